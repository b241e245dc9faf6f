"""Statistics over seeds (:mod:`wr2l_jax.evaluation.stats`) against hand computations, closed forms of the t
distribution and scipy.stats itself; and the figure tables' cells (``experiments/common.py``) use them."""

import math
import os
import sys
import warnings

import numpy as np
import pytest
import scipy.stats

from wr2l_jax.evaluation.core import EvalResult
from wr2l_jax.evaluation.runs import RunEvaluation
from wr2l_jax.evaluation.stats import (
    SeedSummary,
    bootstrap_interval,
    format_summary,
    holm,
    sample_std,
    seed_summary,
    t_quantile,
    welch,
    welch_difference_interval,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_std_is_the_sample_std_by_hand():
    # mean 3.5, squared deviations 6.25 + 2.25 + 0.25 + 12.25 = 21, over n − 1 = 3: variance 7.
    s = seed_summary([1.0, 2.0, 4.0, 7.0])
    assert s.n == 4 and s.mean == 3.5
    assert s.std == pytest.approx(math.sqrt(7.0), rel=1e-15)
    np.testing.assert_allclose(sample_std(np.array([[1.0, 0.0], [2.0, 0.0], [4.0, 0.0], [7.0, 0.0]])), [7**0.5, 0])


def test_t_quantiles_match_the_closed_forms_of_one_and_two_degrees_of_freedom():
    # dof 1 is the Cauchy distribution: t_p = tan(π (p − ½)); dof 2: t_p = (2p − 1) / √(2 p (1 − p)).
    p = 0.975
    assert t_quantile(0.95, 1) == pytest.approx(math.tan(math.pi * (p - 0.5)), rel=1e-12)
    assert t_quantile(0.95, 2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)), rel=1e-12)


@pytest.mark.parametrize("n, level", [(2, 0.95), (3, 0.95), (5, 0.9), (20, 0.99)])
def test_the_interval_is_scipys_student_t_interval_of_the_mean(n, level):
    values = np.random.default_rng(n).normal(300.0, 80.0, size=n)
    s = seed_summary(values, level=level)
    low, high = scipy.stats.t.interval(level, df=n - 1, loc=values.mean(), scale=scipy.stats.sem(values))
    assert (s.low, s.high) == pytest.approx((low, high), rel=1e-12)
    assert s.std == pytest.approx(np.std(values, ddof=1), rel=1e-12)


@pytest.mark.parametrize("sizes", [(3, 3), (3, 7), (10, 4)])
def test_welch_is_scipys_unequal_variance_t_test(sizes):
    rng = np.random.default_rng(sum(sizes))
    a, b = rng.normal(10.0, 1.0, size=sizes[0]), rng.normal(11.0, 4.0, size=sizes[1])
    ours, theirs = welch(a, b), scipy.stats.ttest_ind(a, b, equal_var=False)
    assert ours.t == pytest.approx(theirs.statistic, rel=1e-12)
    assert ours.dof == pytest.approx(theirs.df, rel=1e-12)
    assert ours.p == pytest.approx(theirs.pvalue, rel=1e-10)


def test_welch_without_spread_and_with_too_few_values():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert welch([1.0, 1.0], [2.0, 2.0, 2.0])[::2] == (-math.inf, 0.0)
        assert all(math.isnan(v) for v in welch([3.0, 3.0], [3.0, 3.0]))
    with pytest.raises(ValueError, match="at least 2"):
        welch([1.0], [1.0, 2.0])


def test_one_seed_has_no_spread_and_says_so_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "Degrees of freedom <= 0" would fail here
        s = seed_summary([612.5])
        band = sample_std(np.ones((1, 4)), axis=0)
        boot = bootstrap_interval([612.5], seed=0)
    assert s.mean == 612.5 and s.n == 1
    assert math.isnan(s.std) and math.isnan(s.low) and math.isnan(s.high)
    assert band.shape == (4,) and np.all(np.isnan(band))
    assert all(math.isnan(v) for v in boot)
    assert format_summary(s) == "612.5 ± n/a"
    with pytest.raises(ValueError):
        seed_summary([])


def test_the_percentile_bootstrap_matches_scipys_and_a_seed_fixes_it():
    values = np.random.default_rng(7).gamma(2.0, 50.0, size=12)
    ours = bootstrap_interval(values, seed=1, resamples=20_000)
    theirs = scipy.stats.bootstrap(
        (values,), np.mean, n_resamples=20_000, method="percentile", rng=np.random.default_rng(2)
    ).confidence_interval
    width = theirs.high - theirs.low
    assert abs(ours.low - theirs.low) < 0.03 * width and abs(ours.high - theirs.high) < 0.03 * width
    assert bootstrap_interval(values, seed=1, resamples=20_000) == ours
    assert bootstrap_interval(values, seed=2, resamples=20_000) != ours


@pytest.mark.parametrize("sizes, level", [((3, 3), 0.95), ((5, 3), 0.9), ((10, 4), 0.99)])
def test_the_difference_interval_is_scipys_welch_interval(sizes, level):
    rng = np.random.default_rng(7 * sum(sizes))
    a, b = rng.normal(600.0, 80.0, size=sizes[0]), rng.normal(550.0, 40.0, size=sizes[1])
    theirs = scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval(level)
    assert tuple(welch_difference_interval(a, b, level)) == pytest.approx((theirs.low, theirs.high), rel=1e-12)
    assert tuple(welch_difference_interval([2.0, 2.0], [1.0, 1.0, 1.0])) == (1.0, 1.0)
    with pytest.raises(ValueError, match="at least 2"):
        welch_difference_interval([1.0], [1.0, 2.0])


def test_holm_by_hand():
    # Sorted 0.01, 0.03, 0.04 (m = 3): 3 · 0.01 = 0.03, 2 · 0.03 = 0.06, 1 · 0.04 = 0.04 -> raised to 0.06 (the
    # step-down keeps the adjusted values in the order of the raw ones); NaN is no comparison, so m stays 3.
    np.testing.assert_allclose(holm([0.04, 0.01, math.nan, 0.03]), [0.06, 0.03, math.nan, 0.06])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])  # capped at 1
    assert holm([0.2]).tolist() == [0.2]
    with pytest.raises(ValueError, match=r"allowed: values in \[0, 1\]"):
        holm([0.1, 1.5])


def test_format_summary():
    assert format_summary(SeedSummary(105.0, 7.0711, 2, 41.469, 168.531)) == "105.0 ± 7.1 [41.5, 168.5]"


def _evaluation(nominal: float, per_system: list[float]) -> RunEvaluation:
    """One run's evaluation with every episode at ``nominal`` at φ0 and at ``per_system[i]`` on system i."""
    returns = np.repeat(np.asarray(per_system, np.float64)[:, None], 2, axis=1)
    result = EvalResult(returns, np.full(2, nominal), np.ones_like(returns), np.ones(2), 0)
    return RunEvaluation({"label": "x"}, None, result)


def test_the_figure_tables_report_the_sample_std_and_the_t_interval():
    """Two seeds at φ0 score 100 and 110: the sample std is √((5² + 5²) / 1) = 7.07 (numpy's default ddof = 0
    would print 5.0) and the interval is 105 ± tan(0.475 π) · 7.07 / √2 = 105 ± 63.53."""
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import common

    groups = {"algo": [_evaluation(100.0, [10.0, 30.0]), _evaluation(110.0, [20.0, 60.0])]}
    (row,) = common.table_rows(groups)
    half = math.tan(0.475 * math.pi) * math.sqrt(50.0) / math.sqrt(2.0)
    assert row[:2] == ["algo", "2"]
    assert row[2] == f"105.0 ± 7.1 [{105 - half:.1f}, {105 + half:.1f}]" == "105.0 ± 7.1 [41.5, 168.5]"
    # The mean over systems: 20 and 40 -> 30 ± √200; the worst: 10 and 20; CVaR10 of two systems is the worst.
    assert row[3].startswith(f"30.0 ± {math.sqrt(200.0):.1f} [")
    assert row[4].startswith("15.0 ± 7.1 [") and row[5] == row[4]
    (one,) = common.table_rows({"one": groups["algo"][:1]})
    # Runs without a run directory have no summary.json: no budget or step count to report.
    assert one == ["one", "1", "100.0 ± n/a", "20.0 ± n/a", "10.0 ± n/a", "10.0 ± n/a", "n/a", "n/a"]
    band = common.seed_series("algo", groups["algo"]).spread
    np.testing.assert_allclose(band, [math.sqrt(50.0), math.sqrt(450.0)])


def test_the_figure_comparison_tests_every_row_against_the_first_on_the_per_seed_means():
    """Three groups of per-seed means over two systems; the comparison's p is scipy's Welch test against the first
    group, its interval scipy's, and its Holm p the hand adjustment of the two p-values."""
    from wr2l_jax.evaluation.figures import comparison_rows

    seeds = {"wr2l": [[600.0, 620.0], [700.0, 760.0], [650.0, 690.0]], "ppo": [[500.0, 540.0], [560.0, 520.0]]}
    seeds["one"] = [[300.0, 310.0]]
    groups = {k: [_evaluation(0.0, v) for v in runs] for k, runs in seeds.items()}
    ref, ppo, one = comparison_rows(groups)
    assert ref == ["wr2l (reference)", "610.0 / 730.0 / 670.0", "—", "—", "—"]
    means = {k: [np.mean(v) for v in runs] for k, runs in seeds.items()}
    theirs = scipy.stats.ttest_ind(means["ppo"], means["wr2l"], equal_var=False)
    low, high = theirs.confidence_interval(0.95)
    assert ppo[:2] == ["ppo", "520.0 / 540.0"]
    assert ppo[2] == f"{-140.0:+.1f} [{low:+.1f}, {high:+.1f}]"
    # One comparison with a p-value (the one-seed group has none): Holm leaves it as it is.
    assert ppo[3] == ppo[4] == f"{theirs.pvalue:.3g}"
    assert one == ["one", "305.0", "n/a", "n/a", "n/a"]
    groups["ppo2"] = groups["ppo"][::-1]  # a second comparison with the same p: each doubles
    assert comparison_rows(groups)[1][4] == f"{min(1.0, 2 * theirs.pvalue):.3g}"
