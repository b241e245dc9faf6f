"""episode_returns against a plain Python loop on cart-pole, and its batching over models."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.coords import Coords
from wr2l_jax.envs import make
from wr2l_jax.episodes import episode_returns, play_episodes, return_objective

TASK = make("cartpole")
PARAMS = TASK.parameters("1d")
MAX_STEPS = 80
NUM_EPISODES = 6


def noisy_pd_policy(obs, key):
    """Balances for a while; the noise makes some episodes fail early and uses the per-step key."""
    x, x_dot, theta, theta_dot = obs
    return jnp.clip(0.5 * x + x_dot + 8.0 * theta + 1.5 * theta_dot, -1, 1)[None] + 2.0 * jax.random.normal(key, (1,))


def python_loop_returns(model, key):
    returns = []
    for episode_key in jax.random.split(key, NUM_EPISODES):
        reset_key, policy_key = jax.random.split(episode_key)
        state, total = TASK.reset(model, reset_key), 0.0
        for step_key in jax.random.split(policy_key, MAX_STEPS):
            state = TASK.step(model, state, noisy_pd_policy(state.obs, step_key))
            total += float(state.reward)
            if float(state.done):
                break
        returns.append(total)
    return np.array(returns)


@pytest.fixture(scope="module")
def returns_fn():
    return jax.jit(
        functools.partial(
            episode_returns, TASK, policy_fn=noisy_pd_policy, num_episodes=NUM_EPISODES, max_steps=MAX_STEPS
        )
    )


def test_returns_equal_a_python_loop(returns_fn):
    model, key = TASK.base_model, jax.random.PRNGKey(3)
    expected = python_loop_returns(model, key)
    got = np.asarray(returns_fn(model, key=key))
    np.testing.assert_allclose(got, expected)
    assert expected.min() < MAX_STEPS and expected.max() > 1, expected  # both early ends and long episodes


def test_returns_vmap_over_a_batch_of_models(returns_fn):
    key = jax.random.PRNGKey(4)
    lengths = jnp.array([0.5, 1.0, 2.0])
    models = jax.vmap(PARAMS.apply, in_axes=(None, 0))(TASK.base_model, lengths[:, None])
    batched = jax.vmap(lambda m: returns_fn(m, key=key))(models)
    assert batched.shape == (3, NUM_EPISODES)
    for i, length in enumerate(lengths):
        single = returns_fn(PARAMS.apply(TASK.base_model, jnp.array([length])), key=key)
        np.testing.assert_allclose(batched[i], single)


def test_return_objective_is_the_mean_return_at_normalised_parameters(returns_fn):
    coords = Coords.from_parameterization(PARAMS)
    objective = return_objective(TASK, PARAMS, coords, noisy_pd_policy, num_episodes=NUM_EPISODES, max_steps=MAX_STEPS)
    key = jax.random.PRNGKey(5)
    x = jnp.array([0.5])  # pole 50 % longer than the reference
    expected = returns_fn(PARAMS.apply(TASK.base_model, jnp.array([1.5])), key=key).mean()
    np.testing.assert_allclose(jax.jit(objective)(x, key), expected, rtol=1e-6)


def test_a_batch_stops_when_its_longest_episode_ends():
    """The policy runs once per world per loop step: a batch whose episodes all end early stops early (a scan of
    ``max_steps`` would call it 4 × 400 times)."""
    calls = []

    def push_right(obs, key):
        jax.debug.callback(lambda o: calls.append(np.size(o) // TASK.obs_size), obs)  # worlds in this call
        return jnp.ones((1,))

    play = jax.jit(lambda m, k: play_episodes(TASK, m, push_right, k, num_episodes=4, max_steps=400))
    episodes = play(TASK.base_model, jax.random.PRNGKey(0))
    jax.effects_barrier()
    lengths = np.asarray(episodes.lengths)
    assert lengths.max() < 50  # pushing one way tips the pole within a few dozen steps
    assert sum(calls) == 4 * lengths.max()
    np.testing.assert_array_equal(episodes.returns, lengths)  # cart-pole pays 1 per step played
