"""What each algorithm does between two Phase II phases, behind one contract.

Every algorithm is an :class:`Algorithm`: a ``worlds(trainer, state, key) -> Worlds`` function that chooses the
systems the PPO worlds train under in the coming outer iteration (and what to report about them), a Phase II
learner other than PPO where it has one, and its label. The trainer (:mod:`wr2l_jax.train.trainer`) does the rest
the same way for all of them: the bucket, the PPO phase, the metrics, the budget. Its name, description and flags
are its row of :mod:`wr2l_jax.algorithm_table`. A new baseline is one new module and one row::

    # my_package/plus10.py
    def my_worlds(trainer, state, key):
        x = 0.1 * jnp.ones_like(state.x)                     # always train at +10 % of every parameter
        return Worlds(model=trainer.model_at(x), x=x, worst_return=jnp.nan, metrics={})

    PLUS10 = Algorithm(my_worlds)

    register(AlgorithmEntry("plus10", "my_package.plus10:PLUS10", "PPO at phi0 * 1.1"))
    make_train(preset("cartpole", "smoke", algo="plus10"))

or, without registering, ``make_train(config, algorithm=Algorithm(...))`` (``config.algo`` then only labels it).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax import algorithm_table
from wr2l_jax.adversary import Survey
from wr2l_jax.baselines import (
    ActionRobustConfig,
    DDPGConfig,
    RARLConfig,
    TrajectoryCVaRConfig,
    TRPOConfig,
    make_action_robust,
    make_ddpg,
    make_rarl,
    make_trajectory_cvar,
    make_trpo,
    ppo_shapes,
    presets,
)
from wr2l_jax.train.randomization import Systems, ball_axes, worst_fraction

if TYPE_CHECKING:
    from wr2l_jax.train.trainer import Trainer, TrainerState


class Worlds(NamedTuple):
    """An outer iteration's choice of systems.

    Attributes:
      model: what the PPO worlds run under in this outer iteration: a model (one system for every world), or a
        :class:`~wr2l_jax.train.randomization.Systems` for algorithms whose worlds draw a system per episode.
      x: ``[d]`` the system reported as the worst case (normalised; carried to the next outer iteration).
      worst_return: ``[]`` the return the algorithm measured there (NaN where it measured none).
      metrics: extra ``[]`` metrics of this outer iteration (``adversary_env_steps``: env steps it simulated
        beside PPO's; ``wasserstein_measured``: W at ``x``, which the trainer measures itself where it is absent).
    """

    model: Any
    x: jax.Array
    worst_return: jax.Array
    metrics: dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """What an algorithm does; its name, description and flags are its row of :mod:`wr2l_jax.algorithm_table`.

    Attributes:
      worlds: ``(trainer, state, key) -> Worlds``, traced inside the outer iteration.
      per_episode_systems: the PPO worlds draw their system at every episode start and keep it to its end
        (:class:`~wr2l_jax.train.randomization.RandomizedTask`); ``worlds`` then returns a ``Systems``.
      uses_ball: estimate H0 and the Wasserstein ball at init (Phase I needs them).
      uses_probes: hold the ball's probe set to the measured W at init (``TrainerState.probes``), for an algorithm
        that reports the return on it (WR²L's ``return_probes_min``); the others skip that bucket simulation.
      learner: ``(TrainConfig.learner, task) -> learner`` for a Phase II learner other than PPO (the PPO contract:
        ``init``, ``run``, ``act_fn``, ``evaluate``, ``task``, ``config``); None trains PPO from
        ``TrainConfig.ppo``.
      learner_config: the type ``TrainConfig.learner`` must have with ``learner`` (None otherwise).
      default: ``task name -> learner config``, its per-task default (with ``learner``).
      on_ppo_shapes: ``(learner config, PPOConfig, budget) -> learner config`` for a learner built on PPO's
        networks and rollouts: the config on PPO's shapes and hyper-parameters, keeping only its own settings,
        with one iteration spending about ``budget`` env steps where its batch is its own (None: as it is).
      detail: ``TrainConfig -> str``, the setting that tells its runs apart in labels (``ε=0.01``); None: none.
    """

    worlds: Callable[[Trainer, TrainerState, jax.Array], Worlds]
    per_episode_systems: bool = False
    uses_ball: bool = False
    uses_probes: bool = False
    learner: Callable[[Any, Any], Any] | None = None
    learner_config: type | None = None
    default: Callable[[str], Any] | None = None
    on_ppo_shapes: Callable[[Any, Any, int], Any] | None = None
    detail: Callable[[Any], str] | None = None


def wr2l_survey(trainer: Trainer, state: TrainerState) -> Survey:
    """What WR²L's Phase I plays in its first batch beside its own points: the deterministic policy at φ0 (the
    ``return_nominal`` metric, with the trainer's key for it), then the sampled policy at the ball's probe set
    (``state.probes``), so neither has a rollout of its own in the program."""
    probes = state.probes.shape[0]
    return Survey(
        points=jnp.concatenate([jnp.zeros_like(state.x)[None], state.probes]),
        keys=jnp.stack([trainer.iteration_keys(state).nominal] * (probes + 1)),
        deterministic=jnp.arange(probes + 1) == 0,
    )


def _wr2l(trainer: Trainer, state: TrainerState, key: jax.Array) -> Worlds:
    adversary = trainer.phase_one(state, key, wr2l_survey(trainer, state))
    on_probes = adversary.survey[1:]
    metrics = {
        "return_nominal": adversary.survey[0],
        "return_probes_min": jnp.min(on_probes),
        "probes_argmin": jnp.argmin(on_probes).astype(jnp.int32),
        "wasserstein_measured": adversary.measured,
        "adversary_grad_norm": adversary.grad_norm,
        "adversary_step": adversary.step_size,
        "adversary_env_steps": adversary.evaluations * trainer.adversary_steps_per_evaluation,
    }
    return Worlds(model=trainer.model_at(adversary.x), x=adversary.x, worst_return=adversary.objective, metrics=metrics)


def _at_reference() -> dict[str, jax.Array]:
    # The algorithms below never move x from the reference, where W is 0 by definition: nothing to simulate.
    return {"wasserstein_measured": jnp.zeros(())}


def _nominal(trainer: Trainer, state: TrainerState, key: jax.Array) -> Worlds:
    return Worlds(model=trainer.nominal_model, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference())


def _domain_randomization(trainer: Trainer, state: TrainerState, key: jax.Array) -> Worlds:
    return Worlds(
        model=trainer.ppo.task.base_model, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference()
    )


def _ball_randomization(trainer: Trainer, state: TrainerState, key: jax.Array) -> Worlds:
    base = trainer.ppo.task.base_model
    systems = base.replace(axes=ball_axes(state.ball.hessian, state.epsilon))
    return Worlds(model=systems, x=state.x, worst_return=jnp.asarray(jnp.nan), metrics=_at_reference())


def _epopt(trainer: Trainer, state: TrainerState, key: jax.Array) -> Worlds:
    r = trainer.config.randomization
    k_draw, k_score = jax.random.split(key)
    candidates = trainer.ppo.task.draw_many(k_draw, r.candidates)
    scores = jax.vmap(trainer.objective(state.ppo), in_axes=(0, None))(candidates, k_score)
    worst = worst_fraction(scores, r.fraction)
    metrics = {
        **_at_reference(),
        "epopt_cvar": jnp.mean(scores[worst]),
        # The scoring episodes are simulation beside PPO's, counted where the adversary's are.
        "adversary_env_steps": jnp.asarray(r.candidates * trainer.eval_env_steps, jnp.int32),
    }
    return Worlds(
        model=Systems(base=trainer.task.base_model, pool=candidates[worst]),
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


WR2L = Algorithm(_wr2l, uses_ball=True, uses_probes=True, detail=_wr2l_detail)
PPO_AT_PHI0 = Algorithm(_nominal)
DOMAIN_RANDOMIZATION = Algorithm(_domain_randomization, per_episode_systems=True, detail=_randomized)
DR_OVER_BALL = Algorithm(
    _ball_randomization, per_episode_systems=True, uses_ball=True, detail=lambda c: f"ε={c.wr2l.epsilon:g}"
)
EPOPT = Algorithm(
    _epopt, per_episode_systems=True, detail=lambda c: f"{_randomized(c)} worst {c.randomization.fraction:g}"
)
EPOPT_TRAJECTORY = Algorithm(
    _domain_randomization,
    per_episode_systems=True,
    learner=make_trajectory_cvar,
    learner_config=TrajectoryCVaRConfig,
    default=presets.trajectory_cvar,
    on_ppo_shapes=ppo_shapes.whole_episodes,
    detail=lambda c: f"{_randomized(c)} worst {c.learner.fraction:g}",
)
TRPO = Algorithm(
    _nominal, learner=make_trpo, learner_config=TRPOConfig, default=presets.trpo, on_ppo_shapes=ppo_shapes.trpo
)
RARL = Algorithm(
    _nominal,
    learner=make_rarl,
    learner_config=RARLConfig,
    default=presets.rarl,
    on_ppo_shapes=ppo_shapes.same_shapes,
    detail=lambda c: f"F={c.learner.adv_force:g}",
)
DDPG = Algorithm(_nominal, learner=make_ddpg, learner_config=DDPGConfig, default=presets.ddpg)
_ALPHA = dict(detail=lambda c: f"α={float(c.learner.hyper.alpha):g}")
PR_MDP = Algorithm(
    _nominal, learner=make_action_robust, learner_config=ActionRobustConfig, default=presets.pr_mdp, **_ALPHA
)
NR_MDP = Algorithm(
    _nominal, learner=make_action_robust, learner_config=ActionRobustConfig, default=presets.nr_mdp, **_ALPHA
)


def get(name: str) -> Algorithm:
    """The ``Algorithm`` of the row called ``name`` (imported on first use); a ``ValueError`` naming the known
    ones for an unknown name."""
    module, _, attr = algorithm_table.get(name).ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def learner_configs() -> dict[str, type]:
    """The learner config types of every registered algorithm by class name (what a run's ``config.json``
    names)."""
    types = (get(name).learner_config for name in algorithm_table.ENTRIES)
    return {t.__name__: t for t in types if t is not None}
