"""Keep XLA:CPU from deadlocking: on a CPU-only machine the process runs JAX on one core.

XLA:CPU runs vmapped programs in an intra-op thread pool sized from the process's CPU affinity when JAX starts its
backend. When batched LAPACK kernels (Cholesky, eigh, triangular solves: MJX's Newton solver and our ``d × d``
factorisations, under ``vmap``) run inside that pool, every pool thread can end up waiting in ``ParallelBatchMap``
for pieces no free thread is left to run: 0 % CPU, forever (seen on 2 cores with the ``docs/api.md`` idiom
``jax.jit(jax.vmap(make_train(...)))(keys)``). ``--xla_cpu_multi_thread_eigen=false`` alone did not prevent it.
A pool of one thread cannot wait on itself, so :func:`apply` pins the calling thread (and the threads JAX starts
from it, its pool among them) to one core before the backend exists; the cost is measured in
``docs/benchmarks.md``.

``import wr2l_jax`` calls :func:`apply`, so the command line, the experiment scripts and library users are all
covered. It does nothing when an accelerator plugin is installed (``JAX_PLATFORMS`` not ``cpu``), on a one-core
mask, where ``sched_setaffinity`` does not exist, or with ``WR2L_CPU_PIN=off``. Once JAX's backend has started it
is too late to resize the pool: :func:`apply` then only warns.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings

ENV = "WR2L_CPU_PIN"  # "off" keeps every core (at the risk above)
# The cores the process was given before apply() pinned it (None until it has), for code that starts subprocesses.
given_cores: frozenset[int] | None = None
_ACCELERATOR_PLUGINS = ("jax_plugins", "jax_cuda12_plugin", "jax_cuda13_plugin", "jax_rocm7_plugin", "libtpu")


def cpu_only() -> bool:
    """Whether JAX will run on the CPU: ``JAX_PLATFORMS`` says so, or no accelerator plugin is installed."""
    platforms = os.environ.get("JAX_PLATFORMS", "").strip().lower()
    if platforms:
        return all(p.strip() == "cpu" for p in platforms.split(","))
    return not any(importlib.util.find_spec(name) is not None for name in _ACCELERATOR_PLUGINS)


def opted_out(variable: str) -> bool:
    """Whether the environment ``variable`` turns an import-time measure off (``off``, ``0`` or ``false``)."""
    return os.environ.get(variable, "").strip().lower() in ("off", "0", "false")


def backend_started() -> bool:
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def apply() -> int | None:
    """Pin this thread to one core if JAX will run on a multi-core CPU; returns the core, or None if nothing
    was done. Idempotent; safe to call before or after ``import jax``."""
    if opted_out(ENV) or not hasattr(os, "sched_setaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) == 1 or not cpu_only():
        return None
    if backend_started():
        warnings.warn(
            f"JAX's CPU backend started before wr2l_jax could size its thread pool ({len(cores)} cores): vmapped "
            "programs with batched LAPACK kernels can deadlock. Import wr2l_jax before running any JAX code, or "
            "pin the process to one core (taskset -c 0).",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    global given_cores
    given_cores = frozenset(cores)
    # Processes started side by side (one per seed) land on different cores.
    core = cores[os.getpid() % len(cores)]
    os.sched_setaffinity(0, {core})
    return core
