"""PPO end to end on the pure-JAX cart-pole: rollout semantics, update, learning, vmap, tracing, stopping rule.

Compiled functions are shared through module-scoped fixtures; batches are tiny except in the learning test.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.envs import make
from wr2l_jax.ppo import PPOConfig, PPOHyper, PPOStatic, default_config, make_ppo, make_ppo_train
from wr2l_jax.ppo.gae import gae_advantages
from wr2l_jax.ppo.rollout import PolicyStep, Rollout
from wr2l_jax.ppo.update import flatten_batch, make_loss

TINY = PPOConfig(
    PPOStatic(num_envs=4, num_steps=16, num_minibatches=2, update_epochs=2, num_iterations=3),
    PPOHyper(learning_rate=1e-3),
)


@pytest.fixture(scope="module")
def task():
    return make("cartpole_discrete")


@pytest.fixture(scope="module")
def ppo(task):
    return make_ppo(TINY, task)


@pytest.fixture(scope="module")
def iteration(ppo):
    return jax.jit(chex.assert_max_traces(ppo.iteration, n=1))


def _pole_model(task, length):
    return task.parameters("1d").apply(task.base_model, jnp.array([length]))


def _value_of(obs):
    """A stand-in critic whose value identifies the observation it was computed from."""
    return obs @ jnp.array([1.0, 10.0, 100.0, 1000.0])


def _fixed_policy(task):
    def policy(obs, key):
        action = jax.random.bernoulli(key, 0.5, obs.shape[:1]).astype(jnp.int32)
        return PolicyStep(action=action, env_action=action, log_prob=jnp.zeros(obs.shape[:1]), value=_value_of(obs))

    return policy


def test_rollout_bootstraps_from_the_terminal_observation_and_resets(task):
    short = make("cartpole_discrete")
    short.max_steps = 5  # every episode is truncated after 5 steps (random play needs longer to fall)
    rollout = Rollout(short, num_envs=3, num_steps=12)
    run = jax.jit(lambda state, key: rollout.run(state, short.base_model, _fixed_policy(short), _value_of, key))
    state, batch, episodes = run(rollout.reset(short.base_model, jax.random.key(0)), jax.random.key(1))

    done = np.asarray(batch.done)
    assert done[4].all() and done[9].all() and done.sum() == 6
    assert not np.asarray(batch.terminated).any()
    following = np.asarray(batch.value[1:])
    # Within an episode the successor's value is the next step's; at an episode end it is the terminal state's,
    # and the next step acts on a fresh reset observation instead.
    np.testing.assert_allclose(np.asarray(batch.next_value[:-1])[done[:-1] == 0], following[done[:-1] == 0])
    assert np.all(np.asarray(batch.next_value[:-1])[done[:-1] == 1] != following[done[:-1] == 1])
    assert np.all(np.abs(np.asarray(batch.obs[5])) <= 0.05)  # Gymnasium's reset range
    assert float(episodes.count) == 6 and float(episodes.mean_return) == 5.0
    np.testing.assert_array_equal(state.env.steps, [2, 2, 2])  # 12 steps = 2 episodes of 5, then 2 more
    np.testing.assert_array_equal(state.episode_length, [2, 2, 2])


def test_rollout_terminates_without_bootstrap(task):
    rollout = Rollout(task, num_envs=2, num_steps=40)
    state = rollout.reset(task.base_model, jax.random.key(2))
    push_right = lambda obs, key: PolicyStep(  # noqa: E731
        action=jnp.ones(2, jnp.int32), env_action=jnp.ones(2, jnp.int32), log_prob=jnp.zeros(2), value=_value_of(obs)
    )
    _, batch, episodes = jax.jit(lambda s, k: rollout.run(s, task.base_model, push_right, _value_of, k))(
        state, jax.random.key(3)
    )
    assert np.asarray(batch.terminated).sum() >= 2  # pushing one way tips the pole within 40 steps
    np.testing.assert_array_equal(batch.terminated, batch.done)
    adv, _ = gae_advantages(batch.reward, batch.value, batch.next_value, batch.terminated, batch.done, 0.9, 1.0)
    t, b = np.argwhere(np.asarray(batch.terminated))[0]
    np.testing.assert_allclose(adv[t, b], 1.0 - batch.value[t, b], rtol=1e-5)  # δ = r − V(s), no bootstrap
    assert float(episodes.count) == np.asarray(batch.done).sum()


def test_rollout_with_one_model_per_world(task):
    lengths = jnp.array([0.5, 2.0])
    models = jax.vmap(task.parameters("1d").apply, in_axes=(None, 0))(task.base_model, lengths[:, None])
    rollout = Rollout(task, num_envs=2, num_steps=3, model_axes=0)
    _, batch, _ = rollout.run(
        rollout.reset(models, jax.random.key(4)), models, _fixed_policy(task), _value_of, jax.random.key(5)
    )
    for world, length in enumerate(lengths):
        model = _pole_model(task, float(length))
        state = task.reset(model, jax.random.key(0)).replace(obs=batch.obs[0, world])
        state = state.replace(physics=state.physics.replace(state=batch.obs[0, world]))
        np.testing.assert_allclose(task.step(model, state, batch.action[0, world]).obs, batch.obs[1, world], rtol=1e-5)


def test_ppo_update_on_a_fixed_batch_lowers_the_loss(ppo, task):
    config = dataclasses.replace(TINY, static=dataclasses.replace(TINY.static, update_epochs=8))
    learner = make_ppo(config, task)
    state = learner.init(jax.random.key(6), task.base_model)
    state, batch, _ = jax.jit(learner.collect)(state, task.base_model, jax.random.key(7))
    adv, targets = gae_advantages(
        batch.reward, batch.value, batch.next_value, batch.terminated, batch.done, TINY.hyper.gamma, 0.95
    )
    loss = jax.jit(make_loss(learner.networks, config.static))
    everything = flatten_batch(batch, adv, targets)
    before, terms_before = loss(state.params, everything, state.obs_stats, state.hyper)
    updated, metrics = jax.jit(learner.update)(state, batch, jax.random.key(8))
    after, terms_after = loss(updated.params, everything, updated.obs_stats, updated.hyper)
    assert float(after) < float(before)
    assert float(terms_after.policy) < float(terms_before.policy)
    assert float(terms_after.value) < float(terms_before.value)
    np.testing.assert_allclose(float(terms_before.approx_kl), 0.0, atol=1e-6)  # same policy: ratio exactly 1
    assert int(updated.iteration) == 1 and np.isfinite(float(metrics["loss"]))
    np.testing.assert_allclose(float(before), terms_before.policy + 0.5 * terms_before.value, rtol=1e-5)


def test_no_retrace_across_iterations_and_models(ppo, iteration, task):
    state = ppo.init(jax.random.key(9), task.base_model)
    for i, length in enumerate([1.0, 0.6, 1.7]):
        state, metrics = iteration(state, _pole_model(task, length), jax.random.key(i))
    assert int(state.iteration) == 3 and int(state.env_steps) == 3 * TINY.static.batch_size
    assert int(metrics["env_steps"]) == int(state.env_steps)


def test_entropy_rule_freezes_training(ppo, iteration, task):
    hyper = dataclasses.replace(TINY.hyper, entropy_threshold=10.0)  # above any 2-action entropy: fires at once
    state = ppo.init(jax.random.key(10), task.base_model, hyper)
    state, first = iteration(state, task.base_model, jax.random.key(11))
    assert bool(first["stopped"]) and np.isfinite(float(first["loss"]))
    frozen, second = iteration(state, task.base_model, jax.random.key(12))
    assert bool(second["stopped"]) and np.isnan(float(second["loss"]))
    chex.assert_trees_all_equal(frozen, state)


def test_vmap_over_seeds_equals_separate_runs(task):
    train = jax.jit(make_ppo_train(TINY, task))
    keys = jax.random.split(jax.random.key(13), 2)
    states, metrics = jax.jit(jax.vmap(make_ppo_train(TINY, task), in_axes=(0, None)))(keys, task.base_model)
    for i in range(2):
        state, single = train(keys[i], task.base_model)
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, i=i: x[i], states.params), state.params, atol=1e-5, rtol=1e-5
        )
        np.testing.assert_allclose(metrics["loss"][i], single["loss"], atol=1e-5, rtol=1e-5)
    assert not np.allclose(metrics["loss"][0], metrics["loss"][1])


def test_vmap_over_learning_rates(task):
    train = make_ppo_train(TINY, task)
    hypers = jax.vmap(lambda lr: TINY.hyper.as_arrays().replace(learning_rate=lr))(jnp.array([1e-4, 1e-2]))
    states, metrics = jax.jit(jax.vmap(train, in_axes=(None, None, 0)))(jax.random.key(14), task.base_model, hypers)
    np.testing.assert_allclose(states.hyper.learning_rate, [1e-4, 1e-2])
    np.testing.assert_allclose(metrics["learning_rate"][:, 0], [1e-4, 1e-2], rtol=1e-6)
    assert not np.allclose(metrics["loss"][0], metrics["loss"][1])


@pytest.mark.slow  # a learning test: `make test` runs it, `make test-fast` does not
def test_discrete_cartpole_learns_to_near_its_maximum(task):
    """The preset reaches a mean greedy return >= 450 of 500 for two seeds in ~205k env steps each.

    One compiled ``train`` is called per seed: ``jit(vmap(train))`` of this size deadlocked the XLA CPU runtime of
    jaxlib 0.10.2 on this 2-core machine (every thread idle, the host waiting for buffers), while the tiny vmap test
    above runs fine.
    """
    config = default_config("cartpole_discrete")
    ppo = make_ppo(config, task)
    train = jax.jit(make_ppo_train(config, task))
    evaluate = jax.jit(lambda state, key: ppo.evaluate(state, task.base_model, key, num_episodes=16))
    for seed in range(2):
        state, metrics = train(jax.random.key(seed), task.base_model)
        mean_return = float(evaluate(state, jax.random.key(100 + seed)).mean())
        assert mean_return >= 450, (seed, mean_return)
        assert np.nanmax(np.asarray(metrics["episode_return"])) >= 450
