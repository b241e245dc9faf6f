"""A trained policy read back from a run directory of ``wr2l train`` (config.json + latest checkpoint).

Runs whose PPO architecture matches share one :class:`~wr2l_jax.evaluation.core.Evaluator`: the policy is
``(act, params)`` with the restored learner state as ``params``, so seeds and algorithms compile once.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
from jax.sharding import Mesh

from wr2l_jax import algorithm_table
from wr2l_jax.envs.base import Task
from wr2l_jax.evaluation.core import EvalResult, Evaluator, summarize
from wr2l_jax.evaluation.systems import TestSystems
from wr2l_jax.learner import Learner
from wr2l_jax.train.config import TrainConfig
from wr2l_jax.train.run import restore_checkpoint
from wr2l_jax.train.trainer import make_train


@dataclasses.dataclass(frozen=True)
class LoadedRun:
    """One run: its config, task, learner (networks), restored learner state and a label for plots (``algo ε seed``).

    ``task`` is the plain task test systems are written into; ``learner.task`` may be the training-time wrapper that
    draws a system per episode (DR, EPOpt)."""

    path: str
    config: TrainConfig
    task: Task
    learner: Learner
    state: Any
    label: str

    @property
    def phi0(self) -> dict[str, float]:
        """The run's reference overrides (unnamed parameters of a test system take these values)."""
        return dict(self.config.phi0)

    def policy_fn(self):
        """Deterministic ``(obs [obs_size], key) -> action``: the mode of the policy."""
        return self.learner.act_fn(self.state, deterministic=True)


def deterministic_act(learner: Learner):
    """``(learner_state, obs, key) -> action``: the policy's mode, with the state as an argument (see module doc)."""
    return lambda state, obs, key: learner.act_fn(state, deterministic=True)(obs, key)


def algo_label(config: TrainConfig) -> str:
    """The algorithm with the setting that tells its runs apart (``wr2l ε=0.01``, ``dr ±0.5``, ...)."""
    return f"{config.algo}{algo_detail(config, ' ')}"


def algo_detail(config: TrainConfig, sep: str) -> str:
    """The setting that tells runs of one algorithm apart (its ``Algorithm.detail``), e.g. ``ε=0.01`` (WR²L),
    ``±0.5`` (DR), ``α=0.1`` (PR-/NR-MDP), ``F=5`` (RARL); ``sep`` joins it to the name; empty for the others."""
    detail = algorithm_table.load(config.algo).detail
    return "" if detail is None else sep + detail(config)


def run_label(config: TrainConfig) -> str:
    return f"{algo_label(config)} seed {config.seed}"


def load_run(path: str) -> LoadedRun:
    """Read ``config.json`` and restore the latest checkpoint's learner state from the run directory ``path``."""
    config_path = os.path.join(path, "config.json")
    if not os.path.exists(config_path):
        raise ValueError(f"{path} is not a run directory: no config.json (make one with `wr2l train --out DIR`)")
    with open(config_path) as f:
        config = TrainConfig.from_json(json.load(f))
    trainer = make_train(config)
    # An abstract template (shapes only): building a real TrainerState would estimate H0 for nothing.
    template = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    state: Any = restore_checkpoint(path, template)
    return LoadedRun(
        path=path,
        config=config,
        task=trainer.task,
        learner=trainer.learner,
        state=state.learner,
        label=run_label(config),
    )


class RunEvaluation(NamedTuple):
    """One run's returns on its test systems; ``meta`` is ``{run, label, algo, seed, epsilon, phi0}``."""

    meta: dict[str, Any]
    systems: TestSystems
    result: EvalResult

    def to_json(self) -> dict[str, Any]:
        mean, std, length = self.result.mean, self.result.std, self.result.lengths.mean(axis=1)
        rows = [
            {
                "params": self.systems.params(i),
                "mean": float(mean[i]),
                "std": float(std[i]),
                "mean_length": float(length[i]),
            }
            for i in range(len(self.systems))
        ]
        return {
            **self.meta,
            "systems": rows,
            "summary": summarize(self.result),
            "stepped_world_steps": self.result.stepped_world_steps,
        }


def config_meta(path: str, c: TrainConfig) -> dict[str, Any]:
    """``{run, label, algo, seed, epsilon, params, phi0}`` of the run in ``path`` with config ``c``."""
    return {
        "run": os.path.abspath(path),
        "label": run_label(c),
        "algo": c.algo,
        "seed": c.seed,
        "epsilon": c.wr2l.epsilon if algorithm_table.load(c.algo).uses_ball else None,
        "params": c.params if isinstance(c.params, str) else list(c.params),
        "phi0": dict(c.phi0),
    }


def run_meta(run: LoadedRun) -> dict[str, Any]:
    return config_meta(run.path, run.config)


def evaluate_runs(
    runs: Sequence[LoadedRun],
    build: Callable[[Any, dict[str, float]], TestSystems],
    key: jax.Array,
    *,
    episodes: int,
    max_steps: int,
    chunk_size: int | None = None,
    progress: bool = False,
    mesh: Mesh | None = None,
    on_result: Callable[[int, RunEvaluation], None] | None = None,
) -> list[RunEvaluation]:
    """Each run on ``build(task, run.phi0)``, all with ``key``; runs of one env, solver profile and network shape
    (and so the same systems' parameterisation) share one compiled :class:`Evaluator`, whose chunks of systems
    are split over ``mesh``. ``on_result(i, evaluation)`` is called as soon as ``runs[i]`` is done, so a caller
    can keep each result before the next run starts (a job cut part-way keeps what it finished)."""
    envs = sorted({r.config.env for r in runs})
    if len(envs) > 1:
        raise ValueError(f"runs of different tasks {envs} cannot be evaluated together; allowed: runs of one task")
    evaluators: dict[tuple, Evaluator] = {}
    out = []
    for i, run in enumerate(runs):
        systems = build(run.task, run.phi0)
        cache_key = (
            run.config.profile,
            type(run.learner).__name__,
            run.learner.config.static,
            systems.parameterization.names,
        )
        if cache_key not in evaluators:
            evaluators[cache_key] = Evaluator(
                run.task, systems.parameterization, deterministic_act(run.learner), episodes, max_steps, mesh
            )
        result = evaluators[cache_key](
            run.state, systems.phis, systems.reference, key, chunk_size=chunk_size, progress=progress, desc=run.label
        )
        out.append(RunEvaluation(run_meta(run), systems, result))
        if on_result is not None:
            on_result(i, out[-1])
    return out
