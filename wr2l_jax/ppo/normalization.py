"""Running mean/variance of observations (parallel Welford merge, Chan et al. 1979), float32 throughout."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# A tiny prior count keeps the first normalisation finite and close to the identity.
_PRIOR_COUNT = 1e-4
# Added to the variance under the square root, so a constant observation normalises to 0 instead of NaN.
VAR_EPS = 1e-8


@struct.dataclass
class RunningStats:
    """Statistics of ``[obs_size]`` vectors seen so far.

    Attributes:
      mean: ``[obs_size]``.
      var: ``[obs_size]`` population variance.
      count: ``[]`` number of vectors merged (plus a tiny prior).
    """

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_stats(obs_size: int) -> RunningStats:
    return RunningStats(
        mean=jnp.zeros((obs_size,), jnp.float32),
        var=jnp.ones((obs_size,), jnp.float32),
        count=jnp.asarray(_PRIOR_COUNT, jnp.float32),
    )


def update_stats(stats: RunningStats, obs: jax.Array) -> RunningStats:
    """Merge a batch ``[..., obs_size]`` (all leading axes are samples) into ``stats``."""
    flat = obs.reshape(-1, obs.shape[-1]).astype(jnp.float32)
    n = jnp.asarray(flat.shape[0], jnp.float32)
    batch_mean = flat.mean(axis=0)
    batch_var = flat.var(axis=0)
    total = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * (n / total)
    m2 = stats.var * stats.count + batch_var * n + delta**2 * (stats.count * n / total)
    return RunningStats(mean=mean, var=m2 / total, count=total)


def normalize(stats: RunningStats, obs: jax.Array, clip: jax.Array | float) -> jax.Array:
    """``[..., obs_size]`` standardised by ``stats`` and clipped to ``[-clip, clip]``."""
    return jnp.clip((obs - stats.mean) / jnp.sqrt(stats.var + VAR_EPS), -clip, clip)
