"""Algorithm 1 of the paper as pure functions: H0 once at φ0, then a ``lax.scan`` of outer iterations, each
Phase I (the adversary moves φ inside the Wasserstein ball, θ fixed) then Phase II (PPO under the worst case).

    trainer = make_train(config)
    state = trainer.init(key)                        # bucket, H0 and its ball, fresh PPO state
    state, metrics = trainer.train_chunk(state)      # config.chunk outer iterations; jit once, call repeatedly
    state, metrics = trainer.train(key)              # everything fused; vmap over keys or epsilon

With a device mesh (``make_train(config, mesh)``, :mod:`wr2l_jax.sharding`) the PPO worlds and the adversary's
perturbed points are split over the devices and the rest is replicated; the numbers are those of one device up to
the order of float reductions.

Outer iteration ``i`` draws its randomness from ``fold_in(state.key, i)``, so a run cut into chunks (or resumed
from a checkpoint) reaches exactly the parameters of an uninterrupted run with the same seed.

The PPO worlds keep running across outer iterations: an episode that started under the previous worst case
continues under the new one (the adversary moves φ a little each time), so long episodes are not cut short.
The baselines keep the same PPO budget and seeds. With ``algo="ppo"`` Phase I is skipped and φ stays at φ0. The
sampling baselines (:mod:`wr2l_jax.train.randomization`) skip it too and redraw random systems at each outer
iteration instead: ``algo="dr"`` runs every PPO world under its own draw, ``algo="epopt"`` under the worst-scoring
fraction of its draws.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.sharding import Mesh

from wr2l_jax.adversary import AdversaryConfig, AdversaryState, WassersteinBall, phase_one
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.episodes import episode_returns, return_objective
from wr2l_jax.estimators import make_positive_definite, smoothed_hessian
from wr2l_jax.ppo.state import TrainState
from wr2l_jax.ppo.train import PPO, make_ppo
from wr2l_jax.sharding import check_divides, replicate, shard_batch, use_mesh
from wr2l_jax.train.config import SAMPLING_ALGOS, TrainConfig
from wr2l_jax.train.randomization import sample_box, worst_fraction
from wr2l_jax.wasserstein import collect_bucket, wasserstein_objective


@struct.dataclass
class TrainerState:
    """Everything a run carries between outer iterations (a pytree of arrays: checkpointable, vmappable).

    Attributes:
      ppo: the PPO training state (policy, optimiser, running worlds).
      x: ``[d]`` the adversary's current worst case in normalised coordinates (0 is φ0).
      ball: the Wasserstein ball (H0 estimated at φ0, its inverse, physical bounds).
      epsilon: ``[]`` radius ε (traced, so a sweep over ε is a ``vmap``).
      outer: ``[]`` int32 outer iterations done.
      key: the run's base key; outer iteration ``i`` uses ``fold_in(key, i)``.
    """

    ppo: TrainState
    x: jax.Array
    ball: WassersteinBall
    epsilon: jax.Array
    outer: jax.Array
    key: jax.Array


class EPOptSelection(NamedTuple):
    """One outer iteration's EPOpt draw.

    Attributes:
      candidates: ``[n, d]`` normalised systems drawn from the box.
      scores: ``[n]`` the current policy's mean return under each.
      selected: ``[k]`` indices of the worst ``k``, worst first.
      world_xs: ``[num_envs, d]`` the selected systems cycled over the PPO worlds.
    """

    candidates: jax.Array
    scores: jax.Array
    selected: jax.Array
    world_xs: jax.Array


@dataclasses.dataclass(frozen=True)
class Trainer:
    """The compiled pieces of one configuration. ``init``, ``train_chunk`` and ``train`` are pure.

    ``mesh`` (optional) is the device mesh their batches are split over; it is active while they are traced.
    """

    config: TrainConfig
    task: Any
    coords: Coords
    ppo: PPO
    parameterization: Any
    mesh: Mesh | None = None

    @property
    def nominal_model(self) -> Any:
        """The model at φ0."""
        return self.parameterization.apply(self.task.base_model, self.coords.reference)

    def model_at(self, x: jax.Array) -> Any:
        """The model at normalised parameters ``x`` ``[d]``."""
        return model_at(self.parameterization, self.coords, self.task.base_model, x)

    @property
    def adversary_steps_per_iteration(self) -> int:
        """Env steps simulated by one Phase I iteration: every J evaluation (the gradient's samples, its baseline,
        the line search's candidates and the accepted point) runs ``episodes`` whole scans of ``episode_steps``."""
        cfg = self.config.wr2l
        return (cfg.grad_samples + cfg.step_sizes + 2) * cfg.episodes * cfg.episode_steps

    @property
    def eval_env_steps(self) -> int:
        """Env steps simulated per outer iteration by the return-at-φ0 metric."""
        return self.config.wr2l.episodes * self.config.wr2l.episode_steps

    def models_at(self, xs: jax.Array) -> Any:
        """One model per row of ``xs`` ``[n, d]`` (normalised, in bounds): only the fields φ writes get the
        ``[n, ...]`` axis, as the PPO worlds of ``dr`` and ``epopt`` expect."""
        return self.parameterization.batch(self.task.base_model, self.coords.to_physical(xs))[0]

    def world_models(self, key: jax.Array) -> Any:
        """Domain randomisation's models: one per PPO world, each at its own draw from the box (see
        :mod:`wr2l_jax.train.randomization`)."""
        r = self.config.randomization
        return self.models_at(sample_box(key, self.config.ppo.static.num_envs, self.coords, r.half_width))

    def epopt_selection(self, ppo_state: TrainState, key: jax.Array) -> EPOptSelection:
        """EPOpt's systems for the next PPO run: ``candidates`` draws from the box, scored by J of the current
        policy (common random numbers), the worst ``fraction`` of them cycled over the PPO worlds."""
        r = self.config.randomization
        k_draw, k_score = jax.random.split(key)
        xs = sample_box(k_draw, r.candidates, self.coords, r.half_width)
        scores = jax.vmap(self._objective(ppo_state), in_axes=(0, None))(xs, k_score)
        world_xs, selected = worst_fraction(scores, xs, r.fraction, self.config.ppo.static.num_envs)
        return EPOptSelection(candidates=xs, scores=scores, selected=selected, world_xs=world_xs)

    @property
    def epopt_env_steps(self) -> int:
        """Env steps EPOpt simulates per outer iteration to score its candidates."""
        return self.config.randomization.candidates * self.eval_env_steps

    def estimate_ball(self, key: jax.Array) -> tuple[WassersteinBall, jax.Array]:
        """The ball around φ0 from the zero-order H0 of W (Prop. 2), made positive definite; and the raw H0."""
        cfg = self.config.wr2l
        k_bucket, k_hessian = jax.random.split(key)
        bucket = collect_bucket(self.task, self.nominal_model, k_bucket, num_envs=cfg.bucket_envs,
                                num_steps=cfg.bucket_steps)
        w = wasserstein_objective(self.task, self.parameterization, self.coords, bucket)
        h0 = smoothed_hessian(w, jnp.zeros(self.parameterization.size), k_hessian, sigma=cfg.hessian_sigma,
                              num_samples=cfg.hessian_samples, batch_size=cfg.hessian_batch)
        return WassersteinBall.from_coords(make_positive_definite(h0), self.coords), h0

    def place(self, state: TrainerState) -> TrainerState:
        """``state`` laid out on the mesh: the PPO worlds split along their batch axis, everything else (policy,
        optimiser, φ, the ball) replicated. In traced code a constraint, on concrete arrays (a restored
        checkpoint) a transfer; without a mesh, ``state`` itself."""
        with use_mesh(self.mesh):
            rollout = shard_batch(state.ppo.rollout)
            rest = replicate(state.replace(ppo=state.ppo.replace(rollout=None)))
        return rest.replace(ppo=rest.ppo.replace(rollout=rollout))

    def init(self, key: jax.Array, epsilon: jax.Array | float | None = None) -> TrainerState:
        with use_mesh(self.mesh):
            return self.place(self._init(key, epsilon))

    def _init(self, key: jax.Array, epsilon: jax.Array | float | None) -> TrainerState:
        k_ball, k_ppo, k_run = jax.random.split(key, 3)
        if self.config.algo == "wr2l":
            ball, _ = self.estimate_ball(k_ball)
        else:
            d = self.parameterization.size
            ball = WassersteinBall(center=jnp.zeros(d), hessian=jnp.eye(d), hessian_inv=jnp.eye(d),
                                   low=self.coords.x_low, high=self.coords.x_high)
        eps = self.config.wr2l.epsilon if epsilon is None else epsilon
        worlds = self.world_models(k_ball) if self.config.algo in SAMPLING_ALGOS else self.nominal_model
        return TrainerState(ppo=self.ppo.init(k_ppo, worlds), x=jnp.zeros(self.parameterization.size),
                            ball=ball, epsilon=jnp.asarray(eps, jnp.float32), outer=jnp.zeros((), jnp.int32),
                            key=k_run)

    def _objective(self, ppo_state: TrainState):
        cfg = self.config.wr2l
        # Fixed-length episodes: the env steps a Phase I iteration simulates are then known exactly
        # (adversary_steps_per_iteration), which the throughput numbers count.
        return return_objective(self.task, self.parameterization, self.coords, self.ppo.act_fn(ppo_state, False),
                                num_episodes=cfg.episodes, max_steps=cfg.episode_steps, stop_early=False)

    def nominal_return(self, ppo_state: TrainState, key: jax.Array) -> jax.Array:
        """``[]`` the deterministic policy's mean return at φ0 over ``episodes`` fixed-length episodes (the
        ``return_nominal`` metric; ``eval_env_steps`` steps)."""
        cfg = self.config.wr2l
        return jnp.mean(episode_returns(self.task, self.nominal_model, self.ppo.act_fn(ppo_state, False), key,
                                        num_episodes=cfg.episodes, max_steps=cfg.episode_steps, stop_early=False))

    def _phase_one(self, state: TrainerState, key: jax.Array) -> AdversaryState:
        cfg = self.config.wr2l
        adversary = AdversaryConfig(epsilon=state.epsilon, sigma=cfg.sigma, num_samples=cfg.grad_samples,
                                    max_iterations=cfg.adversary_iterations, num_step_sizes=cfg.step_sizes)
        return phase_one(self._objective(state.ppo), state.ball, state.x, key, adversary)

    def outer_iteration(self, state: TrainerState) -> tuple[TrainerState, dict]:
        """Phase I then Phase II; metrics are ``[]`` scalars of this iteration (see ``docs/api.md``)."""
        with use_mesh(self.mesh):
            return self._outer_iteration(state)

    def _outer_iteration(self, state: TrainerState) -> tuple[TrainerState, dict]:
        k_adv, k_ppo, k_eval = jax.random.split(jax.random.fold_in(state.key, state.outer), 3)
        x, worst_return, adv_metrics, worlds = state.x, jnp.asarray(jnp.nan), {}, None
        if self.config.algo == "wr2l":
            adversary = self._phase_one(state, k_adv)
            x, worst_return = adversary.x, adversary.objective
            adv_metrics = {"adversary_grad_norm": adversary.grad_norm, "adversary_step": adversary.step_size,
                           "adversary_env_steps": adversary.iteration * self.adversary_steps_per_iteration}
        elif self.config.algo == "dr":
            worlds = self.world_models(k_adv)
        elif self.config.algo == "epopt":
            selection = self.epopt_selection(state.ppo, k_adv)
            worlds = self.models_at(selection.world_xs)
            worst_return = jnp.min(selection.scores)
            # The scoring episodes are simulation beside PPO's, counted where the adversary's are.
            adv_metrics = {"epopt_cvar": jnp.mean(selection.scores[selection.selected]),
                           "adversary_env_steps": jnp.asarray(self.epopt_env_steps, jnp.int32)}
        worlds = self.model_at(x) if worlds is None else worlds
        ppo_state, ppo_metrics = self.ppo.run(state.ppo, worlds, k_ppo, self.config.ppo_iterations)
        nominal = self.nominal_return(ppo_state, k_eval)
        last = jax.tree.map(lambda v: v[-1], ppo_metrics)
        metrics = {
            "outer": state.outer + 1,
            "return_nominal": nominal,
            "return_worst": worst_return,
            "wasserstein": state.ball.quadratic_distance(x),
            "phi_distance": jnp.linalg.norm(x),
            "phi": self.coords.to_physical(x),
            "entropy": last["entropy"],
            "episode_return": jnp.nanmean(ppo_metrics["episode_return"]),
            "policy_loss": last["policy_loss"],
            "value_loss": last["value_loss"],
            "env_steps": ppo_state.env_steps,
            "stopped": ppo_state.stopped,
            **adv_metrics,
        }
        # Pinned so the scan carry (and a chunk's output) keeps the layout ``place`` gave its input.
        return self.place(state.replace(ppo=ppo_state, x=x, outer=state.outer + 1)), metrics

    def train_chunk(self, state: TrainerState) -> tuple[TrainerState, dict]:
        """``config.chunk`` outer iterations as a ``lax.scan``; metrics stacked to ``[chunk]``."""
        return jax.lax.scan(lambda s, _: self.outer_iteration(s), state, None, length=self.config.chunk)

    def train(self, key: jax.Array, epsilon: jax.Array | float | None = None) -> tuple[TrainerState, dict]:
        """The whole run fused: ``init`` then ``config.outer_iterations`` outer iterations; metrics ``[outer]``."""
        state = self.init(key, epsilon)
        return jax.lax.scan(lambda s, _: self.outer_iteration(s), state, None, length=self.config.outer_iterations)


def make_train(config: TrainConfig, mesh: Mesh | None = None) -> Trainer:
    """The :class:`Trainer` of ``config``; ``jax.jit(trainer.train)`` is the fused research entry point.

    With ``mesh`` (:func:`wr2l_jax.sharding.make_mesh`) the ``num_envs`` PPO worlds, which must divide over it,
    and the perturbed points of every zero-order estimate are split over its devices.
    """
    check_divides(mesh, config.ppo.static.num_envs, "num_envs (PPO worlds)")
    task = config.task()
    parameterization = config.parameterization(task)
    coords = Coords.from_parameterization(parameterization, reference=parameterization.vector(dict(config.phi0)))
    # Domain randomisation batches only the fields φ writes, one φ per world; the others run every world at φ0.
    sampling = config.algo in SAMPLING_ALGOS
    model_axes = parameterization.batch(task.base_model, coords.reference[None])[1] if sampling else None
    return Trainer(config=config, task=task, coords=coords, ppo=make_ppo(config.ppo, task, model_axes),
                   parameterization=parameterization, mesh=mesh)


