"""Algorithm 1 of the paper as pure functions: H0 once at φ0, then a ``lax.scan`` of outer iterations, each
Phase I (the adversary moves φ inside the Wasserstein ball, θ fixed) then Phase II (PPO under the worst case).

    train = make_train(config)                       # callable: the whole run fused
    state, metrics = jax.jit(train)(key)             # vmap it over keys, ε or PPO hyper-parameters
    state = train.init(key)                          # bucket, H0 and its ball, fresh PPO state
    state, metrics = train.train_chunk(state)        # config.chunk outer iterations; jit once, call repeatedly

What happens between two PPO phases is the algorithm's (:mod:`wr2l_jax.train.algorithms`: ``wr2l``, the baselines
``ppo``, ``dr``, ``epopt``, or one a user passes as ``make_train(config, algorithm=...)``); the rest (bucket,
PPO, metrics, budget) is the same for all, so they compare like with like.

With a device mesh (``make_train(config, mesh)``, :mod:`wr2l_jax.sharding`) the PPO worlds and the adversary's
perturbed points are split over the devices and the rest is replicated; the numbers are those of one device up to
the order of float reductions.

Outer iteration ``i`` draws its randomness from ``fold_in(state.key, i)``, so a run cut into chunks (or resumed
from a checkpoint) reaches exactly the parameters of an uninterrupted run with the same seed.

The PPO worlds keep running across outer iterations: an episode that started under the previous worst case
continues under the new one (the adversary moves φ a little each time), so long episodes are not cut short. The
sampling baselines' worlds draw a system per episode instead, so none of their episodes spans two systems.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from wr2l_jax import algorithm_table
from wr2l_jax.adversary import (
    AdversaryState,
    Simulate,
    Survey,
    WassersteinBall,
    evaluation_width,
    phase_one_passes,
    probe_set,
)
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.episodes import episode_returns, return_objective
from wr2l_jax.estimators import PositiveDefinite, make_positive_definite, smoothed_hessian
from wr2l_jax.initial_ball import BucketDraw, collects_in_loop, initial_ball
from wr2l_jax.learner import Learner
from wr2l_jax.ppo.config import PPOHyper
from wr2l_jax.ppo.train import make_ppo
from wr2l_jax.sharding import check_divides, replicate, shard_batch, use_mesh
from wr2l_jax.train.algorithms import Algorithm, Context
from wr2l_jax.train.config import TrainConfig
from wr2l_jax.train.passes import phase_one_simulator
from wr2l_jax.train.randomization import RandomizedTask
from wr2l_jax.train.state import TrainerState, iteration_keys
from wr2l_jax.wasserstein import (
    Bucket,
    collect_bucket,
    empty_bucket,
    gauss_newton_hessian,
    paired_wasserstein_objective,
    wasserstein_objective,
)


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: jax.jit(trainer) caches on it
class Trainer:
    """The compiled pieces of one configuration; calling it is :meth:`train`. ``init``, ``train_chunk`` and
    ``train`` are pure.

    ``mesh`` (optional) is the device mesh their batches are split over; it is active while they are traced.
    """

    config: TrainConfig
    task: Any
    coords: Coords
    learner: Learner  # the Phase II learner: PPO, or a baseline's
    parameterization: Any
    algorithm: Algorithm
    mesh: Mesh | None = None

    @property
    def nominal_model(self) -> Any:
        """The model at φ0."""
        return self.parameterization.apply(self.task.base_model, self.coords.reference)

    def model_at(self, x: jax.Array) -> Any:
        """The model at normalised parameters ``x`` ``[d]``."""
        return model_at(self.parameterization, self.coords, self.task.base_model, x)

    @property
    def adversary_lanes(self) -> int:
        """Lanes of one of Phase I's batched J evaluations: :func:`~wr2l_jax.adversary.evaluation_width` points (the
        gradient's samples and x; x and the line search's candidates; or a pass of the survey: the probe set, the
        return at φ0, the candidate starts), ``episodes`` episodes each."""
        cfg = self.config.wr2l
        return evaluation_width(cfg.grad_samples, cfg.num_step_sizes) * cfg.episodes

    @property
    def adversary_steps_per_evaluation(self) -> int:
        """Env steps simulated by one of Phase I's batched J evaluations at most: every lane's episode playing
        ``episode_steps`` (a pass stops once all its episodes have ended: the ``adversary_env_steps`` metric counts
        what it simulated). The measured-W probes (two steps of each bucket pair per probe) are not counted."""
        return self.adversary_lanes * self.config.wr2l.episode_steps

    @property
    def adversary_steps_per_iteration(self) -> int:
        """Env steps simulated by one Phase I iteration: two batched J evaluations (the gradient's, the line
        search's), beside the survey's once per outer iteration."""
        return 2 * self.adversary_steps_per_evaluation

    @property
    def eval_env_steps(self) -> int:
        """Env steps simulated per outer iteration by the return-at-φ0 metric."""
        return self.config.wr2l.episodes * self.config.wr2l.episode_steps

    @property
    def bucket_pairs(self) -> int:
        """The (s, a) pairs one run's bucket holds: ``WR2LConfig.bucket_pairs``, none for an algorithm that measures
        no W on it (``Algorithm.uses_bucket``)."""
        return self.config.wr2l.bucket_pairs if self.algorithm.uses_bucket else 0

    def collect_bucket(self, key: jax.Array) -> Bucket:
        """The (s, a) bucket at φ0 (uniform random actions), scaled as ``WR2LConfig.state_scale`` says; an empty
        one, simulating nothing, for an algorithm that measures no W on it (``Algorithm.uses_bucket``)."""
        if not self.algorithm.uses_bucket:
            return empty_bucket(self.task, self.nominal_model, key)
        return collect_bucket(self.task, self.nominal_model, key, **self._bucket_rule)

    @property
    def _bucket_rule(self) -> dict[str, Any]:
        """The bucket's size and state scale rule: one for init's bucket and the ball check's held-out one."""
        cfg = self.config.wr2l
        return dict(num_envs=cfg.bucket_envs, num_steps=cfg.bucket_steps, state_scale=cfg.state_scale)

    def wasserstein(self, bucket: Bucket):
        """``W(x) -> []``: the measured W on ``bucket`` (the reference's and x's bucket simulation per call, one
        copy of the step in the program: :func:`~wr2l_jax.wasserstein.paired_wasserstein_objective`)."""
        return paired_wasserstein_objective(self.task, self.parameterization, self.coords, bucket)

    def hessian(self, bucket: Bucket, key: jax.Array) -> jax.Array:
        """``[d, d]`` H0 of W at φ0: exact Gauss–Newton or the paper's zero-order estimate (``WR2LConfig.hessian``)."""
        cfg = self.config.wr2l
        if cfg.hessian == "gauss_newton":
            return gauss_newton_hessian(self.task, self.parameterization, self.coords, bucket)
        # Built once per run: the reference successors are simulated once, not beside each of the samples.
        return smoothed_hessian(
            wasserstein_objective(self.task, self.parameterization, self.coords, bucket),
            jnp.zeros(self.parameterization.size),
            key,
            sigma=cfg.hessian_sigma,
            num_samples=cfg.hessian_samples,
            batch_size=cfg.hessian_batch,
        )

    def estimate_ball(self, bucket: Bucket, key: jax.Array) -> tuple[WassersteinBall, PositiveDefinite]:
        """The ball around φ0 from H0 made positive definite, and that positive-definite H0."""
        # The exact (Gauss–Newton) H0 is PSD and keeps its spectrum; a zero-order estimate may be indefinite, and its
        # negative directions keep the relative floor they always had (else only the box would bound them).
        relative = 1e-3 if self.config.wr2l.hessian == "zero_order" else 0.0
        h0 = make_positive_definite(self.hessian(bucket, key), relative_floor=relative)
        return WassersteinBall.from_coords(h0, self.coords), h0

    def place(self, state: TrainerState) -> TrainerState:
        """``state`` laid out on the mesh: the PPO worlds split along their batch axis, everything else (policy,
        optimiser, φ, the ball) replicated. In traced code a constraint, on concrete arrays (a restored
        checkpoint) a transfer; without a mesh, ``state`` itself."""
        with use_mesh(self.mesh):
            rollout = shard_batch(state.learner.rollout)
            rest = replicate(state.replace(learner=state.learner.replace(rollout=None)))
        return rest.replace(learner=rest.learner.replace(rollout=rollout))

    def init(
        self, key: jax.Array, epsilon: jax.Array | float | None = None, hyper: PPOHyper | None = None
    ) -> TrainerState:
        """A fresh run: bucket, ball (H0 for algorithms that use it), learner state (``hyper`` overrides the
        config's traced learner hyper-parameters), ``epsilon`` overriding ``config.wr2l.epsilon``."""
        with use_mesh(self.mesh):
            return self.place(self._init(key, epsilon, hyper))

    def initial_ball(self, key: jax.Array) -> tuple[WassersteinBall, Bucket, jax.Array]:
        """The ball, the bucket and ``[]`` the eigenvalues of H0 floored that ``init`` builds from its ball key
        (``wr2l ball`` rebuilds a run's ball this way). Algorithms without a ball get the identity in its place."""
        k_bucket, k_hessian = self._ball_keys(key)
        bucket = self.collect_bucket(k_bucket)
        ball, floored = self._ball_of(bucket, k_hessian)
        return ball, bucket, floored

    @staticmethod
    def init_keys(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``init``'s keys: for the ball (and bucket), the PPO state and the outer iterations."""
        return tuple(jax.random.split(key, 3))

    def bucket_key(self, key: jax.Array) -> jax.Array:
        """The key ``init(key)`` collects its bucket with (the first half of its ball key)."""
        return self._ball_keys(self.init_keys(key)[0])[0]

    @staticmethod
    def _ball_keys(k_ball: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The ball key's halves: for the bucket and for H0's estimate."""
        return tuple(jax.random.split(k_ball))

    def _ball_of(self, bucket: Bucket, k_hessian: jax.Array) -> tuple[WassersteinBall, jax.Array]:
        if self.algorithm.uses_ball:
            ball, h0 = self.estimate_ball(bucket, k_hessian)
            return ball, h0.num_floored.astype(jnp.int32)
        d = self.parameterization.size
        ball = WassersteinBall(
            center=jnp.zeros(d),
            hessian=jnp.eye(d),
            hessian_inv=jnp.eye(d),
            low=self.coords.x_low,
            high=self.coords.x_high,
        )
        return ball, jnp.zeros((), jnp.int32)

    @property
    def ball_in_one_loop(self) -> bool:
        """Whether ``init`` collects the bucket and builds H0, the ball and its measured probe set in one loop
        (:func:`~wr2l_jax.initial_ball.initial_ball`: one copy of the step) rather than one after the other: for the
        exact H0 with the measured W, the defaults."""
        cfg = self.config.wr2l
        uses = self.algorithm.uses_ball and self.algorithm.uses_probes
        return uses and cfg.hessian == "gauss_newton" and cfg.constraint == "measured"

    @property
    def bucket_in_loop(self) -> bool:
        """Whether ``init`` collects its bucket in the first passes of H0's loop (with ``ball_in_one_loop``) rather
        than as a rollout of its own before it: where :func:`~wr2l_jax.initial_ball.collects_in_loop` says that
        saves time (on an accelerator always; on the CPU for small buckets)."""
        cfg = self.config.wr2l
        lanes = 2 * self.parameterization.size
        return self.ball_in_one_loop and collects_in_loop(lanes, cfg.bucket_pairs, cfg.bucket_steps)

    def _init(self, key: jax.Array, epsilon, hyper: PPOHyper | None) -> TrainerState:
        k_ball, k_learner, k_run = self.init_keys(key)
        k_bucket, k_hessian = self._ball_keys(k_ball)
        d = self.parameterization.size
        cfg = self.config.wr2l
        eps = jnp.asarray(cfg.epsilon if epsilon is None else epsilon, jnp.float32)
        if self.ball_in_one_loop:
            source = BucketDraw(k_bucket, **self._bucket_rule) if self.bucket_in_loop else self.collect_bucket(k_bucket)
            found = initial_ball(
                self.task, self.parameterization, self.coords, source, epsilon=eps, max_halvings=cfg.max_halvings
            )
            ball, bucket, probes = found.ball, found.bucket, found.probes
            floored = found.h0.num_floored.astype(jnp.int32)
        else:
            bucket = self.collect_bucket(k_bucket)
            ball, floored = self._ball_of(bucket, k_hessian)
            probes = jnp.zeros((2 * d + 1, d))
            if self.algorithm.uses_probes:
                measured = self.wasserstein(bucket) if cfg.constraint == "measured" else None
                probes = probe_set(ball, eps, measured, cfg.max_halvings)
        initial = self.learner.task.base_model if self.algorithm.per_episode_systems else self.nominal_model
        return TrainerState(
            learner=self.learner.init(k_learner, initial, hyper),
            x=jnp.zeros(d),
            ball=ball,
            bucket=bucket,
            h0_floored=floored,
            probes=probes,
            epsilon=eps,
            outer=jnp.zeros((), jnp.int32),
            key=k_run,
        )

    def objective(self, learner_state: Any):
        """``J(x, key, deterministic=False) -> []``: the current policy's mean return at normalised ``x``, a sample
        of the policy at each step (its mode where ``deterministic``, which may be traced)."""
        cfg = self.config.wr2l

        def objective(x: jax.Array, key: jax.Array, deterministic=False) -> jax.Array:
            # Fixed-length episodes: EPOpt's scoring counts its steps as candidates × eval_env_steps.
            return return_objective(
                self.task,
                self.parameterization,
                self.coords,
                self.learner.act_fn(learner_state, deterministic),
                num_episodes=cfg.episodes,
                max_steps=cfg.episode_steps,
                stop_early=False,
            )(x, key)

        return objective

    def nominal_return(self, learner_state: Any, key: jax.Array) -> jax.Array:
        """``[]`` the deterministic policy's mean return at φ0 over ``episodes`` fixed-length episodes (the
        ``return_nominal`` metric, taken before the outer iteration's Phase II; ``eval_env_steps`` steps)."""
        cfg = self.config.wr2l
        return jnp.mean(
            episode_returns(
                self.task,
                self.nominal_model,
                self.learner.act_fn(learner_state, True),
                key,
                num_episodes=cfg.episodes,
                max_steps=cfg.episode_steps,
                stop_early=False,
            )
        )

    def phase_one(self, state: TrainerState, key: jax.Array, survey: Survey | None = None) -> AdversaryState:
        """Phase I with the policy of ``state`` fixed, from the last worst case or φ0 (``WR2LConfig.start``), with
        ``WR2LConfig.starts`` candidate starts, bounded by the measured W or by its quadratic model alone
        (``WR2LConfig.constraint``); W is measured at each iterate either way (``AdversaryState.measured``).
        ``survey``'s points are evaluated in Phase I's batches beside its own (``AdversaryState.survey``)."""
        cfg = self.config.wr2l
        adversary = cfg.adversary(state.epsilon)
        constrain = cfg.constraint == "measured"
        x0 = state.x if cfg.start == "last" else jnp.zeros_like(state.x)
        simulate = self.phase_one_simulator(state)
        return phase_one_passes(simulate, state.ball, x0, key, adversary, True, constrain, survey)

    def phase_one_simulator(self, state: TrainerState) -> Simulate:
        """Phase I's passes for the policy and bucket of ``state``: J's episodes and W's bucket pairs on the same
        lanes of one loop (:func:`~wr2l_jax.train.passes.phase_one_simulator`)."""
        cfg = self.config.wr2l
        adversary = cfg.adversary(state.epsilon)
        return phase_one_simulator(
            self.task,
            self.parameterization,
            self.coords,
            state.bucket,
            lambda deterministic: self.learner.act_fn(state.learner, deterministic),
            width=evaluation_width(adversary.grad_samples, adversary.num_step_sizes),
            episodes=cfg.episodes,
            max_steps=cfg.episode_steps,
        )

    @property
    def context(self) -> Context:
        """What the algorithm's ``worlds`` may use of this trainer."""
        return Context(
            config=self.config,
            task=self.task,
            learner_task=self.learner.task,
            nominal_model=self.nominal_model,
            model_at=self.model_at,
            objective=self.objective,
            phase_one=self.phase_one,
            adversary_lanes=self.adversary_lanes,
            eval_env_steps=self.eval_env_steps,
        )

    def outer_iteration(self, state: TrainerState) -> tuple[TrainerState, dict]:
        """The algorithm's choice of worlds (Phase I for WR²L) then Phase II; metrics are ``[]`` scalars of this
        iteration (see ``docs/api.md``)."""
        with use_mesh(self.mesh):
            return self._outer_iteration(state)

    def _outer_iteration(self, state: TrainerState) -> tuple[TrainerState, dict]:
        keys = iteration_keys(state)
        worlds = self.algorithm.worlds(self.context, state, keys.worlds)
        extra = dict(worlds.metrics)
        # Before Phase II: the policy the algorithm's worlds were chosen against (WR²L evaluates it inside Phase I).
        nominal = extra.pop("return_nominal", None)
        if nominal is None:
            nominal = self.nominal_return(state.learner, keys.nominal)
        learner_state, learner_metrics = self.learner.run(
            state.learner, worlds.model, keys.learner, self.config.ppo_iterations
        )
        last = jax.tree.map(lambda v: v[-1], learner_metrics)
        measured = extra.get("wasserstein_measured")
        if measured is None:
            measured = self.wasserstein(state.bucket)(worlds.x)
        metrics = {
            "outer": state.outer + 1,
            "epsilon": state.epsilon,
            "return_nominal": nominal,
            "return_worst": worlds.worst_return,
            "wasserstein_model": state.ball.quadratic_distance(worlds.x),
            "wasserstein_measured": measured,
            "h0_floored": state.h0_floored,
            "phi_distance": jnp.linalg.norm(worlds.x),
            "phi": self.coords.to_physical(worlds.x),
            "entropy": last["entropy"],
            "episode_return": jnp.nanmean(learner_metrics["episode_return"]),
            "simulator_failures": jnp.sum(learner_metrics["simulator_failures"]),
            "policy_loss": last["policy_loss"],
            "value_loss": last["value_loss"],
            "env_steps": learner_state.env_steps,
            "stopped": learner_state.stopped,
            **extra,
        }
        # Pinned so the scan carry (and a chunk's output) keeps the layout ``place`` gave its input.
        return self.place(state.replace(learner=learner_state, x=worlds.x, outer=state.outer + 1)), metrics

    def train_chunk(self, state: TrainerState) -> tuple[TrainerState, dict]:
        """``config.chunk`` outer iterations as a ``lax.scan``; metrics stacked to ``[chunk]``."""
        return jax.lax.scan(lambda s, _: self.outer_iteration(s), state, None, length=self.config.chunk)

    def train(
        self, key: jax.Array, epsilon: jax.Array | float | None = None, hyper: PPOHyper | None = None
    ) -> tuple[TrainerState, dict]:
        """The whole run fused: ``init`` then ``config.outer_iterations`` outer iterations; metrics ``[outer]``.
        ``vmap`` over ``key`` (seeds), ``epsilon`` or ``hyper`` (a :class:`PPOHyper` of arrays)."""
        state = self.init(key, epsilon, hyper)
        return jax.lax.scan(lambda s, _: self.outer_iteration(s), state, None, length=self.config.outer_iterations)

    def __call__(
        self, key: jax.Array, epsilon: jax.Array | float | None = None, hyper: PPOHyper | None = None
    ) -> tuple[TrainerState, dict]:
        return self.train(key, epsilon, hyper)


def make_train(config: TrainConfig, mesh: Mesh | None = None, algorithm: Algorithm | None = None) -> Trainer:
    """The :class:`Trainer` of ``config``, a callable: ``jax.jit(make_train(config))(key)`` runs it all.

    ``algorithm`` replaces the table's entry for ``config.algo`` (:mod:`wr2l_jax.train.algorithms`). With ``mesh``
    (:func:`wr2l_jax.sharding.make_mesh`) the ``num_envs`` PPO worlds, which must divide over it, and the perturbed
    points of every zero-order estimate are split over its devices.
    """
    check_divides(mesh, config.ppo.static.num_envs, "num_envs (PPO worlds)")
    algorithm = algorithm_table.load(config.algo) if algorithm is None else algorithm
    task = config.task()
    parameterization = config.parameterization(task)
    coords = Coords.from_parameterization(parameterization, reference=parameterization.vector(dict(config.phi0)))
    ppo_task = task
    if algorithm.per_episode_systems:
        r = config.randomization
        ppo_task = RandomizedTask(task, parameterization, coords, r.half_width, r.distribution, algorithm.uses_ball)
    learner = (
        make_ppo(config.ppo, ppo_task) if algorithm.learner is None else algorithm.learner(config.learner, ppo_task)
    )
    return Trainer(
        config=config,
        task=task,
        coords=coords,
        learner=learner,
        parameterization=parameterization,
        algorithm=algorithm,
        mesh=mesh,
    )
