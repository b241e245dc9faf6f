"""Statistics over seeds for tables and plots: the sample mean and std, the Student-t interval of the mean, a
percentile-bootstrap interval, Welch's t-test between two groups with the interval of their difference, and Holm's
adjustment of a table's p-values for its number of comparisons.

A seed is one independent training run; its value is one number (a run's return at φ0, its mean over the test
systems, its worst system, its CVaR10). Over ``n`` seeds a table reports the mean, the sample standard deviation
(``ddof = 1``, the unbiased variance's root: numpy's default ``ddof = 0`` is ``√((n−1)/n)`` of it, 0.82 at
``n = 3``) and the 95 % interval of the mean ``mean ± t_{0.975, n−1} · std / √n``. With one seed there is no
spread: std and interval are NaN (no warning). scipy, which jax itself depends on, gives the t distribution
(imported on first use: ``scipy.stats`` takes seconds to import).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

LEVEL = 0.95


class SeedSummary(NamedTuple):
    """``n`` values' mean, sample std (``ddof = 1``; NaN for ``n = 1``) and the Student-t interval
    ``[low, high]`` of the mean at the level asked for (NaN for ``n = 1``)."""

    mean: float
    std: float
    n: int
    low: float
    high: float


class Interval(NamedTuple):
    low: float
    high: float


class WelchTest(NamedTuple):
    """Welch's unequal-variance t-test of two groups' means: statistic ``t`` (positive where the first group's
    mean is larger), Welch–Satterthwaite degrees of freedom ``dof``, two-sided ``p``."""

    t: float
    dof: float
    p: float


def _values(values, name: str = "values", minimum: int = 1) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size < minimum:
        raise ValueError(f"{name}: shape {v.shape}; allowed: one axis of at least {minimum} value(s)")
    return v


def sample_std(values, axis: int = 0) -> np.ndarray:
    """The sample standard deviation (``ddof = 1``) along ``axis``; NaN where that axis has one entry (numpy would
    warn about the zero degrees of freedom)."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[axis] < 2:
        return np.full(np.delete(v.shape, axis), np.nan)
    return v.std(axis=axis, ddof=1)


def t_quantile(level: float, dof: float) -> float:
    """The two-sided Student-t quantile ``t_{(1+level)/2, dof}``; NaN for ``dof < 1``."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level}; allowed: strictly between 0 and 1")
    from scipy import stats

    return float(stats.t.ppf(0.5 + level / 2, dof)) if dof >= 1 else math.nan


def seed_summary(values, level: float = LEVEL) -> SeedSummary:
    """Mean, sample std and Student-t interval of the mean of ``values`` ``[n]`` (one per seed)."""
    v = _values(values)
    n = v.size
    mean = float(v.mean())
    if n == 1:
        t_quantile(level, 1)  # validates level
        return SeedSummary(mean, math.nan, 1, math.nan, math.nan)
    std = float(v.std(ddof=1))
    half = t_quantile(level, n - 1) * std / math.sqrt(n)
    return SeedSummary(mean, std, n, mean - half, mean + half)


def bootstrap_interval(
    values,
    seed: int | np.random.Generator,
    *,
    resamples: int = 10_000,
    level: float = LEVEL,
    statistic: Callable[..., np.ndarray] = np.mean,
) -> Interval:
    """The percentile-bootstrap interval of ``statistic`` over ``values`` ``[n]``: ``resamples`` draws of ``n``
    values with replacement (from ``np.random.default_rng(seed)``, so a seed fixes it), and the ``(1 ± level)/2``
    quantiles of the statistic over the draws. ``statistic(x, axis=1)`` reduces ``[resamples, n]`` to
    ``[resamples]``. NaN for ``n = 1`` (one value has no spread to resample)."""
    v = _values(values)
    t_quantile(level, 1)  # validates level
    if v.size == 1:
        return Interval(math.nan, math.nan)
    rng = np.random.default_rng(seed)
    draws = statistic(v[rng.integers(0, v.size, size=(resamples, v.size))], axis=1)
    low, high = np.quantile(draws, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(float(low), float(high))


def _welch_terms(a, b) -> tuple[float, float, float]:
    """``(mean(a) − mean(b), its squared standard error, Welch–Satterthwaite degrees of freedom)`` of ``a`` and
    ``b`` (at least 2 values each); the degrees of freedom are NaN where the standard error is 0."""
    a, b = _values(a, "a", 2), _values(b, "b", 2)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    diff = float(a.mean() - b.mean())
    if va + vb == 0.0:
        return diff, 0.0, math.nan
    return diff, float(va + vb), float((va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)))


def welch(a, b) -> WelchTest:
    """Welch's t-test of the means of ``a`` ``[n_a]`` and ``b`` ``[n_b]`` (at least 2 values each), as
    ``scipy.stats.ttest_ind(a, b, equal_var=False)``. Both groups without spread: ``t = ±inf``, ``p = 0`` where the
    means differ, NaN where they are equal; ``dof`` is then NaN."""
    diff, variance, dof = _welch_terms(a, b)
    if variance == 0.0:
        return WelchTest(math.copysign(math.inf, diff), math.nan, 0.0) if diff else WelchTest(*[math.nan] * 3)
    t = diff / math.sqrt(variance)
    from scipy import stats

    return WelchTest(t, dof, float(2.0 * stats.t.sf(abs(t), dof)))


def welch_difference_interval(a, b, level: float = LEVEL) -> Interval:
    """The ``level`` interval of ``mean(a) − mean(b)`` (at least 2 values each) with Welch's standard error and
    degrees of freedom, as ``scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval(level)``; both groups
    without spread: the difference itself at both ends."""
    diff, variance, dof = _welch_terms(a, b)
    if variance == 0.0:
        t_quantile(level, 1)  # validates level
        return Interval(diff, diff)
    half = t_quantile(level, dof) * math.sqrt(variance)
    return Interval(diff - half, diff + half)


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjustment of ``m`` p-values ``[m]`` (one family, e.g. a table's rows against one
    reference): the ``k``-th smallest becomes ``max_{j ≤ k} min(1, (m − j + 1) · p_(j))``, in the input's order.
    Rejecting where the adjusted value is ≤ α keeps the chance of any false rejection ≤ α whatever the tests'
    dependence. NaN stays NaN and is not counted in ``m``."""
    p = np.asarray(pvalues, dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"pvalues: shape {p.shape}; allowed: one axis")
    if np.any((p < 0) | (p > 1)):
        raise ValueError(f"pvalues = {p.tolist()}; allowed: values in [0, 1] (or NaN)")
    adjusted = np.full_like(p, np.nan)
    finite = np.flatnonzero(~np.isnan(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m = order.size
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted[order] = np.maximum.accumulate(scaled)
    return adjusted


def format_summary(summary: SeedSummary, digits: int = 1) -> str:
    """``mean ± std [low, high]``; one seed: ``mean ± n/a``."""
    if summary.n < 2:
        return f"{summary.mean:.{digits}f} ± n/a"
    return f"{summary.mean:.{digits}f} ± {summary.std:.{digits}f} [{summary.low:.{digits}f}, {summary.high:.{digits}f}]"
