"""Tasks whose dynamics are an explicit, traced model argument. ``make(name)`` builds one."""

from __future__ import annotations

from wr2l_jax import tasks
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import ParamEntry, Parameterization, ParamSpec
from wr2l_jax.tasks import TASK_NAMES

__all__ = ["EnvState", "Task", "ParamEntry", "ParamSpec", "Parameterization", "make", "TASK_NAMES"]


def make(name: str, profile: str | None = None) -> Task:
    """The task called ``name`` (one of :data:`TASK_NAMES`, built as its :mod:`wr2l_jax.tasks` entry says).

    ``profile`` chooses the constraint solver's settings (``"gym"``, ``"fast"``, ...: the MJX tasks' ``PROFILES``;
    None: the default) of a task that has a solver; the others have no solver to set (the cart-pole is pure JAX)
    and ignore it, so a caller passes its configured profile whatever the task."""
    entry = tasks.get(name)
    kwargs = dict(entry.options)
    if entry.solver_profiles and profile is not None:
        kwargs["profile"] = profile
    return entry.load_class()(**kwargs)
