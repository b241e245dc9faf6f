"""Typed configuration of a WR²L (or PPO-baseline) run, with per-task presets and validation.

A :class:`TrainConfig` is static: it sets shapes and program structure and is closed over by the compiled
functions. The few values a research sweep wants to ``vmap`` over (ε, seeds) are arguments of ``train`` instead.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Mapping
from typing import Any

from wr2l_jax import algorithm_table, config_paths, tasks
from wr2l_jax.adversary import PERTURBATIONS, AdversaryConfig
from wr2l_jax.envs import TASK_NAMES, make
from wr2l_jax.ppo.config import PPOConfig, PPOStatic
from wr2l_jax.ppo.presets import default_config
from wr2l_jax.train.randomization import DISTRIBUTIONS
from wr2l_jax.wasserstein import STATE_SCALES

HESSIANS = ("gauss_newton", "zero_order")
CONSTRAINTS = ("measured", "model")
STARTS_FROM = ("last", "phi0")
PRESETS = ("paper", "smoke")
# What "the same budget" counts (wr2l_jax.train.budget): Phase II's env steps alone, or those plus Phase I's and
# EPOpt's scoring steps.
BUDGETS = ("learning", "total")


def _check(value, name, ok, allowed):
    if isinstance(value, bool) or not ok(value):
        raise ValueError(f"{name} = {value!r}; allowed: {allowed}")


@dataclasses.dataclass(frozen=True)
class WR2LConfig:
    """Phase I settings (the adversary) and the estimates it rests on. Every field of
    :class:`~wr2l_jax.adversary.AdversaryConfig` is one of these, under the same name (:meth:`adversary`).

    Attributes:
      epsilon: radius ε ≥ 0 of the ball ``W(φ) ≤ ε``, W the mean over the bucket's (s, a) pairs of the squared
        distance between the successor state under φ and under φ0 (``state_vector``: qpos and qvel for MJX tasks),
        each dimension divided by ``state_scale``; Phase I steps by the second-order model ``½ xᵀH0x`` of W and,
        with ``constraint="measured"``, holds every step to the measured W ≤ ε as well. With
        ``state_scale="raw"`` ε is in squared state units, the paper's definition; ``wr2l ball`` prints what a
        given ε reaches in parameter units.
      sigma: Gaussian-smoothing size σ > 0 of the return gradient (relative change of φ; with
        ``perturbation="ball"`` a fraction of the ball's semi-axis in each direction).
      hessian: how H0 is computed: ``gauss_newton`` (exact: ``2·mean(JᵀJ)`` of the successors' Jacobian in φ by
        forward-mode autodiff, positive semi-definite) or ``zero_order`` (the paper's Prop. 2 estimate from
        ``hessian_samples`` perturbations, floored to positive definite).
      state_scale: ``raw`` (the paper's W, state units) or ``bucket_std`` (each state dimension divided by its
        spread over the bucket: dimensionless, but dependent on the bucket's draw).
      perturbation: samples of the return gradient: ``isotropic`` (σ·u in normalised units) or ``ball``
        (σ·√(2ε)·H0^{-1/2}·u, in the ball's own metric).
      constraint: which W bounds Phase I: ``measured`` (the default: each step's closed-form direction, taken on
        the quadratic model, is shortened until W measured on the bucket is ≤ ε, so the worst case lies in the
        ball W ≤ ε itself) or ``model`` (the paper's: the quadratic model alone, which far from φ0 can admit
        systems whose true W is many times ε).
      start: where each outer iteration's Phase I starts: ``last`` (the previous worst case, a warm start) or
        ``phi0`` (the reference, as the paper's Algorithm 1, line 4).
      starts: K ≥ 0 candidate starts on the ball's surface (its semi-axis ends, then random directions),
        evaluated in one batch beside the start above; the worst, held to the measured ball, starts Phase I's
        iterations. 0 is the paper's Phase I.
      grad_samples: J evaluations per gradient estimate (even when ``antithetic``).
      adversary_iterations: Phase I iterations per outer iteration (fewer once ‖g‖ ≤ ``grad_tol``).
      num_step_sizes: candidate steps 1, β, β², ... of the batched Armijo backtracking (β: ``backtrack``).
      grad_tol: Phase I stops once the gradient's norm is ≤ this (a step is not taken from such a point).
      armijo: the sufficient-decrease constant c1 ∈ (0, 1) of the line search.
      backtrack: the ratio β ∈ (0, 1) of its candidate steps.
      antithetic: the gradient's samples come in antithetic pairs.
      max_halvings: bisection rounds that hold a step (and the probe set) to the measured W ≤ ε.
      episodes: episodes per J evaluation (common random numbers across perturbations).
      episode_steps: step cap of those episodes.
      hessian_sigma: σ of the zero-order H0 estimate (Prop. 2, ``hessian="zero_order"``).
      hessian_samples: samples of that estimate (done once, at φ0).
      hessian_batch: samples evaluated at once (each simulates the whole bucket: memory scales with
        ``hessian_batch · bucket_envs · bucket_steps`` worlds).
      bucket_envs, bucket_steps: the (s, a) bucket, collected once at φ0 with a uniform random policy.
    """

    epsilon: float = 0.01
    sigma: float = 0.05
    grad_samples: int = 16
    adversary_iterations: int = 2
    num_step_sizes: int = 4
    grad_tol: float = 1e-6
    armijo: float = 1e-4
    backtrack: float = 0.5
    antithetic: bool = True
    max_halvings: int = 10
    episodes: int = 4
    episode_steps: int = 1000
    hessian_sigma: float = 0.05
    hessian_samples: int = 4096
    hessian_batch: int = 256
    bucket_envs: int = 64
    bucket_steps: int = 16
    hessian: str = "gauss_newton"
    state_scale: str = "raw"
    perturbation: str = "isotropic"
    constraint: str = "measured"
    start: str = "last"
    starts: int = 0

    def __post_init__(self):
        _check(self.epsilon, "epsilon", lambda v: math.isfinite(v) and v >= 0, "a finite float >= 0")
        for name, allowed in (
            ("hessian", HESSIANS),
            ("state_scale", STATE_SCALES),
            ("perturbation", PERTURBATIONS),
            ("constraint", CONSTRAINTS),
            ("start", STARTS_FROM),
        ):
            _check(getattr(self, name), name, lambda v, allowed=allowed: v in allowed, ", ".join(allowed))
        for name in ("sigma", "hessian_sigma"):
            _check(getattr(self, name), name, lambda v: math.isfinite(v) and v > 0, "a finite float > 0")
        _check(
            self.hessian_samples,
            "hessian_samples",
            lambda v: isinstance(v, int) and v >= 2 and v % 2 == 0,
            "an even integer >= 2 (antithetic pairs)",
        )
        if not isinstance(self.antithetic, bool):
            raise ValueError(f"antithetic = {self.antithetic!r}; allowed: true or false")
        even = self.antithetic
        _check(
            self.grad_samples,
            "grad_samples",
            lambda v: isinstance(v, int) and v >= 1 + even and v % (1 + even) == 0,
            "an even integer >= 2 (antithetic pairs)" if even else "an integer >= 1",
        )
        _check(self.grad_tol, "grad_tol", lambda v: math.isfinite(v) and v >= 0, "a finite float >= 0")
        for name in ("armijo", "backtrack"):
            _check(getattr(self, name), name, lambda v: 0 < v < 1, "a float in (0, 1)")
        for name in (
            "adversary_iterations",
            "num_step_sizes",
            "max_halvings",
            "episodes",
            "episode_steps",
            "bucket_envs",
            "bucket_steps",
            "hessian_batch",
        ):
            _check(getattr(self, name), name, lambda v: isinstance(v, int) and v >= 1, "an integer >= 1")
        _check(self.starts, "starts", lambda v: isinstance(v, int) and v >= 0, "an integer >= 0")

    @property
    def bucket_pairs(self) -> int:
        """The (s, a) pairs of one run's bucket."""
        return self.bucket_envs * self.bucket_steps

    def adversary(self, epsilon) -> AdversaryConfig:
        """Phase I's settings (:class:`~wr2l_jax.adversary.AdversaryConfig`): this config's fields of the same
        names, with the radius ``epsilon`` (``[]``, traced: the run's ``TrainerState.epsilon``)."""
        same = {f.name: getattr(self, f.name) for f in dataclasses.fields(AdversaryConfig) if f.name != "epsilon"}
        return AdversaryConfig(epsilon=epsilon, **same)


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """The random systems of the sampling baselines (``algo="dr"`` and ``algo="epopt"``), drawn per episode
    (:mod:`wr2l_jax.train.randomization`).

    Attributes:
      half_width: r > 0 of the source distribution around φ0 in normalised coordinates (0.5: every parameter
        within ±50 % of φ0), clipped to the physical bounds.
      distribution: ``uniform`` on ``[−r, r]^d`` or ``truncated_normal`` (N(0, (r/2)²) truncated at ±r).
      fraction: EPOpt's CVaR fraction in (0, 1]: PPO trains on the worst ``ceil(fraction · candidates)``.
      candidates: systems EPOpt draws and scores each outer iteration (each by ``WR2LConfig.episodes`` episodes of
        ``episode_steps``).
    """

    half_width: float = 0.5
    fraction: float = 0.1
    candidates: int = 64
    distribution: str = "uniform"

    def __post_init__(self):
        _check(self.distribution, "distribution", lambda v: v in DISTRIBUTIONS, ", ".join(DISTRIBUTIONS))
        _check(
            self.half_width,
            "half_width",
            lambda v: isinstance(v, int | float) and math.isfinite(v) and v > 0,
            "a finite float > 0",
        )
        _check(self.fraction, "fraction", lambda v: isinstance(v, int | float) and 0 < v <= 1, "a float in (0, 1]")
        _check(self.candidates, "candidates", lambda v: isinstance(v, int) and v >= 1, "an integer >= 1")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One run.

    Attributes:
      env: task name (:data:`wr2l_jax.envs.TASK_NAMES`).
      algo: a name in the algorithm table (:mod:`wr2l_jax.train.algorithms`): ``wr2l``; or a baseline with the same
        PPO budget and seeds: ``ppo`` (PPO at φ0, no adversary), ``dr`` (domain randomisation: every episode under
        its own random φ) or ``epopt`` (episodes under the worst-scoring fraction of random systems); see
        :mod:`wr2l_jax.train.randomization` and ``randomization``.
      params: the parameters the adversary moves: a named set (``1d``, ``2d``, ``high``, ``all``) or names.
      phi0: reference values that differ from the model's (the paper: hopper/walker torso density 1750).
      profile: solver profile of the MJX tasks (ignored by ``cartpole``).
      outer_iterations: Algorithm 1's outer loop length.
      ppo_iterations: PPO iterations (Phase II) per outer iteration.
      chunk: outer iterations per ``train_chunk`` call (the host logs and checkpoints between chunks).
      seed: base PRNG seed.
      randomization: the random systems of ``dr`` and ``epopt`` (unused by the others).
      ppo: PPO settings (its ``num_iterations`` is unused: the trainer sets the budget).
      wr2l: Phase I settings.
      learner: the Phase II learner's settings for the baselines that are not PPO (``ddpg``, ``pr-mdp``,
        ``nr-mdp``, ``trpo``, ``rarl``: :mod:`wr2l_jax.baselines`); None for the others. ``preset`` fills it with
        the baseline's per-task default at the PPO budget.
      budget: what the budget counts, one of :data:`BUDGETS`: ``learning`` (Phase II's env steps) or ``total``
        (Phase I's and EPOpt's scoring steps charged to it too); set by :func:`wr2l_jax.train.budget.charge_budget`,
        which shrinks ``ppo_iterations`` to match.
    """

    env: str = "cartpole"
    algo: str = "wr2l"
    params: str | tuple[str, ...] = "1d"
    phi0: Mapping[str, float] = dataclasses.field(default_factory=dict)
    profile: str = "fast"
    outer_iterations: int = 10
    ppo_iterations: int = 5
    chunk: int = 1
    seed: int = 0
    randomization: RandomizationConfig = RandomizationConfig()
    ppo: PPOConfig = PPOConfig()
    wr2l: WR2LConfig = WR2LConfig()
    learner: Any = None
    budget: str = "learning"

    def __post_init__(self):
        _check(self.budget, "budget", lambda v: v in BUDGETS, ", ".join(BUDGETS))
        if self.env not in TASK_NAMES:
            raise ValueError(f"env = {self.env!r}; allowed: {', '.join(TASK_NAMES)}")
        algorithm = algorithm_table.load(self.algo)  # raises for an unknown name, listing the table
        wanted = algorithm.learner_config
        if wanted is not None and not isinstance(self.learner, wanted):
            raise ValueError(
                f"algo = {self.algo!r} trains with a {wanted.__name__} in TrainConfig.learner, got "
                f"{type(self.learner).__name__}; allowed: preset(env, algo={self.algo!r}) fills it"
            )
        if wanted is None and self.learner is not None:
            raise ValueError(
                f"learner = {type(self.learner).__name__} is set, but algo = {self.algo!r} trains "
                f"with PPO (TrainConfig.ppo); allowed: learner=None"
            )
        for name in ("outer_iterations", "ppo_iterations", "chunk"):
            _check(getattr(self, name), name, lambda v: isinstance(v, int) and v >= 1, "an integer >= 1")
        if self.outer_iterations % self.chunk:
            raise ValueError(
                f"outer_iterations = {self.outer_iterations} is not divisible by chunk = {self.chunk}; "
                f"allowed: a chunk that divides it"
            )
        _check(self.seed, "seed", lambda v: isinstance(v, int) and v >= 0, "an integer >= 0")
        parameterization = self.parameterization()  # raises on unknown names and sets
        parameterization.vector(dict(self.phi0))  # raises on unknown names and out-of-bounds values

    def task(self):
        return make(self.env, profile=self.profile)

    def parameterization(self, task=None):
        task = task or self.task()
        return task.parameters(self.params if isinstance(self.params, str) else list(self.params))

    @property
    def env_steps_per_outer(self) -> int:
        """Env steps Phase II simulates per outer iteration (the budget's unit)."""
        return self.ppo_iterations * (self.ppo if self.learner is None else self.learner).steps_per_iteration

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["phi0"] = dict(self.phi0)
        out["params"] = self.params if isinstance(self.params, str) else list(self.params)
        if self.learner is not None:
            out["learner"] = {"type": type(self.learner).__name__, **out["learner"]}
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrainConfig:
        """The inverse of :meth:`to_json` (a ``config.json`` of a run directory)."""
        data = dict(data)
        ppo, wr2l, params = data.pop("ppo"), dict(data.pop("wr2l")), data.pop("params")
        # Run directories written before WR2LConfig and AdversaryConfig shared one vocabulary (campaign/ holds some).
        if "step_sizes" in wr2l:
            wr2l["num_step_sizes"] = wr2l.pop("step_sizes")
        randomization = RandomizationConfig(**data.pop("randomization", {}))
        learner = data.pop("learner", None)
        return cls(
            **data,
            params=params if isinstance(params, str) else tuple(params),
            randomization=randomization,
            ppo=_learner_from_json(PPOConfig, ppo),
            wr2l=WR2LConfig(**wr2l),
            learner=None
            if learner is None
            else _learner_from_json(algorithm_table.learner_configs()[learner.pop("type")], learner),
        )

    def override(self, changes: Mapping[str, Any]) -> TrainConfig:
        """This config with ``{dotted.path: value}`` changes (``{"wr2l.epsilon": 0.05,
        "ppo.hyper.learning_rate": 1e-3, "phi0.torso.density": 1750}``); strings are parsed to the field's type
        and every changed dataclass is validated again (:mod:`wr2l_jax.config_paths`)."""
        return config_paths.override(self, changes)

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=2, sort_keys=True)


def _tuples(values: Mapping[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def _learner_from_json(kind: type, data: Mapping[str, Any]):
    """A learner config (``PPOConfig`` or a baseline's) from its ``dataclasses.asdict``."""
    hints = typing.get_type_hints(kind)  # the classes of its ``static`` and ``hyper`` fields
    static, hyper = hints["static"], hints["hyper"]
    rest = _tuples({k: v for k, v in data.items() if k not in ("static", "hyper")})
    return kind(static(**_tuples(data["static"])), hyper(**data["hyper"]), **rest)


def _with_learner(base: TrainConfig, algo: str) -> dict[str, Any]:
    """For a baseline with its own learner: its per-task default (on ``base``'s PPO shapes where it is built on
    PPO's), with as many iterations per outer iteration as spend (about) the same env steps as the PPO budget of
    ``base``."""
    algorithm = algorithm_table.load(algo)
    if algorithm.learner_config is None:
        return {}
    learner = algorithm.default(tasks.get(base.env).presets_of)
    if algorithm.on_ppo_shapes is not None:
        learner = algorithm.on_ppo_shapes(learner, base.ppo, base.env_steps_per_outer)
    per_outer = max(1, round(base.env_steps_per_outer / learner.steps_per_iteration))
    static = dataclasses.replace(learner.static, num_iterations=per_outer * base.outer_iterations)
    return {"learner": dataclasses.replace(learner, static=static), "ppo_iterations": per_outer}


# The ε of a task whose entry has no paper ε (the cart-poles).
_FALLBACK_EPSILON = 0.01


def preset(env: str, name: str = "paper", changes: Mapping[str, Any] | None = None, **overrides) -> TrainConfig:
    """The ``paper`` (GPU-sized) or ``smoke`` (CPU, minutes) configuration of ``env``, with field overrides, then
    ``changes`` by dotted path (:meth:`TrainConfig.override`).

    ``changes`` are a comparison's (a figure's ``--set``, the same for every algorithm): a baseline with a learner
    of its own gets its iterations from PPO's budget under them, so ``{"ppo_iterations": 20}`` gives DDPG as many
    env steps per outer iteration as 20 PPO iterations take; its ``learner.*`` changes then apply to its learner.
    Given in ``overrides`` instead, ``ppo_iterations`` is the learner's own iteration count.

    ``paper`` is the paper's experiment (its parameter set, reference φ0 and ε) sized for an accelerator: it takes
    PPO's ``gpu`` scale whole (many parallel worlds, its hyper-parameters and budget; :mod:`wr2l_jax.ppo.presets`).
    ``smoke`` shrinks every size so a run finishes on a laptop CPU, with the hyper-parameters of PPO's ``paper``
    scale (the standard PPO MuJoCo settings) rather than the ``gpu`` scale's, which were chosen with its 2,048
    worlds. The preset names are the run's, PPO's scale names say where its numbers come from; both stay, as the
    runs already made carry them (``tests/test_preset_numbers.py`` pins every preset's numbers).
    """
    if name not in PRESETS:
        raise ValueError(f"preset = {name!r}; allowed: {', '.join(PRESETS)}")
    if env not in TASK_NAMES:
        raise ValueError(f"env = {env!r}; allowed: {', '.join(TASK_NAMES)}")
    entry = tasks.get(env)
    if name == "paper":
        ppo = default_config(env, "gpu")
        ppo_iterations = 10
        outer = max(1, ppo.static.num_iterations // ppo_iterations)
        base = TrainConfig(
            env=env,
            params=entry.paper_params,
            phi0=dict(entry.paper_phi0),
            outer_iterations=outer,
            ppo_iterations=ppo_iterations,
            chunk=1,
            ppo=ppo,
            wr2l=WR2LConfig(epsilon=_FALLBACK_EPSILON if entry.paper_epsilon is None else entry.paper_epsilon),
        )
    else:
        ppo = PPOConfig(
            PPOStatic(num_envs=8, num_steps=32, num_minibatches=4, update_epochs=2, num_iterations=1),
            default_config(env, "paper").hyper,
        )
        base = TrainConfig(
            env=env,
            params=entry.paper_params,
            phi0=dict(entry.paper_phi0),
            outer_iterations=4,
            ppo_iterations=2,
            chunk=2,
            ppo=ppo,
            wr2l=WR2LConfig(
                epsilon=0.01,
                grad_samples=4,
                adversary_iterations=1,
                num_step_sizes=2,
                episodes=2,
                episode_steps=50,
                hessian_samples=64,
                bucket_envs=4,
                bucket_steps=4,
            ),
        )
    algo = overrides.get("algo", base.algo)
    changes = dict(changes or {})
    own_learner = "learner" not in overrides and algorithm_table.load(algo).learner_config is not None
    if own_learner:
        staged = dataclasses.replace(
            base, **{k: v for k, v in overrides.items() if k not in ("algo", "ppo_iterations")}
        )
        # The learner's budget is PPO's under the comparison's changes; ppo_iterations among them is in PPO's units.
        staged = staged.override({k: v for k, v in changes.items() if not k.startswith("learner.")})
        overrides = {**_with_learner(staged, algo), **overrides}
        changes.pop("ppo_iterations", None)
    config = dataclasses.replace(base, **overrides)
    return config.override(changes) if changes else config
