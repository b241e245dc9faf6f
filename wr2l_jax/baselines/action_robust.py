"""Action-robust DDPG (Tessler, Efroni & Mannor 2019): PR-MDP and NR-MDP on the DDPG machinery.

An adversary actor ν plays against the agent's actor μ through the executed action:

- **PR-MDP** (probabilistic): with probability α the adversary's action ν(s) replaces the agent's. The critic's
  target averages the two, ``Q'(s', μ'(s'))·(1 − α) + Q'(s', ν'(s'))·α``; the agent ascends ``(1 − α)·Q(s, μ(s))``,
  the adversary descends ``α·Q(s, ν(s))``.
- **NR-MDP** (noisy): the executed action is the mixture ``(1 − α)·μ(s) + α·ν(s)``; the critic's target is
  ``Q'(s', (1 − α)·μ'(s') + α·ν'(s'))``; the agent ascends and the adversary descends ``Q(s, (1 − α)·μ(s) + α·ν(s))``,
  each holding the other's action fixed.

Exploration noise goes on the agent's action only, as in AR-DDPG. Updates alternate: each iteration's
``updates_per_iteration`` agent steps (critic and actor, DDPG's) are followed by ``adversary_updates`` adversary
steps (adversary and its target only). So with α = 0 the adversary never touches the agent's numbers and the run is
DDPG's exactly: the adversary draws its randomness from keys folded off DDPG's, never from DDPG's own splits.
At test time the policy is the agent's actor alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from wr2l_jax.baselines import replay
from wr2l_jax.baselines.config import ActionRobustConfig, ActionRobustHyper
from wr2l_jax.baselines.ddpg import DDPG, DDPGState, ddpg_parts, polyak
from wr2l_jax.baselines.optim import descend
from wr2l_jax.envs.base import Task
from wr2l_jax.ppo.state import make_optimizer

# fold_in data of the adversary's key streams (DDPG itself only ever splits its keys).
_ADVERSARY_INIT, _ADVERSARY_UPDATES = 1, 2


@struct.dataclass
class AdversaryState:
    """The adversary actor ν: parameters, their Polyak-averaged target and its Adam state."""

    params: dict
    target: dict
    opt_state: optax.OptState


@struct.dataclass
class ActionRobustState(DDPGState):
    """DDPG's state plus the adversary (``hyper`` is an :class:`ActionRobustHyper`)."""

    adversary: AdversaryState


@dataclasses.dataclass(frozen=True)
class ActionRobustDDPG(DDPG):
    """PR-MDP (``config.static.kind == "pr"``) or NR-MDP (``"nr"``); the methods are DDPG's but for the three
    places the adversary enters (behaviour, the critic's target, the actor's loss) and its own update steps."""

    config: ActionRobustConfig

    @property
    def probabilistic(self) -> bool:
        return self.static.kind == "pr"

    def init(self, key: jax.Array, model: Any, hyper: ActionRobustHyper | None = None) -> ActionRobustState:
        """DDPG's fresh state (from the same key, so its numbers are DDPG's) plus a fresh adversary."""
        state = super().init(key, model, hyper)
        params = self.networks.init_actor(jax.random.fold_in(key, _ADVERSARY_INIT), self.task.obs_size)
        adversary = AdversaryState(params=params, target=params, opt_state=make_optimizer(state.hyper).init(params))
        fields = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}
        return ActionRobustState(**fields, adversary=adversary)

    def _mix(self, agent: jax.Array, adversary: jax.Array, alpha: jax.Array) -> jax.Array:
        """NR-MDP's executed action ``(1 − α)·a + α·ā`` (``[..., A]``)."""
        return (1.0 - alpha) * agent + alpha * adversary

    def behaviour(self, state: ActionRobustState, x: jax.Array, perturbation: jax.Array, key: jax.Array) -> jax.Array:
        agent = super().behaviour(state, x, perturbation, key)
        adversary = self.networks.act(state.adversary.params, x)
        alpha = state.hyper.alpha
        if self.probabilistic:
            replaced = jax.random.bernoulli(key, alpha, agent.shape[:1])
            return jnp.where(replaced[:, None], adversary, agent)
        return self._mix(agent, adversary, alpha)

    def next_value(self, state: ActionRobustState, next_x: jax.Array) -> jax.Array:
        alpha, q = state.hyper.alpha, lambda a: self.networks.q(state.target.critic, next_x, a)
        agent = self.networks.act(state.target.actor, next_x)
        adversary = self.networks.act(state.adversary.target, next_x)
        if self.probabilistic:
            return (1.0 - alpha) * q(agent) + alpha * q(adversary)
        return q(self._mix(agent, adversary, alpha))

    def actor_loss(self, actor: dict, state: ActionRobustState, x: jax.Array) -> jax.Array:
        alpha, agent = state.hyper.alpha, self.networks.act(actor, x)
        if self.probabilistic:
            return -(1.0 - alpha) * jnp.mean(self.networks.q(state.params.critic, x, agent))
        adversary = jax.lax.stop_gradient(self.networks.act(state.adversary.params, x))
        return -jnp.mean(self.networks.q(state.params.critic, x, self._mix(agent, adversary, alpha)))

    def adversary_loss(self, params: dict, state: ActionRobustState, x: jax.Array) -> jax.Array:
        """``[]`` what the adversary descends: the critic's value of the action it takes part in."""
        alpha, adversary = state.hyper.alpha, self.networks.act(params, x)
        if self.probabilistic:
            return alpha * jnp.mean(self.networks.q(state.params.critic, x, adversary))
        agent = jax.lax.stop_gradient(self.networks.act(state.params.actor, x))
        return jnp.mean(self.networks.q(state.params.critic, x, self._mix(agent, adversary, alpha)))

    def adversary_step(self, state: ActionRobustState, key: jax.Array) -> tuple[ActionRobustState, jax.Array]:
        """One minibatch step of the adversary down :meth:`adversary_loss`, then its target moves by τ."""
        hyper, adversary = state.hyper, state.adversary
        x = self.network_input(state, replay.sample(state.buffer, key, self.static.minibatch_size).obs)
        loss, grads = jax.value_and_grad(self.adversary_loss)(adversary.params, state, x)
        params, opt_state = descend(make_optimizer(hyper), hyper.actor_lr, adversary.params, grads, adversary.opt_state)
        adversary = AdversaryState(
            params=params, target=polyak(adversary.target, params, hyper.tau), opt_state=opt_state
        )
        return state.replace(adversary=adversary), loss

    def updates(self, state: ActionRobustState, key: jax.Array) -> tuple[ActionRobustState, dict]:
        """DDPG's agent steps, then the adversary's."""
        state, metrics = super().updates(state, key)
        keys = jax.random.split(jax.random.fold_in(key, _ADVERSARY_UPDATES), self.static.adversary_updates)
        state, losses = jax.lax.scan(self.adversary_step, state, keys)
        return state, {**metrics, "adversary_loss": jnp.mean(losses)}


def make_action_robust(config: ActionRobustConfig, task: Task, model_axes: Any = None) -> ActionRobustDDPG:
    """PR-MDP or NR-MDP (``config.static.kind``) for ``task``; ``model_axes`` as in :func:`make_ddpg`."""
    algo = f"{config.static.kind}-mdp"
    return ActionRobustDDPG(**ddpg_parts(config, task, model_axes, algo))
