"""The contract of a Phase II learner (PPO, TRPO, RARL, EPOpt's trajectory CVaR, DDPG, PR-/NR-MDP), with the two
methods every learner shares written once.

A learner is a frozen dataclass of compiled pieces for one task and static configuration; every method is pure and
jittable, takes the model (φ is data) as an argument and returns a new typed state::

    state = learner.init(key, model)                               # fresh parameters, optimisers, worlds
    state, metrics = learner.iteration(state, model, key)          # one collect + update under `model`
    state, metrics = learner.run(state, model, key, 100)           # 100 iterations as one scan: metrics [100]
    returns = learner.evaluate(state, model, key, num_episodes=16) # [16] returns of the test-time policy

A learner class subclasses :class:`Learner` explicitly and inherits ``run`` and ``evaluate`` from it: they need
only its ``iteration``, ``act_fn`` and ``task``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, TypeVar, runtime_checkable

import jax

from wr2l_jax.envs.base import Task
from wr2l_jax.episodes import episode_returns

State = TypeVar("State")


@runtime_checkable
class Learner(Protocol[State]):
    """What the trainer, the evaluation and the export use of a learner.

    Attributes:
      task: the environment its worlds run.
      config: its static fields (closed over) and default traced hyper-parameters (``config.steps_per_iteration``:
        env steps of one iteration).
    """

    task: Task
    config: Any

    def init(self, key: jax.Array, model: Any, hyper: Any = None) -> State:
        """A fresh state: new parameters and optimisers (``hyper`` replaces the config's traced
        hyper-parameters), every world reset under ``model``."""
        ...

    def iteration(self, state: State, model: Any, key: jax.Array) -> tuple[State, dict]:
        """One iteration under ``model`` (collect, then learn); metrics are ``[]`` scalars, among them
        ``episode_return``, ``entropy``, ``policy_loss``, ``value_loss``, ``simulator_failures`` (steps undone as
        not finite), ``env_steps`` and ``stopped``."""
        ...

    def act_fn(self, state: State, deterministic=True) -> Callable[[jax.Array, jax.Array], jax.Array]:
        """``(obs [N, obs_size], key) -> [N, ...] env action`` of the test-time policy (no adversary)."""
        ...

    def run(self, state: State, model: Any, key: jax.Array, num_iterations: int) -> tuple[State, dict]:
        """``num_iterations`` (static) iterations under one model as a ``lax.scan``: a chunk for a host loop.

        Returns the final state and metrics stacked to ``[num_iterations]``.
        """
        step = lambda s, k: self.iteration(s, model, k)  # noqa: E731
        return jax.lax.scan(step, state, jax.random.split(key, num_iterations))

    def evaluate(
        self, state: State, model: Any, key: jax.Array, num_episodes: int, deterministic: bool = True
    ) -> jax.Array:
        """``[num_episodes]`` undiscounted returns of whole episodes (at most ``task.max_steps`` steps) of
        :meth:`act_fn` under one ``model``; :func:`wr2l_jax.episodes.episode_returns`. Many models at once:
        :mod:`wr2l_jax.evaluation`."""
        return episode_returns(
            self.task,
            model,
            self.act_fn(state, deterministic),
            key,
            num_episodes=num_episodes,
            max_steps=self.task.max_steps,
        )
