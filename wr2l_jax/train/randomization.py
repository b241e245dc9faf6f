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
- Domain randomisation over the ball (``algo="dr-ball"``): every episode under its own draw, uniform in WR²L's own
  ball ``½ xᵀH0x ≤ ε`` (the quadratic model, the run's H0 and ε) and the physical box. It trains on the very
  set WR²L's adversary searches, spread over it instead of at its worst point: the control that tells "worst
  case" apart from "spread" (DR ±50 % differs from WR²L in both the set and the use of it). Until the first outer
  iteration hands the ball over, episodes run at φ0, the ball's centre. The measured-W constraint of Phase I
  (``WR2LConfig.constraint="measured"``) is not applied to the draws: the set is the model's ball.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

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


def ball_axes(hessian: jax.Array, epsilon: jax.Array) -> jax.Array:
    """``[d, d]`` the ball's semi-axes as columns: ``{½ xᵀ H0 x ≤ ε} = {A u : ‖u‖ ≤ 1}`` with
    ``A = √(2ε) V Λ^{-1/2}`` (``H0 = V Λ Vᵀ``, positive definite)."""
    eigenvalues, vectors = jnp.linalg.eigh(hessian)
    return vectors * jnp.sqrt(2.0 * epsilon / eigenvalues)[None, :]


def sample_in_ball(key: jax.Array, num: int, axes: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """``[num, d]`` points uniform in the ellipsoid ``{A u : ‖u‖ ≤ 1}`` (``axes`` A ``[d, d]``), each drawn back
    towards the centre onto the box ``[low, high]`` where it lies outside: the segment to the centre stays in
    both convex sets, so the point lies in the ellipsoid and the box."""
    k_direction, k_radius = jax.random.split(key)
    d = axes.shape[0]
    direction = jax.random.normal(k_direction, (num, d))
    direction = direction / jnp.linalg.norm(direction, axis=1, keepdims=True)
    radius = jax.random.uniform(k_radius, (num, 1)) ** (1.0 / d)  # uniform in volume, not in radius
    x = (radius * direction) @ axes.T
    # The largest fraction of x inside the box, per coordinate (1 where x is inside or 0).
    inside = jnp.where(x > high, high / x, jnp.where(x < low, low / x, 1.0))
    return x * jnp.min(inside, axis=1, keepdims=True)


@struct.dataclass
class Systems:
    """The model argument of a :class:`RandomizedTask`.

    Attributes:
      base: the model φ is written into.
      pool: ``[k, d]`` normalised systems an episode draws one of uniformly (EPOpt's selection); with ``k = 0``
        (a static shape) an episode draws from the task's source distribution instead (DR).
      axes: ``[d, d]`` with an empty pool, the semi-axes of the ball an episode draws from uniformly instead of
        the source distribution (:func:`ball_axes`; DR over the ball); None: no ball.
    """

    base: Any
    pool: jax.Array
    axes: jax.Array | None = None


@struct.dataclass
class SystemPhysics:
    """A world's simulator state and the system ``x`` ``[d]`` (normalised) its current episode runs under."""

    physics: Any
    x: jax.Array


class RandomizedTask(Task):
    """``task`` with a system drawn at every reset and kept by the world until its episode ends.

    ``reset(Systems, key)`` draws ``x`` (from the pool; with an empty pool from the ball of ``Systems.axes``, or
    the source distribution where it has none) and resets under ``apply(base, x)``; ``step`` runs under the system
    the state carries. Observations, rewards and terminations are the wrapped task's. With ``over_ball`` the
    initial model (``base_model``) is the ball of zero size: φ0 until a ball is handed over.
    """

    def __init__(
        self,
        task: Task,
        parameterization: Parameterization,
        coords: Coords,
        half_width: float,
        distribution: str = "uniform",
        over_ball: bool = False,
    ):
        self.task, self.parameterization, self.coords = task, parameterization, coords
        self.half_width, self.distribution, self.over_ball = half_width, distribution, over_ball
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
        d = self.parameterization.size
        axes = jnp.zeros((d, d)) if self.over_ball else None
        return Systems(base=self.task.base_model, pool=jnp.zeros((0, d)), axes=axes)

    def draw_many(self, key: jax.Array, num: int) -> jax.Array:
        """``[num, d]`` systems from the source distribution."""
        return sample_systems(key, num, self.coords, self.half_width, self.distribution)

    def draw(self, systems: Systems, key: jax.Array) -> jax.Array:
        """``[d]`` the system of an episode that starts now."""
        if systems.pool.shape[0] == 0 and systems.axes is not None:
            return sample_in_ball(key, 1, systems.axes, self.coords.x_low, self.coords.x_high)[0]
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
