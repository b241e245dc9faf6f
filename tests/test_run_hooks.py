"""The host loop's hooks and what it measures after training: a user callback sees every outer iteration's
metrics; ``summary.json`` has W at the worst case on a held-out bucket and the measured ball's reach, each
checked against an independent computation."""

from __future__ import annotations

import json
import os

import jax
import numpy as np
import pytest

from wr2l_jax.train.config import preset
from wr2l_jax.train.hooks import ChunkDone
from wr2l_jax.train.run import restore_checkpoint, train_run
from wr2l_jax.train.trainer import make_train
from wr2l_jax.wasserstein import collect_bucket, wasserstein_objective

CONFIG = preset("cartpole", "smoke", outer_iterations=4, chunk=2)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A WR²L cart-pole run of two chunks; what its callback saw; its summary, trainer and final state."""
    out = str(tmp_path_factory.mktemp("runs") / "cartpole")
    seen: list[ChunkDone] = []
    summary = train_run(CONFIG, out, progress=False, callbacks=[seen.append])
    trainer = make_train(CONFIG)
    state = restore_checkpoint(out, jax.eval_shape(trainer.init, jax.random.PRNGKey(0)))
    return out, seen, summary, trainer, state


def test_a_user_callback_sees_every_outer_iterations_metrics(run):
    out, seen, _, _, _ = run
    with open(os.path.join(out, "metrics.jsonl")) as f:
        written = [json.loads(line) for line in f]
    assert [len(done.rows) for done in seen] == [2, 2]  # once per chunk
    assert [row for done in seen for row in done.rows] == written
    assert [r["outer"] for r in written] == [1, 2, 3, 4]
    assert [int(done.state.outer) for done in seen] == [2, 4] and {done.index for done in seen} == {0}
    assert all(done.run.path == out for done in seen)


def _w(trainer, bucket):
    """W by the unpaired estimator (reference successors simulated once), jitted: independent of the trainer's."""
    return jax.jit(wasserstein_objective(trainer.task, trainer.parameterization, trainer.coords, bucket))


def test_summary_reports_w_on_a_held_out_bucket(run):
    """The held-out W is the same estimator on a fresh bucket of the same size, drawn with the ball key folded
    with 1; it is not the W of the bucket that constrains Phase I."""
    _, _, summary, trainer, state = run
    w = CONFIG.wr2l
    k_ball = jax.random.split(jax.random.PRNGKey(CONFIG.seed), 3)[0]
    held_out = collect_bucket(
        trainer.task,
        trainer.nominal_model,
        jax.random.fold_in(k_ball, 1),
        num_envs=w.bucket_envs,
        num_steps=w.bucket_steps,
        state_scale=w.state_scale,
    )
    assert held_out.actions.shape == state.bucket.actions.shape
    x = state.x
    assert float(np.abs(x).max()) > 0  # the adversary moved: W is not 0 on every bucket
    expected = float(_w(trainer, held_out)(x))
    assert summary["wasserstein_held_out"] == pytest.approx(expected, rel=1e-5)
    constraining = float(_w(trainer, state.bucket)(x))
    assert summary["wasserstein_measured"] == pytest.approx(constraining, rel=1e-5)
    assert summary["wasserstein_held_out"] != pytest.approx(summary["wasserstein_measured"], rel=1e-3)


def test_a_runs_init_in_two_programs_is_the_trainers_init(run):
    """A run compiles its bucket's collection apart from the rest of init (the ball check's held-out bucket
    reuses it); what it trains from is ``trainer.init`` all the same: the bucket, ball and probe set, which
    training leaves alone, are init's to float reordering."""
    _, _, _, trainer, state = run
    fresh = jax.jit(trainer.init)(jax.random.PRNGKey(CONFIG.seed))
    for got, want in [(state.bucket, fresh.bucket), (state.ball, fresh.ball), (state.probes, fresh.probes)]:
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def _largest_feasible(W, x_end: float, eps: float) -> float:
    """The largest t ∈ [0, 1] with W(t · x_end) ≤ ε, by the test's own bisection (1 if the whole segment is)."""
    at = lambda t: float(W(np.array([t * x_end], np.float32)))  # noqa: E731
    if at(1.0) <= eps:
        return 1.0
    inside, outside = 0.0, 1.0
    for _ in range(30):
        mid = (inside + outside) / 2
        inside, outside = (mid, outside) if at(mid) <= eps else (inside, mid)
    return inside


def test_summary_reports_the_measured_reach_beside_the_models(run):
    """Each measured end is where the measured W on the run's bucket meets ε along the model's own ``alone``
    segment, to the 2^-12 of the segment the trainer's search resolves."""
    _, _, summary, trainer, state = run
    reach = summary["ball_reach"]["pole.length"]
    eps, coords, W = float(state.epsilon), trainer.coords, _w(trainer, state.bucket)
    for side in (0, 1):
        x_end = float(coords.to_normalised(np.float32(reach["alone"][side]))[0])
        measured = float(coords.to_normalised(np.float32(reach["measured_alone"][side]))[0])
        assert measured / x_end == pytest.approx(_largest_feasible(W, x_end, eps), abs=2.0**-12 + 1e-5)
        assert float(W(np.array([measured], np.float32))) <= eps * (1 + 1e-5)


@pytest.mark.parametrize("algo", ["ppo", "dr-ball"])
def test_every_algorithm_with_a_ball_and_only_those_report_the_check(algo, tmp_path):
    """DR over the ball (no Phase I) reports the check too; PPO, without a ball, reports none."""
    summary = train_run(
        preset("cartpole", "smoke", algo=algo, outer_iterations=2, chunk=2), str(tmp_path), progress=False
    )
    if algo == "ppo":
        assert summary["wasserstein_held_out"] is None and summary["ball_reach"] is None
    else:
        assert np.isfinite(summary["wasserstein_held_out"])
        low, high = summary["ball_reach"]["pole.length"]["measured_alone"]
        assert summary["ball_reach"]["pole.length"]["alone"][0] <= low < 1.0 < high  # around φ0's 1 m pole
