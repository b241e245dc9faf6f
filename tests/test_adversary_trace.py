"""The adversary's trace read from a run directory, against counts made by hand on a small metrics.jsonl."""

import json

import numpy as np
import pytest

from wr2l_jax.evaluation.adversary_trace import append_trace_section, probe_name, read_trace


def _run(tmp_path, rows, seed=3):
    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "config.json").write_text(json.dumps({"seed": seed}))
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(tmp_path)


def _row(phi, worst, probes_min, argmin, w=0.1):
    return {
        "phi": phi,
        "return_worst": worst,
        "return_probes_min": probes_min,
        "probes_argmin": argmin,
        "wasserstein_measured": w,
        "epsilon": 0.4,
    }


def test_trace_counts_moves_and_missed_probes(tmp_path):
    # Iteration 2 moves, 3 stays, 4 moves back; probes score lower than the adversary in iterations 1 and 4.
    rows = [
        _row([0.6], 50.0, 40.0, 2),
        _row([0.9], 30.0, 35.0, 1),
        _row([0.9], 1000.0, 1000.0, 0),
        _row([0.6], 1000.0, 120.0, 2, w=0.2),
    ]
    trace = read_trace(_run(tmp_path / "run", rows))
    assert trace.iterations == 4 and trace.moved == 2 and trace.missed == 2
    np.testing.assert_array_equal(trace.phi, [0.6])
    assert (trace.wasserstein, trace.epsilon, trace.return_worst, trace.return_probes_min, trace.probe) == (
        0.2,
        0.4,
        1000.0,
        120.0,
        2,
    )
    markdown = tmp_path / "fig.md"
    markdown.write_text("# a table\n")
    append_trace_section(str(markdown), {"wr2l ε = 0.4": [str(tmp_path / "run")], "missing": None})
    text = markdown.read_text()
    assert "| wr2l ε = 0.4 seed 3 | 4 | 0.6 | 0.2 / 0.4 | 2 | 1000.0 | 120.0 (axis 1 −) | 2 |" in text
    assert "missing" not in text


def test_probe_names_follow_the_probe_sets_order():
    assert [probe_name(i) for i in range(5)] == ["centre", "axis 1 +", "axis 1 −", "axis 2 +", "axis 2 −"]


def test_a_run_without_probe_returns_is_named(tmp_path):
    path = _run(tmp_path / "ppo", [{"phi": [0.6], "return_worst": 1.0}])
    with pytest.raises(ValueError, match="metrics.jsonl: no probe-set returns"):
        read_trace(path)
