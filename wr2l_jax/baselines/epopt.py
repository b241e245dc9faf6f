"""EPOpt's trajectory-level CVaR (Rajeswaran et al. 2017) on PPO's machinery (``algo="epopt-traj"``).

Each iteration restarts every world (so each draws a fresh system from the source distribution, through
:class:`~wr2l_jax.train.randomization.RandomizedTask`), plays one rollout long enough for every first episode to
end, and updates PPO on the transitions of the worst ``ceil(ε · B)`` of those first episodes alone (weight 1;
every other transition weight 0 in the loss means, :mod:`wr2l_jax.ppo.losses`). That is published EPOpt's
"sample N trajectories, keep the worst ε-fraction, update on them", with PPO in place of TRPO. The system-level
variant (``algo="epopt"``) selects systems instead, each scored by whole episodes.

Warm-up, as published: EPOpt (Rajeswaran, Ghotra, Ravindran, Levine, "EPOpt: Learning Robust Neural Network
Policies Using Model Ensembles", ICLR 2017, §3.1 and its hopper experiments) updates on every trajectory (ε = 1)
for the first 100 of its 150 iterations and on the worst ε = 0.1 after: a policy initialised at random fails on
every model, so ranking its trajectories selects noise (counts as recalled from the paper: no copy of it is in this
repository to check them against). ``warmup_iterations=None`` (the default) takes that share,
:data:`PUBLISHED_WARMUP_SHARE` of the run's iterations; an integer sets the count.

Steps it uses: the fixed-shape rollout simulates ``num_envs · num_steps`` steps (``env_steps``), but only each
world's first episode is a trajectory EPOpt ranks. :class:`TrajectoryCVaRState` counts those (``used_steps``:
``Σ`` first-episode lengths) and the steps its updates train on (``update_steps``), so a budget can be read in
the steps the method uses as well as in the steps it simulates.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.baselines.config import TrajectoryCVaRConfig
from wr2l_jax.baselines.cvar import worst_fraction
from wr2l_jax.envs.base import Task
from wr2l_jax.ppo.config import PPOHyper
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.ppo.state import PPOState
from wr2l_jax.ppo.train import PPO, make_ppo

PUBLISHED_WARMUP_SHARE = 100 / 150  # EPOpt's ε = 1 iterations of its hopper runs' total (module doc)


@struct.dataclass
class TrajectoryCVaRState(PPOState):
    """PPO's state plus ``used_steps`` (``[]`` int32: env steps of the first episodes ranked so far) and
    ``update_steps`` (``[]`` int32: env steps of the trajectories the updates trained on)."""

    used_steps: jax.Array
    update_steps: jax.Array


def warmup_iterations(config: TrajectoryCVaRConfig) -> int:
    """The iterations that update on every trajectory: ``config.warmup_iterations``, or where it is None the
    published share of ``config.static.num_iterations`` (rounded)."""
    if config.warmup_iterations is not None:
        return config.warmup_iterations
    return round(PUBLISHED_WARMUP_SHARE * config.static.num_iterations)


def first_episodes(batch: Transition) -> jax.Array:
    """``[T, B]`` 1.0 on each world's first episode of the rollout (up to and including its first ``done``; the
    whole rollout where no episode ended)."""
    steps = jnp.arange(batch.done.shape[0])[:, None]
    ended = jnp.any(batch.done > 0, axis=0)
    last = jnp.where(ended, jnp.argmax(batch.done > 0, axis=0), batch.done.shape[0] - 1)
    return (steps <= last[None, :]).astype(batch.reward.dtype)


def worst_trajectory_weights(batch: Transition, fraction: float) -> jax.Array:
    """``[T, B]`` the weights of an EPOpt update: 1 on the first episodes of the ``ceil(fraction · B)`` worlds whose
    first-episode return is lowest, 0 elsewhere."""
    first = first_episodes(batch)
    returns = jnp.sum(batch.reward * first, axis=0)  # [B]
    chosen = jnp.zeros_like(returns).at[worst_fraction(returns, fraction)].set(1.0)
    return first * chosen[None, :]


def update_weights(batch: Transition, fraction: float, warming_up: jax.Array) -> jax.Array:
    """``[T, B]`` the weights of one update: every first episode while ``warming_up`` (``[]`` bool), else those of
    :func:`worst_trajectory_weights`."""
    return jnp.where(warming_up, first_episodes(batch), worst_trajectory_weights(batch, fraction))


def step_counts(batch: Transition, weights: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``([], [])`` int32: the env steps of ``batch``'s first episodes (the trajectories ranked) and of those
    ``weights`` ``[T, B]`` keeps (the trajectories trained on)."""
    return jnp.sum(first_episodes(batch)).astype(jnp.int32), jnp.sum(weights > 0).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class TrajectoryCVaR(PPO):
    """PPO whose every rollout starts fresh episodes and whose update sees only the worst trajectories."""

    config: TrajectoryCVaRConfig

    def init(self, key: jax.Array, model: Any, hyper: PPOHyper | None = None) -> TrajectoryCVaRState:
        state = super().init(key, model, hyper)
        zero = jnp.zeros((), jnp.int32)
        fields = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}
        return TrajectoryCVaRState(**fields, used_steps=zero, update_steps=zero)

    def collect(self, state: PPOState, model: Any, key: jax.Array) -> tuple[PPOState, Transition, dict]:
        """Every world restarts (a new system each) before the rollout, so each contributes one whole episode."""
        k_reset, k_rollout = jax.random.split(key)
        return super().collect(self.reset_worlds(state, model, k_reset), model, k_rollout)


def make_trajectory_cvar(config: TrajectoryCVaRConfig, task: Task, model_axes: Any = None) -> TrajectoryCVaR:
    """The learner of ``config`` on ``task`` (a :class:`~wr2l_jax.train.randomization.RandomizedTask` draws the
    systems); ``config.static.num_steps`` must be at least ``task.max_steps``."""
    if config.static.num_steps < task.max_steps:
        raise ValueError(
            f"num_steps = {config.static.num_steps} is shorter than the task's episodes ({task.max_steps} steps); "
            f"allowed: num_steps >= {task.max_steps}, so that every trajectory EPOpt ranks is whole"
        )
    ppo = make_ppo(config, task, model_axes)
    weighted = ppo.update
    warmup = warmup_iterations(config)

    def update(state: TrajectoryCVaRState, batch: Transition, key: jax.Array):
        weights = update_weights(batch, config.fraction, state.iteration < warmup)
        used, trained = step_counts(batch, weights)
        state, metrics = weighted(state, batch, key, weights)
        state = state.replace(used_steps=state.used_steps + used, update_steps=state.update_steps + trained)
        return state, {**metrics, "used_steps": used, "update_steps": trained}

    fields = {f.name: getattr(ppo, f.name) for f in dataclasses.fields(ppo)}
    return TrajectoryCVaR(**{**fields, "config": config, "update": update})
