"""``wr2l eval RUN_DIR [RUN_DIR ...]``: robustness of trained policies on test systems (see :func:`add_eval`).

Exactly one source of test systems: ``--sweep NAME=LO:HI:N`` (repeatable: several make their full grid),
``--grid FILE.json`` (a list of ``{name: value}``; unnamed parameters at the run's φ0), or ``--random N`` with
``--set SET --scale S`` (each coordinate of SET uniform within ±S relative around φ0, clipped to its bounds).
Writes ``eval.json``, ``eval.csv`` and ``eval.png`` (formats: :mod:`wr2l_jax.evaluation.report`) into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from collections import Counter

from wr2l_jax.cli.common import add_devices_option, preset_of


def _systems_builder(args: argparse.Namespace):
    """``build(task, phi0) -> TestSystems`` for the one source of systems the arguments name."""
    from wr2l_jax.evaluation import grid_systems, parse_sweep, random_systems, sweep_systems

    given = [
        flag
        for flag, value in (("--sweep", args.sweep), ("--grid", args.grid), ("--random", args.random))
        if value is not None
    ]
    if len(given) != 1:
        raise ValueError(f"give exactly one of --sweep, --grid, --random (got {', '.join(given) or 'none'})")
    if args.random is None and (args.set is not None or args.scale is not None):
        raise ValueError("--set and --scale go with --random N")
    if args.sweep is not None:
        sweeps = [parse_sweep(s) for s in args.sweep]
        return lambda task, phi0: sweep_systems(task, sweeps, phi0)
    if args.grid is not None:
        try:
            with open(args.grid) as f:
                entries = json.load(f)
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"--grid {args.grid}: {err}") from None
        return lambda task, phi0: grid_systems(task, entries, phi0)
    set_name = args.set or "high"
    if "," in set_name:
        set_name = set_name.split(",")
    scale = 0.5 if args.scale is None else args.scale
    return lambda task, phi0: random_systems(task, args.random, set_name, scale, args.systems_seed, phi0)


def run_labels(configs: list, paths: list[str]) -> list[str]:
    """Each run's label, ``algorithm setting seed S`` (``wr2l ε=0.01 seed 0``), with what tells apart runs that
    would share one: their preset or budget (``wr2l ε=0.01 smoke seed 0``), else their directory's name, else
    its path."""
    from wr2l_jax.evaluation.runs import algo_label

    def tell(labels: list[str], extra) -> list[str]:
        counts = Counter(labels)
        return [
            extra(c, path, label) if counts[label] > 1 else label
            for c, path, label in zip(configs, paths, labels, strict=True)
        ]

    labels = tell(
        [f"{algo_label(c)} seed {c.seed}" for c in configs],
        lambda c, _, __: f"{algo_label(c)} {preset_of(c)} seed {c.seed}",
    )
    named = tell(labels, lambda _, path, label: f"{label} ({os.path.basename(os.path.normpath(path))})")
    if len(set(named)) == len(named):
        return named
    return tell(labels, lambda _, path, label: f"{label} ({os.path.abspath(path)})")


def cmd_eval(args: argparse.Namespace) -> int:
    from wr2l_jax import sharding

    sharding.initialize_distributed()  # before anything touches a device
    import jax

    from wr2l_jax.evaluation.report import plot_systems, series_of, write_csv, write_json
    from wr2l_jax.evaluation.runs import evaluate_runs, load_run
    from wr2l_jax.train.run import load_config

    build = _systems_builder(args)
    for name in ("episodes", "max_steps"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} = {getattr(args, name)}; allowed: an integer >= 1")
    mesh = sharding.make_mesh(args.devices)
    labels = run_labels([load_config(path) for path in args.runs], args.runs)  # a broken config.json named first
    runs = [dataclasses.replace(load_run(path), label=label) for path, label in zip(args.runs, labels, strict=True)]
    out = args.out or os.path.join(args.runs[0], "eval")
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    evaluations = evaluate_runs(
        runs,
        build,
        jax.random.PRNGKey(args.seed),
        episodes=args.episodes,
        max_steps=args.max_steps,
        chunk_size=args.chunk_size,
        progress=True,
        mesh=mesh,
    )
    wall = time.perf_counter() - t0
    for e, run in zip(evaluations, runs, strict=True):
        e.meta["label"] = run.label  # the evaluation's meta labels a run by its config alone
    env = runs[0].config.env
    write_json(os.path.join(out, "eval.json"), evaluations, env=env, episodes=args.episodes, max_steps=args.max_steps)
    write_csv(os.path.join(out, "eval.csv"), evaluations)
    plot_systems(
        os.path.join(out, "eval.png"),
        evaluations[0].systems,
        series_of(evaluations),
        title=f"{env}: {evaluations[0].systems.kind} of {', '.join(evaluations[0].systems.named)}",
    )
    for e in evaluations:
        s = e.to_json()["summary"]
        print(
            f"{e.meta['label']}: at φ0 {s['nominal']:.1f}  mean {s['mean']:.1f}  worst {s['worst']:.1f}  "
            f"CVaR10 {s['cvar10']:.1f}  ({s['num_systems']} systems × {s['episodes']} episodes)"
        )
    print(f"wrote {out}/eval.json, eval.csv, eval.png in {wall:.1f} s (compile included)")
    return 0


def add_eval(sub) -> None:
    """Register ``wr2l eval`` on the subparsers ``sub``."""
    p = sub.add_parser(
        "eval",
        help="evaluate trained runs on swept, listed or random test systems",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories of `wr2l train` (one task)")
    p.add_argument(
        "--sweep",
        action="append",
        default=None,
        metavar="NAME=LO:HI:N",
        help="N evenly spaced values of a parameter from LO to HI; repeat for a full grid",
    )
    p.add_argument("--grid", default=None, metavar="FILE.json", help='JSON list of systems [{"name": value}, ...]')
    p.add_argument("--random", type=int, default=None, metavar="N", help="N random systems around φ0")
    p.add_argument(
        "--set", default=None, help="parameters --random varies: a named set or comma-separated names (default high)"
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help="--random half-width relative to φ0: φ0·(1 + S·U[-1, 1]) per coordinate (default 0.5)",
    )
    p.add_argument("--systems-seed", type=int, default=0, help="seed of the --random draw")
    p.add_argument("--episodes", type=int, default=20, help="episodes per system (default 20)")
    p.add_argument("--max-steps", type=int, default=1000, help="step cap of an episode (default 1000)")
    p.add_argument("--chunk-size", type=int, default=None, help="systems per compiled chunk (default: ~8k worlds)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes' resets (common to every system)")
    p.add_argument("--out", default=None, help="output directory (default RUN_DIR/eval of the first run)")
    add_devices_option(p)
    p.set_defaults(func=cmd_eval)
