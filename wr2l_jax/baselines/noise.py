"""DDPG's exploration noise in the actor's unit action box: i.i.d. Gaussian, or an Ornstein-Uhlenbeck process per
world (Lillicrap et al. 2016), whose state is carried between env steps and restarted with each episode."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gaussian(key: jax.Array, shape: tuple[int, ...], std: jax.Array | float) -> jax.Array:
    """``shape`` draws of ``N(0, std²)``."""
    return std * jax.random.normal(key, shape)


def ou_step(
    state: jax.Array, key: jax.Array, std: jax.Array | float, theta: jax.Array | float, dt: jax.Array | float
) -> jax.Array:
    """One Euler-Maruyama step of ``dx = −θ x dt + σ dW`` from ``state`` ``[B, A]``; the new state is the noise."""
    return state - theta * state * dt + std * jnp.sqrt(dt) * jax.random.normal(key, state.shape)
