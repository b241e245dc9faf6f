"""Tasks whose dynamics are an explicit, traced model argument. ``make(name)`` builds one."""

from __future__ import annotations

from wr2l_jax.config_paths import TASK_NAMES
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import ParamEntry, Parameterization, ParamSpec

__all__ = ["EnvState", "Task", "ParamEntry", "ParamSpec", "Parameterization", "make", "TASK_NAMES"]


def make(name: str, **kwargs) -> Task:
    """The task called ``name`` (one of :data:`TASK_NAMES`); MJX tasks take ``profile="gym"|"fast"``."""
    if name == "cartpole":
        from wr2l_jax.envs.cartpole import CartPole

        return CartPole(discrete=False, **kwargs)
    if name == "cartpole_discrete":
        from wr2l_jax.envs.cartpole import CartPole

        return CartPole(discrete=True, **kwargs)
    if name in TASK_NAMES:
        from wr2l_jax.envs.mjx_tasks import make_mjx_task

        return make_mjx_task(name, **kwargs)
    raise ValueError(f"unknown task {name!r}; allowed: {', '.join(TASK_NAMES)}")
