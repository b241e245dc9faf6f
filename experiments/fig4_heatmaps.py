"""Fig. 4 of the paper: return over torso density × ground friction, PPO (the paper's ε = 0) and WR²L at two ε,
for hopper, walker2d and halfcheetah.

    python experiments/fig4_heatmaps.py --preset smoke            # CPU check: hopper, first ε, 1 seed, temp dir
    python experiments/fig4_heatmaps.py --preset paper            # GPU: three tasks, both ε, 3 seeds

Training uses the ``2d`` set (torso density, ground friction) around φ0 (hopper/walker2d torso density 1750). The
ε defaults are the paper's numbers (hopper 0.003/0.015, walker 0.1/1.0, halfcheetah 0.005/0.03), but our ε is
measured in normalised coordinates (:mod:`wr2l_jax.coords`), not in the paper's units: treat them as a starting
point and pass ``--epsilons`` to change them. The test ranges are ours (the paper does not state them): each axis
from 0.25× to 1.75× its φ0.
"""

from __future__ import annotations

import argparse
import os

from common import parser, setup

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

PAPER_EPSILONS = {"hopper": (0.003, 0.015), "walker2d": (0.1, 1.0), "halfcheetah": (0.005, 0.03)}
RANGE = (0.25, 1.75)  # relative to φ0, both axes


def _systems(points: int):
    def build(task, phi0):
        ref = task.parameters(["torso.density", "ground.friction"]).vector(
            {k: v for k, v in phi0.items() if k in ("torso.density", "ground.friction")}
        )
        sweeps = [
            Sweep(name, RANGE[0] * r, RANGE[1] * r, points)
            for name, r in zip(("torso.density", "ground.friction"), ref, strict=True)
        ]
        return sweep_systems(task, sweeps, phi0)

    return build


def arguments() -> argparse.ArgumentParser:
    """The command line (``tests/test_campaign.py`` parses every campaign stage's with it)."""
    p = parser(__doc__)
    p.add_argument(
        "--envs",
        nargs="+",
        choices=tuple(PAPER_EPSILONS),
        default=None,
        help="default all three for paper, hopper for smoke",
    )
    p.add_argument(
        "--epsilons",
        nargs="+",
        type=float,
        default=None,
        help="ε of WR²L for every task (default: the paper's per task; smoke: its first)",
    )
    return p


def main() -> None:
    args = arguments().parse_args()
    s = setup(args)
    envs = args.envs or (tuple(PAPER_EPSILONS) if s.preset == "paper" else ("hopper",))
    sections, traced, every = [], {}, {}
    for env in envs:
        epsilons = args.epsilons or (PAPER_EPSILONS[env] if s.preset == "paper" else PAPER_EPSILONS[env][:1])
        wr2l = wr2l_groups(s, env, "2d", epsilons)
        traced |= {f"{env}: {label}": paths for label, paths in wr2l.items()}
        groups = baseline_groups(s, env, "2d") | wr2l
        every |= {f"{env}: {label}": paths for label, paths in groups.items()}
        name = f"fig4_{env}_density_friction.png"
        results = evaluate_and_plot(groups, _systems(s.size.points), s, name, f"{env}: torso density × ground friction")
        sections.append((f"{env} (plot `{name}`)", results))
    notes = (
        f"Preset `{s.preset}`; each axis {RANGE[0]}–{RANGE[1]}× φ0 ({s.size.points}² systems), "
        f"{episodes_note(s.size)}, deterministic policies. "
        f"Mean ± std over seeds; heat maps show the mean over seeds."
    )
    notes += overrides_note(s)
    if s.as_they_stand:
        notes += progress_note(every)
    write_markdown(os.path.join(s.out, "fig4_heatmaps.md"), "Fig. 4: torso density × friction", notes, sections, traced)


if __name__ == "__main__":
    main()
