"""Whole-episode returns J(θ, φ): the objective the adversary minimises and the number evaluation reports.

One function, :func:`play_episodes` (and :func:`episode_returns`, its returns), rolls out ``num_episodes`` complete
episodes under one model; it is pure and ``vmap``-pable over a batch of models, so J for many perturbed φ and many
episodes is a single batched call, which stops as soon as every episode in it has ended.
:func:`return_objective` wraps it as ``J(x, key)`` on normalised parameters for the estimators and the adversary.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization

PolicyFn = Callable[[jax.Array, jax.Array], jax.Array]  # (obs [obs_size], key) -> action [action_size]


class Episodes(NamedTuple):
    """Whole episodes under one model.

    Attributes:
      returns: ``[K]`` undiscounted returns.
      lengths: ``[K]`` int32 steps each episode played (at most ``max_steps``).
    """

    returns: jax.Array
    lengths: jax.Array


class _Carry(NamedTuple):
    state: EnvState
    total: jax.Array
    length: jax.Array
    t: jax.Array


def freeze_where_done(state: EnvState, next_state: EnvState) -> EnvState:
    """``next_state``, except a world that was already done keeps ``state`` (there is no auto-reset).

    Stepping a terminated world can drive the physics to NaN; freezing it keeps every later masked quantity finite.
    The reset's ``metrics`` are carried so a loop carry keeps one structure (steps may add metric keys).
    """
    next_state = next_state.replace(metrics=state.metrics)
    return jax.tree.map(lambda old, new: jnp.where(state.done, old, new), state, next_state)


def _play(task: Task, model: Any, policy_fn: PolicyFn, key: jax.Array, max_steps: int, stop_early: bool) -> _Carry:
    reset_key, policy_key = jax.random.split(key)
    step_keys = jax.random.split(policy_key, max_steps)
    state = task.reset(model, reset_key)

    def running(c: _Carry) -> jax.Array:
        return (c.t < max_steps) & (c.state.done == 0) if stop_early else c.t < max_steps

    def step(c: _Carry) -> _Carry:
        next_state = task.step(model, c.state, policy_fn(c.state.obs, step_keys[c.t]))
        live = 1.0 - c.state.done
        return _Carry(
            freeze_where_done(c.state, next_state), c.total + live * next_state.reward, c.length + (live > 0), c.t + 1
        )

    zero = jnp.zeros((), jnp.int32)
    return jax.lax.while_loop(running, step, _Carry(state, jnp.zeros_like(state.reward), zero, zero))


def play_episodes(
    task: Task,
    model: Any,
    policy_fn: PolicyFn,
    key: jax.Array,
    *,
    num_episodes: int,
    max_steps: int,
    stop_early: bool = True,
) -> Episodes:
    """``num_episodes`` whole episodes under ``model``: their returns and lengths.

    Each episode runs from ``task.reset`` until it is done or has played ``max_steps`` steps (no auto-reset).
    Episode ``i`` uses key ``split(key, num_episodes)[i]``, split into a reset key and a key per step for
    ``policy_fn(obs, key) -> action``. Calling it with one ``key`` for every model of a batch gives common random
    numbers: the same reset states and policy noise under every perturbation. ``vmap`` over ``model`` for a batch.

    ``stop_early``: under ``vmap`` a batch stops when its longest episode ends (worlds that ended before are held
    where they stopped), so a batch whose episodes all end early costs their length, not ``max_steps``. ``False``
    always steps ``max_steps`` times, so the simulated steps are known in advance (the trainer counts its
    Phase I simulation that way). The returns and lengths are the same either way.
    """
    keys = jax.random.split(key, num_episodes)
    carry = jax.vmap(lambda k: _play(task, model, policy_fn, k, max_steps, stop_early))(keys)
    return Episodes(returns=carry.total, lengths=carry.length)


def episode_returns(
    task: Task,
    model: Any,
    policy_fn: PolicyFn,
    key: jax.Array,
    *,
    num_episodes: int,
    max_steps: int,
    stop_early: bool = True,
) -> jax.Array:
    """``[num_episodes]`` undiscounted returns of whole episodes under ``model``: :func:`play_episodes`'s
    returns."""
    return play_episodes(
        task, model, policy_fn, key, num_episodes=num_episodes, max_steps=max_steps, stop_early=stop_early
    ).returns


def return_objective(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    policy_fn: PolicyFn,
    *,
    num_episodes: int,
    max_steps: int,
    stop_early: bool = True,
) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``J(x, key) -> []``: the mean return at normalised parameters ``x`` ``[d]`` over ``num_episodes`` episodes.

    ``x`` is clipped into the physical bounds first, so the perturbed samples of an estimator never build an invalid
    model. Close ``policy_fn`` over the current policy parameters; pass one ``key`` for all perturbations of an
    estimate (common random numbers). ``stop_early`` as in :func:`play_episodes`.
    """

    def objective(x: jax.Array, key: jax.Array) -> jax.Array:
        model = model_at(parameterization, coords, task.base_model, x)
        return jnp.mean(
            episode_returns(
                task, model, policy_fn, key, num_episodes=num_episodes, max_steps=max_steps, stop_early=stop_early
            )
        )

    return objective
