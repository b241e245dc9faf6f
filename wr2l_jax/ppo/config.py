"""PPO configuration: static (shape-setting) fields apart from traced hyper-parameters.

:class:`PPOStatic` fixes array shapes and program structure, so changing it recompiles. :class:`PPOHyper` is a
pytree of scalars carried in the training state, so a sweep over e.g. learning rate or seeds is a ``vmap``::

    hypers = jax.vmap(lambda lr: config.hyper.replace(learning_rate=lr))(jnp.array([1e-4, 3e-4]))
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

ACTIVATIONS = ("tanh", "relu", "elu", "swish")


@dataclasses.dataclass(frozen=True)
class PPOStatic:
    """Fields that set shapes or control flow (hashable; a change means a new compile).

    Attributes:
      num_envs: B, parallel worlds per rollout.
      num_steps: T, steps per world per rollout; one PPO iteration consumes ``B * T`` transitions.
      num_minibatches: minibatches per epoch; ``B * T`` must be divisible by it.
      update_epochs: passes over each batch.
      num_iterations: PPO iterations of :func:`~wr2l_jax.ppo.train.make_ppo_train` (the step budget is
        ``num_iterations * B * T``) and the horizon of learning-rate annealing.
      actor_hidden, critic_hidden: hidden layer widths.
      activation: hidden activation, one of :data:`ACTIVATIONS`.
      init_log_std: initial value of the Gaussian policy's state-independent log-std.
      normalize_obs: feed observations through running mean/std statistics.
      normalize_advantages: standardise advantages within each minibatch.
      clip_value_loss: clip the value update around the rollout's value estimates (PPO2 style).
      anneal_lr: decay the learning rate linearly to 0 over ``num_iterations``.
    """

    num_envs: int = 8
    num_steps: int = 128
    num_minibatches: int = 4
    update_epochs: int = 4
    num_iterations: int = 100
    actor_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = 0.0
    normalize_obs: bool = True
    normalize_advantages: bool = True
    clip_value_loss: bool = True
    anneal_lr: bool = False

    def __post_init__(self):
        for name in ("num_envs", "num_steps", "num_minibatches", "update_epochs", "num_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} = {value!r}; allowed: an integer >= 1")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"num_envs * num_steps = {self.num_envs} * {self.num_steps} = {self.batch_size} is not divisible by "
                f"num_minibatches = {self.num_minibatches}; allowed: a divisor of {self.batch_size}"
            )
        for name in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, name)
            if not isinstance(sizes, tuple) or not all(isinstance(s, int) and s >= 1 for s in sizes):
                raise ValueError(f"{name} = {sizes!r}; allowed: a tuple of integers >= 1, e.g. (64, 64)")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation = {self.activation!r}; allowed: {', '.join(ACTIVATIONS)}")
        if not math.isfinite(self.init_log_std):
            raise ValueError(f"init_log_std = {self.init_log_std!r}; allowed: a finite float")

    @property
    def batch_size(self) -> int:
        """``B * T`` transitions per PPO iteration."""
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def total_env_steps(self) -> int:
        return self.num_iterations * self.batch_size


@struct.dataclass
class PPOHyper:
    """Traced hyper-parameters (every field a scalar; a batch of them is a ``vmap`` axis).

    Attributes:
      learning_rate: Adam step size (annealed when ``PPOStatic.anneal_lr``).
      adam_eps: Adam's epsilon.
      max_grad_norm: global-norm gradient clipping threshold.
      gamma: discount.
      gae_lambda: GAE(λ) mixing.
      clip_eps: clip range of the surrogate's probability ratio.
      value_clip_eps: clip range of the value update (used when ``PPOStatic.clip_value_loss``).
      vf_coef: weight of the value loss.
      ent_coef: weight of the entropy bonus.
      reward_scale: rewards are multiplied by it before GAE (reported returns stay unscaled).
      obs_clip: normalised observations are clipped to ``[-obs_clip, obs_clip]``.
      entropy_threshold: the paper's stopping rule: once the mean policy entropy of an update falls below it,
        later iterations leave the training state unchanged. ``-inf`` disables it.
    """

    learning_rate: jax.Array | float = 3e-4
    adam_eps: jax.Array | float = 1e-5
    max_grad_norm: jax.Array | float = 0.5
    gamma: jax.Array | float = 0.99
    gae_lambda: jax.Array | float = 0.95
    clip_eps: jax.Array | float = 0.2
    value_clip_eps: jax.Array | float = 0.2
    vf_coef: jax.Array | float = 0.5
    ent_coef: jax.Array | float = 0.0
    reward_scale: jax.Array | float = 1.0
    obs_clip: jax.Array | float = 10.0
    entropy_threshold: jax.Array | float = -math.inf

    def validate(self) -> PPOHyper:
        """Check concrete values (traced ones pass through); returns ``self``."""
        rules = {
            "learning_rate": (lambda v: v > 0, "> 0"),
            "adam_eps": (lambda v: v > 0, "> 0"),
            "max_grad_norm": (lambda v: v > 0, "> 0"),
            "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "gae_lambda": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "clip_eps": (lambda v: v > 0, "> 0"),
            "value_clip_eps": (lambda v: v > 0, "> 0"),
            "vf_coef": (lambda v: v >= 0, ">= 0"),
            "ent_coef": (lambda v: v >= 0, ">= 0"),
            "reward_scale": (lambda v: v > 0, "> 0"),
            "obs_clip": (lambda v: v > 0, "> 0"),
            "entropy_threshold": (lambda v: not math.isnan(v) and v < math.inf, "a float < inf (-inf disables)"),
        }
        for name, (ok, allowed) in rules.items():
            value = getattr(self, name)
            if isinstance(value, jax.core.Tracer):
                continue
            for v in np.ravel(np.asarray(value)).tolist():
                if not ok(v):
                    raise ValueError(f"{name} = {v!r}; allowed: {allowed}")
        return self

    def as_arrays(self) -> PPOHyper:
        """Every field as a float32 array, so hyper-parameters are traced rather than baked into the program."""
        return jax.tree.map(lambda v: jnp.asarray(v, jnp.float32), self)


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """A full PPO configuration: ``static`` (closed over by the compiled functions) and ``hyper`` (traced)."""

    static: PPOStatic = PPOStatic()
    hyper: PPOHyper = PPOHyper()

    def __post_init__(self):
        self.hyper.validate()

    @property
    def steps_per_iteration(self) -> int:
        """Env steps one iteration simulates (every learner config has this: the budget's unit)."""
        return self.static.batch_size
