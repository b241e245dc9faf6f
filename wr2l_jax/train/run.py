"""The host loop of ``wr2l train``: compiled chunks, a progress bar, logs, checkpoints, plots and a summary.

Run directory::

    config.json      the TrainConfig (``--resume`` reads it back)
    metrics.jsonl    one JSON object per outer iteration
    tb/              TensorBoard event files of the same metrics
    checkpoints/     orbax checkpoints of the TrainerState, one per chunk (the last two kept)
    summary.json     final returns, the worst-case φ by name, W(φ), env steps (Phase II's, and every simulated step
                     by purpose: wr2l_jax.train.budget), the budget mode, wall-clock
    curves.png, phi.png

A non-finite metric or parameter stops the run with a clear message before anything of that chunk is saved, so
the last checkpoint stays the last good state. ``--resume`` continues from the last checkpoint; because outer
iteration ``i`` draws from ``fold_in(key, i)``, a resumed run ends exactly where an uninterrupted one would.
Ctrl-C stops a run at once, also inside a compile (:mod:`wr2l_jax.progress`), with one line that says how to
continue it; a chunk's files are written whole before it stops.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import sys
import time
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from jax.sharding import Mesh
from tensorboardX import SummaryWriter
from tqdm.auto import tqdm

from wr2l_jax import algorithm_table
from wr2l_jax.ball_reach import ball_reach, reach_sentence
from wr2l_jax.progress import deferred_interrupt, interruptible, phase, say
from wr2l_jax.tasks import TASK_NAMES
from wr2l_jax.train.budget import budget_summary, final_steps, outer_steps, simulated_steps
from wr2l_jax.train.config import TrainConfig, preset
from wr2l_jax.train.plots import plot_run
from wr2l_jax.train.trainer import Trainer, TrainerState, make_train


class NonFiniteError(RuntimeError):
    """Training produced a NaN or infinity; the run directory keeps the last good checkpoint."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped training; the message (already printed) says where, and how to continue."""


def load_config(run_dir: str) -> TrainConfig:
    """The TrainConfig in run directory ``run_dir``'s ``config.json``. A file that is missing, not JSON or not a
    config raises a ``ValueError`` that names it and, where it can tell, the field and what is wrong with it."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise ValueError(f"{run_dir} is not a run directory: no config.json (make one with `wr2l train --out DIR`)")
    try:
        with open(path) as f:
            data = json.load(f)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read ({err})") from None
    try:
        return TrainConfig.from_json(data)
    except Exception as err:  # a wrong value makes the constructors raise anything from KeyError to TypeError
        raise ValueError(f"{path}: {_config_fault(data, err)}") from None


def _config_fault(data: Any, err: Exception) -> str:
    """What is wrong with ``data``, a config.json that ``TrainConfig.from_json`` rejected with ``err``."""
    if not isinstance(data, dict):
        return f"expected a JSON object of config fields, got {type(data).__name__}"
    for name, allowed in (("env", TASK_NAMES), ("algo", tuple(algorithm_table.ENTRIES))):
        value = data.get(name, getattr(TrainConfig, name))
        if value not in allowed:
            return f"field {name} = {value!r}: allowed: {', '.join(allowed)}"
    try:  # every field of a preset of the same task and algorithm has its proper JSON kind
        reference = preset(data.get("env", TrainConfig.env), "smoke", algo=data.get("algo", TrainConfig.algo))
        misfit = _misfit(data, json.loads(reference.dumps()), "")  # as config.json holds it: tuples are lists
    except Exception:  # no reference to hold it against: say what the constructors said
        misfit = None
    if misfit:
        return misfit
    if isinstance(err, KeyError):
        return f"field {err.args[0]}: missing"
    if isinstance(err, ValueError):  # a dataclass's own check: "name = value; allowed: ..."
        return str(err)
    return f"not a config of `wr2l train` ({type(err).__name__}: {err})"


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, int | float):  # JSON writes 5.0 as 5: integers and floats are one kind here
        return "a number"
    return {str: "a string", list: "a list", dict: "an object"}.get(type(value), type(value).__name__)


def _misfit(given: Any, reference: Any, path: str) -> str | None:
    """The first field of ``given`` whose JSON kind differs from ``reference``'s, as ``field X = V: expected
    ...``; None if every field fits. Null on either side fits (optional fields), and so do unknown ``phi0`` names
    (the config's own check names them)."""
    if isinstance(reference, dict) and isinstance(given, dict):
        for key, value in given.items():
            name = f"{path}.{key}" if path else key
            if path == "phi0":
                found = None if _kind(value) == "a number" else f"field {name} = {value!r}: expected a number"
            elif key not in reference:
                found = f"field {name}: unknown; allowed: {', '.join(reference)}"
            else:
                found = _misfit(value, reference[key], name)
            if found:
                return found
        return None
    if given is None or reference is None or _kind(given) == _kind(reference):
        return None
    if path == "params" and isinstance(given, str | list):  # a named set or a list of names
        return None
    return f"field {path} = {given!r}: expected {_kind(reference)}"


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
        for k in ("return_nominal", "wasserstein_model", "wasserstein_measured", "phi_distance"):
            if not np.all(np.isfinite(row[k])):
                raise NonFiniteError(f"outer iteration {row['outer']}: {k} = {row[k]} is not finite")
        # NaN marks a loss that was not computed (DDPG's warm-up, an entropy a deterministic policy lacks, a run
        # stopped by the entropy rule); an infinity is a diverged one.
        for k in ("entropy", "policy_loss", "value_loss"):
            if np.any(np.isinf(row[k])):
                raise NonFiniteError(f"outer iteration {row['outer']}: {k} = {row[k]} is not finite")
    for path, leaf in jax.tree_util.tree_leaves_with_path(state.learner.params):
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


def _say(progress: bool, message: str) -> None:
    say(message, progress)


def _shape_config(config: TrainConfig) -> TrainConfig:
    """What must agree for runs to share one compiled program: everything but the seed and ε (traced)."""
    return dataclasses.replace(config, seed=0, wr2l=dataclasses.replace(config.wr2l, epsilon=0.0))


def _open_runs(configs: list[TrainConfig], out_dirs: list[str], resume: bool) -> tuple[list[RunDir], list]:
    """The run directories, their configs (``resume`` reads them back) and a check that they share a program."""
    if len(configs) != len(out_dirs) or not configs:
        raise ValueError(f"{len(configs)} configs for {len(out_dirs)} run directories; allowed: one config per run")
    runs, loaded = [RunDir(d) for d in out_dirs], []
    for run, config in zip(runs, configs, strict=True):
        path = run.file("config.json")
        if resume:
            if not os.path.exists(path):
                raise ValueError(f"--resume: no config.json in {run.path}; start the run without --resume")
            config = load_config(run.path)
        elif run.checkpoints.latest_step() is not None:
            raise ValueError(f"{run.path} already holds a run; pass --resume to continue it or choose another --out")
        else:
            with open(path, "w") as f:
                f.write(config.dumps())
        loaded.append(config)
    if any(_shape_config(c) != _shape_config(loaded[0]) for c in loaded):
        raise ValueError(
            "runs trained together must differ only in seed and wr2l.epsilon; allowed: one "
            "configuration apart from those (train the others separately)"
        )
    return runs, loaded


def _stack(states: list) -> Any:
    return states[0] if len(states) == 1 else jax.tree.map(lambda *leaves: jnp.stack(leaves), *states)


def _unstack(state: Any, n: int) -> list:
    return [state] if n == 1 else [jax.tree.map(lambda leaf, i=i: leaf[i], state) for i in range(n)]


def _report_balls(trainer: Trainer, states: list, runs: list[RunDir], progress: bool) -> None:
    """Print, per run of an algorithm with a ball, what its ε reaches in parameter units (the quadratic model's
    reach; under the measured constraint Phase I may stop short of it, which ``wr2l ball`` measures)."""
    if not trainer.algorithm.uses_ball:
        return
    names = trainer.parameterization.names
    units = [trainer.task.param_spec.entry(n).unit for n in names]
    held = trainer.config.algo == "wr2l" and trainer.config.wr2l.constraint == "measured"  # DR over it has no Phase I
    for run, state in zip(runs, states, strict=True):
        eps = float(state.epsilon)
        reach = ball_reach(jax.device_get(state.ball), trainer.coords, eps)
        sentence = reach_sentence(reach, names, units, eps)
        if held:
            sentence += "; within it, Phase I keeps the measured W ≤ ε (wr2l ball prints how far that reaches)"
        _say(progress, f"{os.path.basename(run.path)}: {sentence}")


def _warn_outside_ball(rows: list[dict], run: RunDir, warned: set, progress: bool) -> None:
    """Warn once per run when the measured W at the worst case exceeds 2ε: the second-order model is off there
    (only Phase I on the model alone, ``wr2l.constraint=model``, can get there)."""
    for row in rows:
        eps, measured = row["epsilon"], row["wasserstein_measured"]
        if eps > 0 and measured > 2 * eps and run.path not in warned:
            warned.add(run.path)
            message = (
                f"{os.path.basename(run.path)}, outer iteration {row['outer']}: the measured W at the worst "
                f"case is {measured:.3g} = {measured / eps:.1f}× ε = {eps:g}; the second-order model "
                f"½xᵀH0x underestimates W there (wr2l.constraint=measured holds Phase I to the measured W)"
            )
            _say(True, f"warning: {message}") if progress else warnings.warn(message, stacklevel=2)


def train_run(
    config: TrainConfig, out_dir: str, *, resume: bool = False, progress: bool = True, mesh: Mesh | None = None
) -> dict:
    """Train ``config`` into ``out_dir`` (or continue it with ``resume``), its batches split over ``mesh``
    (:func:`wr2l_jax.sharding.make_mesh`; a resumed run may use another); returns the summary."""
    return train_runs([config], [out_dir], resume=resume, progress=progress, mesh=mesh)[0]


def train_runs(
    configs: list[TrainConfig],
    out_dirs: list[str],
    *,
    resume: bool = False,
    progress: bool = True,
    mesh: Mesh | None = None,
) -> list[dict]:
    """Train runs that differ only in seed and ε as ONE vmapped program (one compile; on a GPU, one batch of
    work), each into its own run directory, exactly as :func:`train_run` would train it alone (same files, same
    numbers up to float reassociation); returns their summaries. ``resume`` continues runs whose last
    checkpoints are at the same outer iteration."""
    runs, configs = _open_runs(list(configs), list(out_dirs), resume)
    n = len(runs)
    if n > 1 and mesh is not None and mesh.size > 1:
        raise ValueError(
            f"{n} runs trained together on a mesh of {mesh.size} devices; allowed: one run per "
            f"program when splitting over devices, or one device for runs trained together"
        )
    try:
        return _train(runs, configs, resume, progress, mesh)
    except KeyboardInterrupt:
        raise _interrupted(runs) from None


def _interrupted(runs: list[RunDir]) -> TrainingInterrupted:
    """Say where Ctrl-C stopped the runs (their last checkpoint) and how to continue them; the error to raise."""
    outer = runs[0].checkpoints.latest_step() or 0
    commands = ", ".join(f"`wr2l train --out {shlex.quote(run.path)} --resume`" for run in runs)
    message = f"interrupted at outer iteration {outer}; continue with {commands}"
    sys.stdout.flush()
    print(f"wr2l: {message}", file=sys.stderr, flush=True)
    return TrainingInterrupted(message)


def _ready(fn, *args):
    """``fn(*args)`` with its result computed (for :func:`interruptible`: the wait happens in the worker)."""
    return jax.block_until_ready(fn(*args))


def _initial_state(trainer: Trainer, configs: list[TrainConfig], vectorize, progress: bool):
    """The stacked initial TrainerState of the runs: bucket, H0 and the PPO worlds' resets."""
    config, n = configs[0], len(configs)
    keys = _stack([jax.random.PRNGKey(c.seed) for c in configs])
    epsilons = _stack([jnp.asarray(c.wr2l.epsilon, jnp.float32) for c in configs])
    what = (
        f"{config.algo} {config.env}: {n} run(s); collecting the bucket"
        f"{' and estimating H0 (' + config.wr2l.hessian + ')' if trainer.algorithm.uses_ball else ''}, "
        f"resetting {config.ppo.static.num_envs} worlds"
    )
    with phase(what, progress, short=f"{config.algo} {config.env}: initialising"):
        init = interruptible(jax.jit(vectorize(trainer.init)).lower(keys, epsilons).compile)
        return interruptible(_ready, init, keys, epsilons)


def _restore(trainer: Trainer, runs: list[RunDir], state, resume: bool, progress: bool):
    """The state to start from (the runs' last checkpoint with ``resume``) and the metric rows up to it."""
    n, total = len(runs), trainer.config.outer_iterations
    steps = {run.checkpoints.latest_step() for run in runs}
    if not resume or steps == {None}:
        for run in runs:
            if resume:
                _say(progress, f"resuming {run.path} at outer iteration 0 of {total} (no checkpoint yet)")
        # From the start: metric lines of an earlier start that saved no checkpoint go.
        return state, [run.keep_metrics_until(0) for run in runs]
    if len(steps) > 1:
        raise ValueError(
            f"--resume: the runs' last checkpoints are at different outer iterations {sorted(steps)};"
            " allowed: runs resumed together from the same one (resume the others separately)"
        )
    (step,) = steps
    template = _unstack(state, n)
    state = _stack([trainer.place(restore_checkpoint(run.path, t)) for run, t in zip(runs, template, strict=True)])
    for run in runs:
        _say(progress, f"resuming {run.path} at outer iteration {step} of {total}")
    return state, [run.keep_metrics_until(int(step)) for run in runs]


def _compile_chunk(trainer: Trainer, state, vectorize, progress: bool):
    """The compiled ``train_chunk`` for ``state`` and the seconds its compile took."""
    start = time.perf_counter()
    what = f"compiling the training chunk ({trainer.config.chunk} outer iteration(s) per call)"
    with phase(what, progress, short="compiling the training chunk"):
        chunk_fn = interruptible(jax.jit(vectorize(trainer.train_chunk)).lower(state).compile)
    compile_s = time.perf_counter() - start
    _say(progress, f"compiled in {compile_s:.1f} s")
    return chunk_fn, compile_s


def _train(runs: list[RunDir], configs: list[TrainConfig], resume: bool, progress: bool, mesh: Mesh | None):
    n, config = len(runs), configs[0]
    with phase(f"{config.algo} {config.env}: building the trainer", progress):
        trainer = make_train(config, mesh)
    vectorize = (lambda f: f) if n == 1 else jax.vmap
    t_start = time.perf_counter()
    state = _initial_state(trainer, configs, vectorize, progress)
    _say(progress, f"initialised in {time.perf_counter() - t_start:.1f} s")
    state, rows = _restore(trainer, runs, state, resume, progress)
    _report_balls(trainer, _unstack(state, n), runs, progress)
    total = config.outer_iterations
    outer = lambda s: int(np.asarray(s.outer).reshape(-1)[0])  # noqa: E731
    # A finished run that is resumed only writes its summary again: nothing to compile.
    chunk_fn, compile_s = _compile_chunk(trainer, state, vectorize, progress) if outer(state) < total else (None, 0.0)
    writers = [SummaryWriter(run.file("tb")) for run in runs]
    names = trainer.parameterization.names
    bar = tqdm(
        total=total,
        initial=outer(state),
        disable=not progress,
        unit="outer",
        desc=f"{config.algo} {config.env}" + (f" ×{n}" if n > 1 else ""),
    )
    wall_train, warned = 0.0, set()
    try:
        while outer(state) < total:
            t0 = time.perf_counter()
            new_state, metrics = interruptible(_ready, chunk_fn, state)
            per_run = [_host(m) for m in _unstack(metrics, n)]
            elapsed = time.perf_counter() - t0
            wall_train += elapsed
            for run, s, chunk_rows in zip(runs, _unstack(new_state, n), per_run, strict=True):
                try:
                    _check_finite(s, chunk_rows)
                except NonFiniteError as err:
                    raise NonFiniteError(f"{run.path}: {err}") from None
            state = new_state
            with deferred_interrupt():  # a chunk's metrics, checkpoint and logs are written whole
                for i, (run, s, chunk_rows) in enumerate(zip(runs, _unstack(state, n), per_run, strict=True)):
                    adversary = sum(r.get("adversary_env_steps", 0) for r in rows[i])
                    for r in chunk_rows:
                        adversary += r.get("adversary_env_steps", 0)
                        # Every step simulated so far, by the summary's count: curves can be drawn against it.
                        so_far = simulated_steps(trainer, r["env_steps"], r["outer"], adversary)
                        r["simulated_env_steps"] = so_far["total"]
                        r["wall_s"] = elapsed / len(chunk_rows)
                        simulated = config.env_steps_per_outer + outer_steps(trainer, r.get("adversary_env_steps", 0))
                        r["env_steps_per_s"] = n * config.env_steps_per_outer / r["wall_s"]
                        r["simulated_steps_per_s"] = n * simulated / r["wall_s"]
                    run.append_metrics(chunk_rows)
                    run.checkpoints.save(int(s.outer), args=ocp.args.StandardSave(_leaves_to_save(s)))
                    run.checkpoints.wait_until_finished()
                    _write_tensorboard(writers[i], chunk_rows, names)
                    _warn_outside_ball(chunk_rows, run, warned, progress)
                    rows[i] += chunk_rows
            last = per_run[0][-1]
            bar.set_postfix(
                R0=f"{last['return_nominal']:.1f}",
                Rworst=f"{last['return_worst']:.1f}",
                W=f"{last['wasserstein_measured']:.3g}",
                dphi=f"{last['phi_distance']:.3g}",
                H=f"{last['entropy']:.2f}",
                sps=f"{last['env_steps_per_s']:.3g}",
            )
            bar.update(len(per_run[0]))
    finally:
        bar.close()
        for writer in writers:
            writer.close()
    wall = time.perf_counter() - t_start
    summaries = []
    for run, c, s, run_rows in zip(runs, configs, _unstack(state, n), rows, strict=True):
        summary = {**_summary(c, trainer, s, run_rows, wall_train, compile_s, wall), "trained_together": n}
        with open(run.file("summary.json"), "w") as f:
            json.dump(summary, f, indent=2)
        plot_run(run_rows, names, np.asarray(trainer.coords.reference), run.path)
        summaries.append(summary)
    return summaries


def _ball_summary(trainer: Trainer, state: TrainerState) -> dict | None:
    """What the run's ball reaches per parameter (alone and anywhere, physical units); None without a ball."""
    if not trainer.algorithm.uses_ball:
        return None
    reach = ball_reach(jax.device_get(state.ball), trainer.coords, float(state.epsilon))
    return {
        name: {
            "alone": [reach.alone_low[i], reach.alone_high[i]],
            "anywhere": [reach.anywhere_low[i], reach.anywhere_high[i]],
        }
        for i, name in enumerate(trainer.parameterization.names)
    }


def _summary(config: TrainConfig, trainer: Trainer, state: TrainerState, rows, wall_train, compile_s, wall) -> dict:
    last = rows[-1] if rows else {}
    phi = np.asarray(trainer.coords.to_physical(state.x)).tolist()
    return {
        "ball_reach": _ball_summary(trainer, state),
        "h0_eigenvalues": np.linalg.eigvalsh(np.asarray(state.ball.hessian)).tolist()
        if trainer.algorithm.uses_ball
        else None,
        "env": config.env,
        "algo": config.algo,
        "epsilon": float(state.epsilon),
        "outer_iterations": int(state.outer),
        "return_nominal": last.get("return_nominal"),
        "return_worst": last.get("return_worst"),
        "worst_case_phi": dict(zip(trainer.parameterization.names, phi, strict=True)),
        "phi0": dict(zip(trainer.parameterization.names, np.asarray(trainer.coords.reference).tolist(), strict=True)),
        "wasserstein_model": last.get("wasserstein_model"),
        "wasserstein_measured": last.get("wasserstein_measured"),
        "env_steps": int(state.learner.env_steps),
        "simulated_steps": final_steps(trainer, state, rows),
        "budget": budget_summary(trainer),
        "wall_clock_train_s": wall_train,
        "compile_s": compile_s,
        "wall_clock_s": wall,
        "devices": 1 if trainer.mesh is None else trainer.mesh.size,
    }
