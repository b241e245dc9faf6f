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

from wr2l_jax.cli.common import add_devices_option, epsilon, preset_of
from wr2l_jax.progress import phase
from wr2l_jax.tasks import TASK_NAMES

# The built-in algorithms as `--algo` offers them, spelled out because their table
# (wr2l_jax.train.algorithms.ALGORITHMS) imports JAX, which `--help` must not wait for; tests/test_cli_behaviour.py
# holds the two equal. An algorithm registered in-process before the parser is built is offered too.
BUILTIN_ALGORITHMS = (
    ("wr2l", "Phase I moves phi to the worst case inside the Wasserstein ball, PPO trains there"),
    ("ppo", "PPO at phi0 (no adversary)"),
    ("dr", "domain randomisation: every episode under its own random phi"),
    ("epopt", "EPOpt: episodes under the worst-scoring fraction of random systems"),
    ("epopt-traj", "EPOpt's trajectory-level CVaR: whole episodes under random systems, PPO on the worst fraction"),
    ("trpo", "TRPO at phi0 (natural gradient by conjugate gradients, KL-constrained line search)"),
    ("rarl", "RARL at phi0: a PPO adversary pushes named bodies with bounded forces, zero-sum"),
    ("ddpg", "DDPG at phi0 (replay buffer on the device, target networks)"),
    ("pr-mdp", "PR-MDP (AR-DDPG): with probability alpha an adversary's action replaces the agent's"),
    ("nr-mdp", "NR-MDP (AR-DDPG): the executed action is (1 - alpha) a + alpha a_adversary"),
)

# The flags that set one config field each: parsed argument -> dotted path.
FIELD_FLAGS = {
    "seed": "seed",
    "epsilon": "wr2l.epsilon",
    "randomize": "randomization.half_width",
    "epopt_fraction": "randomization.fraction",
    "epopt_candidates": "randomization.candidates",
    "alpha": "learner.hyper.alpha",
    "adv_force": "learner.adv_force",
}


def _algorithms() -> dict[str, str]:
    table = sys.modules.get("wr2l_jax.train.algorithms")
    registered = {a.name: a.description for a in table.ALGORITHMS.values()} if table else {}
    return dict(BUILTIN_ALGORITHMS) | registered


def _given_fields(args: argparse.Namespace, algo: str | None) -> dict[str, tuple[str, Any]]:
    """Each config field a flag sets: dotted path -> (the flag, its value); ``--set`` last, so it wins."""
    from wr2l_jax.config_paths import parse_assignments

    given = {
        path: (f"--{name.replace('_', '-')}", getattr(args, name))
        for name, path in FIELD_FLAGS.items()
        if getattr(args, name) is not None
    }
    if algo == "epopt-traj" and "randomization.fraction" in given:  # its CVaR fraction belongs to its learner
        given["learner.fraction"] = given.pop("randomization.fraction")
    if args.params:
        given["params"] = ("--params", args.params if "," not in args.params else tuple(args.params.split(",")))
    return given | {path: (f"--set {path}", value) for path, value in parse_assignments(args.set).items()}


def train_overrides(args: argparse.Namespace, algo: str | None = None) -> dict:
    """The config changes ``wr2l train``'s flags ask for, as dotted paths (``--set`` last, so it wins); ``algo``:
    the algorithm they are for when ``--algo`` is not given (a resumed run's)."""
    fields = _given_fields(args, args.algo or algo)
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
            f"wall-clock {summary['wall_clock_s']:.1f} s (compile {summary['compile_s']:.1f} s, training "
            f"{summary['wall_clock_train_s']:.1f} s)",
            f"run directory: {os.path.abspath(out)}",
        ]
    )


def _config(args: argparse.Namespace, backend: str):
    """The config to train and its run directory: the run's own with ``--resume`` (its flags checked against
    it), else the preset's with the flags' changes."""
    from wr2l_jax.train.config import preset
    from wr2l_jax.train.run import load_config

    what = f"wr2l train: {args.env}, algo {args.algo or 'wr2l'}"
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
            changes = train_overrides(args)
            config = preset(args.env, name, algo=changes.pop("algo", "wr2l")).override(changes)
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

        from wr2l_jax.train.run import NonFiniteError, train_run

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
    algorithms = _algorithms()
    p.add_argument(
        "--algo",
        default=None,
        choices=list(algorithms),
        help="default wr2l; " + "; ".join(f"{name}: {about}" for name, about in algorithms.items()),
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=("paper", "smoke"),
        help="default: paper with an accelerator, smoke (CPU-sized, minutes) without",
    )
    p.add_argument("--epsilon", type=epsilon, default=None, help="radius ε ≥ 0 of the Wasserstein ball")
    p.add_argument("--params", default=None, help="parameter set (1d, 2d, high, all) or comma-separated names")
    p.add_argument(
        "--randomize",
        type=float,
        default=None,
        help="dr/epopt: half-width of the box of random phi, relative to phi0 (default 0.5)",
    )
    p.add_argument(
        "--epopt-fraction",
        type=float,
        default=None,
        help="epopt: the worst fraction of the candidates PPO trains on (default 0.1)",
    )
    p.add_argument(
        "--epopt-candidates",
        type=int,
        default=None,
        help="epopt: random systems scored per outer iteration (default 64)",
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=None,
        help="pr-mdp/nr-mdp: the adversary's probability (PR) or mixture weight (NR) (default 0.1)",
    )
    p.add_argument(
        "--adv-force",
        type=float,
        default=None,
        help="rarl: the bound of every force component the adversary applies, in newtons (default 5)",
    )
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
