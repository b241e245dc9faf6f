"""PPO's loss terms as pure functions of arrays (Schulman et al. 2017). Every input is a flat minibatch ``[N]``."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def standardize(advantages: jax.Array) -> jax.Array:
    """``[N]`` zero mean, unit standard deviation (epsilon-guarded for constant advantages)."""
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def clipped_surrogate_loss(
    log_prob: jax.Array, old_log_prob: jax.Array, advantages: jax.Array, clip_eps: jax.Array | float
) -> jax.Array:
    """``[]`` the negated clipped surrogate ``-E[min(ρA, clip(ρ, 1-ε, 1+ε)A)]``, ``ρ = π/π_old``."""
    ratio = jnp.exp(log_prob - old_log_prob)
    unclipped = ratio * advantages
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
    return -jnp.mean(jnp.minimum(unclipped, clipped))


def value_loss(
    values: jax.Array, old_values: jax.Array, returns: jax.Array, clip_eps: jax.Array | float, clip: bool
) -> jax.Array:
    """``[]`` ``½ E[(V − R)²]``; with ``clip`` the pessimistic max against ``V_old + clip(V − V_old, ±ε)``."""
    squared = (values - returns) ** 2
    if clip:
        clipped_values = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
        squared = jnp.maximum(squared, (clipped_values - returns) ** 2)
    return 0.5 * jnp.mean(squared)


def entropy_bonus(entropy: jax.Array) -> jax.Array:
    """``[]`` mean policy entropy (added to the objective, i.e. subtracted from the loss)."""
    return jnp.mean(entropy)


def approx_kl(log_prob: jax.Array, old_log_prob: jax.Array) -> jax.Array:
    """``[]`` the low-variance estimator ``E[(ρ − 1) − log ρ]`` of KL(π_old ‖ π) (Schulman 2020)."""
    log_ratio = log_prob - old_log_prob
    return jnp.mean(jnp.expm1(log_ratio) - log_ratio)


def clip_fraction(log_prob: jax.Array, old_log_prob: jax.Array, clip_eps: jax.Array | float) -> jax.Array:
    """``[]`` the share of samples whose ratio lies outside ``[1-ε, 1+ε]``."""
    return jnp.mean((jnp.abs(jnp.exp(log_prob - old_log_prob) - 1.0) > clip_eps).astype(jnp.float32))
