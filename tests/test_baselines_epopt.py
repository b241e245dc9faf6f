"""EPOpt's trajectory-level CVaR: which transitions the update keeps, and that weight 0 removes a sample."""

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax.baselines.epopt import first_episodes, num_selected, worst_trajectory_weights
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
