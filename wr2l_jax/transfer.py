"""A trained run's policy leaves MJX: exported to numpy, and its returns in Gymnasium beside those in MJX under
the same φ (the transfer check of ``wr2l play``)."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from wr2l_jax.envs.base import Task
from wr2l_jax.envs.mjx_tasks import MjxTask
from wr2l_jax.episodes import Episodes, PolicyFn, play_episodes
from wr2l_jax.evaluation.runs import LoadedRun, run_meta
from wr2l_jax.export import NumpyPolicy
from wr2l_jax.gym_twin import make_env, play
from wr2l_jax.ppo.numpy_export import numpy_policy
from wr2l_jax.tasks import TASKS


def run_policy(run: LoadedRun) -> NumpyPolicy:
    """The run's deterministic policy in numpy, its metadata naming the task, Gymnasium id, φ0 and solver profile."""
    task = run.task
    meta = {
        **run_meta(run),
        "task": task.name,
        "gym_id": TASKS[task.name].gym_id,
        "obs_size": task.obs_size,
        "action_size": task.action_size,
        "num_actions": task.num_actions,
        "max_steps": task.max_steps,
        "profile": task.profile if isinstance(task, MjxTask) else None,
    }
    return numpy_policy(run.learner, run.state, meta)


def mjx_episodes(task: Task, policy_fn: PolicyFn, model: Any, episodes: int, seed: int) -> Episodes:
    """``[episodes]`` returns and lengths of ``policy_fn`` in the MJX (or JAX) ``task`` under ``model``, with keys
    from ``PRNGKey(seed)`` (:func:`wr2l_jax.episodes.play_episodes`, at most ``task.max_steps`` steps)."""

    def episodes_at(model: Any, key: jax.Array) -> Episodes:
        return play_episodes(task, model, policy_fn, key, num_episodes=episodes, max_steps=task.max_steps)

    out = jax.jit(episodes_at)(model, jax.random.PRNGKey(seed))
    return Episodes(returns=np.asarray(out.returns, np.float64), lengths=np.asarray(out.lengths))


def gym_episodes(task: Task, policy: NumpyPolicy, model: Any, episodes: int, seed: int) -> Episodes:
    """``[episodes]`` returns and lengths of ``policy`` in Gymnasium's own environment of ``task`` with the φ of
    ``model`` (:func:`wr2l_jax.gym_twin.play`: episode ``i`` resets with seed ``seed + i``)."""
    env = make_env(task, model)
    try:
        return play(env, policy, episodes, seed)
    finally:
        env.close()
