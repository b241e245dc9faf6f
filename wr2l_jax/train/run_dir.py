"""A run directory's files: ``metrics.jsonl`` and the orbax checkpoints of its TrainerState (the layout is in
:mod:`wr2l_jax.train.run`)."""

from __future__ import annotations

import json
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp


def leaves_to_save(state: Any) -> dict[str, Any]:
    """The state's non-empty leaves by position: orbax cannot write zero-size arrays, and MJX data has some
    (``act`` of a model without actuator activations). Works on arrays and on ``jax.ShapeDtypeStruct``s."""
    return {f"leaf_{i:05d}": leaf for i, leaf in enumerate(jax.tree.leaves(state)) if math.prod(np.shape(leaf))}


def _placed_here(leaves: dict[str, Any]) -> dict[str, Any]:
    """``leaves`` (arrays or ``ShapeDtypeStruct``s) with a sharding on this process's default device where they
    have none: orbax otherwise restores each array onto the devices it was saved from, which a checkpoint written
    on a GPU names and a CPU-only machine does not have ("Topology mismatch")."""
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])

    def placed(leaf):
        if getattr(leaf, "sharding", None) is not None:
            return leaf
        return jax.ShapeDtypeStruct(np.shape(leaf), leaf.dtype, sharding=device)

    return {name: placed(leaf) for name, leaf in leaves.items()}


def _restore_leaves(template: Any, saved: dict[str, Any]) -> Any:
    """``template`` with its non-empty leaves taken from ``saved`` (same configuration, so the same positions);
    empty leaves are made from the template's shape and dtype."""
    leaves, treedef = jax.tree.flatten(template)
    leaves = [
        saved.get(f"leaf_{i:05d}", None) if math.prod(np.shape(leaf)) else jnp.zeros(np.shape(leaf), leaf.dtype)
        for i, leaf in enumerate(leaves)
    ]
    return jax.tree.unflatten(treedef, leaves)


def latest_checkpoint(path: str) -> int | None:
    """The outer iteration of run directory ``path``'s latest checkpoint, or None before its first."""
    checkpoints = os.path.join(os.path.abspath(path), "checkpoints")
    return ocp.CheckpointManager(checkpoints).latest_step() if os.path.isdir(checkpoints) else None


def restore_checkpoint(path: str, template: Any, step: int | None = None) -> Any:
    """The TrainerState saved in run directory ``path`` (latest step by default), shaped like ``template``
    (a state or its ``jax.eval_shape``)."""
    manager = ocp.CheckpointManager(os.path.join(os.path.abspath(path), "checkpoints"))
    step = manager.latest_step() if step is None else step
    if step is None:
        raise ValueError(
            f"{path} has no checkpoint yet; allowed: a run directory whose init finished (it saves outer iteration 0)"
        )
    leaves = _placed_here(leaves_to_save(template))
    try:
        saved = manager.restore(step, args=ocp.args.StandardRestore(leaves))
    except ValueError as err:
        if not any(sign in str(err) for sign in ("Structure mismatch", "structures do not match")):  # orbax's two
            raise
        saved = _written_beside_empties(manager, step, leaves, len(jax.tree.leaves(template)))
        if saved is None:
            raise ValueError(
                f"{path}: the checkpoint of outer iteration {step} does not have this version's state layout "
                f"({len(leaves)} leaves; states gained a leaf per world for `simulator_failed` on 2026-12-18); "
                "allowed: a checkpoint written by this version (an older run's summary and cached evaluations still "
                "read)"
            ) from None
    return _restore_leaves(template, saved)


def _written_beside_empties(
    manager: ocp.CheckpointManager, step: int, leaves: dict[str, Any], count: int
) -> dict[str, Any] | None:
    """The checkpoint's leaves as written where they hold ``leaves`` (a template's non-empty leaves,
    :func:`leaves_to_save`), shape and dtype alike, and otherwise only leaves at positions below ``count`` (the
    template's leaf count) that the template holds empty: a run of a built-in algorithm without a ball saved before
    its bucket held no pairs (2026-12-18) wrote the bucket's leaves, which it never reads. None for any other
    difference."""
    written = manager.restore(step, args=ocp.args.StandardRestore())
    same = lambda a, b: (np.shape(a), np.dtype(a.dtype)) == (np.shape(b), np.dtype(b.dtype))  # noqa: E731
    held = all(key in written and same(written[key], leaf) for key, leaf in leaves.items())
    extra_in_place = all(int(key.removeprefix("leaf_")) < count for key in written.keys() - leaves.keys())
    return written if held and extra_in_place else None


class RunDir:
    """Files of one run."""

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        os.makedirs(self.path, exist_ok=True)
        self.metrics_path = os.path.join(self.path, "metrics.jsonl")
        self.checkpoints = ocp.CheckpointManager(
            os.path.join(self.path, "checkpoints"),
            options=ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False),
        )

    def file(self, name: str) -> str:
        return os.path.join(self.path, name)

    def read_metrics(self) -> list[dict]:
        if not os.path.exists(self.metrics_path):
            return []
        with open(self.metrics_path) as f:
            return [json.loads(line) for line in f if line.strip()]

    def keep_metrics_until(self, outer: int) -> list[dict]:
        """Drop metric lines past the restored checkpoint (written after it, before a crash)."""
        rows = [r for r in self.read_metrics() if r["outer"] <= outer]
        with open(self.metrics_path, "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in rows)
        return rows

    def append_metrics(self, rows: list[dict]) -> None:
        with open(self.metrics_path, "a") as f:
            f.writelines(json.dumps(r) + "\n" for r in rows)

    def save_checkpoint(self, state: Any) -> None:
        """Checkpoint ``state`` at its outer iteration, written whole before this returns."""
        self.checkpoints.save(int(state.outer), args=ocp.args.StandardSave(leaves_to_save(state)))
        self.checkpoints.wait_until_finished()
