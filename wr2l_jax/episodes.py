"""Whole-episode returns J(θ, φ): the objective the adversary minimises and the number evaluation reports.

One function, :func:`episode_returns`, rolls out ``num_episodes`` complete episodes under one model; it is pure and
``vmap``-pable over a batch of models, so J for many perturbed φ and many episodes is a single batched call.
:func:`return_objective` wraps it as ``J(x, key)`` on normalised parameters for the estimators and the adversary.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization

PolicyFn = Callable[[jax.Array, jax.Array], jax.Array]  # (obs [obs_size], key) -> action [action_size]


def freeze_where_done(state: EnvState, next_state: EnvState) -> EnvState:
    """``next_state``, except a world that was already done keeps ``state`` (there is no auto-reset).

    Stepping a terminated world can drive the physics to NaN; freezing it keeps every later masked quantity finite.
    The reset's ``metrics`` are carried so a ``scan`` carry keeps one structure (steps may add metric keys).
    """
    next_state = next_state.replace(metrics=state.metrics)
    return jax.tree.map(lambda old, new: jnp.where(state.done, old, new), state, next_state)


def _episode_return(task: Task, model: Any, policy_fn: PolicyFn, key: jax.Array, max_steps: int) -> jax.Array:
    reset_key, policy_key = jax.random.split(key)
    state = task.reset(model, reset_key)

    def step(carry, step_key):
        state, total = carry
        next_state = task.step(model, state, policy_fn(state.obs, step_key))
        total = total + (1.0 - state.done) * next_state.reward
        return (freeze_where_done(state, next_state), total), None

    (_, total), _ = jax.lax.scan(step, (state, jnp.zeros_like(state.reward)), jax.random.split(policy_key, max_steps))
    return total


def episode_returns(
    task: Task, model: Any, policy_fn: PolicyFn, key: jax.Array, *, num_episodes: int, max_steps: int
) -> jax.Array:
    """``[num_episodes]`` undiscounted returns of whole episodes under ``model``.

    Each episode runs from ``task.reset`` for at most ``max_steps`` steps; rewards after the first ``done`` are masked
    (no auto-reset). Episode ``i`` uses key ``split(key, num_episodes)[i]``, split into a reset key and a key per step
    for ``policy_fn(obs, key) -> action``. Calling it with one ``key`` for every model of a batch gives common random
    numbers: the same reset states and policy noise under every perturbation. ``vmap`` over ``model`` for a batch.
    """
    keys = jax.random.split(key, num_episodes)
    return jax.vmap(lambda k: _episode_return(task, model, policy_fn, k, max_steps))(keys)


def return_objective(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    policy_fn: PolicyFn,
    *,
    num_episodes: int,
    max_steps: int,
) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``J(x, key) -> []``: the mean return at normalised parameters ``x`` ``[d]`` over ``num_episodes`` episodes.

    ``x`` is clipped into the physical bounds first, so the perturbed samples of an estimator never build an invalid
    model. Close ``policy_fn`` over the current policy parameters; pass one ``key`` for all perturbations of an
    estimate (common random numbers).
    """

    def objective(x: jax.Array, key: jax.Array) -> jax.Array:
        model = model_at(parameterization, coords, task.base_model, x)
        return jnp.mean(episode_returns(task, model, policy_fn, key, num_episodes=num_episodes, max_steps=max_steps))

    return objective
