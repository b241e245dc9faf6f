"""Fig. 5 of the paper: returns on 1,000 random test systems varying every parameter of the ``high`` set, for PPO,
WR²L trained on ``2d`` (train low, test high), WR²L trained on ``high`` (train high, test high), and the
baselines; the sampling ones (domain randomisation, EPOpt) draw from ``high``, the approach the paper argues
against in high dimensions.

    python experiments/fig5_random_systems.py --preset smoke      # CPU check: hopper, 16 systems, 1 seed
    python experiments/fig5_random_systems.py --preset paper      # GPU: hopper and halfcheetah, 1,000 systems

Test systems: each coordinate of ``high`` drawn independently as φ0·(1 + S·U[-1, 1]), clipped to its physical
bounds, one draw (``--systems-seed``) shared by every run; ``--scale`` S defaults to 0.5 (our choice: the paper
does not give its distribution). A histogram per algorithm of the systems' mean returns (mean over seeds).
"""

from __future__ import annotations

import argparse
import os

from common import parser, setup

from wr2l_jax.evaluation.figures import (
    baseline_groups,
    ensure_runs,
    episodes_note,
    evaluate_and_plot,
    overrides_note,
    progress_note,
    write_markdown,
)
from wr2l_jax.evaluation.systems import random_systems

ENVS = ("hopper", "halfcheetah")
TRAIN_SETS = ("2d", "high")


def arguments() -> argparse.ArgumentParser:
    """The command line (``tests/test_campaign.py`` parses every campaign stage's with it)."""
    p = parser(__doc__)
    p.add_argument("--envs", nargs="+", choices=ENVS, default=None, help="default both for paper, hopper for smoke")
    p.add_argument("--scale", type=float, default=0.5, help="relative half-width of the random systems")
    p.add_argument("--systems-seed", type=int, default=0)
    p.add_argument(
        "--systems", type=int, default=None, help="random test systems (default the preset's: paper 1,000, smoke 16)"
    )
    p.add_argument(
        "--train-sets",
        nargs="+",
        choices=TRAIN_SETS,
        default=TRAIN_SETS,
        help="the sets WR²L trains on (default both): one per process lets two cores train them side by side",
    )
    return p


def main() -> None:
    args = arguments().parse_args()
    s = setup(args)
    envs = args.envs or (ENVS if s.preset == "paper" else ENVS[:1])
    num = s.size.random if args.systems is None else args.systems
    if num < 1:
        raise SystemExit(f"--systems = {num}; allowed: an integer >= 1")
    build = lambda task, phi0: random_systems(task, num, "high", args.scale, args.systems_seed, phi0)  # noqa: E731
    sections, every = [], {}
    for env in envs:
        groups = {
            **{f"wr2l train {t}": ensure_runs(s, env, "wr2l", s.seeds, params=t)[None] for t in args.train_sets},
            # The sampling baselines draw from the set the test varies, the setting the paper argues about.
            **baseline_groups(s, env, "high"),
        }
        every |= {f"{env}: {label}": paths for label, paths in groups.items()}
        name = f"fig5_{env}_random_high.png"
        results = evaluate_and_plot(
            groups, build, s, name, f"{env}: {num} random systems over the high set (±{args.scale:g} relative)"
        )
        sections.append((f"{env} (plot `{name}`)", results))
    notes = (
        f"Preset `{s.preset}`; {num} random systems, every `high` parameter φ0·(1 + {args.scale:g}·U[-1, 1]) "
        f"clipped to its bounds (seed {args.systems_seed}), {episodes_note(s.size)}, deterministic policies. "
        "Mean ± std over seeds."
    )
    notes += overrides_note(s)
    if s.as_they_stand:
        notes += progress_note(every)
    write_markdown(
        os.path.join(s.out, "fig5_random_systems.md"), "Fig. 5: random high-dimensional systems", notes, sections
    )


if __name__ == "__main__":
    main()
