"""Fig. 2 of the paper: return against pole length 0.3–3.0, WR²L vs PPO trained at the reference pole (and domain
randomisation of the pole length).

    python experiments/fig2_pendulum.py --preset smoke            # CPU check, ~2 minutes, output in a temp dir
    python experiments/fig2_pendulum.py --preset paper --env inverted_pendulum   # GPU: docs/results/fig2_*
    python experiments/fig2_pendulum.py --preset paper --env inverted_pendulum --epsilons 0.01 0.2   # two ε

The paper calls the task "CartPole" but names it InvertedPendulum in its Table 1 and uses the MuJoCo benchmarks
of OpenAI Gym, so ``inverted_pendulum`` (MJX, Gymnasium's InvertedPendulum-v5, pole length 0.6 m) is the faithful
choice for the paper run; ``cartpole`` (the classic pure-JAX cart-pole, pole length 1.0 m, 500 steps at most) is
the fast stand-in and the smoke default. Both train on the ``1d`` set (pole length) around their own reference.
"""

from __future__ import annotations

import argparse
import os

from common import parser, setup

from wr2l_jax.envs import make
from wr2l_jax.evaluation.figures import (
    baseline_groups,
    episodes_note,
    evaluate_and_plot,
    overrides_note,
    progress_note,
    wr2l_groups,
    write_markdown,
)
from wr2l_jax.evaluation.systems import Sweep, sweep_systems


def arguments() -> argparse.ArgumentParser:
    """The command line (``tests/test_campaign.py`` parses every campaign stage's with it)."""
    p = parser(__doc__, smoke_seeds=2)
    p.add_argument(
        "--env",
        choices=("cartpole", "inverted_pendulum"),
        default=None,
        help="default inverted_pendulum for paper, cartpole for smoke",
    )
    p.add_argument(
        "--epsilons",
        nargs="+",
        type=float,
        default=None,
        help="ε of WR²L, one group each, all trained as one vmapped program (default: the preset's)",
    )
    return p


def main() -> None:
    args = arguments().parse_args()
    s = setup(args, smoke_seeds=2)
    env = args.env or ("inverted_pendulum" if s.preset == "paper" else "cartpole")
    wr2l = wr2l_groups(s, env, "1d", args.epsilons or [None])
    groups = wr2l | baseline_groups(s, env, "1d")
    sweep = Sweep("pole.length", 0.3, 3.0, s.size.points)
    png = f"fig2_{env}_pole_length.png"
    results = evaluate_and_plot(
        groups, lambda task, phi0: sweep_systems(task, [sweep], phi0), s, png, f"{env}: pole length"
    )
    notes = (
        f"{env}, preset `{s.preset}`, pole length {sweep.low}–{sweep.high} m ({sweep.num} systems), "
        f"{episodes_note(s.size, min(s.size.max_steps, make(env).max_steps))}, deterministic policies. "
        f"Mean ± std over seeds. Plot: `{png}`."
    )
    notes += overrides_note(s)
    if s.as_they_stand:
        notes += progress_note(groups)
    sections = [(f"{env} pole length sweep", results)]
    write_markdown(os.path.join(s.out, f"fig2_{env}.md"), "Fig. 2: pole length", notes, sections, wr2l)


if __name__ == "__main__":
    main()
