"""RARL: the adversary's forces (bounded, on the named bodies, moving the state; one compiled MJX step), the
zero-sum split of a joint rollout, the alternation under vmap over seeds, and learning on the cart-pole with the
adversary off at test time."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wr2l_jax.baselines.config import RARLConfig
from wr2l_jax.baselines.forces import PushedCartPole, forced_task
from wr2l_jax.baselines.rarl import AgentPair, agent_batch, make_rarl
from wr2l_jax.envs import make
from wr2l_jax.ppo import PPOStatic
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.tasks import TASKS

TINY = RARLConfig(
    PPOStatic(num_envs=4, num_steps=16, num_minibatches=2, update_epochs=2, num_iterations=2), adv_force=2.0
)


def test_forces_on_an_mjx_task_are_bounded_and_move_it():
    """InvertedPendulum's pole pushed by ``(+F, −F)`` in (x, z), asked for far beyond the bound: ``xfrc_applied``
    holds exactly ``±F`` on the pole and nothing elsewhere, and the cart is pushed along +x."""
    forced = forced_task(make("inverted_pendulum"), None, max_force=5.0)
    assert (forced.protagonist_size, forced.adversary_size, forced.action_size) == (1, 2, 3)
    model = forced.base_model
    step = jax.jit(lambda action: forced.step(model, forced.reset(model, jax.random.key(0)), action))
    free, pushed = step(jnp.array([0.0, 0.0, 0.0])), step(jnp.array([0.0, 40.0, -40.0]))
    pole = mujoco.mj_name2id(forced.inner.mj_model, mujoco.mjtObj.mjOBJ_BODY, "pole")
    xfrc = np.asarray(pushed.physics.xfrc_applied)
    np.testing.assert_array_equal(xfrc[pole], [5.0, 0.0, -5.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.delete(xfrc, pole, axis=0), 0.0)
    np.testing.assert_array_equal(free.physics.xfrc_applied, 0.0)
    assert float(pushed.physics.qvel[0]) > float(free.physics.qvel[0]) + 1e-4  # the slider's velocity
    assert not np.allclose(forced.state_vector(pushed), forced.state_vector(free))
    np.testing.assert_array_equal(pushed.reward, free.reward)  # the task's own reward (alive), unchanged


def test_forced_tasks_per_task_and_errors():
    for name in ("hopper", "walker2d", "halfcheetah"):
        forced = forced_task(make(name), None, 5.0)
        assert forced.bodies == TASKS[name].force_bodies and forced.adversary_size == 2 * len(forced.bodies)
    with pytest.raises(ValueError, match=r"body 'tail' is not a body of hopper; allowed: torso, thigh, leg, foot"):
        forced_task(make("hopper"), ("torso", "tail"), 5.0)
    with pytest.raises(ValueError, match="continuous actions"):
        forced_task(make("cartpole_discrete"), None, 1.0)
    with pytest.raises(ValueError, match=r"adv_force = -1.0; allowed: a finite number >= 0"):
        RARLConfig(adv_force=-1.0)


def test_the_cartpole_push_adds_a_bounded_force_to_the_motor():
    task = PushedCartPole(max_force=2.0)
    model = task.base_model
    np.testing.assert_allclose(task.force(model, jnp.array([0.5, 3.0])), 10.0 * 0.5 + 2.0)
    np.testing.assert_allclose(task.force(model, jnp.array([-2.0, -0.25])), -10.0 - 0.5)


@pytest.fixture(scope="module")
def cartpole():
    return make("cartpole")


def test_a_joint_rollout_splits_into_zero_sum_agent_batches():
    pair = lambda p, a: AgentPair(jnp.full((2, 3), p), jnp.full((2, 3), a))  # noqa: E731
    reward = jnp.arange(6.0).reshape(2, 3)
    batch = Transition(
        obs=jnp.zeros((2, 3, 4)),
        action=pair(1.0, 2.0),
        log_prob=pair(3.0, 4.0),
        value=pair(5.0, 6.0),
        reward=reward,
        terminated=jnp.zeros((2, 3)),
        done=jnp.ones((2, 3)),
        next_value=pair(7.0, 8.0),
    )
    protagonist, adversary = agent_batch(batch, "protagonist", 1.0), agent_batch(batch, "adversary", -1.0)
    for agent, values in ((protagonist, (1.0, 3.0, 5.0, 7.0)), (adversary, (2.0, 4.0, 6.0, 8.0))):
        for field, value in zip(("action", "log_prob", "value", "next_value"), values, strict=True):
            np.testing.assert_array_equal(getattr(agent, field), value)
        np.testing.assert_array_equal(agent.done, batch.done)
    np.testing.assert_array_equal(protagonist.reward, reward)
    np.testing.assert_array_equal(adversary.reward, -reward)


def test_rarl_alternates_under_vmap_over_seeds(cartpole):
    rarl = make_rarl(TINY, cartpole)
    model = cartpole.base_model
    keys = jax.random.split(jax.random.key(2), 2)
    run = jax.vmap(lambda key: rarl.run(rarl.init(key, model), model, key, 2))
    states, metrics = jax.jit(run)(keys)
    np.testing.assert_array_equal(states.env_steps, [4 * 64, 4 * 64])  # 2 iterations × (1 + 1) rollouts of 64
    np.testing.assert_array_equal(states.iteration, [2, 2])  # protagonist updates
    np.testing.assert_array_equal(states.adversary.iteration, [2, 2])
    assert states.adversary.rollout is None
    force = np.asarray(metrics["adversary_force"])
    assert np.all((force > 0) & (force <= TINY.adv_force))
    assert not np.allclose(metrics["value_loss"][0], metrics["value_loss"][1])  # the seeds differ
    # Test time: the protagonist alone, on the task without forces.
    first = jax.tree.map(lambda x: x[0], states)
    assert rarl.act_fn(first)(jnp.zeros((3, 4)), jax.random.key(3)).shape == (3, 1)
