"""``wr2l train --env ENV [...]``: train WR²L or a baseline into a run directory (:func:`add_train`)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from wr2l_jax import sharding
from wr2l_jax.envs import TASK_NAMES
from wr2l_jax.train.algorithms import ALGORITHMS


def train_overrides(args: argparse.Namespace) -> dict:
    """The config changes ``wr2l train``'s flags ask for, as dotted paths (``--set`` last, so it wins)."""
    from wr2l_jax.config_paths import parse_assignments

    flags = {
        "algo": args.algo,
        "seed": args.seed,
        "wr2l.epsilon": args.epsilon,
        "randomization.half_width": args.randomize,
        "randomization.fraction": args.epopt_fraction,
        "randomization.candidates": args.epopt_candidates,
        "learner.hyper.alpha": args.alpha,
        "learner.adv_force": args.adv_force,
    }
    if args.algo == "epopt-traj":  # its CVaR fraction belongs to its learner
        flags["learner.fraction"] = flags.pop("randomization.fraction")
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
            print(
                "wr2l: no accelerator found: using the CPU-sized 'smoke' preset (--preset paper for the full run)",
                file=sys.stderr,
            )
    changes = train_overrides(args)
    # The algorithm goes to the preset: a baseline with its own learner gets its settings at the PPO budget there.
    config = preset(args.env, name, algo=changes.pop("algo", "wr2l")).override(changes)
    out = args.out or os.path.join("runs", f"{config.env}-{config.algo}-{name}-seed{config.seed}")
    try:
        summary = train_run(config, out, resume=args.resume, mesh=sharding.make_mesh(args.devices))
    except NonFiniteError as err:
        print(f"wr2l: training stopped: {err}; the last good checkpoint is kept in {out}", file=sys.stderr)
        return 3
    print(json.dumps(summary, indent=2))
    return 0


def add_train(sub) -> None:
    p = sub.add_parser("train", help="train WR2L (or a baseline) and write a run directory")
    p.add_argument("--env", required=True, choices=TASK_NAMES)
    p.add_argument(
        "--algo",
        default="wr2l",
        choices=list(ALGORITHMS),
        help="; ".join(f"{a.name}: {a.description}" for a in ALGORITHMS.values()),
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=("paper", "smoke"),
        help="default: paper with an accelerator, smoke (CPU-sized, minutes) without",
    )
    p.add_argument("--epsilon", type=float, default=None, help="radius of the Wasserstein ball")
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
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    sharding.add_devices_option(p)
    p.set_defaults(func=cmd_train)
