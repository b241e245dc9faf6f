"""The tables' budget and simulated-step cells, read from run directories' summary.json
(:mod:`wr2l_jax.evaluation.steps`)."""

import json

import pytest

from wr2l_jax.evaluation.steps import budget_cell, count, steps_cell


def _run(tmp_path, name: str, mode: str, **steps) -> str:
    run = tmp_path / name
    run.mkdir()
    summary = {"budget": {"mode": mode}, "simulated_steps": {**steps, "total": sum(steps.values())}}
    (run / "summary.json").write_text(json.dumps(summary))
    return str(run)


def test_a_row_gives_its_budget_and_the_mean_steps_per_seed_by_purpose(tmp_path):
    runs = [
        _run(tmp_path, "s0", "total", learning=1_000_000, phase_one=400_000, evaluation=2_000, bucket=1_024),
        _run(tmp_path, "s1", "total", learning=1_000_000, phase_one=200_000, evaluation=2_000, bucket=1_024),
    ]
    assert budget_cell(runs) == "total"
    # Phase I: (400k + 200k) / 2 = 300k; total (1,403,024 + 1,203,024) / 2 = 1,303,024.
    assert steps_cell(runs) == "1.3M (learning 1M, Phase I 300k, evaluation 2k, bucket 1.02k)"


def test_runs_without_a_summary_report_nothing_and_mixed_budgets_are_refused(tmp_path):
    assert budget_cell([str(tmp_path)]) == steps_cell([str(tmp_path)]) == "n/a"
    mixed = [_run(tmp_path, "a", "learning", learning=10), _run(tmp_path, "b", "total", learning=10)]
    with pytest.raises(ValueError, match="allowed: one budget per row"):
        budget_cell(mixed)


def test_count_suffixes():
    assert [count(v) for v in (999, 1_000, 65_536, 2_500_000, 3e9)] == ["999", "1k", "65.5k", "2.5M", "3G"]
