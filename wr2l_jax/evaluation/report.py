"""What an evaluation writes: ``eval.json``, a long-format CSV, and the plot that fits the test systems.

``eval.json``::

    {"env": ..., "kind": "sweep" | "grid" | "random", "named": [varied parameters], "episodes": K,
     "max_steps": M, "runs": [{"run": path, "label": ..., "algo": ..., "seed": ..., "epsilon": ..., "phi0": {...},
                               "systems": [{"params": {name: value}, "mean": ..., "std": ...,
                                            "mean_length": ...}, ...],
                               "summary": {"nominal", "mean", "worst", "cvar10", "worst_index", ...},
                               "stepped_world_steps": ...}]}

``std`` is over a system's episodes; ``mean_length`` is their mean length in steps; ``stepped_world_steps`` is what
the device simulated (:class:`wr2l_jax.evaluation.EvalResult`). The CSV has one row per run and system: ``label,
algo, seed, <every parameter>, mean, std, mean_length``.

Plots (:func:`plot_systems`): one swept parameter -> mean return against it with a band of ± each series'
``spread`` (:class:`Series`), one curve per series; two -> one heat map per series on a shared colour scale;
anything else (grids, random systems, three or more sweeps) -> a histogram of the per-system mean returns, one per
series.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wr2l_jax.evaluation.runs import RunEvaluation  # noqa: E402
from wr2l_jax.evaluation.systems import TestSystems  # noqa: E402


class Series(NamedTuple):
    """One line / panel / histogram of a plot: ``mean`` ``[S]`` per system and a ``spread`` ``[S]`` band (drawn as
    ``mean ± spread``; NaN draws none). Over seeds it is the sample std, ``ddof = 1``
    (:func:`wr2l_jax.evaluation.stats.sample_std`); :func:`series_of` uses one run's std over its episodes."""

    label: str
    mean: np.ndarray
    spread: np.ndarray


def write_json(path: str, evaluations: Sequence[RunEvaluation], *, env: str, episodes: int, max_steps: int) -> None:
    first = evaluations[0].systems
    data = {
        "env": env,
        "kind": first.kind,
        "named": list(first.named),
        "episodes": episodes,
        "max_steps": max_steps,
        "runs": [e.to_json() for e in evaluations],
    }
    with open(path, "w") as f:
        json.dump(data, f, indent=2)


def write_csv(path: str, evaluations: Sequence[RunEvaluation]) -> None:
    names = list(dict.fromkeys(n for e in evaluations for n in e.systems.parameterization.names))
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["label", "algo", "seed", *names, "mean", "std", "mean_length"])
        for e in evaluations:
            for i in range(len(e.systems)):
                params = e.systems.params(i)
                writer.writerow(
                    [
                        e.meta["label"],
                        e.meta.get("algo", ""),
                        e.meta.get("seed", ""),
                        *(params.get(n, "") for n in names),
                        e.result.mean[i],
                        e.result.std[i],
                        e.result.lengths[i].mean(),
                    ]
                )


def series_of(evaluations: Sequence[RunEvaluation]) -> list[Series]:
    """One series per run: per-system mean with the episodes' std as the band."""
    return [Series(e.meta["label"], e.result.mean, e.result.std) for e in evaluations]


def _curve(ax, systems: TestSystems, series: Sequence[Series]) -> None:
    sweep = systems.sweeps[0]
    x = sweep.values
    for s in series:
        (line,) = ax.plot(x, s.mean, marker="o", ms=3, label=s.label)
        ax.fill_between(x, s.mean - s.spread, s.mean + s.spread, color=line.get_color(), alpha=0.2)
    ax.axvline(systems.reference[0], color="grey", lw=0.8, ls="--", label="φ0")
    ax.set(xlabel=sweep.name, ylabel="mean return")
    # Beside the axes: a figure's curves span its whole width, and eight of them leave no corner free.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _heatmaps(fig, axes, systems: TestSystems, series: Sequence[Series]) -> None:
    a, b = systems.sweeps
    lo = min(float(np.min(s.mean)) for s in series)
    hi = max(float(np.max(s.mean)) for s in series)
    for ax, s in zip(axes, series, strict=True):
        image = ax.pcolormesh(
            b.values, a.values, s.mean.reshape(a.num, b.num), vmin=lo, vmax=hi, shading="nearest", cmap="viridis"
        )
        ax.plot(systems.reference[1], systems.reference[0], "w+", ms=10)  # φ0
        ax.set(title=s.label, xlabel=b.name, ylabel=a.name)
    fig.colorbar(image, ax=list(axes), label="mean return")


def _histograms(ax, series: Sequence[Series]) -> None:
    values = np.concatenate([s.mean for s in series])
    bins = np.linspace(values.min(), values.max() + 1e-9, 30)
    for s in series:
        ax.hist(s.mean, bins=bins, histtype="step", lw=1.5, label=s.label)
    ax.set(xlabel="mean return of a test system", ylabel="systems")
    ax.legend(fontsize=8)


def plot_systems(path: str, systems: TestSystems, series: Sequence[Series], title: str = "") -> str:
    """Draw the plot that fits ``systems`` (see the module doc) into ``path``; returns ``path``."""
    swept = len(systems.sweeps) if systems.kind == "sweep" else 0
    if swept == 2:
        fig, axes = plt.subplots(
            1, len(series), figsize=(4.2 * len(series) + 1, 3.8), squeeze=False, constrained_layout=True
        )
        _heatmaps(fig, axes[0], systems, series)
    else:
        fig, ax = plt.subplots(figsize=(9 if swept == 1 else 7, 4.2), constrained_layout=True)
        if swept == 1:
            _curve(ax, systems, series)
        else:
            _histograms(ax, series)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
