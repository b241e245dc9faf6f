"""The sampling baselines, domain randomisation and EPOpt: source distributions of systems and per-episode draws.

Systems are drawn around φ0 in normalised coordinates (:mod:`wr2l_jax.coords`) from a source distribution of
half-width ``r`` (``r = 0.5`` puts every parameter within ±50 % of φ0), clipped into the physical bounds:
``uniform`` on the box ``[−r, r]^d``, or ``truncated_normal``, N(0, (r/2)²) per coordinate truncated to ``[−r, r]``
(EPOpt's Gaussian source, Rajeswaran et al. 2017).

As published DR and EPOpt do, a world draws its system when its episode starts and keeps it until the episode
ends, so no episode (and no GAE bootstrap) spans two systems: :class:`RandomizedTask` wraps a task so that
``reset`` draws the system and the world's state carries it.

- Domain randomisation (``algo="dr"``): every episode under its own draw from the source distribution.
- EPOpt (``algo="epopt"``): each outer iteration scores ``candidates`` draws by the current policy's return and
  the worlds' next episodes draw from the worst ``fraction`` of them (its CVaR objective). Published EPOpt keeps
  the worst fraction of *trajectories* for the update; here the selection is of *systems*, each scored by whole
  episodes with common random numbers, and PPO trains on fresh episodes of the selected systems.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.baselines.epopt import num_selected
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization

DISTRIBUTIONS = ("uniform", "truncated_normal")


def sample_systems(
    key: jax.Array, num: int, coords: Coords, half_width: float, distribution: str = "uniform"
) -> jax.Array:
    """``[num, d]`` normalised systems from the source distribution of ``half_width``, clipped into the physical
    bounds."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution = {distribution!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    shape = (num, coords.reference.shape[0])
    if distribution == "uniform":
        xs = jax.random.uniform(key, shape, minval=-half_width, maxval=half_width)
    else:
        xs = 0.5 * half_width * jax.random.truncated_normal(key, -2.0, 2.0, shape)
    return coords.clip(xs)


def worst_fraction(scores: jax.Array, fraction: float) -> jax.Array:
    """``[k]`` indices of the ``k = num_selected(fraction, n)`` lowest of ``scores`` ``[n]``, worst first."""
    _, worst = jax.lax.top_k(-scores, num_selected(fraction, scores.shape[0]))
    return worst


@struct.dataclass
class Systems:
    """The model argument of a :class:`RandomizedTask`.

    Attributes:
      base: the model φ is written into.
      pool: ``[k, d]`` normalised systems an episode draws one of uniformly (EPOpt's selection); with ``k = 0``
        (a static shape) an episode draws from the task's source distribution instead (DR).
    """

    base: Any
    pool: jax.Array


@struct.dataclass
class SystemPhysics:
    """A world's simulator state and the system ``x`` ``[d]`` (normalised) its current episode runs under."""

    physics: Any
    x: jax.Array


class RandomizedTask(Task):
    """``task`` with a system drawn at every reset and kept by the world until its episode ends.

    ``reset(Systems, key)`` draws ``x`` (from the pool, or the source distribution when the pool is empty) and
    resets under ``apply(base, x)``; ``step`` runs under the system the state carries. Observations, rewards and
    terminations are the wrapped task's.
    """

    def __init__(
        self,
        task: Task,
        parameterization: Parameterization,
        coords: Coords,
        half_width: float,
        distribution: str = "uniform",
    ):
        self.task, self.parameterization, self.coords = task, parameterization, coords
        self.half_width, self.distribution = half_width, distribution
        for name in (
            "name",
            "obs_size",
            "action_size",
            "max_steps",
            "param_spec",
            "action_low",
            "action_high",
            "discrete_actions",
            "num_actions",
        ):
            setattr(self, name, getattr(task, name))

    @property
    def base_model(self) -> Systems:
        return Systems(base=self.task.base_model, pool=jnp.zeros((0, self.parameterization.size)))

    def draw_many(self, key: jax.Array, num: int) -> jax.Array:
        """``[num, d]`` systems from the source distribution."""
        return sample_systems(key, num, self.coords, self.half_width, self.distribution)

    def draw(self, systems: Systems, key: jax.Array) -> jax.Array:
        """``[d]`` the system of an episode that starts now."""
        if systems.pool.shape[0] == 0:
            return self.draw_many(key, 1)[0]
        return systems.pool[jax.random.randint(key, (), 0, systems.pool.shape[0])]

    def _model(self, systems: Systems, x: jax.Array) -> Any:
        return model_at(self.parameterization, self.coords, systems.base, x)

    def reset(self, model: Systems, key: jax.Array) -> EnvState:
        k_draw, k_reset = jax.random.split(key)
        x = self.draw(model, k_draw)
        state = self.task.reset(self._model(model, x), k_reset)
        return state.replace(physics=SystemPhysics(physics=state.physics, x=x))

    def step(self, model: Systems, state: EnvState, action: jax.Array) -> EnvState:
        x = state.physics.x
        inner = self.task.step(self._model(model, x), state.replace(physics=state.physics.physics), action)
        return inner.replace(physics=SystemPhysics(physics=inner.physics, x=x))

    def state_vector(self, state: EnvState) -> jax.Array:
        return self.task.state_vector(state.replace(physics=state.physics.physics))
