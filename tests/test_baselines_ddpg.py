"""DDPG and the action-robust PR-/NR-MDP on the pure-JAX cart-pole: the replay ring, the Polyak targets, α = 0
reproducing DDPG bit for bit, vmap over seeds, configuration errors, and learning.

Compiled functions are shared through module-scoped fixtures; batches are tiny except in the learning test.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.baselines import replay
from wr2l_jax.baselines.action_robust import make_action_robust
from wr2l_jax.baselines.config import (
    ActionRobustConfig,
    ActionRobustHyper,
    ActionRobustStatic,
    DDPGConfig,
    DDPGHyper,
    DDPGStatic,
)
from wr2l_jax.baselines.ddpg import make_ddpg
from wr2l_jax.envs import make

# One gradient step per iteration, so one iteration's target move is one Polyak step; the warm-up ends with the
# first iteration's 4 transitions.
TINY = DDPGConfig(
    DDPGStatic(
        num_envs=2,
        num_steps=2,
        updates_per_iteration=1,
        minibatch_size=8,
        buffer_size=64,
        num_iterations=3,
        actor_hidden=(16,),
        critic_hidden=(16,),
    ),
    DDPGHyper(warmup_steps=4, tau=0.1),
)


def _action_robust_config(kind: str) -> ActionRobustConfig:
    return ActionRobustConfig(
        ActionRobustStatic(**dataclasses.asdict(TINY.static), kind=kind, adversary_updates=2),
        ActionRobustHyper(**dataclasses.asdict(TINY.hyper), alpha=0.0),
    )


@pytest.fixture(scope="module")
def task():
    return make("cartpole")


@pytest.fixture(scope="module")
def ddpg(task):
    return make_ddpg(TINY, task)


@pytest.fixture(scope="module")
def iteration(ddpg, task):
    return jax.jit(lambda state, key: ddpg.iteration(state, task.base_model, key))


def _experience(rewards):
    n = len(rewards)
    return replay.Experience(
        obs=jnp.zeros((n, 3)),
        action=jnp.zeros((n, 1)),
        reward=jnp.asarray(rewards, jnp.float32),
        next_obs=jnp.zeros((n, 3)),
        terminated=jnp.zeros(n),
    )


def test_replay_buffer_wraps_around_and_samples_only_written_rows():
    buffer = replay.add(replay.init_buffer(5, obs_size=3, action_size=1), _experience([1.0, 2.0, 3.0]))
    assert (int(buffer.position), int(buffer.size)) == (3, 3)
    drawn = replay.sample(buffer, jax.random.key(0), 200).reward
    assert set(np.asarray(drawn).tolist()) == {1.0, 2.0, 3.0}  # never the unwritten (zero) rows 3 and 4
    buffer = replay.add(buffer, _experience([4.0, 5.0, 6.0, 7.0]))
    # 7 transitions in a ring of 5: the two oldest (1, 2) were overwritten by the two newest (6, 7).
    np.testing.assert_array_equal(buffer.data.reward, [6.0, 7.0, 3.0, 4.0, 5.0])
    assert (int(buffer.position), int(buffer.size)) == (2, 5)
    drawn = replay.sample(buffer, jax.random.key(1), 200).reward
    assert set(np.asarray(drawn).tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}


def test_one_iteration_fills_the_buffer_and_moves_targets_by_polyak(ddpg, iteration, task):
    state = ddpg.init(jax.random.key(0), task.base_model)
    new, metrics = iteration(state, jax.random.key(1))
    assert int(new.env_steps) == 4 and int(new.buffer.size) == 4 and int(metrics["buffer_size"]) == 4
    assert np.isfinite(float(metrics["value_loss"])) and np.isnan(float(metrics["entropy"]))
    tau = TINY.hyper.tau
    by_hand = jax.tree.map(lambda online, target: tau * online + (1.0 - tau) * target, new.params, state.target)
    chex.assert_trees_all_close(new.target, by_hand, rtol=1e-6, atol=1e-7)
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), new.params, state.params)
    assert min(jax.tree.leaves(moved)) > 0  # both networks took a gradient step
    # The stored transitions are the worlds' steps: each successor is the next observation of its world.
    data = new.buffer.data
    np.testing.assert_array_equal(data.next_obs[:2], data.obs[2:4])


def test_warmup_skips_updates(ddpg, iteration, task):
    hyper = dataclasses.replace(TINY.hyper, warmup_steps=100)
    state = ddpg.init(jax.random.key(2), task.base_model, hyper)
    new, metrics = iteration(state, jax.random.key(3))
    chex.assert_trees_all_equal(new.params, state.params)
    assert np.isnan(float(metrics["value_loss"])) and int(new.buffer.size) == 4


@pytest.mark.parametrize("kind", ["pr", "nr"])
def test_action_robust_with_alpha_zero_is_ddpg_exactly(kind, ddpg, iteration, task):
    robust = make_action_robust(_action_robust_config(kind), task)
    robust_iteration = jax.jit(lambda state, key: robust.iteration(state, task.base_model, key))
    plain, mixed = ddpg.init(jax.random.key(4), task.base_model), robust.init(jax.random.key(4), task.base_model)
    for i in range(3):
        plain, plain_metrics = iteration(plain, jax.random.key(10 + i))
        mixed, mixed_metrics = robust_iteration(mixed, jax.random.key(10 + i))
        for name in ("params", "target", "buffer", "rollout", "obs_stats", "env_steps"):
            chex.assert_trees_all_equal(getattr(plain, name), getattr(mixed, name))
        chex.assert_trees_all_equal(plain_metrics, {k: v for k, v in mixed_metrics.items() if k != "adversary_loss"})
    # The same compiled function with α > 0 departs from DDPG: the comparison above is not vacuous.
    hyper = _action_robust_config(kind).hyper.replace(alpha=0.5)
    mixed = robust.init(jax.random.key(4), task.base_model, hyper)
    for i in range(3):
        mixed, _ = robust_iteration(mixed, jax.random.key(10 + i))
    assert not np.array_equal(mixed.buffer.data.action, plain.buffer.data.action)
    assert not np.allclose(
        jax.tree.leaves(mixed.adversary.params)[0],
        jax.tree.leaves(robust.init(jax.random.key(4), task.base_model).adversary.params)[0],
    )  # the adversary learnt


def test_vmap_over_seeds_equals_separate_runs(ddpg, iteration, task):
    keys = jax.random.split(jax.random.key(5), 2)
    run = jax.vmap(lambda key: ddpg.run(ddpg.init(key, task.base_model), task.base_model, key, 3))
    states, metrics = jax.jit(run)(keys)
    for i in range(2):
        state = ddpg.init(keys[i], task.base_model)
        for step_key in jax.random.split(keys[i], 3):
            state, _ = iteration(state, step_key)
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, i=i: x[i], states.params), state.params, rtol=1e-5, atol=1e-6
        )
    assert not np.allclose(metrics["value_loss"][0], metrics["value_loss"][1])


def test_configuration_errors_name_the_value():
    with pytest.raises(ValueError, match=r"buffer_size = 3 .* allowed: >= 4"):
        DDPGStatic(num_envs=2, num_steps=2, buffer_size=3)
    with pytest.raises(ValueError, match=r"noise = 'pink'; allowed: gaussian, ou"):
        DDPGStatic(noise="pink")
    with pytest.raises(ValueError, match=r"tau = 0.0; allowed: in \(0, 1\]"):
        DDPGConfig(hyper=DDPGHyper(tau=0.0))
    with pytest.raises(ValueError, match=r"alpha = 1.5; allowed: in \[0, 1\]"):
        ActionRobustConfig(hyper=ActionRobustHyper(alpha=1.5))
    with pytest.raises(ValueError, match=r"kind = 'xr'; allowed: pr, nr"):
        ActionRobustStatic(kind="xr")
    with pytest.raises(ValueError, match="continuous actions"):
        make_ddpg(TINY, make("cartpole_discrete"))
