"""The host loop of ``wr2l train``: compiled chunks, a progress bar, logs, checkpoints, plots and a summary.

Run directory::

    config.json      the TrainConfig (``--resume`` reads it back)
    metrics.jsonl    one JSON object per outer iteration
    tb/              TensorBoard event files of the same metrics
    checkpoints/     orbax checkpoints of the TrainerState, one per chunk (the last two kept)
    summary.json     final returns, the worst-case φ by name, W(φ), env steps, wall-clock
    curves.png, phi.png

A non-finite metric or parameter stops the run with a clear message before anything of that chunk is saved, so
the last checkpoint stays the last good state. ``--resume`` continues from the last checkpoint; because outer
iteration ``i`` draws from ``fold_in(key, i)``, a resumed run ends exactly where an uninterrupted one would.
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from jax.sharding import Mesh
from tensorboardX import SummaryWriter
from tqdm.auto import tqdm

from wr2l_jax.train.config import TrainConfig
from wr2l_jax.train.plots import plot_run
from wr2l_jax.train.trainer import Trainer, TrainerState, make_train


class NonFiniteError(RuntimeError):
    """Training produced a NaN or infinity; the run directory keeps the last good checkpoint."""


def _host(metrics: dict) -> list[dict[str, Any]]:
    """Stacked ``[chunk]`` device metrics → one plain dict per outer iteration."""
    metrics = jax.device_get(metrics)
    n = len(np.asarray(metrics["outer"]))
    rows = []
    for i in range(n):
        row = {}
        for k, v in metrics.items():
            value = np.asarray(v)[i]
            row[k] = value.tolist() if value.ndim else (bool(value) if value.dtype == bool else value.item())
        rows.append(row)
    return rows


def _check_finite(state: TrainerState, rows: list[dict]) -> None:
    for row in rows:
        for k in ("return_nominal", "wasserstein", "phi_distance", "entropy", "policy_loss", "value_loss"):
            if not np.all(np.isfinite(row[k])):
                raise NonFiniteError(f"outer iteration {row['outer']}: {k} = {row[k]} is not finite")
    for path, leaf in jax.tree_util.tree_leaves_with_path(state.ppo.params):
        if not np.all(np.isfinite(np.asarray(leaf))):
            raise NonFiniteError(f"policy parameter {jax.tree_util.keystr(path)} is not finite")


def _leaves_to_save(state: Any) -> dict[str, Any]:
    """The state's non-empty leaves by position: orbax cannot write zero-size arrays, and MJX data has some
    (``act`` of a model without actuator activations). Works on arrays and on ``jax.ShapeDtypeStruct``s."""
    return {f"leaf_{i:05d}": leaf for i, leaf in enumerate(jax.tree.leaves(state)) if math.prod(np.shape(leaf))}


def _restore_leaves(template: Any, saved: dict[str, Any]) -> Any:
    """``template`` with its non-empty leaves taken from ``saved`` (same configuration, so the same positions);
    empty leaves are made from the template's shape and dtype."""
    leaves, treedef = jax.tree.flatten(template)
    leaves = [saved.get(f"leaf_{i:05d}", None) if math.prod(np.shape(leaf)) else jnp.zeros(np.shape(leaf), leaf.dtype)
              for i, leaf in enumerate(leaves)]
    return jax.tree.unflatten(treedef, leaves)


def restore_checkpoint(path: str, template: Any, step: int | None = None) -> Any:
    """The TrainerState saved in run directory ``path`` (latest step by default), shaped like ``template``
    (a state or its ``jax.eval_shape``)."""
    manager = ocp.CheckpointManager(os.path.join(os.path.abspath(path), "checkpoints"))
    step = manager.latest_step() if step is None else step
    if step is None:
        raise ValueError(f"{path} has no checkpoint yet; allowed: a run directory with at least one saved chunk")
    saved = manager.restore(step, args=ocp.args.StandardRestore(_leaves_to_save(template)))
    return _restore_leaves(template, saved)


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


def _write_tensorboard(writer: SummaryWriter, rows: list[dict], names) -> None:
    for row in rows:
        for k, v in row.items():
            if k == "phi":
                for name, value in zip(names, v, strict=True):
                    writer.add_scalar(f"phi/{name}", value, row["env_steps"])
            elif isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                # NaN marks a metric that does not apply (the PPO baseline has no worst case): nothing to draw.
                writer.add_scalar(k, v, row["env_steps"])
    writer.flush()


def train_run(config: TrainConfig, out_dir: str, *, resume: bool = False, progress: bool = True,
              mesh: Mesh | None = None) -> dict:
    """Train ``config`` into ``out_dir`` (or continue it with ``resume``), its batches split over ``mesh``
    (:func:`wr2l_jax.sharding.make_mesh`; a resumed run may use another); returns the summary."""
    run = RunDir(out_dir)
    config_path = run.file("config.json")
    if resume:
        if not os.path.exists(config_path):
            raise ValueError(f"--resume: no config.json in {run.path}; start the run without --resume")
        with open(config_path) as f:
            config = TrainConfig.from_json(json.load(f))
    else:
        if run.checkpoints.latest_step() is not None:
            raise ValueError(f"{run.path} already holds a run; pass --resume to continue it or choose another --out")
        with open(config_path, "w") as f:
            f.write(config.dumps())
    trainer = make_train(config, mesh)
    chunk_fn = jax.jit(trainer.train_chunk)
    t_start = time.perf_counter()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(config.seed))
    rows: list[dict] = []
    if resume and run.checkpoints.latest_step() is not None:
        step = run.checkpoints.latest_step()
        state = trainer.place(restore_checkpoint(run.path, state, step))
        rows = run.keep_metrics_until(int(state.outer))
    elif not resume:
        run.keep_metrics_until(0)
    compile_start = time.perf_counter()
    chunk_fn = chunk_fn.lower(state).compile()
    compile_s = time.perf_counter() - compile_start
    writer = SummaryWriter(run.file("tb"))
    names = trainer.parameterization.names
    total = config.outer_iterations
    bar = tqdm(total=total, initial=int(state.outer), disable=not progress, unit="outer",
               desc=f"{config.algo} {config.env}")
    wall_train = 0.0
    try:
        while int(state.outer) < total:
            t0 = time.perf_counter()
            new_state, metrics = chunk_fn(state)
            chunk_rows = _host(metrics)
            elapsed = time.perf_counter() - t0
            wall_train += elapsed
            _check_finite(new_state, chunk_rows)
            for r in chunk_rows:
                r["wall_s"] = elapsed / len(chunk_rows)
                simulated = config.env_steps_per_outer + r.get("adversary_env_steps", 0) + trainer.eval_env_steps
                r["env_steps_per_s"] = config.env_steps_per_outer / r["wall_s"]
                r["simulated_steps_per_s"] = simulated / r["wall_s"]
            state = new_state
            run.append_metrics(chunk_rows)
            run.checkpoints.save(int(state.outer), args=ocp.args.StandardSave(_leaves_to_save(state)))
            run.checkpoints.wait_until_finished()
            _write_tensorboard(writer, chunk_rows, names)
            rows += chunk_rows
            last = chunk_rows[-1]
            bar.set_postfix(R0=f"{last['return_nominal']:.1f}", Rworst=f"{last['return_worst']:.1f}",
                            W=f"{last['wasserstein']:.3g}", dphi=f"{last['phi_distance']:.3g}",
                            H=f"{last['entropy']:.2f}", sps=f"{last['env_steps_per_s']:.3g}")
            bar.update(len(chunk_rows))
    finally:
        bar.close()
        writer.close()
    summary = _summary(config, trainer, state, rows, wall_train, compile_s, time.perf_counter() - t_start)
    with open(run.file("summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    plot_run(rows, names, np.asarray(trainer.coords.reference), run.path)
    return summary


def _summary(config: TrainConfig, trainer: Trainer, state: TrainerState, rows, wall_train, compile_s, wall) -> dict:
    last = rows[-1] if rows else {}
    phi = np.asarray(trainer.coords.to_physical(state.x)).tolist()
    return {
        "env": config.env,
        "algo": config.algo,
        "epsilon": float(state.epsilon),
        "outer_iterations": int(state.outer),
        "return_nominal": last.get("return_nominal"),
        "return_worst": last.get("return_worst"),
        "worst_case_phi": dict(zip(trainer.parameterization.names, phi, strict=True)),
        "phi0": dict(zip(trainer.parameterization.names, np.asarray(trainer.coords.reference).tolist(),
                         strict=True)),
        "wasserstein": last.get("wasserstein"),
        "env_steps": int(state.ppo.env_steps),
        "wall_clock_train_s": wall_train,
        "compile_s": compile_s,
        "wall_clock_s": wall,
        "devices": 1 if trainer.mesh is None else trainer.mesh.size,
    }
