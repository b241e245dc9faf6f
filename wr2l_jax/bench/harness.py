"""``wr2l bench``: the speed of this stack measured one way, in one process, on whatever device JAX finds.

Five measurements (issue 7), each from separately compiled programs, timed after compilation:

1. ``raw``: MJX step throughput of each task's model at the training batch (the ceiling, :mod:`.physics`).
2. ``training``: one WR²L outer iteration (``train_chunk`` with ``chunk=1``) and its pieces compiled alone:
   Phase I (and its gradient estimate), Phase II (``ppo.run``, and its rollout alone), the per-iteration nominal
   return, and the once-per-run H0 estimate. Env steps count everything simulated: PPO rollouts, every J
   evaluation of the adversary, and the nominal-return episodes (fixed-length: no early exit, so counted exactly).
3. ``evaluation``: ``systems x episodes`` whole episodes of at most ``max_steps`` steps, one φ per system, through
   :class:`wr2l_jax.evaluation.Evaluator` (chunks of vmapped :func:`wr2l_jax.episodes.play_episodes`). A chunk stops
   when its longest episode ends; until then worlds whose episode ended are stepped too. Live, stepped and
   full-length world-steps are counted.
4. ``cpu``: Gymnasium's twin of the task on CPU MuJoCo over all cores (:mod:`.cpu_pipeline`), same policy network.
5. ``training.compile_s``: compile time of the training chunk, compiled alone before anything else.

The policy everywhere is the PPO initialisation (untrained): its episodes end early, so the wasted fraction of (3)
is that of an untrained policy; ``ratios`` also give the CPU comparison if every episode ran to ``max_steps``.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import time
from typing import Any, NamedTuple

import jax
import numpy as np

from wr2l_jax.bench.cpu_pipeline import CpuPipeline, CpuRun
from wr2l_jax.bench.physics import ThroughputCase, compile_all, median_seconds, throughput_program
from wr2l_jax.envs.base import Task
from wr2l_jax.estimators import smoothed_value_and_gradient
from wr2l_jax.evaluation import EvalResult, Evaluator, TestSystems, deterministic_act, random_systems
from wr2l_jax.evaluation.core import chunk_size_for
from wr2l_jax.ppo.numpy_export import numpy_policy
from wr2l_jax.tasks import CPU_PIPELINE_TASKS, TASKS
from wr2l_jax.train.algorithms import wr2l_survey
from wr2l_jax.train.config import TrainConfig, preset
from wr2l_jax.train.trainer import Trainer, TrainerState, make_train

SCHEMA = 1


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes of one bench run (see :func:`bench_config`).

    Attributes:
      env: the task trained, evaluated and compared with the CPU.
      quick: tiny sizes (a CPU check of the harness, not a measurement).
      train: the training configuration (``chunk=1``: one outer iteration per call).
      raw_tasks: tasks whose raw step throughput is measured, each at its own training batch (or ``batch``).
      raw_steps: steps per timed raw-throughput call.
      eval_systems, eval_episodes, eval_steps: the evaluation workload.
      cpu_workers, cpu_envs_per_worker: the CPU pipeline's processes (one per core) and envs per process.
      cpu_eval_episodes: episodes per CPU worker (a subset of the workload; the rest is extrapolated).
      repeats: timed calls per program (median), after one warm-up call.
      batch: the ``--batch`` override of every training batch, or None.
    """

    env: str
    quick: bool
    train: TrainConfig
    raw_tasks: tuple[str, ...]
    raw_steps: int
    eval_systems: int
    eval_episodes: int
    eval_steps: int
    cpu_workers: int
    cpu_envs_per_worker: int
    cpu_eval_episodes: int
    repeats: int
    batch: int | None = None


def _training_config(env: str, quick: bool, batch: int | None) -> TrainConfig:
    config = preset(env, "smoke" if quick else "paper", chunk=1)
    if batch is None:
        return config
    return dataclasses.replace(
        config, ppo=dataclasses.replace(config.ppo, static=dataclasses.replace(config.ppo.static, num_envs=batch))
    )


def bench_config(env: str | None = None, quick: bool = False, batch: int | None = None) -> BenchConfig:
    """The paper-scale bench of ``env`` (default hopper), or with ``quick`` the CPU-sized one (default cartpole:
    an MJX hopper compiles for minutes on a CPU)."""
    env = env or ("cartpole" if quick else "hopper")
    if env not in CPU_PIPELINE_TASKS:
        raise ValueError(f"env = {env!r}; allowed: {', '.join(CPU_PIPELINE_TASKS)}")
    cores = os.cpu_count() or 1
    if quick:
        return BenchConfig(
            env=env,
            quick=True,
            train=_training_config(env, True, batch),
            raw_tasks=(env,),
            raw_steps=10,
            eval_systems=4,
            eval_episodes=2,
            eval_steps=50,
            cpu_workers=cores,
            cpu_envs_per_worker=2,
            cpu_eval_episodes=2,
            repeats=2,
            batch=batch,
        )
    raw_tasks = tuple(dict.fromkeys((env, *(t.name for t in TASKS.values() if t.solver_profiles))))
    return BenchConfig(
        env=env,
        quick=False,
        train=_training_config(env, False, batch),
        raw_tasks=raw_tasks,
        raw_steps=50,
        eval_systems=1000,
        eval_episodes=20,
        eval_steps=1000,
        cpu_workers=cores,
        cpu_envs_per_worker=4,
        cpu_eval_episodes=8,
        repeats=2,
        batch=batch,
    )


# --- 1. raw MJX throughput ----------------------------------------------------------------------------------------
def _raw_cases(cfg: BenchConfig, eval_worlds: int) -> list[ThroughputCase]:
    """Each task at its training batch with one shared model (PPO's layout), and ``env`` at ``eval_worlds`` (an
    evaluation chunk) with one φ per world (the evaluation's layout)."""
    cases = []
    for task in cfg.raw_tasks:
        batch = cfg.batch or _training_config(task, cfg.quick, None).ppo.static.num_envs
        cases.append(ThroughputCase(task, cfg.train.profile, batch, per_world_phi=False, steps=cfg.raw_steps))
    cases.append(ThroughputCase(cfg.env, cfg.train.profile, eval_worlds, per_world_phi=True, steps=cfg.raw_steps))
    return cases


def _ceiling(raw: list[dict], task: str, batch: int, per_world_phi: bool) -> float:
    (row,) = [r for r in raw if r["task"] == task and r["batch"] == batch and r["per_world_phi"] == per_world_phi]
    return row["env_steps_per_s"]


# --- 2. training pieces --------------------------------------------------------------------------------------------
def _training_programs(trainer: Trainer, state: TrainerState) -> dict[str, tuple]:
    """The pieces of an outer iteration (and H0) as ``name -> (fn, args)``; state and model are arguments, never
    closed-over constants, as in the chunk itself."""
    cfg, wr2l, key = trainer.config, trainer.config.wr2l, jax.random.PRNGKey(1)

    def gradient(s: TrainerState, k: jax.Array):
        k_grad, k_episode = jax.random.split(k)  # as adversary_step: one episode key for every perturbation
        f = lambda x: trainer.objective(s.learner)(x, k_episode)
        return smoothed_value_and_gradient(f, s.x, k_grad, sigma=wr2l.sigma, num_samples=wr2l.grad_samples)

    model = trainer.nominal_model
    return {
        "phase_one": (lambda s, k: trainer.phase_one(s, k, wr2l_survey(trainer.context, s)), (state, key)),
        "gradient": (gradient, (state, key)),
        "ppo_run": (lambda p, m, k: trainer.learner.run(p, m, k, cfg.ppo_iterations), (state.learner, model, key)),
        "rollout": (trainer.learner.collect, (state.learner, model, key)),
        "h0_estimate": (lambda k: trainer.estimate_ball(trainer.collect_bucket(k), k), (key,)),
    }


def _training_result(
    cfg: BenchConfig,
    trainer: Trainer,
    chunk_s: float,
    compile_s: float,
    chunk_metrics: dict,
    pieces: dict[str, float],
    adversary_iterations: int,
    ceiling: float,
) -> dict:
    """Env steps per outer iteration, throughput, time fractions and ratios from the measured times."""
    tc, wr2l = cfg.train, cfg.train.wr2l
    ppo_steps = tc.ppo_iterations * tc.ppo.static.batch_size
    adversary_steps = int(np.asarray(chunk_metrics["adversary_env_steps"])[0])
    # The return at φ0 is played in a batch of Phase I (the survey), so the adversary's steps hold it.
    steps = {"ppo": ppo_steps, "adversary": adversary_steps}
    steps["total"] = sum(steps.values())
    per_outer = {
        "phase_one": pieces["phase_one"],
        "phase_two": pieces["ppo_run"],
    }
    measured = sum(per_outer.values())
    sps = steps["total"] / chunk_s
    ppo_sps = ppo_steps / pieces["ppo_run"]
    return {
        "config": {
            "env": tc.env,
            "profile": tc.profile,
            "batch": tc.ppo.static.num_envs,
            "num_steps": tc.ppo.static.num_steps,
            "ppo_iterations": tc.ppo_iterations,
            "update_epochs": tc.ppo.static.update_epochs,
            "num_minibatches": tc.ppo.static.num_minibatches,
            "outer_iterations": tc.outer_iterations,
            "grad_samples": wr2l.grad_samples,
            "adversary_iterations": wr2l.adversary_iterations,
            "num_step_sizes": wr2l.num_step_sizes,
            "episodes": wr2l.episodes,
            "episode_steps": wr2l.episode_steps,
            "hessian_samples": wr2l.hessian_samples,
        },
        "compile_s": compile_s,
        "outer_iteration_s": chunk_s,
        "env_steps_per_outer": steps,
        "env_steps_per_s": sps,
        "ppo_env_steps_per_s": ppo_sps,
        "rollout_env_steps_per_s": tc.ppo.static.batch_size / pieces["rollout"],
        "pieces_s": pieces,
        "fractions": {k: v / measured for k, v in per_outer.items()},
        "pieces_over_chunk": measured / chunk_s,
        "phase_two_rollout_fraction": tc.ppo_iterations * pieces["rollout"] / pieces["ppo_run"],
        "ceiling_env_steps_per_s": ceiling,
        "ratio_to_ceiling": sps / ceiling,
        "ppo_ratio_to_ceiling": ppo_sps / ceiling,
        "adversary_iterations_run": adversary_iterations,
        "phase_one_gradient_fraction": adversary_iterations * pieces["gradient"] / pieces["phase_one"],
        # H0 is estimated once per run: its share of a whole run of outer_iterations chunks.
        "h0_fraction_of_run": pieces["h0_estimate"] / (pieces["h0_estimate"] + tc.outer_iterations * chunk_s),
    }


# --- 3. evaluation -------------------------------------------------------------------------------------------------
class _Evaluation(NamedTuple):
    """The evaluation workload through :class:`wr2l_jax.evaluation.Evaluator` (``wr2l eval``'s own path)."""

    evaluator: Evaluator
    systems: TestSystems
    chunk_size: int  # systems per compiled chunk (φ0 rides along as one more row, padding fills the last chunk)

    @property
    def chunk_worlds(self) -> int:
        return self.chunk_size * self.evaluator.episodes

    @property
    def full_length_world_steps(self) -> int:
        """World-steps if every episode, φ0 and the last chunk's padding included, ran ``max_steps``."""
        rows = -(-(len(self.systems) + 1) // self.chunk_size) * self.chunk_size
        return rows * self.evaluator.episodes * self.evaluator.max_steps


def _test_set(task: Task) -> str:
    """The paper's high-dimensional set where a task has one, else its 1D set (inverted_pendulum: pole length)."""
    return "high" if "high" in task.param_spec.sets else "1d"


def _evaluation(cfg: BenchConfig, trainer: Trainer) -> _Evaluation:
    """Random test systems around φ0 (±50%, as Fig. 5) over :func:`_test_set` and their evaluator."""
    systems = random_systems(trainer.task, cfg.eval_systems, _test_set(trainer.task), 0.5, seed=0, phi0=cfg.train.phi0)
    evaluator = Evaluator(
        trainer.task, systems.parameterization, deterministic_act(trainer.learner), cfg.eval_episodes, cfg.eval_steps
    )
    return _Evaluation(evaluator, systems, chunk_size_for(len(systems) + 1, cfg.eval_episodes))


def _time_evaluation(ev: _Evaluation, params: Any) -> tuple[float, float, EvalResult]:
    """``(first_chunk_s, seconds, result)``: one chunk compiles and runs (untimed warm-up), then the whole workload
    runs as ``wr2l eval`` runs it (host loop over chunks, transfers included)."""
    key = jax.random.PRNGKey(3)
    call = lambda phis: ev.evaluator(params, phis, ev.systems.reference, key, chunk_size=ev.chunk_size)
    t0 = time.perf_counter()
    call(ev.systems.phis[:1])
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = call(ev.systems.phis)
    return first_s, time.perf_counter() - t0, result


def _evaluation_result(cfg: BenchConfig, ev: _Evaluation, seconds: float, result: EvalResult, ceiling: float) -> dict:
    returns = np.concatenate([result.nominal[None], result.returns])  # [S + 1, K], φ0 first
    lengths = np.concatenate([result.nominal_lengths[None], result.lengths])
    stepped, live, full = result.stepped_world_steps, int(lengths.sum()), ev.full_length_world_steps
    return {
        "systems": cfg.eval_systems,
        "episodes": cfg.eval_episodes,
        "max_steps": cfg.eval_steps,
        "param_set": list(ev.systems.named),
        "system_draw": "random, phi0 * (1 + 0.5 U[-1, 1])",
        "policy": "PPO initialisation (untrained), deterministic mean action",
        "chunk_systems": ev.chunk_size,
        "chunk_worlds": ev.chunk_worlds,
        "seconds": seconds,
        "stepped_world_steps": stepped,
        "live_world_steps": live,
        "full_length_world_steps": full,
        "wasted_fraction": 1.0 - live / stepped,
        "saved_by_early_stop_fraction": 1.0 - stepped / full,
        "stepped_env_steps_per_s": stepped / seconds,
        "live_env_steps_per_s": live / seconds,
        "mean_return": float(returns.mean()),
        "mean_episode_length": float(lengths.mean()),
        "ceiling_env_steps_per_s": ceiling,
        "stepped_ratio_to_ceiling": stepped / seconds / ceiling,
        "note": "wr2l_jax.evaluation.Evaluator steps every world of a chunk until the chunk's longest episode "
        "ends: worlds whose episode ended before are stepped (results discarded) meanwhile; stepped "
        "world-steps include phi0 and the padding of the last chunk; wasted_fraction = 1 - live/stepped; "
        "saved_by_early_stop_fraction = 1 - stepped/full_length (what stopping a chunk early saved over "
        "stepping every world max_steps). CPU envs stop at the end of an episode and do not pay for "
        "ended episodes.",
    }


# --- 4. CPU pipeline -----------------------------------------------------------------------------------------------
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def _cpu_run_dict(run: CpuRun) -> dict:
    return {"steps": run.steps, "episodes": run.episodes, "seconds": run.seconds, "env_steps_per_s": run.steps_per_s}


def _cpu_result(cfg: BenchConfig, trainer: Trainer, state: TrainerState) -> dict:
    import gymnasium

    from wr2l_jax.envs.mjx_tasks import PROFILES

    entry = TASKS[cfg.env]
    gym_id = entry.cpu_pipeline_id
    space = gymnasium.make(gym_id).action_space
    # The box of the Gymnasium env it drives (cartpole's network drives InvertedPendulum-v5 here).
    policy = dataclasses.replace(
        numpy_policy(trainer.learner, state.learner),
        action_low=space.low.astype(np.float32),
        action_high=space.high.astype(np.float32),
    )
    # The same solver caps as the MJX profile, so both sides simulate the same physics (cartpole has no profile).
    profile = PROFILES[cfg.train.profile] if entry.solver_profiles else PROFILES["gym"]
    envs = cfg.cpu_workers * cfg.cpu_envs_per_worker
    rollout_steps = -(-cfg.train.ppo.static.batch_size // envs)  # ceil: at least one PPO batch in all
    with CpuPipeline(
        gym_id, policy, cfg.cpu_workers, cfg.cpu_envs_per_worker, profile.iterations, profile.ls_iterations
    ) as cpu:
        episodes = cpu.episodes(cfg.cpu_eval_episodes, cfg.eval_steps)
        rollout = cpu.rollout(rollout_steps)
    return {
        "gym_id": gym_id,
        "same_task": gym_id == entry.gym_id,
        "solver_profile": profile.name,
        "systems": "nominal (the Gymnasium XML); per-step cost does not depend on φ",
        "workers": cfg.cpu_workers,
        "envs_per_worker": cfg.cpu_envs_per_worker,
        "cpu_count": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "layout": "one process per core, no per-step synchronisation between processes",
        "evaluation": {**_cpu_run_dict(episodes), "mean_episode_length": episodes.steps / max(episodes.episodes, 1)},
        "rollout": {**_cpu_run_dict(rollout), "ppo_batch": cfg.train.ppo.static.batch_size},
    }


def _ratios(cfg: BenchConfig, training: dict, evaluation: dict, cpu: dict) -> dict:
    cpu_eval_sps = cpu["evaluation"]["env_steps_per_s"]
    # The CPU pays for live steps only: its time for the workload is live world-steps at its measured rate.
    cpu_eval_s = evaluation["live_world_steps"] / cpu_eval_sps
    cpu_eval_full_s = evaluation["full_length_world_steps"] / cpu_eval_sps
    # Ours at full length: every world stepped max_steps at the stepped rate measured.
    full_s = evaluation["full_length_world_steps"] / evaluation["stepped_env_steps_per_s"]
    return {
        "training_over_ceiling": training["ratio_to_ceiling"],
        "ppo_over_ceiling": training["ppo_ratio_to_ceiling"],
        "cpu_evaluation_extrapolated_s": cpu_eval_s,
        "evaluation_speedup_vs_cpu": cpu_eval_s / evaluation["seconds"],
        "cpu_evaluation_full_length_extrapolated_s": cpu_eval_full_s,
        "evaluation_full_length_extrapolated_s": full_s,
        "evaluation_speedup_vs_cpu_if_full_length": cpu_eval_full_s / full_s,
        "cpu_ppo_rollout_extrapolated_s": cfg.train.ppo.static.batch_size / cpu["rollout"]["env_steps_per_s"],
        "rollout_speedup_vs_cpu": training["rollout_env_steps_per_s"] / cpu["rollout"]["env_steps_per_s"],
        "ppo_speedup_vs_cpu_rollout": training["ppo_env_steps_per_s"] / cpu["rollout"]["env_steps_per_s"],
    }


# --- the whole bench -----------------------------------------------------------------------------------------------
def _log(message: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", flush=True)


def run_bench(cfg: BenchConfig, command: str = "", on_part=None) -> dict:
    """Every measurement of ``cfg``; returns the ``bench.json`` document (see ``docs/benchmarks.md``).

    ``on_part(document)``, if given, receives the document so far after each measurement (``complete`` False
    until the end), so a run cut off keeps what it measured."""
    device = jax.devices()[0]
    _log(f"{device.platform} {device.device_kind}, jax {jax.__version__}, env {cfg.env}, quick={cfg.quick}")
    document = {
        "schema": SCHEMA,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command,
        "device": {"platform": device.platform, "kind": device.device_kind, "count": jax.device_count()},
        "jax": jax.__version__,
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "env": cfg.env,
        "quick": cfg.quick,
        "complete": False,
    }

    def part(**entries) -> None:
        document.update(entries)
        if on_part is not None:
            on_part(document)

    trainer = make_train(cfg.train)
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(cfg.train.seed)))

    # 5. The chunk compiles alone, so its compile time is not shared with the parallel compiles below.
    t0 = time.perf_counter()
    chunk = jax.jit(trainer.train_chunk).lower(state).compile()
    compile_s = time.perf_counter() - t0
    _log(f"train_chunk compiled in {compile_s:.1f} s")

    ev = _evaluation(cfg, trainer)
    raw_cases = _raw_cases(cfg, ev.chunk_worlds)
    pieces = _training_programs(trainer, state)
    programs = [throughput_program(c) for c in raw_cases] + list(pieces.values())
    t0 = time.perf_counter()
    compiled = compile_all(programs, workers=max(2, os.cpu_count() or 1))
    _log(f"{len(programs)} other programs compiled in {time.perf_counter() - t0:.1f} s")

    raw = []
    for case, (fn, args, secs) in zip(raw_cases, compiled[: len(raw_cases)], strict=True):
        seconds, _ = median_seconds(fn, args, cfg.repeats)
        raw.append(
            {**dataclasses.asdict(case), "env_steps_per_s": case.batch * case.steps / seconds, "compile_s": secs}
        )
    chunk_s, (_, chunk_metrics) = median_seconds(chunk, (state,), cfg.repeats)
    piece_s, adversary_iterations = {}, 0
    for name, (fn, args, _) in zip(pieces, compiled[len(raw_cases) :], strict=True):
        piece_s[name], out = median_seconds(fn, args, cfg.repeats)
        if name == "phase_one":
            adversary_iterations = int(out.iteration)
    part(raw=raw)
    ceiling = _ceiling(raw, cfg.env, cfg.train.ppo.static.num_envs, per_world_phi=False)
    training = _training_result(
        cfg, trainer, chunk_s, compile_s, jax.device_get(chunk_metrics), piece_s, adversary_iterations, ceiling
    )
    _log(f"training {training['env_steps_per_s']:,.0f} env-steps/s")
    part(training=training)

    first_chunk_s, eval_s, eval_out = _time_evaluation(ev, state.learner)
    eval_ceiling = _ceiling(raw, cfg.env, ev.chunk_worlds, per_world_phi=True)
    evaluation = {
        **_evaluation_result(cfg, ev, eval_s, eval_out, eval_ceiling),
        "first_chunk_with_compile_s": first_chunk_s,
    }
    _log(f"evaluation {evaluation['stepped_env_steps_per_s']:,.0f} stepped env-steps/s")
    part(evaluation=evaluation)

    cpu = _cpu_result(cfg, trainer, state)
    _log(f"cpu rollout {cpu['rollout']['env_steps_per_s']:,.0f} env-steps/s on {cfg.cpu_workers} processes")
    part(cpu=cpu, ratios=_ratios(cfg, training, evaluation, cpu), complete=True)
    return document


class _Row(NamedTuple):
    label: str
    value: float
    unit: str


def format_table(result: dict) -> str:
    """The short text table ``wr2l bench`` prints."""
    t, e, c, r = result["training"], result["evaluation"], result["cpu"], result["ratios"]
    rows = [
        _Row(
            f"raw {x['task']} B={x['batch']}{' per-world φ' if x['per_world_phi'] else ''}",
            x["env_steps_per_s"],
            "env-steps/s",
        )
        for x in result["raw"]
    ]
    rows += [
        _Row(f"training {t['config']['env']} B={t['config']['batch']}", t["env_steps_per_s"], "env-steps/s"),
        _Row("  PPO only (ppo.run)", t["ppo_env_steps_per_s"], "env-steps/s"),
        _Row("  rollout only", t["rollout_env_steps_per_s"], "env-steps/s"),
        _Row("  ratio to raw ceiling", t["ratio_to_ceiling"], "x"),
        *(_Row(f"  fraction {k}", v, "") for k, v in t["fractions"].items()),
        _Row("  compile train_chunk", t["compile_s"], "s"),
        _Row(f"evaluation {e['systems']}x{e['episodes']}x{e['max_steps']}", e["seconds"], "s"),
        _Row("  stepped", e["stepped_env_steps_per_s"], "env-steps/s"),
        _Row("  wasted (ended episodes)", e["wasted_fraction"], ""),
        _Row(f"cpu {c['gym_id']} x{c['workers']} procs, eval", c["evaluation"]["env_steps_per_s"], "env-steps/s"),
        _Row("  rollout", c["rollout"]["env_steps_per_s"], "env-steps/s"),
        _Row("  evaluation workload (extrapolated)", r["cpu_evaluation_extrapolated_s"], "s"),
        _Row("evaluation speed-up vs cpu", r["evaluation_speedup_vs_cpu"], "x"),
        _Row("  if every episode ran max_steps", r["evaluation_speedup_vs_cpu_if_full_length"], "x"),
        _Row("rollout speed-up vs cpu", r["rollout_speedup_vs_cpu"], "x"),
    ]
    width = max(len(row.label) for row in rows)
    head = f"{result['device']['kind']} ({result['device']['platform']}), jax {result['jax']}, {result['date']}"
    return "\n".join([head, *(f"{row.label:<{width}}  {row.value:>14,.3f} {row.unit}" for row in rows)])
