"""The host loop of ``wr2l train``: compiled chunks, a progress bar, logs, checkpoints, plots and a summary.

Run directory::

    config.json      the TrainConfig (``--resume`` reads it back)
    metrics.jsonl    one JSON object per outer iteration
    tb/              TensorBoard event files of the same metrics
    checkpoints/     orbax checkpoints of the TrainerState: init's (outer iteration 0, saved before the training
                     chunk compiles) and one per chunk (the last two kept)
    summary.json     final returns, the worst-case φ by name, W(φ) (also on a held-out bucket) and the ball's reach
                     (also the measured one: wr2l_jax.train.ball_check), env steps (Phase II's, and every
                     simulated step by purpose: wr2l_jax.train.budget), the budget mode, wall-clock
    curves.png, phi.png

A non-finite metric or parameter stops the run with a clear message before anything of that chunk is saved, so
the last checkpoint stays the last good state. ``--resume`` continues from the last checkpoint; because outer
iteration ``i`` draws from ``fold_in(key, i)``, a resumed run ends exactly where an uninterrupted one would.
Ctrl-C stops a run at once, also inside a compile (:mod:`wr2l_jax.progress`), with one line that says how to
continue it; a chunk's files are written whole before it stops.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shlex
import sys
import time
from collections.abc import Sequence
from contextlib import ExitStack
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from wr2l_jax import algorithm_table
from wr2l_jax.ball_reach import ball_reach, reach_sentence
from wr2l_jax.progress import deferred_interrupt, interruptible, phase, say
from wr2l_jax.tasks import TASK_NAMES
from wr2l_jax.train.ball_check import BallCheck, ball_check, held_out_key
from wr2l_jax.train.budget import budget_summary, final_steps, outer_steps, reported_evaluation, simulated_steps
from wr2l_jax.train.config import TrainConfig, preset
from wr2l_jax.train.hooks import (
    Callback,
    ChunkDone,
    OutsideBallWarning,
    ProgressBar,
    TensorBoard,
    append_metrics,
    check_finite,
    save_checkpoint,
)
from wr2l_jax.train.plots import plot_run
from wr2l_jax.train.run_dir import RunDir, restore_checkpoint
from wr2l_jax.train.trainer import Trainer, TrainerState, make_train
from wr2l_jax.xla_cpu_options import run_once_options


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
            if not os.path.exists(path):
                raise ValueError(
                    f"{run.path} holds checkpoints but no config.json (were its checkpoints copied without the rest"
                    " of the run directory?); allowed: the whole run directory, to resume it, or none of it"
                )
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


def train_run(
    config: TrainConfig,
    out_dir: str,
    *,
    resume: bool = False,
    progress: bool = True,
    mesh: Mesh | None = None,
    callbacks: Sequence[Callback] = (),
) -> dict:
    """Train ``config`` into ``out_dir`` (or continue it with ``resume``), its batches split over ``mesh``
    (:func:`wr2l_jax.sharding.make_mesh`; a resumed run may use another); returns the summary. Each of
    ``callbacks`` is called after every chunk with a :class:`~wr2l_jax.train.hooks.ChunkDone`."""
    return train_runs([config], [out_dir], resume=resume, progress=progress, mesh=mesh, callbacks=callbacks)[0]


def train_runs(
    configs: list[TrainConfig],
    out_dirs: list[str],
    *,
    resume: bool = False,
    progress: bool = True,
    mesh: Mesh | None = None,
    callbacks: Sequence[Callback] = (),
) -> list[dict]:
    """Train runs that differ only in seed and ε as ONE vmapped program (one compile; on a GPU, one batch of
    work), each into its own run directory, exactly as :func:`train_run` would train it alone (same files, same
    numbers up to float reassociation); returns their summaries. ``resume`` continues runs whose last
    checkpoints are at the same outer iteration. After every chunk each of ``callbacks`` is called once per run
    with a :class:`~wr2l_jax.train.hooks.ChunkDone` (its metrics of every outer iteration of the chunk), after the
    built-in hooks (:mod:`wr2l_jax.train.hooks`)."""
    runs, configs = _open_runs(list(configs), list(out_dirs), resume)
    n = len(runs)
    if n > 1 and mesh is not None and mesh.size > 1:
        raise ValueError(
            f"{n} runs trained together on a mesh of {mesh.size} devices; allowed: one run per "
            f"program when splitting over devices, or one device for runs trained together"
        )
    try:
        return _train(runs, configs, resume, progress, mesh, list(callbacks))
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


def _compiled_once(fn, bucket_pairs: int, *args):
    """``jax.jit(fn)`` compiled for ``args`` as a program that runs once and simulates ``bucket_pairs`` pairs
    (``run_once_options``: on the CPU, XLA's LLVM level 0 for small buckets), traced and compiled in
    :func:`interruptible`'s worker: a Ctrl-C that lands in the main thread while it traces can fall into JAX's
    garbage-collector callback, where Python drops it, and the run would go on."""
    options = run_once_options(bucket_pairs)
    return interruptible(lambda: jax.jit(fn).lower(*args).compile(compiler_options=options))


def _bucket_pairs(trainer: Trainer, runs: int) -> int:
    """The (s, a) pairs of ``runs`` runs' buckets together."""
    return runs * trainer.bucket_pairs


def _init_steps(trainer: Trainer) -> tuple[str, str]:
    """init's two steps, compiling and running it, as the heartbeat names them."""
    if trainer.algorithm.uses_ball:
        return (
            "compiling the bucket's collection, H0's estimate and the worlds' reset",
            "collecting the bucket, estimating H0 and the ball",
        )
    if trainer.algorithm.uses_bucket:
        return "compiling the bucket's collection and the worlds' reset", "collecting the bucket"
    return "compiling the worlds' reset", "resetting the worlds"


def _initial_state(trainer: Trainer, configs: list[TrainConfig], vectorize, progress: bool):
    """The stacked initial TrainerState of the runs (bucket, H0 and the PPO worlds' resets), one program."""
    config, n = configs[0], len(configs)
    keys = _stack([jax.random.PRNGKey(c.seed) for c in configs])
    epsilons = _stack([jnp.asarray(c.wr2l.epsilon, jnp.float32) for c in configs])
    ball = f" and estimating H0 ({config.wr2l.hessian})" if trainer.algorithm.uses_ball else ""
    bucket = f"collecting the bucket{ball}, " if trainer.algorithm.uses_bucket else ""
    what = f"{config.algo} {config.env}: {n} run(s); {bucket}resetting {config.ppo.static.num_envs} worlds"
    compiling, running = _init_steps(trainer)
    with phase(what, progress, short=f"{config.algo} {config.env}: initialising") as now:
        now.doing(compiling)
        init = _compiled_once(vectorize(trainer.init), _bucket_pairs(trainer, n), keys, epsilons)
        now.doing(running)
        return interruptible(_ready, init, keys, epsilons)


def _start(
    trainer: Trainer,
    runs: list[RunDir],
    configs: list[TrainConfig],
    vectorize,
    resume: bool,
    progress: bool,
):
    """The state to start from and the metric rows up to it: with ``resume``, the runs' last checkpoint, restored
    into init's shapes alone (nothing of init is compiled or simulated: on a fresh machine a resumed stage goes
    straight to the chunk's compile); otherwise, or before a first checkpoint, a fresh init."""
    total = trainer.config.outer_iterations
    steps = {run.checkpoints.latest_step() for run in runs}
    if not resume or steps == {None}:
        for run in runs:
            if resume:
                _say(progress, f"resuming {run.path} at outer iteration 0 of {total} (no checkpoint yet)")
        t_init = time.perf_counter()
        state = _initial_state(trainer, configs, vectorize, progress)
        _say(progress, f"initialised in {time.perf_counter() - t_init:.1f} s")
        # Outer iteration 0 is checkpointed before the chunk's compile: a run cut during that compile (a device
        # call's deadline, Ctrl-C) resumes without running init's bucket and H0 again.
        with deferred_interrupt():
            for run, run_state in zip(runs, _unstack(state, len(runs)), strict=True):
                run.save_checkpoint(run_state)
        # From the start: metric lines of an earlier start that saved no checkpoint go.
        return state, [run.keep_metrics_until(0) for run in runs]
    if len(steps) > 1:
        raise ValueError(
            f"--resume: the runs' last checkpoints are at different outer iterations {sorted(steps)};"
            " allowed: runs resumed together from the same one (resume the others separately)"
        )
    (step,) = steps
    template = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), jnp.float32(0.0))
    state = _stack([trainer.place(restore_checkpoint(run.path, template)) for run in runs])
    for run in runs:
        _say(progress, f"resuming {run.path} at outer iteration {step} of {total}")
    return state, [run.keep_metrics_until(int(step)) for run in runs]


def _compile_chunk(trainer: Trainer, state, vectorize, progress: bool):
    """The compiled ``train_chunk`` for ``state`` and the seconds its compile took."""
    start = time.perf_counter()
    what = f"compiling the training chunk ({trainer.config.chunk} outer iteration(s) per call)"
    with phase(what, progress, short="compiling the training chunk"):
        chunk_fn = interruptible(lambda: jax.jit(vectorize(trainer.train_chunk)).lower(state).compile())
    compile_s = time.perf_counter() - start
    _say(progress, f"compiled in {compile_s:.1f} s")
    return chunk_fn, compile_s


def _timed(trainer: Trainer, n: int, rows: list[dict], history: list[dict], elapsed: float) -> list[dict]:
    """A chunk's ``rows`` of one run with what the host measures added: the simulated steps so far (``history``:
    the run's earlier rows), each iteration's share of the chunk's ``elapsed`` seconds and the speeds of the ``n``
    runs trained together."""
    config = trainer.config
    adversary = sum(r.get("adversary_env_steps", 0) for r in history)
    evaluation = reported_evaluation(history)
    for r in rows:
        adversary += r.get("adversary_env_steps", 0)
        if "evaluation_env_steps" in r:
            evaluation = (evaluation or 0) + r["evaluation_env_steps"]
        # Every step simulated so far, by the summary's count: curves can be drawn against it.
        r["simulated_env_steps"] = simulated_steps(trainer, r["env_steps"], r["outer"], adversary, None, evaluation)[
            "total"
        ]
        r["wall_s"] = elapsed / len(rows)
        simulated = config.env_steps_per_outer + outer_steps(trainer, r.get("adversary_env_steps", 0))
        r["env_steps_per_s"] = n * config.env_steps_per_outer / r["wall_s"]
        r["simulated_steps_per_s"] = n * simulated / r["wall_s"]
    return rows


def _hooks(trainer: Trainer, runs: list[RunDir], outer: int, progress: bool, stack: ExitStack) -> list[Callback]:
    """The built-in hooks in the order they run (:mod:`wr2l_jax.train.hooks`), those with files held open by
    ``stack``; ``outer``: the outer iteration training starts from."""
    config, n = trainer.config, len(runs)
    desc = f"{config.algo} {config.env}" + (f" ×{n}" if n > 1 else "")
    return [
        check_finite,
        append_metrics,
        save_checkpoint,
        stack.enter_context(TensorBoard(runs, trainer.parameterization.names)),
        OutsideBallWarning(progress),
        stack.enter_context(ProgressBar(config.outer_iterations, outer, desc, progress)),
    ]


def _train(
    runs: list[RunDir],
    configs: list[TrainConfig],
    resume: bool,
    progress: bool,
    mesh: Mesh | None,
    callbacks: list[Callback],
) -> list[dict]:
    n, config = len(runs), configs[0]
    with phase(f"{config.algo} {config.env}: building the trainer", progress):
        trainer = make_train(config, mesh)
    vectorize = (lambda f: f) if n == 1 else jax.vmap
    t_start = time.perf_counter()
    state, rows = _start(trainer, runs, configs, vectorize, resume, progress)
    _report_balls(trainer, _unstack(state, n), runs, progress)
    total = config.outer_iterations
    outer = lambda s: int(np.asarray(s.outer).reshape(-1)[0])  # noqa: E731
    # A finished run that is resumed only writes its summary again: nothing to compile.
    chunk_fn, compile_s = _compile_chunk(trainer, state, vectorize, progress) if outer(state) < total else (None, 0.0)
    wall_train = 0.0
    with ExitStack() as stack:
        hooks = _hooks(trainer, runs, outer(state), progress, stack) + callbacks
        while outer(state) < total:
            t0 = time.perf_counter()
            state, metrics = interruptible(_ready, chunk_fn, state)
            per_run = [_host(m) for m in _unstack(metrics, n)]
            elapsed = time.perf_counter() - t0
            wall_train += elapsed
            done = [
                ChunkDone(run, i, s, _timed(trainer, n, chunk_rows, rows[i], elapsed))
                for i, (run, s, chunk_rows) in enumerate(zip(runs, _unstack(state, n), per_run, strict=True))
            ]
            with deferred_interrupt():  # a chunk's metrics, checkpoint and logs are written whole
                for hook in hooks:
                    for d in done:
                        hook(d)
            for d in done:
                rows[d.index] += d.rows
    checks = _ball_checks(trainer, configs, state, vectorize, progress)
    wall = time.perf_counter() - t_start
    return [
        _finish(
            run,
            _summary(c, trainer, s, run_rows, check, wall_train, compile_s, wall) | {"trained_together": n},
            trainer,
            run_rows,
        )
        for run, c, s, run_rows, check in zip(runs, configs, _unstack(state, n), rows, checks, strict=True)
    ]


def _ball_checks(trainer: Trainer, configs: list[TrainConfig], state, vectorize, progress: bool):
    """Per run, its :class:`~wr2l_jax.train.ball_check.BallCheck` on the host (the held-out buckets' collection and
    the check: one compile and call each for the runs trained together); None per run for an algorithm without a
    ball."""
    n = len(configs)
    if not trainer.algorithm.uses_ball:
        return [None] * n
    keys = _stack([held_out_key(trainer, c.seed) for c in configs])
    pairs = _bucket_pairs(trainer, n)
    what = "measuring W at the worst case on a held-out bucket, and how far the measured ball reaches"
    with phase(what, progress, short="measuring the ball") as now:
        now.doing("compiling the held-out bucket's collection")
        collect = _compiled_once(vectorize(trainer.collect_bucket), pairs, keys)
        now.doing("collecting the held-out bucket")
        held_out = interruptible(_ready, collect, keys)
        now.doing("compiling the check")
        check = _compiled_once(vectorize(functools.partial(ball_check, trainer)), pairs, state, held_out)
        now.doing("measuring W")
        checks = interruptible(_ready, check, state, held_out)
    return _unstack(jax.device_get(checks), n)


def _finish(run: RunDir, summary: dict, trainer: Trainer, rows: list[dict]) -> dict:
    """Write the run's ``summary.json`` and plots; ``summary`` itself."""
    with open(run.file("summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    plot_run(rows, trainer.parameterization.names, np.asarray(trainer.coords.reference), run.path)
    return summary


def _ball_summary(trainer: Trainer, state: TrainerState, check: BallCheck | None) -> dict | None:
    """What the run's ball reaches per parameter (physical units): alone and anywhere in the quadratic model's
    ball, and alone in the measured one; None without a ball."""
    if check is None:
        return None
    reach = ball_reach(jax.device_get(state.ball), trainer.coords, float(state.epsilon))
    return {
        name: {
            "alone": [reach.alone_low[i], reach.alone_high[i]],
            "anywhere": [reach.anywhere_low[i], reach.anywhere_high[i]],
            "measured_alone": [float(check.measured_low[i]), float(check.measured_high[i])],
        }
        for i, name in enumerate(trainer.parameterization.names)
    }


def _summary(
    config: TrainConfig,
    trainer: Trainer,
    state: TrainerState,
    rows: list[dict],
    check: BallCheck | None,
    wall_train: float,
    compile_s: float,
    wall: float,
) -> dict:
    last = rows[-1] if rows else {}
    phi = np.asarray(trainer.coords.to_physical(state.x)).tolist()
    return {
        "ball_reach": _ball_summary(trainer, state, check),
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
        # Beside the W Phase I is held to, the same point's W on a bucket it never saw (None without a ball).
        "wasserstein_held_out": None if check is None else float(check.wasserstein_held_out),
        "env_steps": int(state.learner.env_steps),
        "simulated_steps": final_steps(trainer, state, rows),
        "budget": budget_summary(trainer),
        "wall_clock_train_s": wall_train,
        "compile_s": compile_s,
        "wall_clock_s": wall,
        "devices": 1 if trainer.mesh is None else trainer.mesh.size,
    }
