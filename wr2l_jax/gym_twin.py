"""Gymnasium's own environment of a task, with the task's φ and solver profile written in, and episodes of a
:class:`~wr2l_jax.export.NumpyPolicy` in it: the CPU twin a simulator-trained policy is checked against.

The MJX tasks drive Gymnasium's v5 environments on CPU MuJoCo: the fields the task's ``apply`` changes in the MJX
model are copied into the CPU ``MjModel`` and ``mj_setConst`` derives the rest, as MuJoCo's compiler would. The
cart-pole tasks drive ``CartPole-v1``, whose physical constants are attributes; as it takes only a push left or
right of ``force_mag``, the continuous ``cartpole``'s action ``a`` is applied as a push of ``|a| · force_mag`` in the
direction of ``a``, the force the task applies.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import gymnasium
import jax
import mujoco
import numpy as np

from wr2l_jax.envs.base import Task
from wr2l_jax.envs.cartpole import CartPoleModel
from wr2l_jax.envs.mjx_tasks import MjxTask, set_profile
from wr2l_jax.episodes import Episodes
from wr2l_jax.export import NumpyPolicy
from wr2l_jax.tasks import TASKS


def model_with(task: Task, values: Mapping[str, float]) -> Any:
    """The task's model with the named φ values written in (validated); the base model when ``values`` is empty."""
    if not values:
        return task.base_model
    parameterization = task.parameters(list(values))
    return jax.jit(parameterization.apply)(task.base_model, parameterization.vector(values))


def write_mujoco(mj_model: mujoco.MjModel, task: MjxTask, model: Any) -> None:
    """Write the φ of ``model`` (an MJX model of ``task``, e.g. from :func:`model_with`) into ``mj_model``, a CPU model
    compiled from the task's XML (in place).

    Every field in which ``model`` differs from the task's base model is copied (in float32, as MJX computed it),
    then ``mj_setConst`` recomputes in float64 the constants that derive from them.
    """
    if mj_model.nbody != task.mj_model.nbody or not np.array_equal(mj_model.body_mass, task.mj_model.body_mass):
        raise ValueError(f"Gymnasium's {TASKS[task.name].gym_id} model is not {task.spec.xml}: its bodies differ")
    base = task.base_model
    changed = 0
    for (path, new), old in zip(jax.tree_util.tree_leaves_with_path(model), jax.tree.leaves(base), strict=True):
        if np.array_equal(new, old):
            continue
        if len(path) != 1:  # φ reaches only top-level model arrays today; say so if that changes
            raise ValueError(f"φ changes {jax.tree_util.keystr(path)}, which this copy does not write")
        getattr(mj_model, path[0].name)[...] = np.asarray(new)
        changed += 1
    if changed:
        mujoco.mj_setConst(mj_model, mujoco.MjData(mj_model))


def write_cartpole(env: Any, model: CartPoleModel) -> None:
    """Write the constants of ``model`` into Gymnasium's ``CartPoleEnv`` ``env`` (with the ones it derives)."""
    env.gravity, env.masscart, env.masspole = float(model.gravity), float(model.cart_mass), float(model.pole_mass)
    env.length, env.force_mag, env.tau = float(model.pole_half_length), float(model.force_mag), float(model.tau)
    env.total_mass = env.masspole + env.masscart
    env.polemass_length = env.masspole * env.length


class _Push(gymnasium.ActionWrapper):
    """``CartPole-v1`` driven by a continuous action in ``[-1, 1]``: a push of ``|a| · force_mag`` along ``a``."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.force = env.unwrapped.force_mag

    def action(self, action: np.ndarray) -> int:
        a = float(np.clip(np.asarray(action).reshape(()), -1.0, 1.0))
        self.env.unwrapped.force_mag = self.force * abs(a)
        return int(a > 0)


def make_env(task: Task, model: Any, render_mode: str | None = None) -> gymnasium.Env:
    """Gymnasium's environment of ``task`` with the φ of ``model`` (the task's model, e.g. from
    :func:`model_with`) and, for MJX tasks, the task's solver profile."""
    env = gymnasium.make(TASKS[task.name].gym_id, render_mode=render_mode)
    if isinstance(task, MjxTask):
        write_mujoco(env.unwrapped.model, task, model)
        set_profile(env.unwrapped.model, task.profile)
        return env
    write_cartpole(env.unwrapped, model)
    return env if task.discrete_actions else _Push(env)


def play(env: gymnasium.Env, policy: NumpyPolicy, episodes: int, seed: int) -> Episodes:
    """``episodes`` whole episodes of the deterministic ``policy``; episode ``i`` resets with seed ``seed + i``.

    Returns ``[episodes]`` undiscounted returns and lengths (Gymnasium's own termination and time limit).
    """
    returns, lengths = np.zeros(episodes), np.zeros(episodes, np.int32)
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            returns[i] += reward
            lengths[i] += 1
            done = terminated or truncated
    return Episodes(returns=returns, lengths=lengths)


class VideoError(RuntimeError):
    """An episode could not be rendered or written; the message says what to install or set."""


def _frames(env: gymnasium.Env, policy: NumpyPolicy, seed: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    frames, done = [env.render()], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        frames.append(env.render())
        done = terminated or truncated
    return frames


def record_video(task: Task, model: Any, policy: NumpyPolicy, seed: int, path: str) -> int:
    """Render one episode (reset seed ``seed``) of ``policy`` in the Gymnasium twin to the mp4 file ``path``;
    returns its number of frames. Raises :class:`VideoError` when no rendering backend or mp4 writer is there."""
    try:
        env = make_env(task, model, render_mode="rgb_array")
        frames = _frames(env, policy, seed)
    except Exception as err:  # each backend fails its own way (ImportError, mujoco.FatalError, GL errors, ...)
        backend = os.environ.get("MUJOCO_GL") or "(unset)"
        raise VideoError(
            f"rendering {TASKS[task.name].gym_id} failed with MUJOCO_GL={backend}: {type(err).__name__}: "
            f"{err}; allowed: MUJOCO_GL=egl or MUJOCO_GL=osmesa with that library installed "
            f"(CartPole-v1 renders with pygame: pip install 'gymnasium[classic-control]')"
        ) from err
    fps = env.metadata.get("render_fps", 30)
    env.close()
    try:
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), fps=fps)
    except Exception as err:  # a missing mp4 plugin, an unwritable path
        raise VideoError(
            f"writing {path} failed: {type(err).__name__}: {err}; an mp4 needs imageio with ffmpeg "
            f"(pip install 'imageio[ffmpeg]')"
        ) from err
    return len(frames)
