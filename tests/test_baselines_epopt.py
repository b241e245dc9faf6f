"""EPOpt's trajectory-level CVaR: which transitions the update keeps, and that weight 0 removes a sample."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.baselines.config import TrajectoryCVaRConfig
from wr2l_jax.baselines.cvar import num_selected
from wr2l_jax.baselines.epopt import (
    first_episodes,
    make_trajectory_cvar,
    update_weights,
    worst_trajectory_weights,
)
from wr2l_jax.envs import make
from wr2l_jax.ppo import default_config
from wr2l_jax.ppo.networks import make_actor_critic
from wr2l_jax.ppo.normalization import init_stats
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.ppo.update import Minibatch, make_loss


def _transition(reward, done):
    reward, done = jnp.asarray(reward, jnp.float32), jnp.asarray(done, jnp.float32)
    zeros = jnp.zeros_like(reward)
    return Transition(
        obs=zeros[..., None],
        action=zeros[..., None],
        log_prob=zeros,
        value=zeros,
        reward=reward,
        terminated=done,
        done=done,
        next_value=zeros,
    )


def test_worst_trajectories_are_the_lowest_first_episodes():
    # [T = 4, B = 3]: world 0's first episode ends at t = 1 (return 2), world 1 at t = 3 (return 4), world 2 never
    # (return 1 over the whole rollout). A second episode of world 0 (t = 2, 3) is not a trajectory of this update.
    reward = [[1, 1, 0.25], [1, 1, 0.25], [9, 1, 0.25], [9, 1, 0.25]]
    done = [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0]]
    batch = _transition(reward, done)
    np.testing.assert_array_equal(first_episodes(batch), [[1, 1, 1], [1, 1, 1], [0, 1, 1], [0, 1, 1]])
    weights = np.asarray(worst_trajectory_weights(batch, 0.5))  # ceil(0.5 · 3) = 2 worst: worlds 2 and 0
    np.testing.assert_array_equal(weights, [[1, 0, 1], [1, 0, 1], [0, 0, 1], [0, 0, 1]])
    assert [num_selected(f, 160) for f in (0.1, 1e-9, 1.0)] == [16, 1, 160]
    # While warming up every first episode is kept, as with ε = 1; after it, the worst ε-fraction alone.
    np.testing.assert_array_equal(update_weights(batch, 0.5, jnp.array(True)), worst_trajectory_weights(batch, 1.0))
    np.testing.assert_array_equal(update_weights(batch, 0.5, jnp.array(False)), weights)


@pytest.mark.parametrize("bad", [-1, 2.5, True])
def test_a_warm_up_that_is_not_a_count_is_refused(bad):
    ppo = default_config("cartpole")
    with pytest.raises(ValueError, match=f"warmup_iterations = {bad!r}; allowed: an integer >= 0 or None"):
        TrajectoryCVaRConfig(ppo.static, ppo.hyper, warmup_iterations=bad)


def test_weight_zero_samples_take_no_part_in_the_loss():
    """The weighted loss and its gradient equal the plain loss on the kept samples alone."""
    task = make("cartpole")
    config = default_config("cartpole")
    networks = make_actor_critic(config.static, task)
    params = networks.init(jax.random.PRNGKey(0), task.obs_size)
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    n = 64
    mb = Minibatch(
        obs=jax.random.normal(keys[0], (n, 4)),
        action=jax.random.normal(keys[1], (n, 1)),
        log_prob=-jax.random.uniform(keys[2], (n,)),
        value=jax.random.normal(keys[3], (n,)),
        advantage=jax.random.normal(keys[4], (n,)),
        target=jax.random.normal(keys[5], (n,)),
        weight=(jnp.arange(n) % 3 == 0).astype(jnp.float32),
    )
    keep = np.asarray(mb.weight) > 0
    subset = jax.tree.map(lambda leaf: leaf[keep], mb).replace(weight=jnp.ones(int(keep.sum())))
    loss = make_loss(networks, config.static)
    hyper, stats = config.hyper.as_arrays(), init_stats(task.obs_size)
    (weighted, w_terms), w_grad = jax.value_and_grad(loss, has_aux=True)(params, mb, stats, hyper)
    (plain, p_terms), p_grad = jax.value_and_grad(loss, has_aux=True)(params, subset, stats, hyper)
    np.testing.assert_allclose(weighted, plain, rtol=1e-5)
    np.testing.assert_allclose(w_terms.approx_kl, p_terms.approx_kl, rtol=1e-5, atol=1e-7)
    for a, b in zip(jax.tree.leaves(w_grad), jax.tree.leaves(p_grad), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_the_learner_keeps_every_trajectory_while_warming_up_and_the_worst_after():
    """One update of a warming-up learner equals the update with ε = 1; the first one after the warm-up equals the
    update of a learner that selects from the start."""
    task = make("cartpole")
    ppo = default_config("cartpole")
    static = dataclasses.replace(ppo.static, num_envs=4, num_steps=task.max_steps, num_minibatches=4, update_epochs=1)
    learners = {
        name: make_trajectory_cvar(TrajectoryCVaRConfig(static, ppo.hyper, **kw), task)
        for name, kw in (
            ("warm", {"fraction": 0.25, "warmup_iterations": 1}),
            ("all", {"fraction": 1.0}),
            ("select", {"fraction": 0.25, "warmup_iterations": 0}),
        )
    }
    state = learners["warm"].init(jax.random.PRNGKey(0), task.base_model)
    k_collect, k_update = jax.random.split(jax.random.PRNGKey(1))
    state, batch, _ = jax.jit(learners["warm"].collect)(state, task.base_model, k_collect)
    assert int(np.sum(worst_trajectory_weights(batch, 0.25) > 0)) < int(np.sum(first_episodes(batch) > 0))
    update = {name: jax.jit(learner.update) for name, learner in learners.items()}

    def params(s):
        return jax.tree.leaves(s.params)

    during, _ = update["warm"](state, batch, k_update)
    for a, b in zip(params(during), params(update["all"](state, batch, k_update)[0]), strict=True):
        np.testing.assert_array_equal(a, b)
    later = state.replace(iteration=jnp.ones((), jnp.int32))  # the learning rate may anneal with the iteration too
    after, _ = update["warm"](later, batch, k_update)
    for a, b in zip(params(after), params(update["select"](later, batch, k_update)[0]), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(params(during), params(after), strict=True))
