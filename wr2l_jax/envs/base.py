"""The task interface every environment of the package implements.

A task is a static Python object; its dynamics are data. Every function takes the simulator model as an argument
(the shape gymnax uses for ``EnvParams``), so a batch of perturbed models is an ordinary ``vmap`` axis and an
adversary that moves the dynamics parameters φ never triggers a recompile:

    model = task.parameters("1d").apply(task.base_model, phi)   # pure, vmappable in phi
    state = task.reset(model, key)
    state = task.step(model, state, action)
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct

from wr2l_jax.envs.params import Parameterization, ParamSpec


@struct.dataclass
class EnvState:
    """One world's state. Leaves are scalars or ``[obs_size]`` for one world; ``vmap`` adds batch axes.

    Attributes:
      physics: the simulator's own state (``mjx.Data`` or a task-specific dataclass).
      obs: ``[obs_size]`` observation after the last step (or reset).
      reward: ``[]`` reward of the last step (0 after reset).
      terminated: ``[]`` 1.0 when the last step reached a terminal state (unhealthy, out of bounds).
      truncated: ``[]`` 1.0 when the last step hit the episode step limit without terminating.
      steps: ``[]`` int32 steps taken in the current episode.
      metrics: per-task diagnostics (reward terms, positions; MJX tasks: ``simulator_failed``), each ``[]``; the
        same keys after reset and step, so states are a fixed pytree (``lax.scan`` carries).
    """

    physics: Any
    obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    steps: jax.Array
    metrics: dict = struct.field(default_factory=dict)

    @property
    def done(self) -> jax.Array:
        """``[]`` 1.0 when the episode ended (terminated or truncated)."""
        return jax.numpy.maximum(self.terminated, self.truncated)


class Task(abc.ABC):
    """A reinforcement-learning task whose dynamics are an explicit model argument.

    Subclasses set ``name``, ``obs_size``, ``action_size``, ``max_steps`` and ``param_spec`` and implement
    ``base_model``, ``reset``, ``step`` and ``state_vector``. Actions are continuous, ``[action_size]`` within
    ``[action_low, action_high]`` (Gymnasium's action space; the policy clips), unless ``discrete_actions`` is set,
    in which case an action is an int32 index in ``[0, num_actions)``.
    """

    name: str
    obs_size: int
    action_size: int
    max_steps: int
    param_spec: ParamSpec
    action_low: jax.Array
    action_high: jax.Array
    discrete_actions: bool = False
    num_actions: int = 0

    @property
    @abc.abstractmethod
    def base_model(self) -> Any:
        """The unperturbed model (the task's XML or constants): the model every ``apply`` starts from."""

    @abc.abstractmethod
    def reset(self, model: Any, key: jax.Array) -> EnvState:
        """Start an episode under ``model``; ``key`` draws the reset noise."""

    @abc.abstractmethod
    def step(self, model: Any, state: EnvState, action: jax.Array) -> EnvState:
        """Advance one environment step (``frame_skip`` simulator steps) under ``model``."""

    @abc.abstractmethod
    def state_vector(self, state: EnvState) -> jax.Array:
        """``[state_size]`` the full simulator state (``qpos, qvel`` for MJX tasks), the space W2 is measured in."""

    def parameters(self, names: str | list[str] | tuple[str, ...] = "high") -> Parameterization:
        """The parameterisation of a named set (``"1d"``, ``"2d"``, ``"high"``, ``"all"``) or explicit names."""
        return self.param_spec.select(names)
