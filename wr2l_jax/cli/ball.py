"""``wr2l ball ENV_OR_RUN --epsilon E [E ...]``: what a Wasserstein ball of radius ε reaches, in parameter units.

For an environment name the ball is built as ``wr2l train`` would build it from the preset (``--params``,
``--hessian``, ``--state-scale``, ``--seed`` as there); for a run directory, from its ``config.json`` (the same
bucket and H0 as the run's). Prints H0's eigenvalues and, per ε, each parameter's reach alone and anywhere in the
quadratic model's ball, and alone in the ball of the measured W (what Phase I reaches with ``constraint="measured"``;
:mod:`wr2l_jax.ball_reach`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

from wr2l_jax.cli.common import epsilon
from wr2l_jax.tasks import TASK_NAMES


def _config(args: argparse.Namespace):
    from wr2l_jax.train.config import preset
    from wr2l_jax.train.run import load_config

    if os.path.isdir(args.target):
        if not os.path.exists(os.path.join(args.target, "config.json")):
            raise ValueError(
                f"{args.target} is not a run directory: no config.json; allowed: a run directory or "
                f"one of {', '.join(TASK_NAMES)}"
            )
        return dataclasses.replace(load_config(args.target), algo="wr2l")
    if args.target not in TASK_NAMES:
        raise ValueError(f"{args.target!r} is neither a run directory nor a task; allowed: {', '.join(TASK_NAMES)}")
    overrides = {"seed": args.seed} | ({"params": args.params} if args.params else {})
    config = preset(args.target, args.preset, algo="wr2l", **overrides)
    wr2l = {k: v for k, v in (("hessian", args.hessian), ("state_scale", args.state_scale)) if v is not None}
    return dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, **wr2l))


def cmd_ball(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from wr2l_jax.ball_reach import ball_reach, format_reach, measured_reach
    from wr2l_jax.train.trainer import make_train

    config = _config(args)
    trainer = make_train(config)
    k_ball, _, _ = trainer.init_keys(jax.random.PRNGKey(config.seed))
    ball, bucket, floored = jax.jit(trainer.initial_ball)(k_ball)
    names = trainer.parameterization.names
    units = [trainer.task.param_spec.entry(n).unit for n in names]
    eigenvalues = np.linalg.eigvalsh(np.asarray(ball.hessian))
    w = config.wr2l
    epsilons = args.epsilon or [w.epsilon]
    reaches = {eps: ball_reach(ball, trainer.coords, eps) for eps in epsilons}
    measured = measured_reach(trainer.wasserstein(bucket), ball, trainer.coords, epsilons)
    if args.json:
        print(
            json.dumps(
                {
                    "env": config.env,
                    "params": list(names),
                    "hessian": w.hessian,
                    "state_scale": w.state_scale,
                    "bucket": [w.bucket_envs, w.bucket_steps],
                    "h0": np.asarray(ball.hessian).tolist(),
                    "eigenvalues": eigenvalues.tolist(),
                    "floored": int(floored),
                    "reach": {
                        f"{eps:g}": {k: v.tolist() for k, v in r._asdict().items()}
                        | {"measured_low": measured[eps][0].tolist(), "measured_high": measured[eps][1].tolist()}
                        for eps, r in reaches.items()
                    },
                },
                indent=2,
            )
        )
        return 0
    print(
        f"{config.env}, parameters {', '.join(names)}; H0 by {w.hessian} on a {w.bucket_envs}×{w.bucket_steps} "
        f"bucket at φ0, state scale {w.state_scale}, seed {config.seed}"
    )
    print(
        f"H0 eigenvalues (normalised coordinates x = (φ − φ0)/scale): "
        f"{', '.join(f'{v:.4g}' for v in eigenvalues)}; floored: {int(floored)}"
    )
    for eps, reach in reaches.items():
        print()
        print(format_reach(reach, names, units, eps, measured[eps]))
    return 0


def add_ball(sub) -> None:
    p = sub.add_parser("ball", help="what a Wasserstein ball of radius epsilon reaches, in parameter units")
    p.add_argument("target", metavar="ENV_OR_RUN", help="a task name or a run directory")
    p.add_argument("--epsilon", type=epsilon, nargs="+", default=None, help="radii ε ≥ 0 (default: the config's)")
    p.add_argument(
        "--preset",
        default="paper",
        choices=("paper", "smoke"),
        help="for a task name: the preset whose bucket and H0 settings are used (default paper)",
    )
    p.add_argument("--params", default=None, help="for a task name: the parameter set (default the preset's)")
    p.add_argument("--hessian", default=None, choices=("gauss_newton", "zero_order"))
    p.add_argument("--state-scale", default=None, choices=("raw", "bucket_std"))
    p.add_argument("--seed", type=int, default=0, help="for a task name: the run seed (its bucket's draw)")
    p.add_argument("--json", action="store_true", help="print H0, its eigenvalues and the reach as JSON")
    p.set_defaults(func=cmd_ball)
