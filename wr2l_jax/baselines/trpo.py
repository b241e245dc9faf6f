"""TRPO (Schulman et al. 2015) on PPO's machinery: the same networks, rollout, GAE, observation normalisation,
iteration and stopping rule (:class:`wr2l_jax.ppo.train.PPO`); only the update differs::

    trpo = make_trpo(config, task)
    state = trpo.init(key, model)
    state, metrics = trpo.run(state, model, key, num_iterations)

The update takes one natural-gradient step on the actor: ``g = ∇L`` of the importance-sampled surrogate
``L(θ) = E[π_θ(a|s) / π_old(a|s) · Â]``, ``x ≈ (F + λI)⁻¹ g`` by conjugate gradients on Fisher-vector products, the
step ``sqrt(2δ / xᵀ(F + λI)x) · x`` scaled back by the line search until the mean KL is within δ and ``L``
improves. The critic then fits the GAE targets by Adam (``update_epochs`` passes of ``num_minibatches``), as PPO's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from wr2l_jax.baselines.config import TRPOConfig, TRPOHyper, TRPOStatic
from wr2l_jax.baselines.natural_gradient import (
    LineSearch,
    backtracking_line_search,
    conjugate_gradient,
    fisher_vector_product,
    kl_divergence,
)
from wr2l_jax.baselines.optim import descend
from wr2l_jax.envs.base import Task
from wr2l_jax.ppo import losses
from wr2l_jax.ppo.networks import ActorCritic
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.ppo.state import PPOState, make_optimizer, network_input
from wr2l_jax.ppo.train import PPO, make_ppo
from wr2l_jax.ppo.update import Minibatch, UpdateFn, learning_rate, minibatch_epochs, rollout_samples


class TRPO(PPO):
    """PPO's rollout, iteration, stopping rule, acting and evaluation around TRPO's update (``self.update``)."""


def natural_step(
    networks: ActorCritic,
    actor: dict,
    x: jax.Array,
    samples: Minibatch,
    advantage: jax.Array,
    hyper: TRPOHyper,
    static: TRPOStatic,
) -> tuple[dict, LineSearch, dict]:
    """The actor after one trust-region step on the flat samples ``[N]`` (``x`` their network inputs).

    Returns the new actor parameters, the line search's outcome and ``[]`` diagnostics.
    """
    theta0, unravel = ravel_pytree(actor)
    policy = lambda theta: networks.actor.apply(unravel(theta), x)  # noqa: E731
    old = jax.lax.stop_gradient(policy(theta0))

    def surrogate(theta: jax.Array) -> jax.Array:
        dist = policy(theta)
        ratio = jnp.exp(dist.log_prob(samples.action) - samples.log_prob)
        return jnp.mean(ratio * advantage) + hyper.ent_coef * losses.entropy_bonus(dist.entropy())

    def kl(theta: jax.Array) -> jax.Array:
        return jnp.mean(kl_divergence(old, policy(theta)))

    fisher = lambda v: fisher_vector_product(kl, theta0, v) + hyper.cg_damping * v  # noqa: E731
    grad = jax.grad(surrogate)(theta0)
    direction = conjugate_gradient(fisher, grad, static.cg_iterations)
    curvature = direction @ fisher(direction)
    step = jnp.sqrt(2.0 * hyper.max_kl / jnp.maximum(curvature, 1e-12)) * direction
    search = backtracking_line_search(
        surrogate, kl, theta0, step, hyper.max_kl, hyper.backtrack_ratio, static.line_search_steps
    )
    diagnostics = {
        "grad_norm": jnp.linalg.norm(grad),
        "expected_improvement": grad @ step,
        "entropy": jnp.mean(policy(search.theta).entropy()),
    }
    return unravel(search.theta), search, diagnostics


def fit_critic(
    networks: ActorCritic, static: TRPOStatic, state: PPOState, samples: Minibatch, key: jax.Array
) -> tuple[PPOState, jax.Array]:
    """``update_epochs`` passes of shuffled minibatch Adam steps on PPO's value loss; returns the mean loss.

    The optimiser state is PPO's, over both networks: the actor's gradient here is zero, so Adam leaves it as is.
    """
    hyper = state.hyper
    optimizer, step_size = make_optimizer(hyper), learning_rate(static, state)

    def loss(params, mb: Minibatch) -> jax.Array:
        values = networks.value(params, network_input(static, state.obs_stats, hyper, mb.obs))
        return losses.value_loss(values, mb.value, mb.target, hyper.value_clip_eps, static.clip_value_loss)

    def minibatch_step(carry: PPOState, mb: Minibatch):
        value, grads = jax.value_and_grad(loss)(carry.params, mb)
        params, opt_state = descend(optimizer, step_size, carry.params, grads, carry.opt_state)
        return carry.replace(params=params, opt_state=opt_state), value

    state, values = minibatch_epochs(minibatch_step, state, samples, key, static)
    return state, jnp.mean(values)


def make_trpo_update(networks: ActorCritic, static: TRPOStatic) -> UpdateFn:
    """``trpo_update(train_state, batch, key) -> (train_state, metrics)`` on a ``[T, B]`` rollout: GAE, the
    actor's trust-region step, then the critic's fit. Only ``params``, ``opt_state`` and ``iteration`` change.

    ``metrics`` (``[]``): ``policy_loss`` (``−L`` after the step), ``surrogate_improvement``, ``expected_improvement``
    (``gᵀ step``), ``approx_kl`` (the step's exact mean KL), ``step_fraction`` (``β^j``, 0 if rejected),
    ``step_accepted``, ``entropy`` (after the step), ``value_loss``, ``grad_norm`` (``‖g‖``), ``learning_rate``.
    """

    def trpo_update(state: PPOState, batch: Transition, key: jax.Array) -> tuple[PPOState, dict]:
        hyper = state.hyper
        samples = rollout_samples(batch, hyper)
        advantage = losses.standardize(samples.advantage) if static.normalize_advantages else samples.advantage
        x = network_input(static, state.obs_stats, hyper, samples.obs)
        actor, search, diagnostics = natural_step(networks, state.params.actor, x, samples, advantage, hyper, static)
        state = state.replace(params=state.params.replace(actor=actor))
        state, value_loss = fit_critic(networks, static, state, samples, key)
        metrics = {
            "policy_loss": -search.objective,
            "surrogate_improvement": search.improvement,
            "approx_kl": search.kl,
            "step_fraction": search.fraction,
            "step_accepted": search.accepted.astype(jnp.float32),
            "value_loss": value_loss,
            "learning_rate": learning_rate(static, state),
            **diagnostics,
        }
        return state.replace(iteration=state.iteration + 1), metrics

    return trpo_update


def make_trpo(config: TRPOConfig, task: Task, model_axes: Any = None) -> TRPO:
    """TRPO for ``task`` (PPO's networks, continuous or discrete); ``model_axes`` as in
    :func:`wr2l_jax.ppo.make_ppo`."""
    ppo = make_ppo(config, task, model_axes)
    fields = {f.name: getattr(ppo, f.name) for f in dataclasses.fields(ppo)}
    return TRPO(**{**fields, "update": make_trpo_update(ppo.networks, config.static)})
