"""The simulated env steps of a group of runs, as a table reports them beside their returns.

Each run directory's ``summary.json`` holds its ``simulated_steps`` by purpose and the ``budget`` mode it was
trained under (:mod:`wr2l_jax.train.budget`). A table row gives the mode, so a reader sees whether "the same
budget" counted the learner's steps alone or also the steps spent choosing the systems, and the mean over the
row's seeds of every purpose's steps.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

# Purposes in the order a cell lists them, with their names in a table.
PURPOSES = {
    "learning": "learning",
    "phase_one": "Phase I",
    "scoring": "scoring",
    "choosing": "choosing systems",
    "evaluation": "evaluation",
    "bucket": "bucket",
}
BUDGET_NOTE = (
    "Budget: `learning` gives every algorithm the same learner (Phase II) env steps; `total` charges Phase I's and "
    "EPOpt's scoring steps to that same total. Steps: mean per seed of every simulated env step, by purpose."
)


def read_summary(run: str) -> dict | None:
    """``run``'s ``summary.json``, or None where the run has none yet (a run evaluated as it stands)."""
    path = os.path.join(run, "summary.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def count(steps: float) -> str:
    """``steps`` with a k / M / G suffix and three significant digits."""
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if steps >= scale:
            return f"{steps / scale:.3g}{suffix}"
    return f"{steps:.3g}"


def budget_cell(runs: Sequence[str]) -> str:
    """The budget mode of ``runs`` (``n/a`` where none has a summary); a ValueError where they differ."""
    modes = {s["budget"]["mode"] for s in map(read_summary, runs) if s is not None and "budget" in s}
    if len(modes) > 1:
        raise ValueError(f"runs of one row were trained under budgets {sorted(modes)}; allowed: one budget per row")
    return modes.pop() if modes else "n/a"


def steps_cell(runs: Sequence[str]) -> str:
    """``total (learning a, Phase I b, ...)``: the mean over ``runs`` with a summary of their simulated steps;
    ``n/a`` where none has one."""
    counted = [s["simulated_steps"] for s in map(read_summary, runs) if s is not None and "simulated_steps" in s]
    if not counted:
        return "n/a"
    mean = lambda key: sum(c.get(key, 0) for c in counted) / len(counted)  # noqa: E731
    parts = [f"{name} {count(mean(key))}" for key, name in PURPOSES.items() if key in counted[0]]
    return f"{count(mean('total'))} ({', '.join(parts)})"
