"""A replay buffer as fixed-size device arrays: a ring over the newest ``C`` transitions, written and sampled inside
the jitted training loop (no host round trip, a constant pytree shape for ``lax.scan`` carries)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Experience:
    """Transitions, every field with leading axis ``[N]`` (``[C]`` inside a buffer).

    Attributes:
      obs: ``[N, obs_size]`` raw observation acted on.
      action: ``[N, A]`` the executed action in the actor's unit box ``[-1, 1]^A``.
      reward: ``[N]`` unscaled reward.
      next_obs: ``[N, obs_size]`` the true successor's raw observation (the terminal one when the episode ended).
      terminated: ``[N]`` 1.0 where the successor is terminal (no bootstrap); truncation still bootstraps.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array


@struct.dataclass
class ReplayBuffer:
    """Attributes:
    data: :class:`Experience` of capacity ``C`` (unwritten rows are zeros and never sampled).
    position: ``[]`` int32 row the next transition is written to.
    size: ``[]`` int32 rows written so far, at most ``C``.
    """

    data: Experience
    position: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init_buffer(capacity: int, obs_size: int, action_size: int) -> ReplayBuffer:
    zeros = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)  # noqa: E731
    data = Experience(
        obs=zeros(obs_size), action=zeros(action_size), reward=zeros(), next_obs=zeros(obs_size), terminated=zeros()
    )
    return ReplayBuffer(data=data, position=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add(buffer: ReplayBuffer, batch: Experience) -> ReplayBuffer:
    """Write ``[N]`` transitions (``N ≤ C``) after the newest, wrapping around and overwriting the oldest."""
    n, capacity = batch.reward.shape[0], buffer.capacity
    rows = (buffer.position + jnp.arange(n)) % capacity
    data = jax.tree.map(lambda stored, new: stored.at[rows].set(new.astype(stored.dtype)), buffer.data, batch)
    return ReplayBuffer(
        data=data, position=(buffer.position + n) % capacity, size=jnp.minimum(buffer.size + n, capacity)
    )


def sample(buffer: ReplayBuffer, key: jax.Array, num: int) -> Experience:
    """``[num]`` transitions drawn uniformly, with replacement, from the ``size`` written rows (``size ≥ 1``)."""
    rows = jax.random.randint(key, (num,), 0, buffer.size)
    return jax.tree.map(lambda stored: stored[rows], buffer.data)
