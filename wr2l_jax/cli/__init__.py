"""The ``wr2l`` command line: ``wr2l params ENV``; further subcommands register themselves in :data:`COMMANDS`."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable

from wr2l_jax import compile_cache, sharding
from wr2l_jax.ball_cli import add_ball
from wr2l_jax.bench_cli import add_bench
from wr2l_jax.envs import TASK_NAMES, make
from wr2l_jax.eval_cli import add_eval
from wr2l_jax.export_cli import add_export, add_play
from wr2l_jax.train.algorithms import ALGORITHMS


def _params_rows(task, set_name: str | None) -> list[dict]:
    spec = task.param_spec
    names = spec.resolve(set_name) if set_name else spec.names
    return [{**spec.entry(n).as_row(), "sets": spec.sets_of(n)} for n in names]


def format_params_table(task, set_name: str | None = None) -> str:
    """The parameter table of a task as aligned text (name, unit, reference, low, high, sets)."""
    rows = _params_rows(task, set_name)
    header = ("name", "unit", "reference", "low", "high", "sets")
    cells = [header] + [
        (r["name"], r["unit"], f"{r['reference']:.6g}", f"{r['low']:.6g}", f"{r['high']:.6g}", ",".join(r["sets"]))
        for r in rows
    ]
    widths = [max(len(c[i]) for c in cells) for i in range(len(header))]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(len(header))).rstrip() for c in cells]
    sets = "; ".join(f"{k} ({len(v)}): {', '.join(v)}" for k, v in task.param_spec.sets.items())
    return "\n".join([*lines, "", f"sets: {sets}"])


def cmd_params(args: argparse.Namespace) -> int:
    task = make(args.env)
    if args.json:
        print(json.dumps(_params_rows(task, args.set), indent=2))
    else:
        print(format_params_table(task, args.set))
    return 0


def _add_params(sub) -> None:
    p = sub.add_parser("params", help="list a task's dynamics parameters and named sets")
    p.add_argument("env", choices=TASK_NAMES)
    p.add_argument("--set", default=None, help="only the parameters of this named set (1d, 2d, high, all)")
    p.add_argument("--json", action="store_true", help="print a JSON list of {name, unit, reference, low, high, sets}")
    p.set_defaults(func=cmd_params)


def train_overrides(args: argparse.Namespace) -> dict:
    """The config changes ``wr2l train``'s flags ask for, as dotted paths (``--set`` last, so it wins)."""
    from wr2l_jax.config_paths import parse_assignments

    flags = {"algo": args.algo, "seed": args.seed, "wr2l.epsilon": args.epsilon,
             "randomization.half_width": args.randomize, "randomization.fraction": args.epopt_fraction,
             "randomization.candidates": args.epopt_candidates}
    changes = {k: v for k, v in flags.items() if v is not None}
    if args.params:
        changes["params"] = args.params if "," not in args.params else tuple(args.params.split(","))
    return changes | parse_assignments(args.set)


def cmd_train(args: argparse.Namespace) -> int:
    sharding.initialize_distributed()  # before anything touches a device
    import jax

    from wr2l_jax.train.config import preset
    from wr2l_jax.train.run import NonFiniteError, train_run

    name = args.preset
    if name is None:
        name = "paper" if jax.default_backend() != "cpu" else "smoke"
        if name == "smoke":
            print("wr2l: no accelerator found: using the CPU-sized 'smoke' preset (--preset paper for the full run)",
                  file=sys.stderr)
    config = preset(args.env, name).override(train_overrides(args))
    out = args.out or os.path.join("runs", f"{config.env}-{config.algo}-{name}-seed{config.seed}")
    try:
        summary = train_run(config, out, resume=args.resume, mesh=sharding.make_mesh(args.devices))
    except NonFiniteError as err:
        print(f"wr2l: training stopped: {err}; the last good checkpoint is kept in {out}", file=sys.stderr)
        return 3
    print(json.dumps(summary, indent=2))
    return 0


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train WR2L (or a baseline) and write a run directory")
    p.add_argument("--env", required=True, choices=TASK_NAMES)
    p.add_argument("--algo", default="wr2l", choices=list(ALGORITHMS),
                   help="; ".join(f"{a.name}: {a.description}" for a in ALGORITHMS.values()))
    p.add_argument("--preset", default=None, choices=("paper", "smoke"),
                   help="default: paper with an accelerator, smoke (CPU-sized, minutes) without")
    p.add_argument("--epsilon", type=float, default=None, help="radius of the Wasserstein ball")
    p.add_argument("--params", default=None, help="parameter set (1d, 2d, high, all) or comma-separated names")
    p.add_argument("--randomize", type=float, default=None,
                   help="dr/epopt: half-width of the box of random phi, relative to phi0 (default 0.5)")
    p.add_argument("--epopt-fraction", type=float, default=None,
                   help="epopt: the worst fraction of the candidates PPO trains on (default 0.1)")
    p.add_argument("--epopt-candidates", type=int, default=None,
                   help="epopt: random systems scored per outer iteration (default 64)")
    p.add_argument("--seed", type=int, default=None, help="run seed (default the preset's, 0)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="any config field by dotted path, repeatable: --set wr2l.hessian=zero_order "
                        "--set ppo.hyper.learning_rate=1e-3 --set phi0.torso.density=1500")
    p.add_argument("--out", default=None, help="run directory (default runs/ENV-ALGO-PRESET-seedS)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    sharding.add_devices_option(p)
    p.set_defaults(func=cmd_train)


# Each entry adds one subcommand to the parser.
COMMANDS: list[Callable] = [_add_params, _add_train, add_eval, add_bench, add_ball, add_export, add_play]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wr2l", description="Wasserstein Robust RL on JAX + MuJoCo MJX")
    parser.add_argument("--compile-cache", metavar="DIR", default=None,
                        help=f"persistent compilation cache (default ${compile_cache.ENV} or ~/.cache/wr2l_jax/xla)")
    parser.add_argument("--no-compile-cache", action="store_true", help="compile every program afresh")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.no_compile_cache:
        compile_cache.enable(args.compile_cache)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"wr2l: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
