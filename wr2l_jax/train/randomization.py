"""The sampling baselines, domain randomisation and EPOpt, as pure functions of normalised parameters.

Both draw systems uniformly from the box ``x ∈ [−r, r]^d`` around φ0 (normalised coordinates,
:mod:`wr2l_jax.coords`; ``r = 0.5`` puts every parameter within ±50 % of φ0), clipped into the physical bounds.

- Domain randomisation (``algo="dr"``) runs every PPO world under its own draw.
- EPOpt (``algo="epopt"``, Rajeswaran et al. 2017) scores ``candidates`` draws by the current policy's return and
  trains on the worst ``fraction`` of them, its CVaR objective. Published EPOpt keeps the worst fraction of
  *trajectories*; here the selection is of *systems*, each scored by whole episodes with common random numbers, so
  that the PPO worlds, which run on across rollouts, keep playing whole episodes of the selected systems.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from wr2l_jax.coords import Coords


def sample_box(key: jax.Array, num: int, coords: Coords, half_width: float) -> jax.Array:
    """``[num, d]`` normalised parameters drawn uniformly from ``[−half_width, half_width]^d``, clipped into the
    physical bounds."""
    d = coords.reference.shape[0]
    return coords.clip(jax.random.uniform(key, (num, d), minval=-half_width, maxval=half_width))


def num_selected(fraction: float, candidates: int) -> int:
    """How many of ``candidates`` systems the worst ``fraction`` is: ``ceil(fraction · candidates)``, at least 1."""
    return max(1, math.ceil(fraction * candidates - 1e-9))


def worst_fraction(scores: jax.Array, xs: jax.Array, fraction: float, num_worlds: int) -> tuple[jax.Array, jax.Array]:
    """The systems EPOpt trains on, one per world.

    Args:
      scores: ``[n]`` the current policy's return under each candidate.
      xs: ``[n, d]`` the candidates.
      fraction: the CVaR fraction in ``(0, 1]``.
      num_worlds: PPO worlds to fill.

    Returns:
      ``[num_worlds, d]``: the ``k = num_selected(fraction, n)`` lowest-scoring candidates, cycled over the worlds
      (world ``i`` gets the ``i mod k``-th worst), and ``[k]`` their indices into ``xs``, worst first.
    """
    k = num_selected(fraction, scores.shape[0])
    _, worst = jax.lax.top_k(-scores, k)
    return xs[worst[jnp.arange(num_worlds) % k]], worst
