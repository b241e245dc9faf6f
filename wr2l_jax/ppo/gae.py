"""Generalised advantage estimation, GAE(λ) (Schulman et al. 2016), with truncation handled by bootstrapping."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae_advantages(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    done: jax.Array,
    gamma: jax.Array | float,
    lam: jax.Array | float,
) -> tuple[jax.Array, jax.Array]:
    """Advantages and value targets of a ``[T, B]`` rollout.

    ``next_values[t]`` is the critic at the true successor of step ``t`` (the terminal observation when the
    episode ended there, before any reset). A terminated step does not bootstrap (``δ = r − V(s)``); a truncated
    one does (``δ = r + γ V(s') − V(s)``). Either way the λ-recursion stops at an episode end (``done``), so
    advantages never leak across episodes; the last step of the rollout bootstraps through ``next_values[T-1]``.

    Args:
      rewards, values, next_values, terminated, done: ``[T, B]``; ``terminated`` and ``done`` are 0/1 floats.
      gamma, lam: scalars.

    Returns:
      ``(advantages, returns)``, each ``[T, B]``, with ``returns = advantages + values``.
    """
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values

    def backward(next_advantage, step):
        delta, episode_end = step
        advantage = delta + gamma * lam * (1.0 - episode_end) * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(deltas[0]), (deltas, done), reverse=True)
    return advantages, advantages + values
