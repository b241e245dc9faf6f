"""Shared pieces of the paper-figure scripts: arguments, training (or reusing) runs, evaluating groups of seeds,
aggregating over seeds, and the markdown table.

Every script trains WR²L and the baselines from the same :func:`wr2l_jax.train.config.preset` (so the same
budget and seeds: ``algo="ppo"`` only drops Phase I; the sampling baselines ``dr`` and ``epopt`` drop it too and
draw random systems of the same parameter set, :mod:`wr2l_jax.train.randomization`), evaluates each seed's
deterministic policy on the same test systems with the same episode keys, and reports per algorithm the mean ±
std over seeds of: the return at φ0, the mean over systems, the worst system, and the lower-10 % mean (CVaR10).
Plots draw the mean over seeds of each system's return with the std over seeds as the band.

A run directory that already holds ``summary.json`` is reused, so an interrupted script picks up where it stopped
and a paper run trained elsewhere can be dropped into ``--runs``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wr2l_jax.evaluation.core import summarize
from wr2l_jax.evaluation.report import Series, plot_systems
from wr2l_jax.evaluation.runs import RunEvaluation, algo_label, evaluate_runs, load_run
from wr2l_jax.train.config import preset
from wr2l_jax.train.run import train_run

BASELINES = ("ppo", "dr", "epopt")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(REPO, "docs", "results")


@dataclasses.dataclass(frozen=True)
class EvalSize:
    """How big the test is: episodes per system, their step cap, sweep points per axis, random systems."""

    episodes: int
    max_steps: int
    points: int
    random: int


# paper: the paper's protocol (20 episodes of at most 1,000 steps; 1,000 random systems). smoke: a CPU check.
EVAL_SIZES = {"paper": EvalSize(episodes=20, max_steps=1000, points=28, random=1000),
              "smoke": EvalSize(episodes=2, max_steps=200, points=4, random=16)}


def parser(description: str, smoke_seeds: int = 1) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=("smoke", "paper"), default="smoke",
                   help="smoke: CPU-sized training and test (minutes); paper: the GPU run")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"seeds 0..N-1 per algorithm (default 3 for paper, {smoke_seeds} for smoke)")
    p.add_argument("--runs", default=None, help="root of the run directories (default runs/ for paper, "
                                                "a temporary directory for smoke)")
    p.add_argument("--out", default=None, help="where the table and PNGs go (default docs/results/ for paper, "
                                               "a temporary directory for smoke)")
    p.add_argument("--baselines", nargs="*", choices=BASELINES, default=list(BASELINES),
                   help="baselines trained beside WR²L (default: all); none: WR²L alone")
    return p


@dataclasses.dataclass(frozen=True)
class Setup:
    preset: str
    seeds: tuple[int, ...]
    runs: str
    out: str
    size: EvalSize
    baselines: tuple[str, ...] = BASELINES


def setup(args: argparse.Namespace, smoke_seeds: int = 1) -> Setup:
    """Resolve defaults; smoke output never lands in ``docs/results`` unless ``--out`` says so."""
    n = args.seeds if args.seeds is not None else (3 if args.preset == "paper" else smoke_seeds)
    if n < 1:
        raise SystemExit(f"--seeds = {n}; allowed: an integer >= 1")
    if args.preset == "paper":
        runs, out = args.runs or os.path.join(REPO, "runs"), args.out or RESULTS
    else:
        tmp = tempfile.mkdtemp(prefix="wr2l-smoke-")
        runs, out = args.runs or os.path.join(tmp, "runs"), args.out or os.path.join(tmp, "results")
    os.makedirs(out, exist_ok=True)
    return Setup(args.preset, tuple(range(n)), runs, out, EVAL_SIZES[args.preset], tuple(args.baselines))


def ensure_run(s: Setup, env: str, algo: str, seed: int, **overrides) -> str:
    """The run directory of one (env, algo, seed, overrides) under ``s.runs``; trained unless already finished."""
    config = preset(env, s.preset, algo=algo, seed=seed, **overrides)
    params = config.params if isinstance(config.params, str) else "-".join(config.params)
    r = config.randomization
    detail = {"wr2l": f"-eps{config.wr2l.epsilon:g}", "dr": f"-r{r.half_width:g}",
              "epopt": f"-r{r.half_width:g}-f{r.fraction:g}"}.get(algo, "")
    path = os.path.join(s.runs, f"{env}-{params}-{algo}{detail}-{s.preset}-seed{seed}")
    if not os.path.exists(os.path.join(path, "summary.json")):
        print(f"training {os.path.basename(path)}", file=sys.stderr)
        train_run(config, path, resume=os.path.exists(os.path.join(path, "config.json")))
    return path


def baseline_groups(s: Setup, env: str, params: str) -> dict[str, list[str]]:
    """The run directories of the chosen baselines (label -> one per seed); DR randomises ``params``."""
    return {algo_label(preset(env, s.preset, algo=b)): [ensure_run(s, env, b, seed, params=params) for seed in s.seeds]
            for b in s.baselines}


def with_epsilon(env: str, preset_name: str, epsilon: float) -> dict[str, Any]:
    """The override that sets ε of a preset."""
    wr2l = preset(env, preset_name).wr2l
    return {"wr2l": dataclasses.replace(wr2l, epsilon=epsilon)}


def evaluate_groups(
    groups: dict[str, Sequence[str]], build: Callable, s: Setup, seed: int = 0
) -> dict[str, list[RunEvaluation]]:
    """Evaluate every group (label -> run directories, one per seed) on ``build(task, phi0)``."""
    import jax

    paths = [p for ps in groups.values() for p in ps]
    evaluations = evaluate_runs([load_run(p) for p in paths], build, jax.random.PRNGKey(seed),
                                episodes=s.size.episodes, max_steps=s.size.max_steps, progress=True)
    by_path = dict(zip(paths, evaluations, strict=True))
    return {label: [by_path[p] for p in ps] for label, ps in groups.items()}


def evaluate_and_plot(
    groups: dict[str, Sequence[str]], build: Callable, s: Setup, png_name: str, title: str
) -> dict[str, list[RunEvaluation]]:
    """:func:`evaluate_groups`, then one plot of every group's seed-mean in ``s.out/png_name``."""
    results = evaluate_groups(groups, build, s)
    systems = next(iter(results.values()))[0].systems
    plot_systems(os.path.join(s.out, png_name), systems, [seed_series(k, v) for k, v in results.items()], title=title)
    return results


def seed_series(label: str, evaluations: Sequence[RunEvaluation]) -> Series:
    """Mean over seeds of each system's mean return, with the std over seeds as the band."""
    means = np.stack([e.result.mean for e in evaluations])
    return Series(f"{label} ({len(evaluations)} seeds)", means.mean(0), means.std(0))


def table_rows(groups: dict[str, list[RunEvaluation]]) -> list[list[str]]:
    """One markdown row per group: nominal, mean, worst, CVaR10 as mean ± std over seeds."""
    rows = []
    for label, evaluations in groups.items():
        summaries = [summarize(e.result) for e in evaluations]
        cells = []
        for k in ("nominal", "mean", "worst", "cvar10"):
            v = np.array([s[k] for s in summaries])
            cells.append(f"{v.mean():.1f} ± {v.std():.1f}")
        rows.append([label, str(len(evaluations)), *cells])
    return rows


def write_markdown(path: str, title: str, notes: str, sections: Sequence[tuple[str, list[list[str]]]]) -> None:
    header = "| algorithm | seeds | return at φ0 | mean | worst | CVaR10 |\n|---|---|---|---|---|---|\n"
    with open(path, "w") as f:
        f.write(f"# {title}\n\n{notes}\n")
        for heading, rows in sections:
            f.write(f"\n## {heading}\n\n{header}")
            f.writelines("| " + " | ".join(r) + " |\n" for r in rows)
    print(f"wrote {path}")
