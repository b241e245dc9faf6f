"""The CPU baseline of ``wr2l bench``: Gymnasium's MuJoCo tasks on CPU MuJoCo, every core, the same policy network.

Each core runs its own process with ``envs_per_worker`` Gymnasium environments and a numpy copy of the policy, and
steps them with no per-step synchronisation between processes (the layout most favourable to the CPU: no
``AsyncVectorEnv`` round trip per step). Worker processes are spawned, never forked from the JAX process, and import
only numpy and Gymnasium. Envs are built and warmed up before the clock starts.

The policy is :class:`NumpyPolicy`: the PPO actor-critic of :mod:`wr2l_jax.ppo.networks` (tanh MLPs, Gaussian
actor with state-independent log-std) with the same weights and observation normalisation, evaluated in numpy.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import time
from typing import Any, NamedTuple

import numpy as np

# The Gymnasium twin of each task. ``cartpole`` has none with the same dynamics: InvertedPendulum-v5 has its
# observation and action shapes (4, 1), so ``--quick`` can exercise the CPU pipeline with cartpole's network.
GYM_IDS = {
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
    "halfcheetah": "HalfCheetah-v5",
    "inverted_pendulum": "InvertedPendulum-v5",
    "cartpole": "InvertedPendulum-v5",
}


@dataclasses.dataclass(frozen=True)
class NumpyPolicy:
    """The actor-critic as numpy arrays: ``actor``/``critic`` are ``[(W [in, out], b [out])]`` per dense layer
    (tanh between layers, linear output); ``log_std`` ``[act]``; observations are standardised by ``obs_mean`` /
    ``obs_var`` ``[obs]`` and clipped to ``±obs_clip``; actions are clipped to ``[action_low, action_high]``."""

    actor: tuple[tuple[np.ndarray, np.ndarray], ...]
    critic: tuple[tuple[np.ndarray, np.ndarray], ...]
    log_std: np.ndarray
    obs_mean: np.ndarray
    obs_var: np.ndarray
    obs_clip: float
    action_low: np.ndarray
    action_high: np.ndarray

    def _input(self, obs: np.ndarray) -> np.ndarray:
        # The same expression as wr2l_jax.ppo.normalization.normalize.
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + 1e-8), -self.obs_clip, self.obs_clip)

    @staticmethod
    def _mlp(layers, x: np.ndarray) -> np.ndarray:
        for w, b in layers[:-1]:
            x = np.tanh(x @ w + b)
        w, b = layers[-1]
        return x @ w + b

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """``[N, act]`` actions for ``[N, obs]``: the mean (``rng`` None) or a Gaussian sample, clipped."""
        mean = self._mlp(self.actor, self._input(obs))
        if rng is not None:
            mean = mean + np.exp(self.log_std) * rng.standard_normal(mean.shape, dtype=mean.dtype)
        return np.clip(mean, self.action_low, self.action_high)

    def value(self, obs: np.ndarray) -> np.ndarray:
        """``[N]`` critic values."""
        return self._mlp(self.critic, self._input(obs))[:, 0]


def _dense_layers(module_params: dict) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    mlp = module_params["params"]["MLP_0"]
    names = sorted(mlp, key=lambda n: int(n.split("_")[1]))  # Dense_0, Dense_1, ... in call order
    return tuple((np.asarray(mlp[n]["kernel"], np.float32), np.asarray(mlp[n]["bias"], np.float32)) for n in names)


def numpy_policy(ppo_state: Any, activation: str, action_low, action_high) -> NumpyPolicy:
    """The policy of a PPO ``TrainState`` (Gaussian actor, ``normalize_obs`` on) as a :class:`NumpyPolicy`.

    ``action_low``/``action_high`` are the box of the environment the policy will drive."""
    if activation != "tanh":
        raise ValueError(f"activation = {activation!r}; allowed: tanh (the paper's network)")
    return NumpyPolicy(
        actor=_dense_layers(ppo_state.params.actor),
        critic=_dense_layers(ppo_state.params.critic),
        log_std=np.asarray(ppo_state.params.actor["params"]["log_std"], np.float32),
        obs_mean=np.asarray(ppo_state.obs_stats.mean, np.float32),
        obs_var=np.asarray(ppo_state.obs_stats.var, np.float32),
        obs_clip=float(ppo_state.hyper.obs_clip),
        action_low=np.asarray(action_low, np.float32),
        action_high=np.asarray(action_high, np.float32),
    )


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


def _init_worker(gym_id: str, num_envs: int, policy: NumpyPolicy, iterations: int | None,
                 ls_iterations: int | None) -> None:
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

    def __init__(self, gym_id: str, policy: NumpyPolicy, workers: int, envs_per_worker: int,
                 iterations: int | None = None, ls_iterations: int | None = None):
        self.workers, self.envs_per_worker = workers, envs_per_worker
        self._pool = concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
            initargs=(gym_id, envs_per_worker, policy, iterations, ls_iterations))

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
