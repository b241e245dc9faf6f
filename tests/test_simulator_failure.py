"""A step whose MJX simulation is not finite is undone and ends its episode (``mjx_tasks.simulator_failed``).

The recorded case is real: a WR²L hopper run's adversary reached a ground friction of 0.010 (its bound) at a torso
density of 2,414, and one falling world's next step came back NaN from MJX (float32) while C MuJoCo (float64)
steps the same state finitely; the NaN reward then made the policy NaN. The synthetic case injects NaN into a
cheap task's simulation so the rollout's count is checked whatever MJX's numerics do.
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wr2l_jax.envs import make
from wr2l_jax.envs.mjx_tasks import simulator_failed
from wr2l_jax.gym_twin import write_mujoco
from wr2l_jax.ppo.rollout import PolicyStep, Rollout

PHI = [2413.8191, 0.010000229]  # torso density, ground friction
QPOS = [
    0.691909909248352,
    0.7377867698669434,
    0.13246434926986694,
    -0.6649531722068787,
    -0.247179314494133,
    -0.7889376282691956,
]
QVEL = [
    1.527580738067627,
    -2.080528736114502,
    -0.6435895562171936,
    -3.537621259689331,
    0.3580312430858612,
    0.0023758995812386274,
]
ACTION = [0.023278294131159782, 1.0, -1.0]


@pytest.fixture(scope="module")
def hopper_case():
    task = make("hopper")
    model = jax.jit(task.parameters("2d").apply)(task.base_model, jnp.asarray(PHI, jnp.float32))
    state = task.reset_to(model, jnp.asarray(QPOS, jnp.float32), jnp.asarray(QVEL, jnp.float32))
    action = jnp.asarray(ACTION, jnp.float32)
    raw = jax.jit(task.simulate)(model, state.physics, action)
    stepped = jax.jit(task.step)(model, state, action)
    return task, model, state, raw, stepped


def test_c_mujoco_steps_the_recorded_state_finitely(hopper_case):
    task, model, _, _, _ = hopper_case
    mj_model = copy.deepcopy(task.mj_model)
    write_mujoco(mj_model, task, model)
    data = mujoco.MjData(mj_model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = QPOS, QVEL, ACTION
    for _ in range(task.spec.frame_skip):
        mujoco.mj_step(mj_model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_the_recorded_hopper_step_is_undone_where_mjx_fails_and_kept_where_it_does_not(hopper_case):
    # Whether MJX fails here depends on its float32 rounding (XLA's optimisation level, matmul precision): the
    # recorded run failed, this suite's settings may not. Either way the step must say which it was.
    _, _, state, raw, stepped = hopper_case
    failed = bool(simulator_failed(raw))
    assert float(stepped.metrics["simulator_failed"]) == float(failed)
    if failed:
        _assert_undone(state, stepped)
    else:
        np.testing.assert_array_equal(stepped.physics.qpos, raw.qpos)
        assert np.isfinite(float(stepped.reward))


def _assert_undone(before, stepped):
    assert float(stepped.metrics["simulator_failed"]) == 1.0
    assert float(stepped.terminated) == 1.0 and float(stepped.reward) == 0.0
    np.testing.assert_array_equal(stepped.physics.qpos, before.physics.qpos)
    np.testing.assert_array_equal(stepped.physics.qvel, before.physics.qvel)
    np.testing.assert_array_equal(stepped.obs, before.obs)
    assert all(np.all(np.isfinite(v)) for v in stepped.metrics.values())


def _failing(task):
    """``task`` whose simulation returns NaN velocities whenever the first action component is positive."""

    class Failing(type(task)):
        def simulate(self, model, data, action):
            out = super().simulate(model, data, action)
            return out.replace(qvel=jnp.where(action[0] > 0, jnp.nan, out.qvel))

    return Failing(task.profile)


def test_the_rollout_counts_failures_and_keeps_every_reward_finite():
    task = _failing(make("inverted_pendulum"))
    worlds, steps = 4, 6
    rollout = Rollout(task, worlds, steps)
    failing_world = jnp.arange(worlds) == 1

    def policy(obs, key):
        action = jnp.where(failing_world[:, None], 0.1, 0.0) * jnp.ones((worlds, task.action_size))
        zeros = jnp.zeros((worlds,))
        return PolicyStep(action=action, env_action=action, log_prob=zeros, value=zeros)

    state = rollout.reset(task.base_model, jax.random.PRNGKey(0))
    run = jax.jit(lambda s, k: rollout.run(s, task.base_model, policy, lambda obs: jnp.zeros(obs.shape[:1]), k))
    _, batch, episodes = run(state, jax.random.PRNGKey(1))
    assert int(episodes.simulator_failures) == steps  # world 1 fails every step, the others never
    assert np.all(np.isfinite(batch.reward)) and np.all(np.isfinite(batch.obs))
    np.testing.assert_array_equal(batch.reward[:, 1], 0.0)
    np.testing.assert_array_equal(batch.terminated[:, 1], 1.0)
    assert np.all(batch.reward[:, [0, 2, 3]] > 0)  # the pendulum's survival reward: those worlds step normally


def test_a_failed_step_is_undone_and_ends_the_episode():
    task = _failing(make("inverted_pendulum"))
    state = task.reset(task.base_model, jax.random.PRNGKey(0))
    step = jax.jit(task.step)
    _assert_undone(state, step(task.base_model, state, jnp.full((task.action_size,), 0.1)))
    kept = step(task.base_model, state, jnp.zeros((task.action_size,)))
    assert float(kept.metrics["simulator_failed"]) == 0.0 and float(kept.reward) == 1.0
