"""Our tasks at a fixed φ behind brax's ``Env`` interface, so brax's wrappers and training code can drive them.

``register()`` adds ``wr2l_<task>`` for every task to brax's registry (``brax.envs.get_environment``). The brax
state's ``done`` is our ``terminated`` (brax's ``EpisodeWrapper`` adds the step limit itself, and bootstraps on
``info["truncation"]``); our full state rides in ``info["wr2l_state"]``.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base
from brax.envs import register_environment

from wr2l_jax.envs import make
from wr2l_jax.tasks import TASKS


class FixedPhiBraxEnv(brax_base.Env):
    """A task whose model is fixed at construction: ``phi`` maps parameter names to values (others at reference)."""

    def __init__(self, task: str, phi: Mapping[str, float] | None = None, **task_kwargs):
        self.task = make(task, **task_kwargs)
        if phi:
            param = self.task.parameters(list(phi))
            self.model = param.apply(self.task.base_model, jnp.asarray(param.vector(phi)))
        else:
            self.model = self.task.base_model

    def reset(self, rng: jax.Array) -> brax_base.State:
        return self._wrap(self.task.reset(self.model, rng))

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        return self._wrap(self.task.step(self.model, state.info["wr2l_state"], action))

    def _wrap(self, s) -> brax_base.State:
        return brax_base.State(
            pipeline_state=s.physics,
            obs=s.obs,
            reward=s.reward,
            done=s.terminated,
            metrics=dict(s.metrics),
            info={"wr2l_state": s},
        )

    @property
    def observation_size(self) -> int:
        return self.task.obs_size

    @property
    def action_size(self) -> int:
        return self.task.action_size

    @property
    def backend(self) -> str:
        return "mjx"


def register() -> list[str]:
    """Register ``wr2l_<task>`` for every continuous-action task; returns the registered names."""
    names = []
    for task in (name for name, entry in TASKS.items() if not entry.discrete_actions):
        name = f"wr2l_{task}"
        register_environment(name, lambda task=task, **kw: FixedPhiBraxEnv(task, **kw))
        names.append(name)
    return names
