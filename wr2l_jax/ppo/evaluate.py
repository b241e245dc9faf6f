"""Undiscounted returns of whole episodes (no auto-reset) under an explicit model."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.ppo.rollout import reset_worlds

# (obs [N, obs_size], key) -> environment action [N, ...]
ActFn = Callable[[jax.Array, jax.Array], jax.Array]


@struct.dataclass
class EvalResult:
    """``returns`` ``[N]`` undiscounted, ``lengths`` ``[N]`` int32 steps, of ``N`` episodes."""

    returns: jax.Array
    lengths: jax.Array


@struct.dataclass
class _EvalCarry:
    env: EnvState
    running: jax.Array  # [N] 1.0 until the episode's first end
    result: EvalResult


def evaluate_policy(
    task: Task, act: ActFn, model: Any, key: jax.Array, num_episodes: int, model_axes: Any = None
) -> EvalResult:
    """Run ``num_episodes`` episodes side by side for ``task.max_steps`` steps, each counted until its first end.

    ``model_axes`` as in :class:`~wr2l_jax.ppo.rollout.Rollout` (``0``: one model per episode). A fixed-length
    scan keeps it jittable: worlds whose episode ended keep stepping but add nothing.
    """
    k_reset, k_act = jax.random.split(key)
    step = jax.vmap(task.step, in_axes=(model_axes, 0, 0))

    def one_step(carry: _EvalCarry, step_key: jax.Array):
        env = step(model, carry.env, act(carry.env.obs, step_key))
        result = EvalResult(
            returns=carry.result.returns + carry.running * env.reward,
            lengths=carry.result.lengths + carry.running.astype(jnp.int32),
        )
        return _EvalCarry(env=env, running=carry.running * (1.0 - env.done), result=result), None

    first = _EvalCarry(
        env=reset_worlds(task, model, jax.random.split(k_reset, num_episodes), model_axes),
        running=jnp.ones((num_episodes,), jnp.float32),
        result=EvalResult(
            returns=jnp.zeros((num_episodes,), jnp.float32), lengths=jnp.zeros((num_episodes,), jnp.int32)
        ),
    )
    last, _ = jax.lax.scan(one_step, first, jax.random.split(k_act, task.max_steps))
    return last.result
