"""A step whose MJX simulation fails MuJoCo's own stability test (a NaN or a value beyond ±mjMAXVAL in qpos, qvel or
qacc) is undone and ends its episode (``mjx_tasks.simulator_failed``).

The recorded cases are real. A WR²L hopper run's adversary reached a ground friction of 0.010 (its bound) at a torso
density of 2,414, and one falling world's next step came back NaN from MJX (float32) while C MuJoCo (float64)
steps the same state finitely; the NaN reward then made the policy NaN. A halfcheetah policy spinning at a quarter
of the ground friction went unstable in C MuJoCo and MJX alike, and MJX, which checks nothing, kept stepping it to
velocities of 10⁷ and a test episode's return of 10⁹. The synthetic case injects NaN into a cheap task's simulation
so the rollout's count is checked whatever MJX's numerics do.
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


# halfcheetah at torso density 413.05 (0.625 of φ0) and ground friction 0.1 (0.25 of φ0), a WR²L policy's test
# episode four steps before MJX's velocities left 10⁷: the state then and the policy's next four actions.
CHEETAH_PHI = {"torso.density": 413.05309379842095, "ground.friction": 0.1}
CHEETAH_QPOS = [
    12.154447555541992,
    -0.0626273900270462,
    -139.0292205810547,
    1.084513783454895,
    -0.38497093319892883,
    0.3478113114833832,
    -1.0287301540374756,
    -0.054605890065431595,
    -0.15411804616451263,
]
CHEETAH_QVEL = [
    -0.7286514043807983,
    -29.018342971801758,
    -25.12569236755371,
    -0.028294678777456284,
    -0.5859087109565735,
    -0.1626870036125183,
    0.020574839785695076,
    -0.26245173811912537,
    -1.714307427406311,
]
CHEETAH_ACTIONS = [
    [
        0.49745336174964905,
        0.8790823817253113,
        0.0525333508849144,
        -0.3104366660118103,
        -0.8340469002723694,
        -0.8956145644187927,
    ],
    [-1.0, 0.6767241358757019, -1.0, 0.045152053236961365, 0.03090635873377323, 1.0],
    [-1.0, 1.0, -1.0, 0.047491803765296936, -0.5398676991462708, 1.0],
    [-1.0, 0.957607626914978, -0.3338339924812317, 1.0, -0.35251110792160034, 1.0],
]
BAD = {"qpos": mujoco.mjtWarning.mjWARN_BADQPOS, "qvel": mujoco.mjtWarning.mjWARN_BADQVEL}
UNSTABLE = (*BAD.values(), mujoco.mjtWarning.mjWARN_BADQACC)


def _c_mujoco(task, model):
    mj_model = copy.deepcopy(task.mj_model)
    write_mujoco(mj_model, task, model)
    return mj_model, mujoco.MjData(mj_model)


def _warnings(data) -> int:
    return sum(int(data.warning[w].number) for w in UNSTABLE)


def test_the_failure_test_is_mujocos_own():
    # C MuJoCo's mj_step warns of an unstable simulation exactly where simulator_failed says it failed.
    task = make("inverted_pendulum")
    mj_model, data = _c_mujoco(task, task.base_model)
    for value in (5e9, -5e9, 2e10, -2e10, np.inf, np.nan):
        for field in ("qpos", "qvel"):
            mujoco.mj_resetData(mj_model, data)
            getattr(data, field)[1] = value
            mujoco.mj_step(mj_model, data)
            c_failed = int(data.warning[BAD[field]].number) > 0
            state = task.reset(task.base_model, jax.random.PRNGKey(0)).physics
            state = state.replace(**{field: getattr(state, field).at[1].set(value)})
            assert bool(simulator_failed(state)) == c_failed, (field, value)
            assert c_failed == (not abs(value) <= 1e10), (field, value)
    state = task.reset(task.base_model, jax.random.PRNGKey(0)).physics
    assert not bool(simulator_failed(state.replace(qacc=state.qacc.at[0].set(5e9))))
    assert bool(simulator_failed(state.replace(qacc=state.qacc.at[0].set(2e10))))


def test_the_recorded_halfcheetah_instability_ends_the_episode_where_c_mujoco_warns():
    task = make("halfcheetah")
    names = list(CHEETAH_PHI)
    model = jax.jit(task.parameters(names).apply)(task.base_model, jnp.asarray(list(CHEETAH_PHI.values()), jnp.float32))
    mj_model, data = _c_mujoco(task, model)
    data.qpos[:], data.qvel[:] = CHEETAH_QPOS, CHEETAH_QVEL
    state = task.reset_to(model, jnp.asarray(CHEETAH_QPOS, jnp.float32), jnp.asarray(CHEETAH_QVEL, jnp.float32))
    step = jax.jit(task.step)
    for k, action in enumerate(CHEETAH_ACTIONS):
        data.ctrl[:] = action
        mujoco.mj_step(mj_model, data, nstep=task.spec.frame_skip)
        stepped = step(model, state, jnp.asarray(action, jnp.float32))
        if k < 3:  # both simulators stable, and alike, up to velocities of ~400
            assert _warnings(data) == 0 and float(stepped.metrics["simulator_failed"]) == 0.0, k
            scale = np.abs(data.qvel).max()
            np.testing.assert_allclose(stepped.physics.qvel, data.qvel, rtol=0.05, atol=0.05 * scale)
            state = stepped
        else:  # C MuJoCo finds the simulation unstable (and resets it); the MJX step is undone
            assert _warnings(data) > 0
            assert np.abs(state.physics.qvel).max() > 100.0
            _assert_undone(state, stepped)


@pytest.fixture(scope="module")
def hopper_case():
    task = make("hopper")
    model = jax.jit(task.parameters("2d").apply)(task.base_model, jnp.asarray(PHI, jnp.float32))
    state = task.reset_to(model, jnp.asarray(QPOS, jnp.float32), jnp.asarray(QVEL, jnp.float32))
    action = jnp.asarray(ACTION, jnp.float32)
    # One program for both: the state is on the edge of failing, and two programs may round it apart.
    both = jax.jit(lambda m, s, a: (task.simulate(m, s.physics, a), task.step(m, s, a)))
    (raw, raw_failed), stepped = both(model, state, action)
    return task, model, state, raw, raw_failed, stepped


def test_c_mujoco_steps_the_recorded_state_finitely(hopper_case):
    task, model = hopper_case[:2]
    mj_model, data = _c_mujoco(task, model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = QPOS, QVEL, ACTION
    mujoco.mj_step(mj_model, data, nstep=task.spec.frame_skip)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_the_recorded_hopper_step_is_undone_where_mjx_fails_and_kept_where_it_does_not(hopper_case):
    # Whether MJX fails here depends on its float32 rounding (XLA's optimisation level, matmul precision): the
    # recorded run failed, this suite's settings may not. Either way the step must say which it was.
    _, _, state, raw, raw_failed, stepped = hopper_case
    failed = bool(raw_failed)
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
            out, failed = super().simulate(model, data, action)
            return out.replace(qvel=jnp.where(action[0] > 0, jnp.nan, out.qvel)), failed | (action[0] > 0)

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
