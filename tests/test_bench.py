"""``wr2l bench --quick`` end to end on CPU: the bench.json document's shape, and ratios consistent with its parts."""

from __future__ import annotations

import json
import math

import jax
import pytest

from wr2l_jax.cli import main


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    with open(out / "bench.json") as f:
        return json.load(f)


def _positive(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def test_document_names_where_and_how_it_ran(bench):
    assert bench["schema"] == 1 and bench["quick"] is True and bench["env"] == "cartpole"
    assert bench["device"]["platform"] == "cpu" and bench["device"]["kind"] and bench["device"]["count"] >= 1
    assert bench["jax"] == jax.__version__
    assert bench["date"].startswith("20") and "bench --quick" in bench["command"]
    assert {"raw", "training", "evaluation", "cpu", "ratios"} <= set(bench)


def test_raw_ceiling_rows(bench):
    assert [(r["per_world_phi"], r["task"]) for r in bench["raw"]] == [(False, "cartpole"), (True, "cartpole")]
    assert all(_positive(r["env_steps_per_s"]) and _positive(r["compile_s"]) for r in bench["raw"])


def test_training_steps_fractions_and_ratios(bench):
    t = bench["training"]
    c = t["config"]
    steps = t["env_steps_per_outer"]
    assert steps["ppo"] == c["ppo_iterations"] * c["batch"] * c["num_steps"]
    # One survey pass (the return at φ0, the probe set), then two batched passes per Phase I iteration (gradient
    # samples + x; x + line-search candidates), the shorter padded to the longer: every lane simulated is counted,
    # for as long as its pass ran (a pass stops at its longest episode: tests/test_passes.py).
    lanes = (max(c["grad_samples"], c["num_step_sizes"]) + 1) * c["episodes"]
    passes = 1 + 2 * t["adversary_iterations_run"]
    phase_one = steps["adversary"]
    assert phase_one % lanes == 0 and passes * lanes <= phase_one <= passes * lanes * c["episode_steps"]
    assert steps["total"] == steps["ppo"] + steps["adversary"]
    for name in ("compile_s", "outer_iteration_s", "env_steps_per_s", "ppo_env_steps_per_s", *t["pieces_s"]):
        assert _positive(t["pieces_s"].get(name, t.get(name))), name
    assert set(t["pieces_s"]) == {"phase_one", "gradient", "ppo_run", "rollout", "h0_estimate"}
    assert sum(t["fractions"].values()) == pytest.approx(1.0)
    assert t["env_steps_per_s"] == pytest.approx(steps["total"] / t["outer_iteration_s"])
    (ceiling,) = [r["env_steps_per_s"] for r in bench["raw"] if r["batch"] == c["batch"] and not r["per_world_phi"]]
    assert t["ceiling_env_steps_per_s"] == ceiling
    assert t["ratio_to_ceiling"] == pytest.approx(t["env_steps_per_s"] / ceiling)
    assert bench["ratios"]["training_over_ceiling"] == t["ratio_to_ceiling"]
    # Medians of separate calls: their ratios are estimates that per-call overhead can push past 1 on a busy CPU,
    # so what is checked is that each is computed from the recorded pieces, never a timing range.
    pieces = t["pieces_s"]
    assert t["phase_one_gradient_fraction"] == pytest.approx(
        t["adversary_iterations_run"] * pieces["gradient"] / pieces["phase_one"]
    )
    assert t["phase_two_rollout_fraction"] == pytest.approx(c["ppo_iterations"] * pieces["rollout"] / pieces["ppo_run"])
    assert t["h0_fraction_of_run"] == pytest.approx(
        pieces["h0_estimate"] / (pieces["h0_estimate"] + c["outer_iterations"] * t["outer_iteration_s"])
    )


def test_evaluation_counts_live_and_stepped_world_steps(bench):
    e = bench["evaluation"]
    # 4 systems + phi0 in one chunk of 5 systems, 2 episodes each, of at most 50 steps; the chunk stops when its
    # longest episode ends, so its stepped world-steps are its 10 worlds times that length.
    assert e["full_length_world_steps"] == 5 * 2 * 50 and e["chunk_worlds"] == 10
    assert 0 < e["live_world_steps"] <= e["stepped_world_steps"] <= e["full_length_world_steps"]
    assert e["stepped_world_steps"] % 10 == 0
    assert e["wasted_fraction"] == pytest.approx(1 - e["live_world_steps"] / e["stepped_world_steps"])
    assert e["saved_by_early_stop_fraction"] == pytest.approx(
        1 - e["stepped_world_steps"] / e["full_length_world_steps"]
    )
    # cartpole pays 1 per live step, so the counted lengths are the returns.
    assert e["mean_episode_length"] == pytest.approx(e["mean_return"])
    assert e["stepped_env_steps_per_s"] == pytest.approx(e["stepped_world_steps"] / e["seconds"])
    assert "stepped" in e["note"]


def test_cpu_pipeline_and_ratios(bench):
    cpu, r, e, t = bench["cpu"], bench["ratios"], bench["evaluation"], bench["training"]
    assert cpu["gym_id"] == "InvertedPendulum-v5" and cpu["same_task"] is False
    assert cpu["workers"] == cpu["cpu_count"]
    assert cpu["rollout"]["steps"] >= cpu["rollout"]["ppo_batch"] == t["config"]["batch"] * t["config"]["num_steps"]
    assert cpu["evaluation"]["episodes"] == cpu["workers"] * 2
    for part in ("evaluation", "rollout"):
        assert _positive(cpu[part]["env_steps_per_s"]) and _positive(cpu[part]["seconds"])
    cpu_eval_s = e["live_world_steps"] / cpu["evaluation"]["env_steps_per_s"]
    assert r["cpu_evaluation_extrapolated_s"] == pytest.approx(cpu_eval_s)
    assert r["evaluation_speedup_vs_cpu"] == pytest.approx(cpu_eval_s / e["seconds"])
    assert r["evaluation_speedup_vs_cpu_if_full_length"] >= r["evaluation_speedup_vs_cpu"]
    full_s = e["full_length_world_steps"] / e["stepped_env_steps_per_s"]
    assert r["evaluation_full_length_extrapolated_s"] == pytest.approx(full_s)
    assert r["evaluation_speedup_vs_cpu_if_full_length"] == pytest.approx(
        r["cpu_evaluation_full_length_extrapolated_s"] / full_s
    )
    rollout_ratio = t["rollout_env_steps_per_s"] / cpu["rollout"]["env_steps_per_s"]
    assert r["rollout_speedup_vs_cpu"] == pytest.approx(rollout_ratio)
