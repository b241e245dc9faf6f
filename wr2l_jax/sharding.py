"""Data parallelism over a one-axis device mesh with JAX's own sharding (``Mesh``, ``NamedSharding``).

The batches that dominate the cost are independent worlds: the PPO rollout's ``num_envs`` worlds, the perturbed
points of a zero-order estimate (and the line search's candidates), and the test systems of an evaluation. Each is
split along its leading axis over the mesh axis :data:`BATCH`; parameters and everything else are replicated, and
XLA inserts the collectives (a gradient all-reduce, the means over worlds) itself. Nothing else changes: the same
program runs on one device or many and, the random streams being partitionable, draws the same numbers.

The code that creates a batch calls :func:`shard_batch` on it; that is a no-op unless a mesh is active. The
:class:`~wr2l_jax.train.trainer.Trainer` and :class:`~wr2l_jax.evaluation.core.Evaluator` hold an optional mesh and
activate it (:func:`use_mesh`) while their functions are traced, so rollouts and estimators need no mesh argument::

    mesh = make_mesh()                              # every device (jax.devices()), or make_mesh(2)
    trainer = make_train(config, mesh)              # worlds and perturbations split over the mesh
    state = jax.jit(trainer.init)(key)              # already laid out; trainer.place(state) after a restore

Multi-host: call :func:`initialize_distributed` first; the mesh then spans the devices of every process
(``docs/multi_gpu.md``).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Iterator
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH = "batch"

_ACTIVE: contextvars.ContextVar[Mesh | None] = contextvars.ContextVar("wr2l_mesh", default=None)


def make_mesh(devices: int | None = None) -> Mesh:
    """A one-axis mesh (:data:`BATCH`) over the first ``devices`` of ``jax.devices()`` (default: all of them)."""
    available = jax.devices()
    count = len(available) if devices is None else devices
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(available):
        raise ValueError(
            f"devices = {devices!r}; allowed: an integer from 1 to {len(available)} "
            f"(the {jax.default_backend()} devices available)"
        )
    return Mesh(np.array(available[:count]), (BATCH,))


def check_divides(mesh: Mesh | None, size: int, what: str) -> None:
    """Raise ``ValueError`` unless ``size`` splits evenly over ``mesh`` (a laid-out input must)."""
    if mesh is not None and size % mesh.size:
        raise ValueError(
            f"{what} = {size} is not divisible by the {mesh.size} devices; allowed: a multiple of "
            f"{mesh.size}, or --devices that divides {size}"
        )


def initialize_distributed() -> bool:
    """``jax.distributed.initialize`` when ``JAX_COORDINATOR_ADDRESS`` is set (one process per host); returns
    whether it ran. ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` give the rest (JAX itself reads only the address;
    Slurm and Open MPI need neither). Call it before anything touches a device."""
    if not os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return False
    given = {
        name: int(os.environ[var])
        for name, var in (("num_processes", "JAX_NUM_PROCESSES"), ("process_id", "JAX_PROCESS_ID"))
        if var in os.environ
    }
    jax.distributed.initialize(**given)
    return True


@contextlib.contextmanager
def use_mesh(mesh: Mesh | None) -> Iterator[None]:
    """Make ``mesh`` (or none) the one :func:`shard_batch` and :func:`replicate` lay arrays out on."""
    token = _ACTIVE.set(mesh)
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def active_mesh() -> Mesh | None:
    return _ACTIVE.get()


def _lay_out(tree: Any, spec_of) -> Any:
    """Every leaf on ``NamedSharding(mesh, spec_of(leaf))``: a constraint in traced code, a transfer outside."""
    mesh = _ACTIVE.get()
    if mesh is None:
        return tree

    def place(leaf):
        sharding = NamedSharding(mesh, spec_of(leaf))
        if isinstance(leaf, jax.core.Tracer):
            return jax.lax.with_sharding_constraint(leaf, sharding)
        return jax.device_put(leaf, sharding)

    return jax.tree.map(place, tree)


def shard_batch(tree: Any) -> Any:
    """``tree`` split along the leading (batch) axis of every leaf over the active mesh; scalars replicated.

    In traced code a batch that does not divide the mesh is padded by XLA (e.g. 17 points on 4 devices run as
    4 × 5); a concrete input must divide it (:func:`check_divides`).
    """
    return _lay_out(tree, lambda leaf: PartitionSpec(BATCH) if np.ndim(leaf) else PartitionSpec())


def replicate(tree: Any) -> Any:
    """``tree`` with every leaf replicated on each device of the active mesh."""
    return _lay_out(tree, lambda leaf: PartitionSpec())
