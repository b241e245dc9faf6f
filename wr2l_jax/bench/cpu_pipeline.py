"""The CPU baseline of ``wr2l bench``: Gymnasium's MuJoCo tasks on CPU MuJoCo, every core, the same policy network.

Each core runs its own process with ``envs_per_worker`` Gymnasium environments and a numpy copy of the policy, and
steps them with no per-step synchronisation between processes (the layout most favourable to the CPU: no
``AsyncVectorEnv`` round trip per step). Worker processes are spawned, never forked from the JAX process, and import
only numpy and Gymnasium. Envs are built and warmed up before the clock starts.

The policy is a :class:`~wr2l_jax.export.NumpyPolicy`: the PPO actor-critic with the same weights and observation
normalisation, evaluated in numpy.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import time
from typing import NamedTuple

import numpy as np

from wr2l_jax.export import NumpyPolicy


class CpuRun(NamedTuple):
    """One timed CPU measurement: ``steps`` env steps (physics steps only, resets excluded), ``episodes`` ended,
    ``seconds`` wall-clock over all workers."""

    steps: int
    episodes: int
    seconds: float

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.seconds


# --- worker side: one process per core, state in module globals set by the pool initialiser ---------------------
_ENVS: list = []
_POLICY: NumpyPolicy | None = None


def _init_worker(
    gym_id: str, num_envs: int, policy: NumpyPolicy, iterations: int | None, ls_iterations: int | None
) -> None:
    import gymnasium

    global _ENVS, _POLICY
    _ENVS = [gymnasium.make(gym_id) for _ in range(num_envs)]
    for env in _ENVS:
        # The same solver caps as the MJX profile being compared (None keeps the XML's own).
        opt = env.unwrapped.model.opt
        if iterations is not None:
            opt.iterations = iterations
        if ls_iterations is not None:
            opt.ls_iterations = ls_iterations
    _POLICY = policy


def _reset_all(seed: int) -> np.ndarray:
    return np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(_ENVS)]).astype(np.float32)


def _episodes(num_episodes: int, max_steps: int, seed: int) -> tuple[int, int]:
    """Deterministic-policy episodes (each at most ``max_steps``) over this worker's envs; ``(steps, episodes)``."""
    obs = _reset_all(seed)
    started = len(_ENVS)
    active = np.ones(len(_ENVS), bool)
    lengths = np.zeros(len(_ENVS), int)
    steps = ended = 0
    while active.any():
        idx = np.flatnonzero(active)
        actions = _POLICY.act(obs[idx])
        for i, a in zip(idx, actions, strict=True):
            o, _, terminated, truncated, _ = _ENVS[i].step(a)
            steps += 1
            lengths[i] += 1
            if terminated or truncated or lengths[i] >= max_steps:
                ended += 1
                lengths[i] = 0
                if started < num_episodes:
                    o, _ = _ENVS[i].reset(seed=seed + started)
                    started += 1
                else:
                    active[i] = False
            obs[i] = o
    return steps, ended


def _rollout(num_steps: int, seed: int) -> tuple[int, int]:
    """A PPO rollout: ``num_steps`` stochastic steps of every env with critic values, auto-reset; ``(steps, ends)``."""
    rng = np.random.default_rng(seed)
    obs = _reset_all(seed)
    ended = 0
    for _ in range(num_steps):
        actions = _POLICY.act(obs, rng)
        _POLICY.value(obs)  # PPO stores V(s) with every transition
        for i, env in enumerate(_ENVS):
            o, _, terminated, truncated, _ = env.step(actions[i])
            if terminated or truncated:
                ended += 1
                o, _ = env.reset()
            obs[i] = o
    return num_steps * len(_ENVS), ended


def _warm(_: int) -> int:
    _reset_all(0)
    time.sleep(0.2)  # holds this worker so every worker of the pool gets (and builds its envs for) one warm task
    return 0


# --- host side -----------------------------------------------------------------------------------------------------
class CpuPipeline:
    """``workers`` spawned processes with ``envs_per_worker`` envs each; use as a context manager.

    ``gym_id`` e.g. ``Hopper-v5``; ``iterations``/``ls_iterations`` the solver caps (None: the XML's).
    """

    def __init__(
        self,
        gym_id: str,
        policy: NumpyPolicy,
        workers: int,
        envs_per_worker: int,
        iterations: int | None = None,
        ls_iterations: int | None = None,
    ):
        self.workers, self.envs_per_worker = workers, envs_per_worker
        self._pool = concurrent.futures.ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(gym_id, envs_per_worker, policy, iterations, ls_iterations),
        )

    def __enter__(self) -> CpuPipeline:
        list(self._pool.map(_warm, range(self.workers)))
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown()

    def _timed(self, fn, *args) -> CpuRun:
        t0 = time.perf_counter()
        futures = [self._pool.submit(fn, *args, 1000 * w) for w in range(self.workers)]
        results = [f.result() for f in futures]
        seconds = time.perf_counter() - t0
        return CpuRun(sum(r[0] for r in results), sum(r[1] for r in results), seconds)

    def episodes(self, episodes_per_worker: int, max_steps: int) -> CpuRun:
        """Whole episodes of the deterministic policy, ``episodes_per_worker`` on each worker."""
        return self._timed(_episodes, episodes_per_worker, max_steps)

    def rollout(self, steps_per_env: int) -> CpuRun:
        """A rollout of ``workers * envs_per_worker`` envs for ``steps_per_env`` steps each."""
        return self._timed(_rollout, steps_per_env)
