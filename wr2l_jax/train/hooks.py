"""The host loop's hooks: what happens to a run after each compiled chunk, one concern each.

After every chunk, :func:`wr2l_jax.train.run.train_runs` calls each hook with a :class:`ChunkDone` per run: one
hook for every run before the next hook, in this order: :func:`check_finite` (so a non-finite chunk of any run
leaves every run's files as they were), :func:`append_metrics` (``metrics.jsonl``), :func:`save_checkpoint`,
:class:`TensorBoard`, :class:`OutsideBallWarning`, :class:`ProgressBar`, then the caller's own ``callbacks``. A
Ctrl-C that arrives meanwhile waits until every hook is done, so a chunk's files are written whole. A hook is any
callable of a :class:`ChunkDone`; one that holds a resource is also a context manager, closed when training ends
or stops.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np
from tensorboardX import SummaryWriter
from tqdm.auto import tqdm

from wr2l_jax.progress import say
from wr2l_jax.train.run_dir import RunDir
from wr2l_jax.train.state import TrainerState


@dataclasses.dataclass(frozen=True)
class ChunkDone:
    """One run's share of a finished chunk.

    Attributes:
      run: the run's directory.
      index: the run's place among the runs trained together (0 for a run trained alone).
      state: the run's TrainerState after the chunk (host or device arrays, unbatched).
      rows: the chunk's metrics, one dict per outer iteration, as ``metrics.jsonl`` holds them.
    """

    run: RunDir
    index: int
    state: TrainerState
    rows: list[dict[str, Any]]


Callback = Callable[[ChunkDone], None]


class NonFiniteError(RuntimeError):
    """Training produced a NaN or infinity; the run directory keeps the last good checkpoint."""


def _first_non_finite(state: TrainerState, rows: list[dict]) -> str | None:
    for row in rows:
        for k in ("return_nominal", "wasserstein_model", "wasserstein_measured", "phi_distance"):
            if not np.all(np.isfinite(row[k])):
                return f"outer iteration {row['outer']}: {k} = {row[k]} is not finite"
        # NaN marks a loss that was not computed (DDPG's warm-up, an entropy a deterministic policy lacks, a run
        # stopped by the entropy rule); an infinity is a diverged one.
        for k in ("entropy", "policy_loss", "value_loss"):
            if np.any(np.isinf(row[k])):
                return f"outer iteration {row['outer']}: {k} = {row[k]} is not finite"
    for path, leaf in jax.tree_util.tree_leaves_with_path(state.learner.params):
        if not np.all(np.isfinite(np.asarray(leaf))):
            return f"policy parameter {jax.tree_util.keystr(path)} is not finite"
    return None


def check_finite(done: ChunkDone) -> None:
    """Stop the run (:class:`NonFiniteError`, naming it) at a non-finite metric or policy parameter."""
    fault = _first_non_finite(done.state, done.rows)
    if fault:
        raise NonFiniteError(f"{done.run.path}: {fault}")


def append_metrics(done: ChunkDone) -> None:
    done.run.append_metrics(done.rows)


def save_checkpoint(done: ChunkDone) -> None:
    done.run.save_checkpoint(done.state)


class TensorBoard:
    """Every scalar metric, and φ per parameter name, against ``env_steps`` in each run's ``tb/``."""

    def __init__(self, runs: Sequence[RunDir], names: Sequence[str]):
        self.names = names
        self.writers = [SummaryWriter(run.file("tb")) for run in runs]

    def __call__(self, done: ChunkDone) -> None:
        writer = self.writers[done.index]
        for row in done.rows:
            for k, v in row.items():
                if k == "phi":
                    for name, value in zip(self.names, v, strict=True):
                        writer.add_scalar(f"phi/{name}", value, row["env_steps"])
                elif isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                    # NaN marks a metric that does not apply (the PPO baseline has no worst case): nothing to draw.
                    writer.add_scalar(k, v, row["env_steps"])
        writer.flush()

    def __enter__(self) -> TensorBoard:
        return self

    def __exit__(self, *exc) -> None:
        for writer in self.writers:
            writer.close()


class OutsideBallWarning:
    """Warn once per run when the measured W at the worst case exceeds 2ε: the second-order model is off there
    (only Phase I on the model alone, ``wr2l.constraint=model``, can get there). Printed with ``progress``, else a
    Python warning."""

    def __init__(self, progress: bool):
        self.progress = progress
        self.warned: set[str] = set()

    def __call__(self, done: ChunkDone) -> None:
        for row in done.rows:
            eps, measured = row["epsilon"], row["wasserstein_measured"]
            if eps > 0 and measured > 2 * eps and done.run.path not in self.warned:
                self.warned.add(done.run.path)
                message = (
                    f"{os.path.basename(done.run.path)}, outer iteration {row['outer']}: the measured W at the "
                    f"worst case is {measured:.3g} = {measured / eps:.1f}× ε = {eps:g}; the second-order model "
                    f"½xᵀH0x underestimates W there (wr2l.constraint=measured holds Phase I to the measured W)"
                )
                say(f"warning: {message}") if self.progress else warnings.warn(message, stacklevel=2)


class ProgressBar:
    """A tqdm bar over outer iterations with the first run's latest returns, W, |x|, entropy and speed."""

    def __init__(self, total: int, initial: int, desc: str, enabled: bool):
        self.bar = tqdm(total=total, initial=initial, disable=not enabled, unit="outer", desc=desc)

    def __call__(self, done: ChunkDone) -> None:
        if done.index:  # runs trained together advance together: the first one speaks for all
            return
        last = done.rows[-1]
        self.bar.set_postfix(
            R0=f"{last['return_nominal']:.1f}",
            Rworst=f"{last['return_worst']:.1f}",
            W=f"{last['wasserstein_measured']:.3g}",
            dphi=f"{last['phi_distance']:.3g}",
            H=f"{last['entropy']:.2f}",
            sps=f"{last['env_steps_per_s']:.3g}",
        )
        self.bar.update(len(done.rows))

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()
