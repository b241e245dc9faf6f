"""The worst fraction of a batch of scores: what EPOpt's CVaR trains on, by systems
(:mod:`wr2l_jax.train.randomization`) or by whole episodes (:mod:`wr2l_jax.baselines.epopt`). Apart from both so
that neither a configuration nor the sampling baselines' systems import EPOpt's learner."""

from __future__ import annotations

import math

import jax


def num_selected(fraction: float, candidates: int) -> int:
    """How many of ``candidates`` the worst ``fraction`` is: ``ceil(fraction · candidates)``, at least 1."""
    return max(1, math.ceil(fraction * candidates - 1e-9))


def worst_fraction(scores: jax.Array, fraction: float) -> jax.Array:
    """``[k]`` indices of the ``k = num_selected(fraction, n)`` lowest of ``scores`` ``[n]``, worst first."""
    _, worst = jax.lax.top_k(-scores, num_selected(fraction, scores.shape[0]))
    return worst
