"""Raw simulator throughput and solver-profile fidelity of the MJX tasks.

Throughput is the ceiling of this stack: B worlds stepped with uniform random actions, no policy and no resets,
one shared model or a different φ per world. Fidelity compares a solver profile with ``gym`` (the XML's own
settings) from identical initial states under identical random actions.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax.envs import make


@functools.cache
def _task(name: str, profile: str):
    return make(name, profile=profile)


@dataclasses.dataclass(frozen=True)
class ThroughputCase:
    task: str
    profile: str
    batch: int
    per_world_phi: bool
    steps: int = 20
    unroll: int = 1  # steps per iteration of the rollout's scan (XLA's loop body holds that many copies)


def _random_phis(param, key, n, spread=0.3):
    """``[n, d]`` φ uniform within ±spread of the reference (zero references in [0, spread])."""
    ref = jnp.asarray(param.reference)
    u = jax.random.uniform(key, (n, param.size), minval=-spread, maxval=spread)
    return jnp.where(ref > 0, ref * (1 + u), jnp.abs(u))


@functools.cache
def _phi_models(name: str, batch: int):
    """``(models, in_axes)``: ``batch`` models with φ uniform within ±30% of the reference on the task's largest
    named set. Built once per task; the solver profile lives in ``model.opt`` and is swapped in per case."""
    task = _task(name, "gym")
    param = task.parameters("high" if "high" in task.param_spec.sets else "1d")
    phis = _random_phis(param, jax.random.PRNGKey(0), batch)
    _, axes = param.batch(task.base_model, phis[:1])
    models = jax.jit(lambda p: param.batch(task.base_model, p)[0])(phis)
    return models, axes


@functools.cache
def _reset_state(name: str):
    """One reset state per task; every world starts from it (uniform random actions separate them at once)."""
    task = _task(name, "gym")
    return jax.jit(task.reset)(task.base_model, jax.random.PRNGKey(1))


def _worlds(name: str, profile: str, per_world_phi: bool, batch: int):
    """``(models, in_axes, states)`` for ``batch`` worlds under ``profile``."""
    task = _task(name, profile)
    if per_world_phi:
        models, axes = _phi_models(name, batch)
        if hasattr(task.base_model, "opt"):  # MJX: swap in this profile's solver settings
            models = models.replace(opt=task.base_model.opt)
            axes = axes.replace(opt=jax.tree.map(lambda _: None, task.base_model.opt))
    else:
        models, axes = task.base_model, None
    states = jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (batch, *jnp.shape(leaf))), _reset_state(name))
    return models, axes, states


def _take(tree, axes, n):
    """The first ``n`` worlds of a batched pytree (leaves with in_axes ``None`` are shared and kept)."""
    if axes is None:
        return tree
    return jax.tree.map(lambda leaf, ax: leaf if ax is None else leaf[:n], tree, axes, is_leaf=lambda x: x is None)


def throughput_program(case: ThroughputCase, max_batch: int | None = None) -> tuple[Callable, tuple]:
    """A jittable ``run(models, states, key) -> states`` for one case, and its arguments.

    ``max_batch`` (at least ``case.batch``) lets cases of several batch sizes slice one cached batch of worlds.
    """
    task = _task(case.task, case.profile)
    models, axes, states = _worlds(case.task, case.profile, case.per_world_phi, max_batch or case.batch)
    models = _take(models, axes, case.batch)
    states = jax.tree.map(lambda leaf: leaf[: case.batch], states)
    step = jax.vmap(task.step, in_axes=(axes, 0, 0))

    def run(models, states, key):
        def body(states, k):
            actions = jax.random.uniform(
                k, (case.batch, task.action_size), minval=task.action_low, maxval=task.action_high
            )
            return step(models, states, actions), None

        states, _ = jax.lax.scan(body, states, jax.random.split(key, case.steps), unroll=case.unroll)
        return states

    return run, (models, states, jax.random.PRNGKey(2))


def compile_all(programs: Sequence[tuple[Callable, tuple]], workers: int = 8):
    """Lower every program here, compile them in parallel threads (XLA compiles outside the GIL).

    Returns ``[(compiled, args, seconds_to_compile)]`` in input order."""
    lowered = [(jax.jit(fn).lower(*args), args) for fn, args in programs]

    def compile_one(item):
        low, args = item
        t0 = time.perf_counter()
        return low.compile(), args, time.perf_counter() - t0

    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        return list(pool.map(compile_one, lowered))


def median_seconds(compiled, args: tuple, repeats: int, warmup: bool = True) -> tuple[float, Any]:
    """Median wall-clock of ``compiled(*args)`` over ``repeats`` calls (after a warm-up call), and the last output."""
    if warmup:
        jax.block_until_ready(compiled(*args))
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def time_compiled(compiled, args, case: ThroughputCase, repeats: int = 3) -> float:
    """Median env-steps/s over ``repeats`` timed calls after one warm-up call."""
    seconds, _ = median_seconds(compiled, args, repeats)
    return case.batch * case.steps / seconds


def fidelity_program(task_name: str, profile: str, worlds: int, horizon: int) -> tuple[Callable, tuple]:
    """``run(key, qpos_noise) -> (returns [W], lengths [W], states [horizon, W, n])`` under one profile.

    Resets and actions come from ``key`` alone, so every profile sees the same initial states and actions;
    ``qpos_noise`` is added to the initial positions (0, or a tiny shift that measures the chaos floor).
    """
    task = _task(task_name, profile)
    model = task.base_model
    step = jax.vmap(task.step, in_axes=(None, 0, 0))

    def run(key, qpos_noise):
        key_reset, key_act = jax.random.split(key)
        states = jax.vmap(task.reset, in_axes=(None, 0))(model, jax.random.split(key_reset, worlds))
        states = jax.vmap(task.reset_to, in_axes=(None, 0, 0))(
            model, states.physics.qpos + qpos_noise, states.physics.qvel
        )
        actions = jax.random.uniform(
            key_act, (horizon, worlds, task.action_size), minval=task.action_low, maxval=task.action_high
        )

        def body(carry, a):
            states, ret, alive = carry
            states = step(model, states, a)
            ret = ret + alive * states.reward
            alive = alive * (1 - states.done)
            return (states, ret, alive), (jax.vmap(task.state_vector)(states), alive)

        zeros = jnp.zeros(worlds)
        (_, returns, _), (traj, alive) = jax.lax.scan(body, (states, zeros, jnp.ones(worlds)), actions)
        return returns, alive.sum(0), traj

    return run, (jax.random.PRNGKey(1), jnp.zeros(()))


def fidelity_summary(reference, candidate) -> dict:
    """Deviation of a profile's episodes from the ``gym`` profile's (outputs of :func:`fidelity_program`)."""
    ret_ref, len_ref, traj_ref = (np.asarray(x) for x in reference)
    ret, length, traj = (np.asarray(x) for x in candidate)
    scale = np.std(traj_ref.reshape(-1, traj_ref.shape[-1]), axis=0) + 1e-8
    dev = np.sqrt(np.mean(((traj - traj_ref) / scale) ** 2, axis=(1, 2)))  # [horizon]
    return {
        "mean_return_gym": float(ret_ref.mean()),
        "mean_return": float(ret.mean()),
        "mean_abs_return_diff": float(np.mean(np.abs(ret - ret_ref))),
        "episode_length_agreement": float(np.mean(length == len_ref)),
        "mean_episode_length_gym": float(len_ref.mean()),
        "mean_episode_length": float(length.mean()),
        "state_rms_dev_step10": float(dev[min(9, len(dev) - 1)]),
        "state_rms_dev_step50": float(dev[min(49, len(dev) - 1)]),
        "state_rms_dev_final": float(dev[-1]),
    }
