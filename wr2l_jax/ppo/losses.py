"""PPO's loss terms as pure functions of arrays (Schulman et al. 2017). Every input is a flat minibatch ``[N]``.

``weight`` ``[N]`` (optional, ≥ 0) turns each mean into a weighted mean, ``Σ w·x / Σ w``: a sample of weight 0
takes no part (trajectory-level EPOpt trains on the worst trajectories of a batch this way); without it every
sample weighs 1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _mean(x: jax.Array, weight: jax.Array | None) -> jax.Array:
    if weight is None:
        return jnp.mean(x)
    return jnp.sum(weight * x) / jnp.maximum(jnp.sum(weight), 1e-8)


def standardize(advantages: jax.Array, weight: jax.Array | None = None) -> jax.Array:
    """``[N]`` zero (weighted) mean, unit (weighted) standard deviation (epsilon-guarded for constant advantages)."""
    mean = _mean(advantages, weight)
    std = jnp.sqrt(_mean((advantages - mean) ** 2, weight))
    return (advantages - mean) / (std + 1e-8)


def clipped_surrogate_loss(
    log_prob: jax.Array,
    old_log_prob: jax.Array,
    advantages: jax.Array,
    clip_eps: jax.Array | float,
    weight: jax.Array | None = None,
) -> jax.Array:
    """``[]`` the negated clipped surrogate ``-E[min(ρA, clip(ρ, 1-ε, 1+ε)A)]``, ``ρ = π/π_old``."""
    ratio = jnp.exp(log_prob - old_log_prob)
    unclipped = ratio * advantages
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
    return -_mean(jnp.minimum(unclipped, clipped), weight)


def value_loss(
    values: jax.Array,
    old_values: jax.Array,
    returns: jax.Array,
    clip_eps: jax.Array | float,
    clip: bool,
    weight: jax.Array | None = None,
) -> jax.Array:
    """``[]`` ``½ E[(V − R)²]``; with ``clip`` the pessimistic max against ``V_old + clip(V − V_old, ±ε)``."""
    squared = (values - returns) ** 2
    if clip:
        clipped_values = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
        squared = jnp.maximum(squared, (clipped_values - returns) ** 2)
    return 0.5 * _mean(squared, weight)


def entropy_bonus(entropy: jax.Array, weight: jax.Array | None = None) -> jax.Array:
    """``[]`` mean policy entropy (added to the objective, i.e. subtracted from the loss)."""
    return _mean(entropy, weight)


def approx_kl(log_prob: jax.Array, old_log_prob: jax.Array, weight: jax.Array | None = None) -> jax.Array:
    """``[]`` the low-variance estimator ``E[(ρ − 1) − log ρ]`` of KL(π_old ‖ π) (Schulman 2020)."""
    log_ratio = log_prob - old_log_prob
    return _mean(jnp.expm1(log_ratio) - log_ratio, weight)


def clip_fraction(
    log_prob: jax.Array, old_log_prob: jax.Array, clip_eps: jax.Array | float, weight: jax.Array | None = None
) -> jax.Array:
    """``[]`` the share of samples whose ratio lies outside ``[1-ε, 1+ε]``."""
    return _mean((jnp.abs(jnp.exp(log_prob - old_log_prob) - 1.0) > clip_eps).astype(jnp.float32), weight)
