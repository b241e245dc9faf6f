"""What each algorithm does between two Phase II phases, behind one contract.

Every algorithm is an :class:`Algorithm`: a ``worlds(context, state, key) -> Worlds`` function that chooses the
systems the learner's worlds train under in the coming outer iteration (and what to report about them), a Phase II
learner other than PPO where it has one, and its label. ``context`` (:class:`Context`) is what of the run it may
read; the trainer (:mod:`wr2l_jax.train.trainer`) does the rest the same way for all of them: the bucket, the
learner's phase, the metrics, the budget. Its name, description and flags are its row of
:mod:`wr2l_jax.algorithm_table`. A new baseline is one new module and one row::

    # my_package/plus10.py
    def my_worlds(context, state, key):
        x = 0.1 * jnp.ones_like(state.x)                     # always train at +10 % of every parameter
        return Worlds(model=context.model_at(x), x=x, worst_return=jnp.nan, metrics={})

    PLUS10 = Algorithm(my_worlds)

    register(AlgorithmEntry("plus10", "my_package.plus10:PLUS10", "PPO at phi0 * 1.1"))
    make_train(preset("cartpole", "smoke", algo="plus10"))

or, without registering, ``make_train(config, algorithm=Algorithm(...))`` (``config.algo`` then only labels it).

This module imports the learners' configurations and presets, not the learners: a :class:`TrainConfig` is built
and checked without them, and :func:`lazy_learner` imports one when a trainer is made.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax import algorithm_table
from wr2l_jax.adversary import AdversaryState, Objective, Survey
from wr2l_jax.baselines import ppo_shapes, presets
from wr2l_jax.baselines.config import (
    ActionRobustConfig,
    DDPGConfig,
    RARLConfig,
    TrajectoryCVaRConfig,
    TRPOConfig,
)
from wr2l_jax.baselines.cvar import worst_fraction
from wr2l_jax.envs.base import Task
from wr2l_jax.learner import Learner
from wr2l_jax.train.randomization import Systems, ball_axes
from wr2l_jax.train.state import TrainerState, iteration_keys

if TYPE_CHECKING:
    from wr2l_jax.train.config import TrainConfig


class Context(NamedTuple):
    """What an algorithm's ``worlds`` may use of the run (built by the trainer; nothing of it is traced state).

    Attributes:
      config: the run's configuration.
      task: the reference task (``task.base_model``: the model every φ is written into).
      learner_task: the task the learner's worlds run: ``task``, or for ``per_episode_systems`` a
        :class:`~wr2l_jax.train.randomization.RandomizedTask` (``base_model``, ``draw_many``).
      nominal_model: the model at φ0.
      model_at: ``x [d] -> model`` at normalised parameters ``x``.
      objective: ``learner state -> J(x [d], key, deterministic=False) -> []``, the policy's mean return at ``x``
        over ``WR2LConfig.episodes`` fixed-length episodes.
      phase_one: ``(state, key, survey) -> AdversaryState``: Phase I with the policy of ``state`` fixed.
      adversary_lanes: lanes of one of Phase I's batched J evaluations (its points × ``WR2LConfig.episodes``).
      eval_env_steps: env steps of one J evaluation (one point).
    """

    config: TrainConfig
    task: Task
    learner_task: Any
    nominal_model: Any
    model_at: Callable[[jax.Array], Any]
    objective: Callable[[Any], Objective]
    phase_one: Callable[[TrainerState, jax.Array, Survey | None], AdversaryState]
    adversary_lanes: int
    eval_env_steps: int


class Worlds(NamedTuple):
    """An outer iteration's choice of systems.

    Attributes:
      model: what the PPO worlds run under in this outer iteration: a model (one system for every world), or a
        :class:`~wr2l_jax.train.randomization.Systems` for algorithms whose worlds draw a system per episode.
      x: ``[d]`` the system reported as the worst case (normalised; carried to the next outer iteration).
      worst_return: ``[]`` the return the algorithm measured there (NaN where it measured none).
      metrics: extra ``[]`` metrics of this outer iteration (``adversary_env_steps``: env steps it simulated
        beside PPO's; ``evaluation_env_steps``: of those, the return at φ0's, where it is played among them
        (else it is a rollout of ``Trainer.eval_env_steps``); ``wasserstein_measured``: W at ``x``, which the
        trainer measures itself where it is absent).
    """

    model: Any
    x: jax.Array
    worst_return: jax.Array
    metrics: dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """What an algorithm does; its name, description and flags are its row of :mod:`wr2l_jax.algorithm_table`.

    Attributes:
      worlds: ``(context, state, key) -> Worlds``, traced inside the outer iteration.
      per_episode_systems: the PPO worlds draw their system at every episode start and keep it to its end
        (:class:`~wr2l_jax.train.randomization.RandomizedTask`); ``worlds`` then returns a ``Systems``.
      uses_ball: estimate H0 and the Wasserstein ball at init (Phase I needs them).
      uses_bucket: collect the (s, a) bucket at init, which W is measured on: needed with ``uses_ball`` and where
        ``worlds`` leaves ``wasserstein_measured`` to the trainer; False for an algorithm that reports it itself
        (the built-ins without a ball, which stay at the reference: their runs then simulate and compile no
        bucket).
      uses_probes: hold the ball's probe set to the measured W at init (``TrainerState.probes``), for an algorithm
        that reports the return on it (WR²L's ``return_probes_min``); the others skip that bucket simulation.
      learner: ``(TrainConfig.learner, task) -> Learner`` (:class:`wr2l_jax.learner.Learner`) for a Phase II
        learner other than PPO; None trains PPO from ``TrainConfig.ppo``.
      learner_config: the type ``TrainConfig.learner`` must have with ``learner`` (None otherwise).
      default: ``task name -> learner config``, its per-task default (with ``learner``).
      on_ppo_shapes: ``(learner config, PPOConfig, budget) -> learner config`` for a learner built on PPO's
        networks and rollouts: the config on PPO's shapes and hyper-parameters, keeping only its own settings,
        with one iteration spending about ``budget`` env steps where its batch is its own (None: as it is).
      detail: ``TrainConfig -> str``, the setting that tells its runs apart in labels (``ε=0.01``); None: none.
    """

    worlds: Callable[[Context, TrainerState, jax.Array], Worlds]
    per_episode_systems: bool = False
    uses_ball: bool = False
    uses_bucket: bool = True
    uses_probes: bool = False
    learner: Callable[[Any, Task], Learner] | None = None
    learner_config: type | None = None
    default: Callable[[str], Any] | None = None
    on_ppo_shapes: Callable[[Any, Any, int], Any] | None = None
    detail: Callable[[Any], str] | None = None

    def __post_init__(self):
        if self.uses_ball and not self.uses_bucket:
            raise ValueError("uses_bucket = False with uses_ball = True; allowed: a ball is estimated on the bucket")


def wr2l_survey(context: Context, state: TrainerState) -> Survey:
    """What WR²L's Phase I plays in its batches beside its own points: the deterministic policy at φ0 (the
    ``return_nominal`` metric, with the outer iteration's key for it), then the sampled policy at the ball's probe set
    (``state.probes``), so neither has a rollout of its own in the program."""
    probes = state.probes.shape[0]
    return Survey(
        points=jnp.concatenate([jnp.zeros_like(state.x)[None], state.probes]),
        keys=jnp.stack([iteration_keys(state).nominal] * (probes + 1)),
        deterministic=jnp.arange(probes + 1) == 0,
    )


def _wr2l(context: Context, state: TrainerState, key: jax.Array) -> Worlds:
    adversary = context.phase_one(state, key, wr2l_survey(context, state))
    on_probes = adversary.survey[1:]
    metrics = {
        "return_nominal": adversary.survey[0],
        "return_probes_min": jnp.min(on_probes),
        "probes_argmin": jnp.argmin(on_probes).astype(jnp.int32),
        "wasserstein_measured": adversary.measured,
        "adversary_grad_norm": adversary.grad_norm,
        "adversary_step": adversary.step_size,
        "adversary_env_steps": adversary.lane_steps * context.adversary_lanes,
        # The return at φ0 is the survey's first lanes: its episodes are stepped as long as the pass carrying them.
        "evaluation_env_steps": adversary.first_lane_steps * context.config.wr2l.episodes,
    }
    return Worlds(model=context.model_at(adversary.x), x=adversary.x, worst_return=adversary.objective, metrics=metrics)


def _at_reference() -> dict[str, jax.Array]:
    # The algorithms below never move x from the reference, where W is 0 by definition: nothing to simulate.
    return {"wasserstein_measured": jnp.zeros(())}


def _nominal(context: Context, state: TrainerState, key: jax.Array) -> Worlds:
    return Worlds(model=context.nominal_model, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference())


def _domain_randomization(context: Context, state: TrainerState, key: jax.Array) -> Worlds:
    return Worlds(
        model=context.learner_task.base_model, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference()
    )


def _ball_randomization(context: Context, state: TrainerState, key: jax.Array) -> Worlds:
    base = context.learner_task.base_model
    systems = base.replace(axes=ball_axes(state.ball.hessian, state.epsilon))
    return Worlds(model=systems, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference())


def _epopt(context: Context, state: TrainerState, key: jax.Array) -> Worlds:
    r = context.config.randomization
    k_draw, k_score = jax.random.split(key)
    candidates = context.learner_task.draw_many(k_draw, r.candidates)
    scores = jax.vmap(context.objective(state.learner), in_axes=(0, None))(candidates, k_score)
    worst = worst_fraction(scores, r.fraction)
    metrics = {
        **_at_reference(),
        "epopt_cvar": jnp.mean(scores[worst]),
        # The scoring episodes are simulation beside PPO's, counted where the adversary's are.
        "adversary_env_steps": jnp.asarray(r.candidates * context.eval_env_steps, jnp.int32),
    }
    return Worlds(
        model=Systems(base=context.task.base_model, pool=candidates[worst]),
        x=state.x,
        worst_return=jnp.min(scores),
        metrics=metrics,
    )


def _randomized(config) -> str:
    return f"±{config.randomization.half_width:g}"


def _wr2l_detail(config) -> str:
    """``ε=0.4``, and Phase I's mode where it is not the default: ``starts=6`` (multi-start), ``from φ0``."""
    words = [f"ε={config.wr2l.epsilon:g}"]
    words += [f"starts={config.wr2l.starts}"] if config.wr2l.starts else []
    words += ["from φ0"] if config.wr2l.start == "phi0" else []
    return " ".join(words)


def lazy_learner(ref: str) -> Callable[[Any, Task], Learner]:
    """``(learner config, task) -> learner`` of the factory ``"module:function"``, imported at its first call."""
    return lambda config, task: algorithm_table.resolve(ref)(config, task)


WR2L = Algorithm(_wr2l, uses_ball=True, uses_probes=True, detail=_wr2l_detail)
PPO_AT_PHI0 = Algorithm(_nominal, uses_bucket=False)
DOMAIN_RANDOMIZATION = Algorithm(_domain_randomization, per_episode_systems=True, uses_bucket=False, detail=_randomized)
DR_OVER_BALL = Algorithm(
    _ball_randomization, per_episode_systems=True, uses_ball=True, detail=lambda c: f"ε={c.wr2l.epsilon:g}"
)
EPOPT = Algorithm(
    _epopt,
    per_episode_systems=True,
    uses_bucket=False,
    detail=lambda c: f"{_randomized(c)} worst {c.randomization.fraction:g}",
)
EPOPT_TRAJECTORY = Algorithm(
    _domain_randomization,
    per_episode_systems=True,
    uses_bucket=False,
    learner=lazy_learner("wr2l_jax.baselines.epopt:make_trajectory_cvar"),
    learner_config=TrajectoryCVaRConfig,
    default=presets.trajectory_cvar,
    on_ppo_shapes=ppo_shapes.whole_episodes,
    detail=lambda c: f"{_randomized(c)} worst {c.learner.fraction:g}",
)
TRPO = Algorithm(
    _nominal,
    uses_bucket=False,
    learner=lazy_learner("wr2l_jax.baselines.trpo:make_trpo"),
    learner_config=TRPOConfig,
    default=presets.trpo,
    on_ppo_shapes=ppo_shapes.trpo,
)
RARL = Algorithm(
    _nominal,
    uses_bucket=False,
    learner=lazy_learner("wr2l_jax.baselines.rarl:make_rarl"),
    learner_config=RARLConfig,
    default=presets.rarl,
    on_ppo_shapes=ppo_shapes.same_shapes,
    detail=lambda c: f"F={c.learner.adv_force:g}",
)
DDPG = Algorithm(
    _nominal,
    uses_bucket=False,
    learner=lazy_learner("wr2l_jax.baselines.ddpg:make_ddpg"),
    learner_config=DDPGConfig,
    default=presets.ddpg,
)
_ALPHA = dict(
    uses_bucket=False,
    learner=lazy_learner("wr2l_jax.baselines.action_robust:make_action_robust"),
    learner_config=ActionRobustConfig,
    detail=lambda c: f"α={float(c.learner.hyper.alpha):g}",
)
PR_MDP = Algorithm(_nominal, default=presets.pr_mdp, **_ALPHA)
NR_MDP = Algorithm(_nominal, default=presets.nr_mdp, **_ALPHA)
