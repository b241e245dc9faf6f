"""Rollouts of B parallel worlds for T steps under an explicit model, with auto-reset.

The model is an argument, never a constant: ``model_axes=None`` runs every world under one model (one φ), while
``model_axes=0`` expects a batched model with one φ per world along axis 0, e.g.
``vmap(params.apply, in_axes=(None, 0))(task.base_model, phis)`` (any ``vmap`` ``in_axes`` pytree works).

Auto-reset: a world whose step ends its episode is restarted within the same step, from a reset state drawn
for it at the start of the rollout. The
transition keeps the true successor: ``next_value`` is the critic at the terminal observation (before the reset),
so truncated episodes bootstrap correctly; the observation the next step acts on is the reset one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.sharding import shard_batch


class PolicyStep(NamedTuple):
    """What the policy returns for a batch of ``[B, obs_size]`` observations.

    Attributes:
      action: ``[B, A]`` float (unclipped sample) or ``[B]`` int32: what the log-probability is of.
      env_action: the action sent to the environment (clipped to the action box).
      log_prob: ``[B]``.
      value: ``[B]`` critic at the observation.
    """

    action: jax.Array
    env_action: jax.Array
    log_prob: jax.Array
    value: jax.Array


# (obs [B, obs_size], key) -> PolicyStep, and obs [B, obs_size] -> value [B].
PolicyFn = Callable[[jax.Array, jax.Array], PolicyStep]
ValueFn = Callable[[jax.Array], jax.Array]


@struct.dataclass
class Transition:
    """A rollout, every field ``[T, B, ...]``.

    Attributes:
      obs: ``[T, B, obs_size]`` raw (unnormalised) observation acted on.
      action: ``[T, B, A]`` or ``[T, B]`` int32, as in :class:`PolicyStep`.
      log_prob, value: ``[T, B]`` of the behaviour policy and critic.
      reward: ``[T, B]`` unscaled reward.
      terminated: ``[T, B]`` 1.0 where the step reached a terminal state (no bootstrap).
      done: ``[T, B]`` 1.0 where the episode ended (terminated or truncated).
      next_value: ``[T, B]`` critic at the step's true successor (the terminal observation when ``done``).
    """

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    done: jax.Array
    next_value: jax.Array


@struct.dataclass
class RolloutState:
    """Worlds between rollouts.

    Attributes:
      env: batched :class:`EnvState`, leaves ``[B, ...]``.
      episode_return: ``[B]`` undiscounted return of each world's current episode so far.
      episode_length: ``[B]`` int32 steps of each world's current episode so far.
    """

    env: EnvState
    episode_return: jax.Array
    episode_length: jax.Array


@struct.dataclass
class EpisodeStats:
    """Episodes that ended during one rollout (``[]`` each); ``simulator_failures``: steps of it whose simulation
    failed MuJoCo's stability test (each undone and ending its episode,
    :func:`wr2l_jax.envs.mjx_tasks.simulator_failed`)."""

    count: jax.Array
    return_sum: jax.Array
    length_sum: jax.Array
    simulator_failures: jax.Array

    @property
    def mean_return(self) -> jax.Array:
        """``[]`` mean undiscounted return of the finished episodes; NaN when none finished."""
        return jnp.where(self.count > 0, self.return_sum / jnp.maximum(self.count, 1), jnp.nan)

    @property
    def mean_length(self) -> jax.Array:
        return jnp.where(self.count > 0, self.length_sum / jnp.maximum(self.count, 1), jnp.nan)


def _tree_where(cond: jax.Array, on_true: Any, on_false: Any) -> Any:
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), on_true, on_false)


def reset_worlds(task: Task, model: Any, keys: jax.Array, model_axes: Any = None) -> EnvState:
    """``[N]`` worlds reset with keys ``[N]``, split over the active mesh (:mod:`wr2l_jax.sharding`); ``metrics``
    already has the structure a step gives it.

    A task's reset may carry fewer diagnostics than its step, while a ``lax.scan`` carry needs one structure.
    """
    env = jax.vmap(task.reset, in_axes=(model_axes, 0))(model, keys)
    if task.discrete_actions:
        action = jnp.zeros(keys.shape[:1], jnp.int32)
    else:
        action = jnp.zeros((keys.shape[0], task.action_size), jnp.float32)
    # One world's step, not the batch's: the step's shapes need no batching of its trace.
    one = lambda tree: jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), tree)
    stepped = jax.eval_shape(task.step, model if model_axes is None else one(model), one(env), one(action))
    zeros = lambda s: jnp.zeros((keys.shape[0], *s.shape), s.dtype)
    return shard_batch(env.replace(metrics=jax.tree.map(zeros, stepped.metrics)))


@dataclasses.dataclass(frozen=True)
class Rollout:
    """``reset`` and ``run`` for ``num_envs`` worlds of ``task``, ``num_steps`` steps per run."""

    task: Task
    num_envs: int
    num_steps: int
    model_axes: Any = None

    def reset(self, model: Any, key: jax.Array) -> RolloutState:
        """Start an episode in every world, each with its own reset key."""
        return shard_batch(
            RolloutState(
                env=reset_worlds(self.task, model, jax.random.split(key, self.num_envs), self.model_axes),
                episode_return=jnp.zeros((self.num_envs,), jnp.float32),
                episode_length=jnp.zeros((self.num_envs,), jnp.int32),
            )
        )

    def _step_world(self, model: Any, state: EnvState, action: jax.Array, fresh: EnvState):
        """One world: ``(stepped, carried)``, the step's outcome and the state to continue from (``fresh`` if done)."""
        stepped = self.task.step(model, state, action)
        done = stepped.done > 0
        carried = stepped.replace(
            physics=_tree_where(done, fresh.physics, stepped.physics),
            obs=jnp.where(done, fresh.obs, stepped.obs),
            reward=jnp.where(done, fresh.reward, stepped.reward),
            terminated=jnp.where(done, fresh.terminated, stepped.terminated),
            truncated=jnp.where(done, fresh.truncated, stepped.truncated),
            steps=jnp.where(done, fresh.steps, stepped.steps),
        )
        return stepped, carried

    def run(
        self, state: RolloutState, model: Any, policy: PolicyFn, value: ValueFn, key: jax.Array
    ) -> tuple[RolloutState, Transition, EpisodeStats]:
        """``num_steps`` steps of every world under ``model``; returns the new state, ``[T, B]`` transitions and
        the statistics of the episodes that ended."""
        step_worlds = jax.vmap(self._step_world, in_axes=(self.model_axes, 0, 0, 0))
        # One reset state per world is drawn per rollout rather than per step, as every run so far has drawn
        # them (a reset no longer costs a forward, but per-step draws would change every result). A world that
        # ends twice within one rollout (T steps, far shorter than a trained episode) restarts from the same state.
        k_fresh, key = jax.random.split(key)
        fresh = reset_worlds(self.task, model, jax.random.split(k_fresh, self.num_envs), self.model_axes)

        def one_step(carry: RolloutState, step_key: jax.Array):
            out = policy(carry.env.obs, step_key)
            stepped, env = step_worlds(model, carry.env, out.env_action, fresh)
            episode_return = carry.episode_return + stepped.reward
            episode_length = carry.episode_length + 1
            done = stepped.done
            transition = Transition(
                obs=carry.env.obs,
                action=out.action,
                log_prob=out.log_prob,
                value=out.value,
                reward=stepped.reward,
                terminated=stepped.terminated,
                done=done,
                next_value=value(stepped.obs),
            )
            ended = EpisodeStats(
                count=jnp.sum(done),
                return_sum=jnp.sum(done * episode_return),
                length_sum=jnp.sum(done * episode_length),
                simulator_failures=jnp.sum(stepped.metrics.get("simulator_failed", jnp.zeros_like(done))),
            )
            # Pinned each step so the scan carry keeps its layout over the mesh (propagation alone may gather it).
            carry = shard_batch(
                RolloutState(
                    env=env,
                    episode_return=episode_return * (1.0 - done),
                    episode_length=jnp.where(done > 0, 0, episode_length),
                )
            )
            return carry, (transition, ended)

        state, (transitions, ended) = jax.lax.scan(one_step, state, jax.random.split(key, self.num_steps))
        return state, transitions, jax.tree.map(jnp.sum, ended)
