"""The paper figures' machinery: where a figure's runs live (:func:`run_path`), training or reusing them
(:func:`ensure_runs`), evaluating groups of seeds with a per-run evaluation cache (:func:`evaluate_groups`),
aggregating over seeds and the markdown table. The scripts in ``experiments/`` are its command lines.

Every figure trains WR²L and the baselines from the same :func:`wr2l_jax.train.config.preset` (so the same
budget and seeds: ``algo="ppo"`` only drops Phase I; the sampling baselines ``dr`` and ``epopt`` drop it too and
draw random systems of the same parameter set, :mod:`wr2l_jax.train.randomization`), evaluates each seed's
deterministic policy on the same test systems with the same episode keys, and reports per algorithm and its number
of seeds, over seeds, the mean ± sample std (``ddof = 1``) [95 % Student-t interval of the mean] of: the return at
φ0, the mean over systems, the worst system, and the lower-10 % mean (CVaR10) (:mod:`wr2l_jax.evaluation.stats`).
Plots draw the mean over seeds of each system's return with the sample std over seeds as the band.

A run directory that already holds ``summary.json`` is reused, so an interrupted figure picks up where it stopped
and a paper run trained elsewhere can be dropped into its runs root.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
from collections.abc import Callable, Sequence

import jax
import numpy as np

from wr2l_jax import config_paths
from wr2l_jax.evaluation.adversary_trace import append_trace_section
from wr2l_jax.evaluation.core import EvalResult, summarize
from wr2l_jax.evaluation.report import Series, plot_systems
from wr2l_jax.evaluation.runs import RunEvaluation, algo_detail, algo_label, config_meta, evaluate_runs, load_run
from wr2l_jax.evaluation.stats import format_summary, holm, sample_std, seed_summary, welch, welch_difference_interval
from wr2l_jax.evaluation.steps import BUDGET_NOTE, budget_cell, steps_cell
from wr2l_jax.train.budget import apply_budget
from wr2l_jax.train.config import TrainConfig, preset
from wr2l_jax.train.run import load_config, train_runs
from wr2l_jax.train.run_dir import latest_checkpoint

DEFAULT_BASELINES = ("ppo", "dr", "epopt")


@dataclasses.dataclass(frozen=True)
class EvalSize:
    """How big the test is: episodes per system, their step cap, sweep points per axis, random systems."""

    episodes: int
    max_steps: int
    points: int
    random: int


# paper: the paper's protocol (20 episodes of at most 1,000 steps; 1,000 random systems). smoke: a CPU check.
EVAL_SIZES = {
    "paper": EvalSize(episodes=20, max_steps=1000, points=28, random=1000),
    "smoke": EvalSize(episodes=2, max_steps=200, points=4, random=16),
}


@dataclasses.dataclass(frozen=True)
class Setup:
    preset: str
    seeds: tuple[int, ...]
    runs: str
    out: str
    size: EvalSize
    baselines: tuple[str, ...] = DEFAULT_BASELINES
    train_algos: tuple[str, ...] | None = None  # None: any algorithm may train
    overrides: tuple[tuple[str, str], ...] = ()
    as_they_stand: bool = False
    starts: tuple[int | None, ...] = (None,)  # WR²L's groups by wr2l.starts; None: the preset's


def applied_overrides(s: Setup, config) -> tuple[tuple[str, str], ...]:
    """The ``--set`` changes that apply to ``config``: all of them, except that a ``learner.*`` setting applies only
    to the runs whose learner has it (``learner.warmup_iterations`` changes EPOpt-traj, not WR²L's PPO)."""
    settable = config_paths.paths(config)
    return tuple((k, v) for k, v in s.overrides if not k.startswith("learner.") or k in settable)


def run_path(s: Setup, config, overrides: tuple[tuple[str, str], ...] = ()) -> str:
    """Where the run of ``config`` lives under ``s.runs`` (its name says env, set, algorithm, setting, seed);
    ``overrides``: the ``--set`` changes it was made with."""
    params = config.params if isinstance(config.params, str) else "-".join(config.params)
    detail = algo_detail(config, "-").replace("ε=", "eps").replace("±", "r").replace(" worst ", "-f")
    detail = detail.replace("α=", "alpha").replace("F=", "force").replace(" from φ0", "-phi0start")
    detail = detail.replace(" ", "-").replace("=", "")  # WR²L's Phase I mode: "eps0.4-starts6"
    if overrides:  # a changed budget or setting is a different run
        detail += "-set" + hashlib.sha1(repr(overrides).encode()).hexdigest()[:8]
    return os.path.join(s.runs, f"{config.env}-{params}-{config.algo}{detail}-{s.preset}-seed{config.seed}")


def ensure_runs(
    s: Setup,
    env: str,
    algo: str,
    seeds: Sequence[int],
    epsilons: Sequence[float | None] = (None,),
    starts: int | None = None,
    **overrides,
) -> dict[float | None, list[str]]:
    """The run directories of ``algo`` for every (ε, seed), ``{ε: [path per seed]}``; the missing ones are trained
    together as one vmapped program (:func:`wr2l_jax.train.run.train_runs`: they differ only in seed and ε).
    ``ε = None`` keeps the preset's, and so does ``starts = None`` its ``wr2l.starts``. A run directory that holds
    ``summary.json`` is reused. An algorithm outside ``s.train_algos`` trains nothing: its groups are ``None``
    unless all their runs are complete."""
    base, changes = _with_overrides(s, env, algo, **overrides)
    if starts is not None:  # a Phase I mode is a WR²L setting, not a --set change: the run's name says it
        base = dataclasses.replace(base, wr2l=dataclasses.replace(base.wr2l, starts=starts))
    base = apply_budget(base)  # --set budget=total: the learner's iterations shrink by the charged steps
    configs = {
        (eps, seed): dataclasses.replace(
            base, seed=seed, wr2l=base.wr2l if eps is None else dataclasses.replace(base.wr2l, epsilon=eps)
        )
        for eps in epsilons
        for seed in seeds
    }
    paths = {k: run_path(s, c, changes) for k, c in configs.items()}
    for k, path in paths.items():
        _check_stored_config(path, configs[k])
    if s.as_they_stand:
        # A checkpoint at outer iteration 0 is init's: nothing of that run is trained yet.
        return {
            eps: None
            if any(latest_checkpoint(paths[(eps, seed)]) in (None, 0) for seed in seeds)
            else [paths[(eps, seed)] for seed in seeds]
            for eps in epsilons
        }
    missing = [k for k, p in paths.items() if not os.path.exists(os.path.join(p, "summary.json"))]
    if missing and s.train_algos is not None and algo not in s.train_algos:
        print(f"{algo}: {len(missing)} run(s) missing and not trained in this call (--algos)", file=sys.stderr)
        return {eps: None for eps in epsilons}
    started = [os.path.exists(os.path.join(paths[k], "config.json")) for k in missing]
    if all(started) or not any(started):
        groups = [missing] if missing else []
    else:  # some were started by an earlier call and some not: they cannot resume as one group
        groups = [[k] for k in missing]
    for group in groups:
        resume = os.path.exists(os.path.join(paths[group[0]], "config.json"))
        print(
            f"training {len(group)} run(s) together: {', '.join(os.path.basename(paths[k]) for k in group)}",
            file=sys.stderr,
        )
        train_runs([configs[k] for k in group], [paths[k] for k in group], resume=resume)
    return {eps: [paths[(eps, seed)] for seed in seeds] for eps in epsilons}


def _check_stored_config(path: str, config: TrainConfig) -> None:
    """Refuse a run directory (to reuse, resume or evaluate) made with another config than this command's: a run's
    name carries its ``--set`` list, not how the code turned it into a config, so a figure could otherwise mix runs
    of two budgets under one label."""
    if not os.path.exists(os.path.join(path, "config.json")):
        return
    stored = load_config(path)
    if stored == config:
        return
    values = [(p, config_paths.get(stored, p), config_paths.get(config, p)) for p in config_paths.paths(config)]
    shown = ", ".join(f"{p} {there!r} there, {here!r} here" for p, there, here in values if there != here)
    raise ValueError(
        f"{path} holds a run made with another config than this command makes ({shown or 'its learner type'}); "
        f"allowed: move that directory aside to train it again, or run the command and code it was made with"
    )


def _trained_step(path: str) -> int | None:
    """The outer iteration run directory ``path``'s policy is from: a finished run's last (its ``summary.json``,
    which travels where checkpoints don't), else its latest checkpoint's."""
    summary = os.path.join(path, "summary.json")
    if os.path.exists(summary):
        with open(summary) as f:
            return int(json.load(f)["outer_iterations"])
    return latest_checkpoint(path)


def progress_note(groups: dict[str, Sequence[str] | None]) -> str:
    """A sentence naming, per group whose runs all exist, the outer iterations its runs reached of their budget
    (runs evaluated as they stand)."""
    parts = []
    for label, paths in groups.items():
        if paths is None:
            continue
        with open(os.path.join(paths[0], "config.json")) as f:
            budget = json.load(f)["outer_iterations"]
        reached = sorted({_trained_step(p) for p in paths})
        parts.append(f"{label} {'/'.join(map(str, reached))} of {budget}")
    return " Runs evaluated as they stand, at their latest checkpoint (outer iterations): " + "; ".join(parts) + "."


def _with_overrides(s: Setup, env: str, algo: str, **overrides):
    """``(config, changes)``: the preset's config of ``algo`` with ``overrides`` and the ``--set`` changes that
    apply to it (a budget change in PPO's units: :func:`~wr2l_jax.train.config.preset`'s ``changes``), and those
    changes."""
    changes = applied_overrides(s, preset(env, s.preset, algo=algo, **overrides))
    return preset(env, s.preset, changes=dict(changes), algo=algo, **overrides), changes


def baseline_groups(s: Setup, env: str, params: str) -> dict[str, list[str]]:
    """The run directories of the chosen baselines (label -> one per seed, seeds trained together); DR
    randomises ``params``. Labels name the setting the runs have (``--set wr2l.epsilon=...`` included)."""
    return {
        algo_label(_with_overrides(s, env, b)[0]): ensure_runs(s, env, b, s.seeds, params=params)[None]
        for b in s.baselines
    }


def wr2l_label(env: str, preset_name: str, epsilon: float | None, starts: int | None = None) -> str:
    """``wr2l ε = E`` with the preset's ε where ``epsilon`` is None, and ``starts = K`` where a multi-start
    Phase I is asked for (``starts = 0`` where the paper's is asked for beside one)."""
    label = f"wr2l ε = {preset(env, preset_name).wr2l.epsilon if epsilon is None else epsilon:g}"
    return label if starts is None else f"{label} starts = {starts}"


def wr2l_groups(
    s: Setup, env: str, params: str, epsilons: Sequence[float | None] = (None,)
) -> dict[str, list[str] | None]:
    """WR²L's groups, ``{label: [path per seed]}``, for every ε and every Phase I mode of ``s.starts``
    (one vmapped program per mode: ``starts`` sets the batch's width)."""
    configured = _with_overrides(s, env, "wr2l")[0].wr2l.epsilon  # the runs' ε where none is given: --set's
    return {
        wr2l_label(env, s.preset, configured if eps is None else eps, starts): paths
        for starts in s.starts
        for eps, paths in ensure_runs(s, env, "wr2l", s.seeds, epsilons, starts, params=params).items()
    }


def _evaluation_cache(path: str, systems, s: Setup, seed: int) -> str:
    """Where a run's returns on ``systems`` (with this episode count, step cap and key) are kept: a small
    ``.npz`` in the run directory, so a figure can be assembled from runs whose checkpoints stayed elsewhere."""
    digest = hashlib.sha1(np.ascontiguousarray(systems.phis, np.float64).tobytes())
    step = _trained_step(path)  # a run trained further is evaluated again
    digest.update(repr((systems.parameterization.names, s.size.episodes, s.size.max_steps, seed, step)).encode())
    return os.path.join(path, "evaluations", f"{digest.hexdigest()[:16]}.npz")


def _cached(path: str, build: Callable, s: Setup, seed: int) -> RunEvaluation | None:
    with open(os.path.join(path, "config.json")) as f:
        config = TrainConfig.from_json(json.load(f))
    systems = build(config.task(), dict(config.phi0))
    cache = _evaluation_cache(path, systems, s, seed)
    if not os.path.exists(cache):
        return None
    with np.load(cache) as data:
        result = EvalResult(
            data["returns"], data["nominal"], data["lengths"], data["nominal_lengths"], int(data["stepped_world_steps"])
        )
    return RunEvaluation(config_meta(path, config), systems, result)


def evaluate_groups(
    groups: dict[str, Sequence[str]], build: Callable, s: Setup, seed: int = 0
) -> dict[str, list[RunEvaluation]]:
    """Every group (label -> run directories, one per seed) on ``build(task, phi0)``: each run's returns come
    from its evaluation cache when present, else from its checkpoint (and are then cached)."""
    paths = [p for ps in groups.values() for p in ps]
    by_path = {p: _cached(p, build, s, seed) for p in paths}
    todo = [p for p, e in by_path.items() if e is None]

    def keep(i: int, evaluation: RunEvaluation) -> None:
        cache = _evaluation_cache(todo[i], evaluation.systems, s, seed)
        os.makedirs(os.path.dirname(cache), exist_ok=True)
        np.savez(cache, **evaluation.result._asdict())
        by_path[todo[i]] = evaluation

    if todo:
        evaluate_runs(
            [load_run(p) for p in todo],
            build,
            jax.random.PRNGKey(seed),
            episodes=s.size.episodes,
            max_steps=s.size.max_steps,
            progress=True,
            on_result=keep,
        )
    return {label: [by_path[p] for p in ps] for label, ps in groups.items()}


def available(groups: dict[str, Sequence[str] | None]) -> dict[str, Sequence[str]]:
    """The groups whose runs all exist (``ensure_runs`` gives ``None`` for the others); names the ones left out."""
    left = [label for label, paths in groups.items() if paths is None]
    if left:
        print(f"not in this table (runs missing): {', '.join(left)}", file=sys.stderr)
    return {label: paths for label, paths in groups.items() if paths is not None}


def evaluate_and_plot(
    groups: dict[str, Sequence[str] | None], build: Callable, s: Setup, png_name: str, title: str
) -> dict[str, list[RunEvaluation]]:
    """:func:`evaluate_groups` of the :func:`available` groups, then one plot of every group's seed-mean in
    ``s.out/png_name``."""
    results = evaluate_groups(available(groups), build, s)
    if results:
        systems = next(iter(results.values()))[0].systems
        series = [seed_series(k, v) for k, v in results.items()]
        plot_systems(os.path.join(s.out, png_name), systems, series, title=title)
    return results


def seed_series(label: str, evaluations: Sequence[RunEvaluation]) -> Series:
    """Mean over seeds of each system's mean return, with the sample std over seeds (``ddof = 1``) as the band
    (NaN, no band, for one seed)."""
    means = np.stack([e.result.mean for e in evaluations])
    return Series(f"{label} ({len(evaluations)} seeds)", means.mean(0), sample_std(means, axis=0))


TABLE_STATISTICS = ("nominal", "mean", "worst", "cvar10")
CELL_NOTE = (
    "Cells: mean ± sample std (ddof = 1) over the row's seeds [95 % Student-t interval of the mean]; one seed: no "
    "spread (n/a). " + BUDGET_NOTE
)


COMPARISON_NOTE = (
    "Against the first row (the reference): Welch's unequal-variance t-test on each seed's mean over the systems, "
    "two-sided, and Holm's adjustment of those p-values for the table's number of comparisons (reject at α where "
    "the Holm p is ≤ α)."
)


def table_rows(groups: dict[str, list[RunEvaluation]]) -> list[list[str]]:
    """One markdown row per group: its label, its number of seeds, then nominal, mean, worst, CVaR10 each as
    ``mean ± std [low, high]`` over seeds (:func:`wr2l_jax.evaluation.stats.seed_summary`), then the runs' budget
    mode and simulated env steps (:mod:`wr2l_jax.evaluation.steps`)."""
    rows = []
    for label, evaluations in groups.items():
        summaries = [summarize(e.result) for e in evaluations]
        cells = [format_summary(seed_summary([s[k] for s in summaries])) for k in TABLE_STATISTICS]
        runs = [e.meta["run"] for e in evaluations if "run" in e.meta]
        rows.append([label, str(len(evaluations)), *cells, budget_cell(runs), steps_cell(runs)])
    return rows


COMPARED = "mean"  # the statistic the comparison table tests: each seed's mean over the test systems


def comparison_rows(groups: dict[str, list[RunEvaluation]]) -> list[list[str]]:
    """Every group against the first (the reference), on each seed's mean over the systems: its label, its per-seed
    values (in seed order), the difference of means with its 95 % Welch interval, Welch's two-sided p and Holm's
    adjusted p over the table's comparisons (:mod:`wr2l_jax.evaluation.stats`); ``n/a`` where a group has one seed.
    The reference's row lists its values alone."""
    per_seed = {label: [summarize(e.result)[COMPARED] for e in evaluations] for label, evaluations in groups.items()}
    (reference, ref_values), *others = per_seed.items()
    tests = {label: welch(v, ref_values) if min(len(v), len(ref_values)) > 1 else None for label, v in others}
    adjusted = dict(zip(tests, holm([math.nan if t is None else t.p for t in tests.values()]), strict=True))
    show = lambda values: " / ".join(f"{v:.1f}" for v in values)  # noqa: E731
    rows = [[f"{reference} (reference)", show(ref_values), "—", "—", "—"]]
    for label, values in others:
        if tests[label] is None:
            rows.append([label, show(values), "n/a", "n/a", "n/a"])
            continue
        low, high = welch_difference_interval(values, ref_values)
        diff = float(np.mean(values) - np.mean(ref_values))
        cells = [f"{diff:+.1f} [{low:+.1f}, {high:+.1f}]", f"{tests[label].p:.3g}", f"{adjusted[label]:.3g}"]
        rows.append([label, show(values), *cells])
    return rows


def episodes_note(size: EvalSize, max_steps: int | None = None) -> str:
    """``N episode(s) of at most M steps per system`` of the test (``max_steps``: a cap below the size's)."""
    steps = size.max_steps if max_steps is None else max_steps
    return f"{size.episodes} episode{'' if size.episodes == 1 else 's'} of at most {steps} steps per system"


def overrides_note(s: Setup) -> str:
    """A sentence naming the ``--set`` changes every run of the figure was trained with (empty without)."""
    if not s.overrides:
        return ""
    changed = ", ".join(f"`{k}={v}`" for k, v in s.overrides)
    scope = (
        " (a `learner.*` setting: the runs whose learner has it)"
        if any(k.startswith("learner.") for k, _ in s.overrides)
        else ""
    )
    return f" Every run's config was changed by {changed}{scope}."


def write_markdown(
    path: str,
    title: str,
    notes: str,
    sections: Sequence[tuple[str, dict[str, list[RunEvaluation]]]],
    traced: dict[str, Sequence[str] | None] | None = None,
) -> None:
    """The figure's table file: ``notes``, then per section (a heading and its groups' evaluations) the table of
    :func:`table_rows` and, for two groups or more, the comparison with the first (:func:`comparison_rows`); then,
    for the WR²L groups ``traced`` (``{label: [run per seed]}``), where each run's adversary went
    (:mod:`wr2l_jax.evaluation.adversary_trace`)."""
    header = (
        "| algorithm | seeds | return at φ0 | mean | worst | CVaR10 | budget | simulated env steps / seed |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    versus = (
        "| algorithm | mean over the systems, per seed | difference from the reference [95 % Welch interval] "
        "| Welch p | Holm p |\n|---|---|---|---|---|\n"
    )
    with open(path, "w") as f:
        f.write(f"# {title}\n\n{notes}\n\n{CELL_NOTE}\n")
        for heading, groups in sections:
            f.write(f"\n## {heading}\n\n{header}")
            f.writelines("| " + " | ".join(r) + " |\n" for r in table_rows(groups))
            if len(groups) > 1:
                f.write(f"\n{COMPARISON_NOTE}\n\n{versus}")
                f.writelines("| " + " | ".join(r) + " |\n" for r in comparison_rows(groups))
    append_trace_section(path, traced or {})
    print(f"wrote {path}")
