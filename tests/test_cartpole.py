"""The JAX cart-pole against Gymnasium's ``CartPole-v1`` (float64 on both sides)."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.envs import make


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def test_discrete_cartpole_tracks_gymnasium():
    task = make("cartpole_discrete")
    model = task.base_model
    step = jax.jit(task.step)
    env = gymnasium.make("CartPole-v1").unwrapped
    rng = np.random.default_rng(0)
    episodes = 0
    for episode in range(5):
        env.reset(seed=episode)
        state = task.reset(model, jax.random.PRNGKey(0))
        state = state.replace(physics=state.physics.replace(state=jnp.asarray(env.state, dtype=jnp.float64)))
        terminated = False
        while not terminated:
            a = int(rng.integers(2))
            obs, reward, terminated, _, _ = env.step(a)
            state = step(model, state, jnp.asarray(a))
            np.testing.assert_allclose(state.obs, obs, rtol=1e-6, atol=1e-6)
            assert float(state.reward) == reward
            assert bool(state.terminated) == terminated
        episodes += 1
    assert episodes == 5


def test_continuous_action_is_scaled_force_and_pole_length_moves_mass():
    task = make("cartpole")
    model = task.parameters("1d").apply(task.base_model, jnp.array([2.0]))
    assert float(model.pole_half_length) == 1.0 and float(model.pole_mass) == pytest.approx(0.2)
    assert float(task.force(model, jnp.array([0.5]))) == pytest.approx(5.0)
    assert float(task.force(model, jnp.array([3.0]))) == pytest.approx(10.0)  # clipped to [-1, 1]


def test_episode_truncates_at_500_steps():
    task = make("cartpole")
    model = task.base_model.replace(gravity=jnp.asarray(0.0))  # nothing falls without gravity
    state = task.reset(model, jax.random.PRNGKey(1))
    state = state.replace(physics=state.physics.replace(state=jnp.zeros(4)))
    state = jax.jit(lambda s: jax.lax.fori_loop(0, 500, lambda _, s: task.step(model, s, jnp.zeros(1)), s))(state)
    assert int(state.steps) == 500 and float(state.truncated) == 1.0 and float(state.terminated) == 0.0
