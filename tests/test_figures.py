"""A paper figure assembled over two calls, as the GPU campaign runs it: each call trains and evaluates one
algorithm (``--algos``), the table gathers every finished group, and evaluations are cached in the run
directories so the second call re-evaluates nothing; ``--as-they-stand`` evaluates what exists and says how far
it trained."""

import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _figure(tmp_path, algo: str, *extra: str) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        "experiments/fig2_pendulum.py",
        "--preset",
        "smoke",
        "--env",
        "cartpole",
        "--seeds",
        "1",
        "--algos",
        algo,
        "--baselines",
        "ppo",
        "--set",
        "outer_iterations=2",
        "--runs",
        str(tmp_path / "runs"),
        "--out",
        str(tmp_path),
        *extra,
    ]
    proc = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_a_figure_split_over_two_calls_gathers_both_groups(tmp_path):
    first = _figure(tmp_path, "wr2l")
    assert "not in this table (runs missing): ppo" in first.stderr
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "| wr2l ε = 0.01 | 1 |" in table and "| ppo |" not in table
    assert "`outer_iterations=2`" in table  # the changed budget is stated
    second = _figure(tmp_path, "ppo")
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "| wr2l ε = 0.01 | 1 |" in table and "| ppo | 1 |" in table
    assert "wr2l ε=0.01 seed 0" not in second.stderr  # its returns came from the cache, not a new evaluation
    runs = sorted(os.listdir(tmp_path / "runs"))
    assert len(runs) == 2 and all("-set" in r for r in runs)
    for run in runs:
        assert len(os.listdir(tmp_path / "runs" / run / "evaluations")) == 1
    # Evaluated as they stand: nothing trains, the note names how far each group got.
    third = _figure(tmp_path, "wr2l", "--as-they-stand")
    assert "training" not in third.stderr.lower()
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "at their latest checkpoint (outer iterations): wr2l ε = 0.01 2 of 2; ppo 2 of 2." in table
