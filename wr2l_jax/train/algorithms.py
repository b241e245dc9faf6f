"""The table of algorithms: what each one does between two PPO phases, behind one contract.

Every algorithm is an :class:`Algorithm`: a ``worlds(trainer, state, key) -> Worlds`` function that chooses the
systems the PPO worlds train under in the coming outer iteration (and what to report about them), plus two flags.
The trainer (:mod:`wr2l_jax.train.trainer`) does the rest the same way for all of them: the bucket, the PPO
phase, the metrics, the budget. A new baseline is one new entry::

    def my_worlds(trainer, state, key):
        x = 0.1 * jnp.ones_like(state.x)                     # always train at +10 % of every parameter
        return Worlds(model=trainer.model_at(x), x=x, worst_return=jnp.nan, metrics={})

    register(Algorithm("plus10", my_worlds, description="PPO at phi0 * 1.1"))
    make_train(preset("cartpole", "smoke", algo="plus10"))

or, without registering, ``make_train(config, algorithm=Algorithm(...))`` (``config.algo`` then only labels it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp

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
)
from wr2l_jax.train.randomization import Systems, worst_fraction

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
    """One row of the table.

    Attributes:
      name: what ``TrainConfig.algo`` calls it.
      worlds: ``(trainer, state, key) -> Worlds``, traced inside the outer iteration.
      per_episode_systems: the PPO worlds draw their system at every episode start and keep it to its end
        (:class:`~wr2l_jax.train.randomization.RandomizedTask`); ``worlds`` then returns a ``Systems``.
      uses_ball: estimate H0 and the Wasserstein ball at init (Phase I needs them).
      description: one line for ``--help`` and the docs.
      learner: ``(TrainConfig.learner, task) -> learner`` for a Phase II learner other than PPO (the PPO contract:
        ``init``, ``run``, ``act_fn``, ``evaluate``, ``task``, ``config``); None trains PPO from
        ``TrainConfig.ppo``.
      learner_config: the type ``TrainConfig.learner`` must have with ``learner`` (None otherwise).
    """

    name: str
    worlds: Callable[[Trainer, TrainerState, jax.Array], Worlds]
    per_episode_systems: bool = False
    uses_ball: bool = False
    description: str = ""
    learner: Callable[[Any, Any], Any] | None = None
    learner_config: type | None = None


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


ALGORITHMS: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    """Add ``algorithm`` to the table (``TrainConfig(algo=algorithm.name)`` then accepts it); returns it."""
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


for _entry in (
    Algorithm(
        "wr2l",
        _wr2l,
        uses_ball=True,
        description="Phase I moves phi to the worst case inside the Wasserstein ball, PPO trains there",
    ),
    Algorithm("ppo", _nominal, description="PPO at phi0 (no adversary)"),
    Algorithm(
        "dr",
        _domain_randomization,
        per_episode_systems=True,
        description="domain randomisation: every episode under its own random phi",
    ),
    Algorithm(
        "epopt",
        _epopt,
        per_episode_systems=True,
        description="EPOpt: episodes under the worst-scoring fraction of random systems",
    ),
    Algorithm(
        "epopt-traj",
        _domain_randomization,
        per_episode_systems=True,
        learner=make_trajectory_cvar,
        learner_config=TrajectoryCVaRConfig,
        description="EPOpt's trajectory-level CVaR: whole episodes under random systems, PPO on the worst fraction",
    ),
    Algorithm(
        "trpo",
        _nominal,
        learner=make_trpo,
        learner_config=TRPOConfig,
        description="TRPO at phi0 (natural gradient by conjugate gradients, KL-constrained line search)",
    ),
    Algorithm(
        "rarl",
        _nominal,
        learner=make_rarl,
        learner_config=RARLConfig,
        description="RARL at phi0: a PPO adversary pushes named bodies with bounded forces, zero-sum",
    ),
    Algorithm(
        "ddpg",
        _nominal,
        learner=make_ddpg,
        learner_config=DDPGConfig,
        description="DDPG at phi0 (replay buffer on the device, target networks)",
    ),
    Algorithm(
        "pr-mdp",
        _nominal,
        learner=make_action_robust,
        learner_config=ActionRobustConfig,
        description="PR-MDP (AR-DDPG): with probability alpha an adversary's action replaces the agent's",
    ),
    Algorithm(
        "nr-mdp",
        _nominal,
        learner=make_action_robust,
        learner_config=ActionRobustConfig,
        description="NR-MDP (AR-DDPG): the executed action is (1 - alpha) a + alpha a_adversary",
    ),
):
    register(_entry)


def get(name: str) -> Algorithm:
    """The entry called ``name``; a ``ValueError`` naming the known ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"algo = {name!r}; allowed: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]
