"""What a WR²L run's adversary did, read from its ``metrics.jsonl``: where Phase I ended, how often it moved, and
whether a fixed probe point of the ball (its centre and semi-axis ends, :func:`wr2l_jax.adversary.probe_set`)
scored below the point it chose — the check that ``return_worst`` is the ball's worst case and not just the
adversary's.

Both returns of an outer iteration are of the same policy (the one Phase I plays against, before that
iteration's PPO phase) and of the sampled policy, so they compare directly.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np


class AdversaryTrace(NamedTuple):
    """One run's adversary over its outer iterations.

    Attributes:
      iterations: outer iterations logged.
      phi: ``[d]`` the adversary's last point, physical units.
      wasserstein: the measured W at it; ``epsilon``: the ball's radius.
      return_worst: the return at the adversary's last point.
      return_probes_min: the lowest return over the probe set in the last iteration; ``probe``: which point it was.
      moved: outer iterations after the first whose point differs from the one before (Phase I moved).
      missed: iterations in which a probe point scored below the adversary's point.
    """

    iterations: int
    phi: np.ndarray
    wasserstein: float
    epsilon: float
    return_worst: float
    return_probes_min: float
    probe: int
    moved: int
    missed: int


def probe_name(index: int) -> str:
    """The probe set's ``index``-th point in words: ``centre`` (φ0), ``axis 1 +``, ``axis 1 −``, ... (longest
    semi-axis first)."""
    if index == 0:
        return "centre"
    axis, sign = divmod(index - 1, 2)
    return f"axis {axis + 1} {'+−'[sign]}"


def read_trace(path: str) -> AdversaryTrace:
    """The :class:`AdversaryTrace` of the WR²L run in directory ``path``."""
    metrics = os.path.join(path, "metrics.jsonl")
    with open(metrics) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    if not rows or "return_probes_min" not in rows[-1]:
        raise ValueError(f"{metrics}: no probe-set returns (a WR²L run logs them every outer iteration)")
    phis = np.array([r["phi"] for r in rows], dtype=float)
    last = rows[-1]
    return AdversaryTrace(
        iterations=len(rows),
        phi=phis[-1],
        wasserstein=float(last["wasserstein_measured"]),
        epsilon=float(last["epsilon"]),
        return_worst=float(last["return_worst"]),
        return_probes_min=float(last["return_probes_min"]),
        probe=int(last["probes_argmin"]),
        moved=int(np.sum(np.any(phis[1:] != phis[:-1], axis=1))),
        missed=sum(r["return_probes_min"] < r["return_worst"] for r in rows),
    )


HEADER = (
    "| run | outer iterations | adversary's last φ | measured W / ε there | iterations it moved after the first "
    "| return there "
    "| lowest probe return (which) | iterations a probe scored lower |\n|---|---|---|---|---|---|---|---|\n"
)


def trace_rows(groups: dict[str, Sequence[str]]) -> list[str]:
    """One markdown row per run of ``groups`` (``{label: [run directory per seed]}``)."""
    rows = []
    for label, paths in groups.items():
        for path in paths:
            t = read_trace(path)
            with open(os.path.join(path, "config.json")) as f:
                seed = json.load(f)["seed"]
            phi = " / ".join(f"{v:.4g}" for v in t.phi)
            rows.append(
                f"| {label} seed {seed} | {t.iterations} | {phi} | {t.wasserstein:.3g} / {t.epsilon:g} | {t.moved} "
                f"| {t.return_worst:.1f} | {t.return_probes_min:.1f} ({probe_name(t.probe)}) | {t.missed} |\n"
            )
    return rows


def append_trace_section(markdown: str, groups: dict[str, Sequence[str] | None]) -> None:
    """Append to the table file ``markdown`` a section with :func:`trace_rows` of the WR²L groups whose runs exist."""
    present = {label: paths for label, paths in groups.items() if paths is not None}
    if not present:
        return
    with open(markdown, "a") as f:
        f.write(
            "\n## Where each WR²L run's adversary went\n\nPer run, its last outer iteration, and counts over all of "
            "them. The returns are of the sampled policy Phase I played against; the probe set is the ball's "
            "centre and semi-axis ends, held to the measured W.\n\n" + HEADER
        )
        f.writelines(trace_rows(present))
