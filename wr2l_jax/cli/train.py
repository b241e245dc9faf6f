"""``wr2l train --env ENV [...]``: train WR²L or a baseline into a run directory (:func:`add_train`).

``--resume --out DIR`` continues the run in DIR as its ``config.json`` says; a flag that asks for something else
(another ``--env``, ``--algo``, ``--epsilon``, ``--set``, ...) is refused rather than ignored.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

from wr2l_jax import algorithm_table
from wr2l_jax.algorithm_table import Flag
from wr2l_jax.cli.common import add_devices_option, epsilon, preset_of
from wr2l_jax.progress import phase
from wr2l_jax.tasks import TASK_NAMES

# The flags that set one config field each whatever the algorithm: parsed argument -> dotted path. An algorithm's
# own settings have their flags in its row of the algorithm table.
DEFAULT_ALGO = "wr2l"
FIELD_FLAGS = {"seed": "seed", "epsilon": "wr2l.epsilon"}


def _option(dest: str) -> str:
    return f"--{dest.replace('_', '-')}"


def _algorithm_flags() -> dict[str, list[tuple[str, Flag]]]:
    """Each algorithm flag of the table: its ``dest`` -> ``[(algorithm, flag), ...]`` of the rows that have it."""
    out: dict[str, list[tuple[str, Flag]]] = {}
    for entry in algorithm_table.ENTRIES.values():
        for flag in entry.flags:
            out.setdefault(flag.dest, []).append((entry.name, flag))
    return out


def _given_fields(args: argparse.Namespace, algo: str) -> dict[str, tuple[str, Any]]:
    """Each config field a flag sets for ``algo``: dotted path -> (the flag, its value); ``--set`` last, so it
    wins. A flag of another algorithm's settings is refused."""
    from wr2l_jax.config_paths import parse_assignments

    given = {
        path: (_option(name), getattr(args, name))
        for name, path in FIELD_FLAGS.items()
        if getattr(args, name) is not None
    }
    own = {flag.dest: flag for flag in algorithm_table.get(algo).flags}
    for dest, users in _algorithm_flags().items():
        if getattr(args, dest) is None:
            continue
        if dest not in own:
            owners = ", ".join(name for name, _ in users)
            raise ValueError(
                f"{_option(dest)} sets a setting of {owners}, not of algo {algo!r}; allowed: --algo {owners}"
            )
        given[own[dest].path] = (_option(dest), getattr(args, dest))
    if args.params:
        given["params"] = ("--params", args.params if "," not in args.params else tuple(args.params.split(",")))
    return given | {path: (f"--set {path}", value) for path, value in parse_assignments(args.set).items()}


def train_overrides(args: argparse.Namespace, algo: str | None = None) -> dict:
    """The config changes ``wr2l train``'s flags ask for, as dotted paths (``--set`` last, so it wins); ``algo``:
    the algorithm they are for when ``--algo`` is not given (a resumed run's)."""
    fields = _given_fields(args, args.algo or algo or DEFAULT_ALGO)
    return ({"algo": args.algo} if args.algo else {}) | {path: value for path, (_, value) in fields.items()}


def _refuse(out: str, held: str, flag: str, given) -> ValueError:
    return ValueError(
        f"--resume: the run in {out} has {held}, but {flag} asks for {given!r}; drop {flag} to continue the run "
        f"as it is, or use another --out for a new run"
    )


def _check_resume(args: argparse.Namespace, held, out: str) -> None:
    """Refuse a resume whose flags ask for another run than the one ``config.json`` (``held``) describes."""
    from wr2l_jax import config_paths

    for name in ("env", "algo"):
        given = getattr(args, name)
        if given is not None and given != getattr(held, name):
            raise _refuse(out, f"{name} = {getattr(held, name)!r}", f"--{name}", given)
    if args.preset is not None and preset_of(held) != args.preset:
        raise _refuse(out, f"the budget of {preset_of(held)!r}", "--preset", args.preset)
    for path, (flag, value) in _given_fields(args, held.algo).items():
        asked, has = config_paths.get(held.override({path: value}), path), config_paths.get(held, path)
        if asked != has:
            raise _refuse(out, f"{path} = {has!r}", flag, asked)


def check_train(args: argparse.Namespace) -> None:
    """The argument checks that need nothing imported."""
    if args.env is None and not (args.resume and args.out):
        raise ValueError("--env is required; allowed without it: --resume --out DIR (the task of the run in DIR)")


def _number(value) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.1f}"


def format_summary(summary: dict, out: str) -> str:
    """The end of ``wr2l train``: the returns, the wall-clock and where the run is."""
    worst = _number(summary["return_worst"])
    if summary["ball_reach"] is not None and worst != "n/a":
        worst += f" (φ: {', '.join(f'{k}={v:.4g}' for k, v in summary['worst_case_phi'].items())})"
    return "\n".join(
        [
            f"{summary['algo']} on {summary['env']}: {summary['outer_iterations']} outer iterations, "
            f"{summary['env_steps']:,} env steps",
            f"return at φ0 {_number(summary['return_nominal'])}, at the worst case {worst}",
            f"wall-clock {summary['wall_clock_s']:.1f} s (compiling the training chunk {summary['compile_s']:.1f} s, "
            f"training {summary['wall_clock_train_s']:.1f} s)",
            f"run directory: {os.path.abspath(out)}",
        ]
    )


def _config(args: argparse.Namespace, backend: str):
    """The config to train and its run directory: the run's own with ``--resume`` (its flags checked against
    it), else the preset's with the flags' changes."""
    from wr2l_jax.train.config import preset
    from wr2l_jax.train.run import load_config

    what = f"wr2l train: {args.env}, algo {args.algo or DEFAULT_ALGO}"
    out = args.out
    if out is None or not args.resume:
        name = args.preset
        if name is None:
            name = "paper" if backend != "cpu" else "smoke"
            if name == "smoke" and not args.resume:
                print(
                    "wr2l: no accelerator found: using the CPU-sized 'smoke' preset (--preset paper for the full run)",
                    file=sys.stderr,
                )
        with phase(f"{what}, preset {name}, on {backend} — building the task"):
            from wr2l_jax.train.budget import apply_budget

            changes = train_overrides(args)
            config = apply_budget(preset(args.env, name, algo=changes.pop("algo", DEFAULT_ALGO)).override(changes))
        out = out or os.path.join("runs", f"{config.env}-{config.algo}-{name}-seed{config.seed}")
        if not args.resume:
            return config, out
    if not os.path.exists(os.path.join(out, "config.json")):
        raise ValueError(f"--resume: no config.json in {os.path.abspath(out)}; start the run without --resume")
    with phase(f"wr2l train: resuming {out}, on {backend} — building the task"):
        held = load_config(out)
        _check_resume(args, held, out)
    return held, out


def cmd_train(args: argparse.Namespace) -> int:
    with phase(f"wr2l train: {args.env or args.out} — importing JAX and the trainer"):
        from wr2l_jax import sharding

        sharding.initialize_distributed()  # before anything touches a device
        import jax

        from wr2l_jax.train.hooks import NonFiniteError
        from wr2l_jax.train.run import train_run

    config, out = _config(args, jax.default_backend())
    try:
        summary = train_run(config, out, resume=args.resume, mesh=sharding.make_mesh(args.devices))
    except NonFiniteError as err:
        print(f"wr2l: training stopped: {err}; the last good checkpoint is kept in {out}", file=sys.stderr)
        return 3
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary, out))
    return 0


def add_train(sub) -> None:
    p = sub.add_parser("train", help="train WR2L (or a baseline) and write a run directory")
    p.add_argument("--env", default=None, choices=TASK_NAMES, help="the task (required unless --resume --out DIR)")
    entries = algorithm_table.ENTRIES.values()
    p.add_argument(
        "--algo",
        default=None,
        choices=[e.name for e in entries],
        help=f"default {DEFAULT_ALGO}; " + "; ".join(f"{e.name}: {e.description}" for e in entries),
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=("paper", "smoke"),
        help="default: paper with an accelerator, smoke (CPU-sized, minutes) without",
    )
    p.add_argument("--epsilon", type=epsilon, default=None, help="radius ε ≥ 0 of the Wasserstein ball")
    p.add_argument("--params", default=None, help="parameter set (1d, 2d, high, all) or comma-separated names")
    for dest, users in _algorithm_flags().items():
        helps = {flag.help for _, flag in users}
        about = (
            f"{'/'.join(name for name, _ in users)}: {helps.pop()}"
            if len(helps) == 1
            else "; ".join(f"{name}: {flag.help}" for name, flag in users)
        )
        p.add_argument(_option(dest), type=users[0][1].type, default=None, help=about)
    p.add_argument("--seed", type=int, default=None, help="run seed (default the preset's, 0)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any config field by dotted path, repeatable: --set wr2l.hessian=zero_order "
        "--set ppo.hyper.learning_rate=1e-3 --set phi0.torso.density=1500",
    )
    p.add_argument("--out", default=None, help="run directory (default runs/ENV-ALGO-PRESET-seedS)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint, as its config.json says (flags that ask "
        "for something else are refused)",
    )
    p.add_argument("--json", action="store_true", help="end with summary.json's content instead of a short summary")
    add_devices_option(p)
    p.set_defaults(func=cmd_train, check=check_train)
