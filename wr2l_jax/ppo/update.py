"""One PPO update: GAE on a rollout, then epochs of shuffled minibatch gradient steps, all as ``lax.scan``."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from wr2l_jax.ppo import losses
from wr2l_jax.ppo.config import PPOStatic
from wr2l_jax.ppo.gae import gae_advantages
from wr2l_jax.ppo.networks import ActorCritic, ActorCriticParams
from wr2l_jax.ppo.normalization import RunningStats
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.ppo.state import PPOState, make_optimizer, network_input

# (state, batch [T, B], key, weight [T, B] or None) -> (state, metrics)
UpdateFn = Callable[..., tuple[PPOState, dict]]


@struct.dataclass
class Minibatch:
    """Flat samples ``[N, ...]`` (``N`` = minibatch size, or ``B * T`` before splitting); ``weight`` ``[N]`` is
    each sample's weight in the loss means (1 unless an update says otherwise)."""

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    advantage: jax.Array
    target: jax.Array
    weight: jax.Array


@struct.dataclass
class LossTerms:
    """``[]`` each: the total loss and its parts, plus diagnostics of the policy change."""

    total: jax.Array
    policy: jax.Array
    value: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_fraction: jax.Array


def learning_rate(static: PPOStatic, state: PPOState) -> jax.Array:
    """``[]`` the step size of this iteration: constant, or linearly annealed to 0 over ``num_iterations``."""
    if not static.anneal_lr:
        return state.hyper.learning_rate
    remaining = 1.0 - state.iteration.astype(jnp.float32) / static.num_iterations
    return state.hyper.learning_rate * jnp.clip(remaining, 0.0, 1.0)


def make_loss(networks: ActorCritic, static: PPOStatic) -> Callable:
    """``loss(params, minibatch, obs_stats, hyper) -> (total, LossTerms)``, differentiable in ``params``."""

    def loss(params: ActorCriticParams, mb: Minibatch, obs_stats: RunningStats, hyper) -> tuple[jax.Array, LossTerms]:
        obs = network_input(static, obs_stats, hyper, mb.obs)
        dist = networks.policy(params, obs)
        log_prob, w = dist.log_prob(mb.action), mb.weight
        advantage = losses.standardize(mb.advantage, w) if static.normalize_advantages else mb.advantage
        policy = losses.clipped_surrogate_loss(log_prob, mb.log_prob, advantage, hyper.clip_eps, w)
        value = losses.value_loss(
            networks.value(params, obs), mb.value, mb.target, hyper.value_clip_eps, static.clip_value_loss, w
        )
        entropy = losses.entropy_bonus(dist.entropy(), w)
        total = policy + hyper.vf_coef * value - hyper.ent_coef * entropy
        terms = LossTerms(
            total=total,
            policy=policy,
            value=value,
            entropy=entropy,
            approx_kl=losses.approx_kl(log_prob, mb.log_prob, w),
            clip_fraction=losses.clip_fraction(log_prob, mb.log_prob, hyper.clip_eps, w),
        )
        return total, terms

    return loss


def flatten_batch(
    batch: Transition, advantages: jax.Array, targets: jax.Array, weight: jax.Array | None = None
) -> Minibatch:
    """``[T, B, ...]`` rollout to ``[T * B, ...]`` samples; ``weight`` ``[T, B]`` defaults to ones."""
    flat = lambda x: x.reshape(-1, *x.shape[2:])
    return Minibatch(
        obs=flat(batch.obs),
        action=flat(batch.action),
        log_prob=flat(batch.log_prob),
        value=flat(batch.value),
        advantage=flat(advantages),
        target=flat(targets),
        weight=flat(jnp.ones_like(batch.reward) if weight is None else weight),
    )


def rollout_samples(batch: Transition, hyper, weight: jax.Array | None = None) -> Minibatch:
    """``[T, B]`` rollout → ``[T * B]`` samples with GAE advantages and value targets (rewards scaled by
    ``hyper.reward_scale``, discounted by ``hyper.gamma``, mixed by ``hyper.gae_lambda``); ``weight`` ``[T, B]``
    as in :func:`flatten_batch`."""
    advantages, targets = gae_advantages(
        batch.reward * hyper.reward_scale,
        batch.value,
        batch.next_value,
        batch.terminated,
        batch.done,
        hyper.gamma,
        hyper.gae_lambda,
    )
    return flatten_batch(batch, advantages, targets, weight)


def minibatch_epochs(step: Callable, state: PPOState, samples: Minibatch, key: jax.Array, static: PPOStatic):
    """``update_epochs`` passes over ``samples``, each in ``num_minibatches`` shuffled minibatches:
    ``step(state, minibatch) -> (state, out)`` as nested ``lax.scan``; returns the state and ``out`` stacked
    ``[epochs, minibatches, ...]``."""

    def epoch(carry: PPOState, epoch_key: jax.Array):
        order = jax.random.permutation(epoch_key, static.batch_size)
        split = lambda x: x[order].reshape(static.num_minibatches, static.minibatch_size, *x.shape[1:])  # noqa: E731
        return jax.lax.scan(step, carry, jax.tree.map(split, samples))

    return jax.lax.scan(epoch, state, jax.random.split(key, static.update_epochs))


def make_ppo_update(networks: ActorCritic, static: PPOStatic) -> UpdateFn:
    """``ppo_update(train_state, batch, key, weight=None) -> (train_state, metrics)``.

    ``batch`` is a ``[T, B]`` :class:`Transition` with ``B * T == static.batch_size``. Advantages come from GAE
    with the train state's γ, λ and reward scale; ``update_epochs`` passes over the batch follow, each in
    ``num_minibatches`` shuffled minibatches. Observations are normalised with ``train_state.obs_stats`` (the
    statistics the rollout acted with, so the first ratio is exactly 1). ``weight`` ``[T, B]`` weighs each
    transition in the loss means (default 1). Only ``params``, ``opt_state`` and ``iteration`` change. ``metrics``
    holds ``[]`` means over all minibatch steps.
    """
    grad_fn = jax.grad(make_loss(networks, static), has_aux=True)

    def ppo_update(
        state: PPOState, batch: Transition, key: jax.Array, weight: jax.Array | None = None
    ) -> tuple[PPOState, dict]:
        hyper = state.hyper
        samples = rollout_samples(batch, hyper, weight)
        optimizer = make_optimizer(hyper)
        step_size = learning_rate(static, state)

        def minibatch_step(carry: PPOState, mb: Minibatch):
            grads, terms = grad_fn(carry.params, mb, carry.obs_stats, hyper)
            updates, opt_state = optimizer.update(grads, carry.opt_state, carry.params)
            params = optax.apply_updates(carry.params, jax.tree.map(lambda u: -step_size * u, updates))
            return carry.replace(params=params, opt_state=opt_state), (terms, optax.tree.norm(grads))

        state, (terms, grad_norms) = minibatch_epochs(minibatch_step, state, samples, key, static)
        metrics = {
            "loss": jnp.mean(terms.total),
            "policy_loss": jnp.mean(terms.policy),
            "value_loss": jnp.mean(terms.value),
            "entropy": jnp.mean(terms.entropy),
            "approx_kl": jnp.mean(terms.approx_kl),
            "clip_fraction": jnp.mean(terms.clip_fraction),
            "grad_norm": jnp.mean(grad_norms),
            "learning_rate": step_size,
        }
        return state.replace(iteration=state.iteration + 1), metrics

    return ppo_update
