"""What a run simulates, by purpose, and what "the same budget" counts.

Every outer iteration simulates env steps for up to four purposes:

- ``learning``: Phase II, the learner's rollouts (``state.learner.env_steps``; RARL's counts both agents', EPOpt's
  trajectory variant every step of its whole-episode rollouts, of which it ranks only the first episodes:
  ``learning_used``, a part of ``learning``).
- ``phase_one``: WR²L's adversary, its batched return evaluations (``adversary_env_steps``: two passes per
  iteration, each for as long as its longest episode, and a survey pass with the probe set before them unless the
  survey rides the first line search's free lanes), less the lanes that play the return at φ0
  (``evaluation_env_steps``).
- ``scoring``: EPOpt's episodes that score the candidate systems (``adversary_env_steps``).
- ``evaluation``: the return-at-φ0 metric of every outer iteration (``Trainer.eval_env_steps`` in a rollout of its
  own; WR²L plays it as lanes of Phase I's batch that carries the survey, ``evaluation_env_steps``).

plus ``bucket``, the (s, a) pairs collected once at φ0 (none where ``Algorithm.uses_bucket`` is off). An algorithm
registered beside these (:func:`wr2l_jax.train.algorithms.register`) that reports ``adversary_env_steps`` has them
counted as ``choosing`` (and not charged by a budget mode, which cannot know them before the run). Not counted: the
simulation behind H0's estimate and the measured-W probes of Phase I's line search (successors of the bucket
pairs, one step each), nor what is measured once after training (:mod:`wr2l_jax.train.ball_check`: the held-out
bucket, the measured reach), which informs no training.

Budget modes (``TrainConfig.budget``): under ``learning`` every algorithm gets the same Phase II steps and the
rest is extra; under ``total`` the steps an algorithm spends choosing its systems (Phase I, EPOpt's scoring, at
their most per outer iteration; the return at φ0 is every algorithm's and is not charged) are charged to the
same total: :func:`charge_budget` takes as many learner iterations off each outer iteration as those steps fill
(whole iterations, rounded up), so ``learning + charged <= the learning budget``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from wr2l_jax.adversary import survey_passes
from wr2l_jax.train.config import TrainConfig
from wr2l_jax.train.trainer import Trainer, make_train

# Algorithms whose Phase I batches hold the return at φ0 as one lane (no rollout of its own): its steps are in
# adversary_env_steps and count as evaluation.
NOMINAL_IN_PHASE_ONE = frozenset({"wr2l"})


def _phase_one_most(t: Trainer) -> int:
    """WR²L's Phase I at its most: the survey's passes of its own (the return at φ0 and the 2d + 1 probes, as
    ``algorithms._wr2l`` lays them out, with ``starts``; none where the survey rides the first line search), then
    two passes per iteration, less the φ0 lane."""
    cfg = t.config.wr2l
    survey = survey_passes(2 * t.parameterization.size + 2, cfg)
    return (survey + 2 * cfg.adversary_iterations) * t.adversary_steps_per_evaluation - t.eval_env_steps


# The algorithms that simulate to choose their systems: the purpose those steps count under, and how many one
# outer iteration simulates at most (static: a budget mode charges them before the run).
CHARGED: dict[str, tuple[str, Callable[[Trainer], int]]] = {
    "wr2l": ("phase_one", _phase_one_most),
    "epopt": ("scoring", lambda t: t.config.randomization.candidates * t.eval_env_steps),
}


def charged_steps_per_outer(trainer: Trainer) -> int:
    """Env steps one outer iteration of ``trainer`` spends choosing its systems, at most (0 for the algorithms
    that simulate nothing to choose them)."""
    entry = CHARGED.get(trainer.config.algo)
    return 0 if entry is None else entry[1](trainer)


def outer_steps(trainer: Trainer, adversary_env_steps: int) -> int:
    """Env steps one outer iteration simulates beside the learner's: ``adversary_env_steps`` (its metric) and the
    return at φ0 where that is a rollout of its own."""
    own = 0 if trainer.config.algo in NOMINAL_IN_PHASE_ONE else trainer.eval_env_steps
    return int(adversary_env_steps) + own


def charge_budget(config: TrainConfig, mode: str) -> TrainConfig:
    """``config`` (a ``learning`` budget) under budget ``mode``: for ``total``, each outer iteration loses the
    fewest whole learner iterations whose steps cover :func:`charged_steps_per_outer`; a baseline learner's
    ``num_iterations`` follows. A ValueError where nothing would be left to learn with."""
    if config.budget != "learning":
        raise ValueError(f"budget = {config.budget!r} is already charged; allowed: a config with budget 'learning'")
    if mode == "learning":
        return config
    charged = charged_steps_per_outer(make_train(config))
    per_iteration = (config.ppo if config.learner is None else config.learner).steps_per_iteration
    kept = config.ppo_iterations - math.ceil(charged / per_iteration)
    if kept < 1:
        raise ValueError(
            f"{config.algo} spends {charged:,} env steps per outer iteration choosing its systems, the whole "
            f"learning budget of {config.env_steps_per_outer:,}; allowed: a larger ppo_iterations or fewer "
            f"Phase I / scoring steps"
        )
    learner = config.learner
    if learner is not None:
        static = dataclasses.replace(learner.static, num_iterations=kept * config.outer_iterations)
        learner = dataclasses.replace(learner, static=static)
    return dataclasses.replace(config, budget=mode, ppo_iterations=kept, learner=learner)


def apply_budget(config: TrainConfig) -> TrainConfig:
    """``config`` charged as its own ``budget`` field says (a ``--set budget=total`` on a preset), ready to train."""
    if config.budget == "learning":
        return config
    return charge_budget(dataclasses.replace(config, budget="learning"), config.budget)


def simulated_steps(
    trainer: Trainer, learning: int, outer: int, adversary: int, used: int | None = None, evaluation: int | None = None
) -> dict[str, int]:
    """``{purpose: env steps}`` of a run (module doc) after ``outer`` outer iterations, with their ``total``:
    ``learning`` the learner's steps, ``adversary`` the sum of ``adversary_env_steps`` over those iterations,
    ``used`` the steps EPOpt's trajectory variant ranked (None for the others), ``evaluation`` the sum of
    ``evaluation_env_steps`` where the algorithm reports it (None: ``outer`` rollouts of ``eval_env_steps``)."""
    config = trainer.config
    evaluation = int(outer) * trainer.eval_env_steps if evaluation is None else int(evaluation)
    choosing = int(adversary) - (evaluation if config.algo in NOMINAL_IN_PHASE_ONE else 0)
    steps = {"learning": int(learning)}
    if config.algo in CHARGED or choosing:
        steps[CHARGED.get(config.algo, ("choosing",))[0]] = choosing
    steps["evaluation"] = evaluation
    steps["bucket"] = trainer.bucket_pairs
    total = sum(steps.values())
    if used is not None:
        steps["learning_used"] = int(used)
    return {**steps, "total": total}


def final_steps(trainer: Trainer, state: Any, rows: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """:func:`simulated_steps` of a run's final TrainerState ``state`` and its metric rows (one per outer
    iteration done)."""
    adversary = sum(r.get("adversary_env_steps", 0) for r in rows)
    used = getattr(state.learner, "used_steps", None)  # only EPOpt's trajectory variant counts them
    return simulated_steps(
        trainer,
        state.learner.env_steps,
        state.outer,
        adversary,
        None if used is None else int(used),
        reported_evaluation(rows),
    )


def reported_evaluation(rows: Sequence[Mapping[str, Any]]) -> int | None:
    """The sum of the rows' ``evaluation_env_steps`` (None where the algorithm reports none)."""
    reported = [r["evaluation_env_steps"] for r in rows if "evaluation_env_steps" in r]
    return sum(reported) if reported else None


def budget_summary(trainer: Trainer) -> dict[str, Any]:
    """What the run's budget counts: its ``mode``, the learner's steps per outer iteration and the steps
    :func:`charge_budget` charges (or would charge, under ``learning``) per outer iteration."""
    return {
        "mode": trainer.config.budget,
        "learning_per_outer": trainer.config.env_steps_per_outer,
        "charged_per_outer": charged_steps_per_outer(trainer),
    }
