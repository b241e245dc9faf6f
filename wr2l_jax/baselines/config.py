"""Typed configurations of the baselines: static (shape-setting) fields apart from traced hyper-parameters.

As in :mod:`wr2l_jax.ppo.config`: a ``*Static`` is hashable and closed over by the compiled functions (a change
recompiles); a ``*Hyper`` is a pytree of scalars carried in the training state, so a sweep over it (or over seeds)
is a ``vmap``. TRPO and RARL are PPO-shaped, so their configurations extend PPO's; DDPG and the action-robust
variants have their own. Every check raises a ``ValueError`` naming the bad value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wr2l_jax.ppo.config import ACTIVATIONS, PPOConfig, PPOHyper, PPOStatic

NOISES = ("gaussian", "ou")
ACTION_ROBUST_KINDS = ("pr", "nr")

Rules = dict[str, tuple[Callable[[float], bool], str]]


def check_rules(hyper, rules: Rules) -> None:
    """Raise for the first concrete value of ``hyper`` that breaks its rule; traced values pass through."""
    for name, (ok, allowed) in rules.items():
        value = getattr(hyper, name)
        if isinstance(value, jax.core.Tracer):
            continue
        bad = [v for v in np.ravel(np.asarray(value)).tolist() if not ok(v)]
        if bad:
            raise ValueError(f"{name} = {bad[0]!r}; allowed: {allowed}")


def _check_counts(static, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(static, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} = {value!r}; allowed: an integer >= 1")


def _check_choice(name: str, value, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} = {value!r}; allowed: {', '.join(allowed)}")


def _check_hidden(static, names: tuple[str, ...]) -> None:
    for name in names:
        sizes = getattr(static, name)
        if not isinstance(sizes, tuple) or not all(isinstance(s, int) and s >= 1 for s in sizes):
            raise ValueError(f"{name} = {sizes!r}; allowed: a tuple of integers >= 1, e.g. (256, 256)")


_POSITIVE = (lambda v: v > 0, "> 0")
_UNIT = (lambda v: 0 <= v <= 1, "in [0, 1]")


@dataclasses.dataclass(frozen=True)
class DDPGStatic:
    """DDPG's shapes and loop lengths.

    Attributes:
      num_envs: B, parallel worlds.
      num_steps: T, env steps each world takes per iteration (``B * T`` transitions enter the buffer).
      updates_per_iteration: G, gradient steps (critic, actor, targets) after each iteration's steps.
      minibatch_size: M, transitions sampled from the buffer per gradient step.
      buffer_size: C, replay capacity (a ring over the newest ``C`` transitions); at least ``B * T``.
      num_iterations: iterations of a whole run (the budget is ``num_iterations * B * T`` env steps).
      actor_hidden, critic_hidden: hidden layer widths.
      activation: hidden activation, one of :data:`wr2l_jax.ppo.config.ACTIVATIONS`.
      normalize_obs: feed observations through running mean/std statistics (PPO's).
      noise: exploration noise, one of :data:`NOISES`: i.i.d. Gaussian or an Ornstein-Uhlenbeck process per world.
    """

    num_envs: int = 4
    num_steps: int = 1
    updates_per_iteration: int = 4
    minibatch_size: int = 256
    buffer_size: int = 1_000_000
    num_iterations: int = 250_000
    actor_hidden: tuple[int, ...] = (256, 256)
    critic_hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    normalize_obs: bool = True
    noise: str = "gaussian"

    def __post_init__(self):
        _check_counts(
            self, ("num_envs", "num_steps", "updates_per_iteration", "minibatch_size", "buffer_size", "num_iterations")
        )
        if self.buffer_size < self.steps_per_iteration:
            raise ValueError(
                f"buffer_size = {self.buffer_size} is smaller than the num_envs * num_steps = "
                f"{self.steps_per_iteration} transitions of one iteration; allowed: >= "
                f"{self.steps_per_iteration}"
            )
        _check_hidden(self, ("actor_hidden", "critic_hidden"))
        _check_choice("activation", self.activation, ACTIVATIONS)
        _check_choice("noise", self.noise, NOISES)

    @property
    def steps_per_iteration(self) -> int:
        """``B * T`` env steps (and new transitions) per iteration."""
        return self.num_envs * self.num_steps

    @property
    def total_env_steps(self) -> int:
        return self.num_iterations * self.steps_per_iteration


@struct.dataclass
class DDPGHyper:
    """DDPG's traced hyper-parameters (every field a scalar).

    Attributes:
      actor_lr, critic_lr: Adam step sizes.
      adam_eps: Adam's epsilon.
      max_grad_norm: global-norm gradient clipping of each network (``inf``: none).
      gamma: discount.
      tau: Polyak rate of the target networks, ``target ← τ·online + (1 − τ)·target`` after every gradient step.
      noise_std: exploration noise scale, a fraction of the action box's half-width (the Gaussian's std, or the
        OU process's σ).
      ou_theta, ou_dt: the OU process's mean reversion θ and time step (``noise="ou"`` only).
      reward_scale: rewards are multiplied by it in the critic's target (reported returns stay unscaled).
      obs_clip: normalised observations are clipped to ``[-obs_clip, obs_clip]``.
      warmup_steps: env steps of uniformly random actions, without gradient steps, at the start of a run.
    """

    actor_lr: jax.Array | float = 1e-3
    critic_lr: jax.Array | float = 1e-3
    adam_eps: jax.Array | float = 1e-8
    max_grad_norm: jax.Array | float = math.inf
    gamma: jax.Array | float = 0.99
    tau: jax.Array | float = 0.005
    noise_std: jax.Array | float = 0.1
    ou_theta: jax.Array | float = 0.15
    ou_dt: jax.Array | float = 1e-2
    reward_scale: jax.Array | float = 1.0
    obs_clip: jax.Array | float = 10.0
    warmup_steps: jax.Array | float = 10_000

    def rules(self) -> Rules:
        return {
            "actor_lr": _POSITIVE,
            "critic_lr": _POSITIVE,
            "adam_eps": _POSITIVE,
            "max_grad_norm": _POSITIVE,
            "gamma": _UNIT,
            "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
            "noise_std": (lambda v: v >= 0, ">= 0"),
            "ou_theta": _POSITIVE,
            "ou_dt": _POSITIVE,
            "reward_scale": _POSITIVE,
            "obs_clip": _POSITIVE,
            "warmup_steps": (lambda v: 0 <= v < math.inf, "a finite number >= 0"),
        }

    def validate(self) -> DDPGHyper:
        """Check concrete values (traced ones pass through); returns ``self``."""
        check_rules(self, self.rules())
        return self

    def as_arrays(self) -> DDPGHyper:
        """Every field as a float32 array, so hyper-parameters are traced rather than baked into the program."""
        return jax.tree.map(lambda v: jnp.asarray(v, jnp.float32), self)


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    static: DDPGStatic = DDPGStatic()
    hyper: DDPGHyper = DDPGHyper()

    def __post_init__(self):
        self.hyper.validate()

    @property
    def steps_per_iteration(self) -> int:
        """Env steps one iteration simulates."""
        return self.static.steps_per_iteration


@dataclasses.dataclass(frozen=True)
class ActionRobustStatic(DDPGStatic):
    """DDPG's static fields plus the action-robust ones (Tessler et al. 2019).

    Attributes:
      kind: ``"pr"`` (probabilistic: with probability α the adversary's action replaces the agent's) or ``"nr"``
        (noisy: the executed action is ``(1 − α)·a + α·ā``).
      adversary_updates: adversary gradient steps after each iteration's ``updates_per_iteration`` agent steps
        (AR-DDPG alternates the two; its published runs use ten agent updates per adversary update).
    """

    kind: str = "pr"
    adversary_updates: int = 1

    def __post_init__(self):
        super().__post_init__()
        _check_choice("kind", self.kind, ACTION_ROBUST_KINDS)
        _check_counts(self, ("adversary_updates",))


@struct.dataclass
class ActionRobustHyper(DDPGHyper):
    """DDPG's hyper-parameters plus ``alpha``, the adversary's share α ∈ [0, 1] (α = 0 is DDPG exactly); the
    adversary's actor learns at ``actor_lr``."""

    alpha: jax.Array | float = 0.1

    def rules(self) -> Rules:
        return {**super().rules(), "alpha": _UNIT}


@dataclasses.dataclass(frozen=True)
class ActionRobustConfig(DDPGConfig):
    static: ActionRobustStatic = ActionRobustStatic()
    hyper: ActionRobustHyper = ActionRobustHyper()


@dataclasses.dataclass(frozen=True)
class TRPOStatic(PPOStatic):
    """PPO's static fields (rollout, networks; ``update_epochs`` × ``num_minibatches`` Adam steps fit the critic)
    plus the natural-gradient step's loop lengths.

    Attributes:
      cg_iterations: conjugate-gradient iterations solving ``F x = g``.
      line_search_steps: backtracking candidates ``β^j · step``, ``j = 0 .. line_search_steps − 1``.
    """

    cg_iterations: int = 10
    line_search_steps: int = 10

    def __post_init__(self):
        super().__post_init__()
        _check_counts(self, ("cg_iterations", "line_search_steps"))


@struct.dataclass
class TRPOHyper(PPOHyper):
    """PPO's hyper-parameters (the critic's Adam, GAE, normalisation, the entropy stopping rule; ``clip_eps`` and
    ``vf_coef`` are unused) plus TRPO's.

    Attributes:
      max_kl: the trust region δ: the accepted step has mean ``KL(π_old ‖ π_new) ≤ δ`` over the batch.
      cg_damping: λ added to the Fisher-vector product, ``(F + λI) v``, so CG solves a well-conditioned system.
      backtrack_ratio: β ∈ (0, 1), the line search's shrink factor.
    """

    max_kl: jax.Array | float = 0.01
    cg_damping: jax.Array | float = 0.1
    backtrack_ratio: jax.Array | float = 0.8

    def validate(self) -> TRPOHyper:
        super().validate()
        check_rules(
            self,
            {
                "max_kl": _POSITIVE,
                "cg_damping": (lambda v: v >= 0, ">= 0"),
                "backtrack_ratio": (lambda v: 0 < v < 1, "in (0, 1)"),
            },
        )
        return self


@dataclasses.dataclass(frozen=True)
class TRPOConfig(PPOConfig):
    static: TRPOStatic = TRPOStatic()
    hyper: TRPOHyper = TRPOHyper()


@dataclasses.dataclass(frozen=True)
class RARLConfig(PPOConfig):
    """RARL (Pinto et al. 2017): ``static`` and ``hyper`` configure both PPO agents (they share the worlds, so the
    rollout sizes must agree), plus the adversary's forces and the alternation.

    Attributes:
      adv_force: the bound F ≥ 0 (newtons) of every force component the adversary applies.
      bodies: the bodies it pushes; ``None`` takes the task's (the ``force_bodies`` of its :mod:`wr2l_jax.tasks` entry).
      protagonist_iterations: N_μ, protagonist PPO iterations (each a fresh rollout) per RARL iteration.
      adversary_iterations: N_ν, adversary PPO iterations after them. One RARL iteration simulates
        ``(N_μ + N_ν) · num_envs · num_steps`` env steps.
    """

    adv_force: float = 5.0
    bodies: tuple[str, ...] | None = None
    protagonist_iterations: int = 1
    adversary_iterations: int = 1

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.adv_force, bool) or not (
            isinstance(self.adv_force, int | float) and math.isfinite(self.adv_force) and self.adv_force >= 0
        ):
            raise ValueError(f"adv_force = {self.adv_force!r}; allowed: a finite number >= 0 (newtons)")
        if self.bodies is not None and (
            not isinstance(self.bodies, tuple) or not self.bodies or not all(isinstance(b, str) for b in self.bodies)
        ):
            raise ValueError(f"bodies = {self.bodies!r}; allowed: None or a non-empty tuple of body names")
        _check_counts(self, ("protagonist_iterations", "adversary_iterations"))

    @property
    def steps_per_iteration(self) -> int:
        """Env steps one RARL iteration simulates (both agents' rollouts)."""
        return (self.protagonist_iterations + self.adversary_iterations) * self.static.batch_size


@dataclasses.dataclass(frozen=True)
class TrajectoryCVaRConfig(PPOConfig):
    """EPOpt's trajectory-level CVaR (Rajeswaran et al. 2017) on PPO: every iteration plays one whole episode in
    each of ``static.num_envs`` worlds (each under its own system) and updates on the worst ``fraction`` of those
    trajectories. ``static.num_steps`` must reach the task's episode limit so that every trajectory is whole.

    Attributes:
      fraction: ε of the CVaR, in (0, 1]: the update keeps ``ceil(ε · num_envs)`` trajectories.
      warmup_iterations: PPO iterations at the start of training that update on every trajectory (ε = 1), as
        published EPOpt warm-starts its policy; 0 selects from the first iteration on; None (the default) takes
        the published share of ``static.num_iterations`` (:func:`wr2l_jax.baselines.epopt.warmup_iterations`).
    """

    fraction: float = 0.1
    warmup_iterations: int | None = None

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.fraction, bool) or not (isinstance(self.fraction, int | float) and 0 < self.fraction <= 1):
            raise ValueError(f"fraction = {self.fraction!r}; allowed: a float in (0, 1]")
        if self.warmup_iterations is not None and (
            isinstance(self.warmup_iterations, bool)
            or not (isinstance(self.warmup_iterations, int) and self.warmup_iterations >= 0)
        ):
            raise ValueError(f"warmup_iterations = {self.warmup_iterations!r}; allowed: an integer >= 0 or None")
