"""Fig. 3 of the paper: hopper and walker2d return against torso density 500–3000 (reference φ0 = 1750).

    python experiments/fig3_torso_density.py --preset smoke       # CPU check: hopper, 1 seed, temp dir
    python experiments/fig3_torso_density.py --preset paper       # GPU: both tasks, 3 seeds, docs/results/fig3_*

WR²L and PPO train on the ``1d`` set (torso density) around the paper's φ0 of 1750 kg/m³ (the trainer presets'
``phi0``); the other parameters stay at Gymnasium's values during training and test. The paper's PPO₂ (PPO
trained at 3000) is not reproduced here.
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

ENVS = ("hopper", "walker2d")


def arguments() -> argparse.ArgumentParser:
    """The command line (``tests/test_campaign.py`` parses every campaign stage's with it)."""
    p = parser(__doc__)
    p.add_argument("--envs", nargs="+", choices=ENVS, default=None, help="default both for paper, hopper for smoke")
    return p


def main() -> None:
    args = arguments().parse_args()
    s = setup(args)
    envs = args.envs or (ENVS if s.preset == "paper" else ENVS[:1])
    sweep = Sweep("torso.density", 500.0, 3000.0, s.size.points)
    sections, traced, every = [], {}, {}
    for env in envs:
        wr2l = wr2l_groups(s, env, "1d")
        traced |= {f"{env}: {label}": paths for label, paths in wr2l.items()}
        groups = wr2l | baseline_groups(s, env, "1d")
        every |= {f"{env}: {label}": paths for label, paths in groups.items()}
        png = f"fig3_{env}_torso_density.png"
        results = evaluate_and_plot(
            groups, lambda task, phi0: sweep_systems(task, [sweep], phi0), s, png, f"{env}: torso density"
        )
        sections.append((f"{env} (plot `{png}`)", results))
    notes = (
        f"Preset `{s.preset}`; torso density {sweep.low:g}–{sweep.high:g} kg/m³ ({sweep.num} systems), "
        f"{episodes_note(s.size)}, deterministic policies. "
        f"Mean ± std over seeds."
    )
    notes += overrides_note(s)
    if s.as_they_stand:
        notes += progress_note(every)
    write_markdown(os.path.join(s.out, "fig3_torso_density.md"), "Fig. 3: torso density", notes, sections, traced)


if __name__ == "__main__":
    main()
