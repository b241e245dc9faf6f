"""Actor and critic networks (the paper's: MLP with two 64-unit tanh layers, linear output).

The Gaussian actor's log-std is a free parameter vector, independent of the state. Hidden layers use orthogonal
initialisation with gain sqrt(2); the policy head starts at gain 0.01 so the initial policy is near the prior
(mean ≈ 0), and the value head at gain 1 (the usual PPO initialisation, Andrychowicz et al. 2021).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wr2l_jax.envs.base import Task
from wr2l_jax.ppo.config import PPOStatic
from wr2l_jax.ppo.distributions import Categorical, DiagGaussian

_ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu, "swish": nn.swish}


class MLP(nn.Module):
    """``[..., in] -> [..., out]``: hidden dense layers with ``activation``, then a linear layer."""

    hidden: Sequence[int]
    out: int
    activation: str = "tanh"
    out_gain: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = _ACTIVATIONS[self.activation]
        for width in self.hidden:
            x = act(nn.Dense(width, kernel_init=nn.initializers.orthogonal(np.sqrt(2.0)))(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_gain))(x)


class GaussianActor(nn.Module):
    """``[..., obs] -> DiagGaussian`` over ``[..., action_size]``."""

    action_size: int
    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> DiagGaussian:
        mean = MLP(self.hidden, self.action_size, self.activation, out_gain=0.01)(obs)
        log_std = self.param("log_std", nn.initializers.constant(self.init_log_std), (self.action_size,))
        return DiagGaussian(mean=mean, log_std=log_std)


class CategoricalActor(nn.Module):
    """``[..., obs] -> Categorical`` over ``num_actions``."""

    num_actions: int
    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> Categorical:
        return Categorical(logits=MLP(self.hidden, self.num_actions, self.activation, out_gain=0.01)(obs))


class Critic(nn.Module):
    """``[..., obs] -> [...]`` state value."""

    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden, 1, self.activation, out_gain=1.0)(obs)[..., 0]


@struct.dataclass
class ActorCriticParams:
    """Parameters of both networks; one optimiser updates them together."""

    actor: dict
    critic: dict


@dataclasses.dataclass(frozen=True)
class ActorCritic:
    """The two modules of a task, and how a distribution's sample becomes an environment action."""

    actor: nn.Module
    critic: nn.Module
    discrete: bool
    action_low: np.ndarray
    action_high: np.ndarray

    def init(self, key: jax.Array, obs_size: int) -> ActorCriticParams:
        k_actor, k_critic = jax.random.split(key)
        dummy = jnp.zeros((obs_size,), jnp.float32)
        return ActorCriticParams(actor=self.actor.init(k_actor, dummy), critic=self.critic.init(k_critic, dummy))

    def policy(self, params: ActorCriticParams, obs: jax.Array) -> DiagGaussian | Categorical:
        return self.actor.apply(params.actor, obs)

    def value(self, params: ActorCriticParams, obs: jax.Array) -> jax.Array:
        return self.critic.apply(params.critic, obs)

    def env_action(self, action: jax.Array) -> jax.Array:
        """The environment's action for a policy sample: Gaussian samples are clipped to the action box, so the
        stored (unclipped) sample keeps its exact log-probability."""
        if self.discrete:
            return action
        return jnp.clip(action, self.action_low, self.action_high)


def make_actor_critic(static: PPOStatic, task: Task) -> ActorCritic:
    """Networks sized for ``task`` (categorical actor when ``task.discrete_actions``)."""
    if task.discrete_actions:
        actor = CategoricalActor(task.num_actions, static.actor_hidden, static.activation)
    else:
        actor = GaussianActor(task.action_size, static.actor_hidden, static.activation, static.init_log_std)
    return ActorCritic(
        actor=actor,
        critic=Critic(static.critic_hidden, static.activation),
        discrete=task.discrete_actions,
        action_low=np.asarray(task.action_low, np.float32),
        action_high=np.asarray(task.action_high, np.float32),
    )
