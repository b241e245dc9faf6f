"""TRPO: each numerical piece against an independent truth (conjugate gradients against a dense solve, the
Fisher-vector product against the Gauss-Newton form of the Fisher, the closed-form KL against sampling), the
trust-region step on a real batch, and learning on the cart-pole."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from wr2l_jax.baselines.config import TRPOConfig, TRPOHyper, TRPOStatic
from wr2l_jax.baselines.natural_gradient import (
    backtracking_line_search,
    conjugate_gradient,
    fisher_vector_product,
    kl_divergence,
)
from wr2l_jax.baselines.trpo import make_trpo
from wr2l_jax.envs import make
from wr2l_jax.ppo.distributions import Categorical, DiagGaussian
from wr2l_jax.ppo.gae import gae_advantages
from wr2l_jax.ppo.networks import GaussianActor
from wr2l_jax.ppo.update import flatten_batch

TINY = TRPOConfig(
    TRPOStatic(num_envs=4, num_steps=32, num_minibatches=2, update_epochs=2, num_iterations=3), TRPOHyper(max_kl=0.01)
)


def test_conjugate_gradient_solves_a_known_spd_system():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(12, 12))
    a = jnp.asarray(m @ m.T + 12.0 * np.eye(12), jnp.float32)
    b = jnp.asarray(rng.normal(size=12), jnp.float32)
    x = conjugate_gradient(lambda v: a @ v, b, iterations=12)
    np.testing.assert_allclose(x, jnp.linalg.solve(a, b), rtol=1e-4, atol=1e-5)
    few = conjugate_gradient(lambda v: a @ v, b, iterations=3)  # fewer steps: a worse but finite residual
    assert 1e-4 < float(jnp.linalg.norm(a @ few - b)) < float(jnp.linalg.norm(b))
    np.testing.assert_array_equal(conjugate_gradient(lambda v: a @ v, jnp.zeros(12), iterations=5), jnp.zeros(12))


def test_kl_divergence_matches_sampling():
    p = DiagGaussian(mean=jnp.array([0.3, -1.0]), log_std=jnp.array([-0.2, 0.4]))
    q = DiagGaussian(mean=jnp.array([-0.1, 0.5]), log_std=jnp.array([0.1, 0.0]))
    draws = p.mean + jnp.exp(p.log_std) * jax.random.normal(jax.random.key(0), (400_000, 2))
    np.testing.assert_allclose(kl_divergence(p, q), jnp.mean(p.log_prob(draws) - q.log_prob(draws)), rtol=1e-2)
    pc, qc = Categorical(logits=jnp.array([0.2, -1.0, 0.5])), Categorical(logits=jnp.array([1.0, 0.0, -0.5]))
    probs = jax.nn.softmax(pc.logits)
    exact = sum(probs[i] * (pc.log_prob(jnp.array(i)) - qc.log_prob(jnp.array(i))) for i in range(3))
    np.testing.assert_allclose(kl_divergence(pc, qc), exact, rtol=1e-5)
    assert float(kl_divergence(p, p)) == 0.0


@jax.jit
def _fisher_both_ways(theta_key: jax.Array, v_key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``F = E_s[Jᵀ M J]``, ``J`` the Jacobian of the Gaussian's (mean, log-std) in θ and ``M = diag(1/σ², 2)`` its
    Fisher information: an independent truth for the forward-over-reverse product of the KL's Hessian. Returns
    ``(F v by fisher_vector_product, F v by the dense Gauss-Newton F)``."""
    actor = GaussianActor(action_size=2, hidden=(5,), init_log_std=-0.3)
    obs = jax.random.normal(jax.random.key(1), (7, 3))
    theta0, unravel = ravel_pytree(actor.init(jax.random.key(2), obs[0]))
    theta0 = theta0 + 0.3 * jax.random.normal(theta_key, theta0.shape)  # a generic point, not the init
    policy = lambda theta: actor.apply(unravel(theta), obs)  # noqa: E731
    old = jax.lax.stop_gradient(policy(theta0))
    kl = lambda theta: jnp.mean(kl_divergence(old, policy(theta)))  # noqa: E731

    def outputs(theta):
        dist = policy(theta)
        return jnp.concatenate([dist.mean, jnp.broadcast_to(dist.log_std, dist.mean.shape)], axis=-1)  # [7, 4]

    jac = jax.jacobian(outputs)(theta0)  # [7, 4, n]
    info = jnp.concatenate([jnp.exp(-2.0 * old.log_std), jnp.full(2, 2.0)])  # [4]
    fisher = jnp.einsum("sin,i,sim->nm", jac, info, jac) / obs.shape[0]
    v = jax.random.normal(v_key, theta0.shape)
    return fisher_vector_product(kl, theta0, v), fisher @ v


def test_fisher_vector_product_equals_the_gauss_newton_fisher():
    by_autodiff, by_hand = _fisher_both_ways(jax.random.key(3), jax.random.key(4))
    np.testing.assert_allclose(by_autodiff, by_hand, rtol=2e-4, atol=1e-5)


def test_line_search_keeps_the_parameters_when_no_candidate_improves():
    theta, step = jnp.array([1.0, -2.0]), jnp.array([0.5, 0.5])
    downhill = lambda t: -jnp.sum(t)  # noqa: E731  every candidate along `step` is worse
    kl = lambda t: jnp.sum((t - theta) ** 2)  # noqa: E731
    search = backtracking_line_search(downhill, kl, theta, step, max_kl=1.0, ratio=0.5, num_steps=5)
    np.testing.assert_array_equal(search.theta, theta)
    assert not bool(search.accepted) and float(search.fraction) == 0.0
    uphill = lambda t: jnp.sum(t)  # noqa: E731  improves, but only small steps fit the KL bound of 0.05
    search = backtracking_line_search(uphill, kl, theta, step, max_kl=0.05, ratio=0.5, num_steps=5)
    assert bool(search.accepted) and float(search.fraction) == 0.25  # 0.5² · 0.5 = 0.125 > 0.05 ≥ 0.25² · 0.5
    np.testing.assert_allclose(search.theta, theta + 0.25 * step)


@pytest.fixture(scope="module")
def trpo():
    return make_trpo(TINY, make("cartpole"))


@pytest.fixture(scope="module")
def rollout(trpo):
    """A state and the ``[T, B]`` rollout it collected (the update's input)."""
    model = trpo.task.base_model
    return jax.jit(trpo.collect)(trpo.init(jax.random.key(0), model), model, jax.random.key(1))[:2]


@pytest.fixture(scope="module")
def update(trpo):
    return jax.jit(trpo.update)


@pytest.mark.parametrize("max_kl", [0.01, 1e-4])
def test_trpo_step_keeps_the_kl_bound_and_improves_the_surrogate(trpo, rollout, update, max_kl):
    """On a real rollout, recomputed outside the update: the new policy's mean KL from the old one is within δ and
    the surrogate went up; for a small δ the step's scale ``sqrt(2δ / xᵀFx)`` puts it close to the bound."""
    state, batch = rollout
    state = state.replace(hyper=state.hyper.replace(max_kl=jnp.float32(max_kl)))  # traced: the same compile
    new, metrics = update(state, batch, jax.random.key(2))
    h = state.hyper
    adv, targets = gae_advantages(
        batch.reward, batch.value, batch.next_value, batch.terminated, batch.done, h.gamma, h.gae_lambda
    )
    samples = flatten_batch(batch, adv, targets)
    adv = (samples.advantage - samples.advantage.mean()) / (samples.advantage.std() + 1e-8)
    # Observations normalised by hand with the rollout's statistics (still the initial ones: mean 0, variance 1).
    obs = (samples.obs - state.obs_stats.mean) / jnp.sqrt(state.obs_stats.var + 1e-8)
    old, updated = trpo.networks.policy(state.params, obs), trpo.networks.policy(new.params, obs)
    kl = float(jnp.mean(kl_divergence(old, updated)))
    surrogate = lambda dist: float(jnp.mean(jnp.exp(dist.log_prob(samples.action) - samples.log_prob) * adv))  # noqa: E731
    assert bool(metrics["step_accepted"])
    assert 0 < kl <= max_kl * (1 + 1e-4)
    np.testing.assert_allclose(kl, float(metrics["approx_kl"]), rtol=1e-3)
    assert surrogate(updated) > surrogate(old)
    np.testing.assert_allclose(
        surrogate(updated) - surrogate(old), float(metrics["surrogate_improvement"]), rtol=1e-2, atol=1e-6
    )
    if max_kl < 1e-3:  # where the KL's quadratic model is accurate the full step fits and lands near the bound
        assert float(metrics["step_fraction"]) == 1.0 and kl >= 0.5 * max_kl
    assert float(metrics["value_loss"]) > 0 and int(new.iteration) == 1
