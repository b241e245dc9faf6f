"""The figure scripts' command line: their arguments and where a smoke or paper figure's runs and tables go. The
machinery itself (run naming, training or reusing runs, the evaluation cache, the tables) is
:mod:`wr2l_jax.evaluation.figures`.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile

from wr2l_jax import algorithm_table, compile_cache
from wr2l_jax.config_paths import parse_assignments

# Beside what parser and setup use, the names tests and older scripts reach through this module (F401: unused here).
from wr2l_jax.evaluation.figures import (  # noqa: F401
    DEFAULT_BASELINES,
    EVAL_SIZES,
    Setup,
    applied_overrides,
    run_path,
    seed_series,
    table_rows,
    wr2l_label,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(REPO, "docs", "results")


def parser(description: str, smoke_seeds: int = 1) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    baselines = [name for name in algorithm_table.ENTRIES if name != "wr2l"]  # read now: rows registered since count
    p.add_argument(
        "--preset",
        choices=("smoke", "paper"),
        default="smoke",
        help="smoke: CPU-sized training and test (minutes); paper: the GPU run",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"N seeds per algorithm, from --first-seed on (default 3 for paper, {smoke_seeds} for smoke)",
    )
    p.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="the first seed (default 0): a result re-run on seeds that no choice was made on starts elsewhere, "
        "e.g. --first-seed 10",
    )
    p.add_argument(
        "--starts",
        nargs="+",
        type=int,
        default=None,
        help="WR²L groups by Phase I's multi-start: wr2l.starts = K for each K given (0: the paper's Phase I), "
        "one group each, e.g. --starts 0 6 (default: the preset's)",
    )
    p.add_argument(
        "--runs",
        default=None,
        help="root of the run directories (default runs/ for paper, a temporary directory for smoke)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="where the table and PNGs go (default docs/results/ for paper, a temporary directory for smoke)",
    )
    p.add_argument(
        "--baselines",
        nargs="*",
        choices=baselines,
        default=list(DEFAULT_BASELINES),
        help=f"baselines trained beside WR²L (default: {' '.join(DEFAULT_BASELINES)}); none: WR²L alone",
    )
    p.add_argument(
        "--algos",
        nargs="*",
        choices=("wr2l", *baselines),
        default=None,
        help="train only these algorithms' missing runs in this call (the others enter the table if their runs are "
        "already complete): a figure split over several device calls",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a config field of every run by dotted path, e.g. --set outer_iterations=24 (a smaller budget); the "
        "run directories' names carry it",
    )
    p.add_argument(
        "--eval-size",
        nargs=3,
        type=int,
        metavar=("POINTS", "EPISODES", "MAX_STEPS"),
        default=None,
        help="the test's size instead of the preset's: sweep points per axis, episodes per system, their step cap "
        "(paper: 28 20 1000; smoke: 4 2 200), e.g. a CPU-sized figure's 8 4 400",
    )
    p.add_argument(
        "--as-they-stand",
        action="store_true",
        help="train nothing: evaluate every started run at its latest checkpoint (the notes name how far each "
        "group trained); a group with an unstarted run is left out",
    )
    return p


def _eval_size(args: argparse.Namespace):
    """The preset's test size, with ``--eval-size`` where given (each value an integer >= 1)."""
    size = EVAL_SIZES[args.preset]
    given = getattr(args, "eval_size", None)
    if given is None:
        return size
    if min(given) < 1:
        raise SystemExit(f"--eval-size = {' '.join(map(str, given))}; allowed: three integers >= 1")
    points, episodes, max_steps = given
    return dataclasses.replace(size, points=points, episodes=episodes, max_steps=max_steps)


def setup(args: argparse.Namespace, smoke_seeds: int = 1) -> Setup:
    """Resolve defaults; smoke output never lands in ``docs/results`` unless ``--out`` says so."""
    compile_cache.enable()
    n = args.seeds if args.seeds is not None else (3 if args.preset == "paper" else smoke_seeds)
    if n < 1:
        raise SystemExit(f"--seeds = {n}; allowed: an integer >= 1")
    first = getattr(args, "first_seed", 0)
    if first < 0:
        raise SystemExit(f"--first-seed = {first}; allowed: an integer >= 0")
    starts = getattr(args, "starts", None) or [None]
    if any(k is not None and k < 0 for k in starts):
        raise SystemExit(f"--starts = {' '.join(map(str, starts))}; allowed: integers >= 0")
    if args.preset == "paper":
        runs, out = args.runs or os.path.join(REPO, "runs"), args.out or RESULTS
    else:
        tmp = tempfile.mkdtemp(prefix="wr2l-smoke-")
        runs, out = args.runs or os.path.join(tmp, "runs"), args.out or os.path.join(tmp, "results")
    os.makedirs(out, exist_ok=True)
    overrides = tuple(sorted(parse_assignments(getattr(args, "set", None)).items()))
    algos = getattr(args, "algos", None)
    return Setup(
        args.preset,
        tuple(range(first, first + n)),
        runs,
        out,
        _eval_size(args),
        tuple(args.baselines),
        None if algos is None else tuple(algos),
        overrides,
        bool(getattr(args, "as_they_stand", False)),
        tuple(dict.fromkeys(starts)),
    )
