"""``wr2l export RUN_DIR`` (the policy as one numpy ``.npz``) and ``wr2l play RUN_DIR [--gym]`` (its returns in
MJX, and in Gymnasium's own environment under the same φ); see :mod:`wr2l_jax.transfer`."""

from __future__ import annotations

import argparse
import math
import os
import sys


def cmd_export(args: argparse.Namespace) -> int:
    # Imported here so that `wr2l --help` and the other commands do not pay for JAX and the tasks.
    from wr2l_jax.evaluation.runs import load_run
    from wr2l_jax.train.run import load_config
    from wr2l_jax.transfer import run_policy

    load_config(args.run)  # a missing or broken config.json named before anything is built
    out = args.out or os.path.join(args.run, "policy.npz")
    policy = run_policy(load_run(args.run))
    policy.save(out)
    about = policy.metadata()
    print(
        f"wrote {out}: {about['task']} ({about['gym_id']}), actor {about['policy']['actor_layers']} "
        f"{about['policy']['activation']}, phi0 {about['phi0'] or 'the model reference'}, "
        f"profile {about['profile']}"
    )
    return 0


def add_export(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write a run's policy (weights, observation statistics, metadata) to one .npz "
        "that runs with numpy alone (wr2l_jax.export.NumpyPolicy)",
    )
    p.add_argument("run", metavar="RUN_DIR", help="a run directory of `wr2l train`")
    p.add_argument("--out", default=None, help="the .npz to write (default RUN_DIR/policy.npz)")
    p.set_defaults(func=cmd_export)


def parse_phi(text: str) -> tuple[str, float]:
    """``"NAME=V"`` -> ``(NAME, V)``, e.g. ``"pole.length=1.2"``."""
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name.strip() or not math.isfinite(number):
        raise ValueError(
            f"--phi {text!r} is not NAME=V with a finite number V (e.g. pole.length=1.2); the names "
            f"are listed by `wr2l params ENV`"
        )
    return name.strip(), number


def _row(label: str, episodes) -> str:
    r = episodes.returns
    return f"{label:<24}{r.mean():>10.1f}{r.std():>9.1f}{r.min():>9.1f}{r.max():>9.1f}{episodes.lengths.mean():>13.1f}"


def _difference(label: str, jax_episodes, gym) -> str:
    """The gap of the two mean returns beside its standard error (the episode noise of both)."""
    n = len(gym.returns)
    error = math.sqrt((jax_episodes.returns.var(ddof=1) + gym.returns.var(ddof=1)) / n) if n > 1 else math.nan
    gap = gym.returns.mean() - jax_episodes.returns.mean()
    return f"Gymnasium - {label} mean return: {gap:+.1f} (standard error {error:.1f})"


def cmd_play(args: argparse.Namespace) -> int:
    from wr2l_jax.evaluation.runs import load_run
    from wr2l_jax.gym_twin import VideoError, model_with, record_video
    from wr2l_jax.train.run import load_config
    from wr2l_jax.transfer import gym_episodes, mjx_episodes, run_policy

    for name, low in (("episodes", 1), ("seed", 0)):
        if getattr(args, name) < low:
            raise ValueError(f"--{name} = {getattr(args, name)}; allowed: an integer >= {low}")
    if args.video and not args.gym:
        raise ValueError("--video records Gymnasium's rendering; allowed: --video with --gym")
    phi = dict(parse_phi(t) for t in args.phi)
    load_config(args.run)  # a missing or broken config.json named before anything is built
    run = load_run(args.run)
    values = {**run.phi0, **phi}
    policy = run_policy(run)
    shown = ", ".join(f"{k}={v:g}" for k, v in values.items()) or "the model reference"
    profile = f", solver profile {policy.meta['profile']}" if policy.meta["profile"] else ""
    print(f"{run.label} on {run.config.env}, phi: {shown}{profile}, {args.episodes} episodes, seed {args.seed}")
    print(f"{'simulator':<24}{'mean':>10}{'std':>9}{'min':>9}{'max':>9}{'mean length':>13}")
    task = run.task
    model = model_with(task, values)
    label = "MJX" if policy.meta["profile"] else "JAX"  # the cart-poles are plain JAX, with no solver profile
    mjx = mjx_episodes(task, run.policy_fn(), model, args.episodes, args.seed)
    print(_row(label, mjx), flush=True)
    if not args.gym:
        return 0
    gym = gym_episodes(task, policy, model, args.episodes, args.seed)
    print(_row(policy.meta["gym_id"], gym))
    print(_difference(label, mjx, gym), flush=True)
    if args.video:
        try:
            frames = record_video(task, model, policy, args.seed, args.video)
        except VideoError as err:
            print(f"wr2l: no video: {err}", file=sys.stderr)
            return 4
        print(f"wrote {args.video} ({frames} frames)")
    return 0


def add_play(sub) -> None:
    p = sub.add_parser(
        "play",
        help="a run's deterministic policy: its returns in MJX and, with --gym, in "
        "Gymnasium's own environment under the same phi",
    )
    p.add_argument("run", metavar="RUN_DIR", help="a run directory of `wr2l train`")
    p.add_argument(
        "--gym",
        action="store_true",
        help="also play the exported numpy policy in Gymnasium's v5 environment on CPU MuJoCo "
        "(CartPole-v1 for the cart-poles) with the same phi and solver profile",
    )
    p.add_argument(
        "--phi",
        action="append",
        default=[],
        metavar="NAME=V",
        help="a dynamics parameter (repeatable), on top of the run's phi0 overrides",
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes in each simulator (default 20)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="MJX keys PRNGKey(S); Gymnasium episode i resets with seed S + i (default 0)",
    )
    p.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4",
        help="with --gym: record one Gymnasium episode (needs MUJOCO_GL=egl or osmesa, and imageio[ffmpeg])",
    )
    p.set_defaults(func=cmd_play)
