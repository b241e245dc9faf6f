"""DDPG (Lillicrap et al. 2016) as pure functions of a typed state and an explicit model, a
:class:`wr2l_jax.learner.Learner` as :class:`wr2l_jax.ppo.train.PPO` is::

    ddpg = make_ddpg(config, task)
    state = ddpg.init(key, model)                           # networks, targets, an empty buffer, worlds reset
    state, metrics = jax.jit(ddpg.run, static_argnums=3)(state, model, key, 100)   # metrics [100]
    returns = ddpg.evaluate(state, model, key, num_episodes=16)

One iteration: the ``B`` worlds take ``T`` steps each (PPO's :class:`~wr2l_jax.ppo.rollout.Rollout`, one step per
call so that exploration noise can carry state between steps), the ``B * T`` transitions enter the replay ring, then
``G`` gradient steps each sample a minibatch, step the critic towards ``r + γ Q'(s', μ'(s'))``, step the actor up
``Q(s, μ(s))`` and move both targets by Polyak averaging. The first ``warmup_steps`` env steps act uniformly at
random and skip the gradient steps. Actions live in the actor's unit box ``[-1, 1]^A`` (stored, and fed to the
critic) and are mapped affinely onto the task's action box for the environment.

The critic's target, the actor's loss and the behaviour action are methods, so the action-robust variants
(:mod:`wr2l_jax.baselines.action_robust`) change only those.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from wr2l_jax.baselines import noise, replay
from wr2l_jax.baselines.config import DDPGConfig, DDPGHyper, DDPGStatic
from wr2l_jax.baselines.optim import descend
from wr2l_jax.baselines.replay import Experience, ReplayBuffer
from wr2l_jax.envs.base import Task
from wr2l_jax.learner import Learner
from wr2l_jax.ppo.networks import MLP
from wr2l_jax.ppo.normalization import RunningStats, init_stats, update_stats
from wr2l_jax.ppo.rollout import PolicyFn, PolicyStep, Rollout, RolloutState
from wr2l_jax.ppo.state import make_optimizer, network_input


class DeterministicActor(nn.Module):
    """``[..., obs] -> [..., A]`` in ``(-1, 1)``: tanh of an MLP (small output gain: initial actions near 0)."""

    action_size: int
    hidden: Sequence[int]
    activation: str

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(MLP(self.hidden, self.action_size, self.activation, out_gain=0.01)(obs))


class QCritic(nn.Module):
    """``([..., obs], [..., A]) -> [...]`` action value of a unit-box action."""

    hidden: Sequence[int]
    activation: str

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return MLP(self.hidden, 1, self.activation)(jnp.concatenate([obs, action], axis=-1))[..., 0]


@struct.dataclass
class DDPGParams:
    actor: dict
    critic: dict


@dataclasses.dataclass(frozen=True)
class DDPGNetworks:
    """The two modules, and the affine map from the unit box onto the task's action box."""

    actor: DeterministicActor
    critic: QCritic
    action_low: np.ndarray
    action_high: np.ndarray

    def init_actor(self, key: jax.Array, obs_size: int) -> dict:
        return self.actor.init(key, jnp.zeros((obs_size,), jnp.float32))

    def init(self, key: jax.Array, obs_size: int) -> DDPGParams:
        k_actor, k_critic = jax.random.split(key)
        dummy_action = jnp.zeros((self.actor.action_size,), jnp.float32)
        return DDPGParams(
            actor=self.init_actor(k_actor, obs_size),
            critic=self.critic.init(k_critic, jnp.zeros((obs_size,), jnp.float32), dummy_action),
        )

    def act(self, actor: dict, obs: jax.Array) -> jax.Array:
        """``[..., A]`` unit-box action of (normalised) observations ``[..., obs_size]``."""
        return self.actor.apply(actor, obs)

    def q(self, critic: dict, obs: jax.Array, action: jax.Array) -> jax.Array:
        return self.critic.apply(critic, obs, action)

    def env_action(self, unit: jax.Array) -> jax.Array:
        """``[..., A]`` the task's action for a unit-box action."""
        return self.action_low + 0.5 * (unit + 1.0) * (self.action_high - self.action_low)


@struct.dataclass
class DDPGState:
    """Everything DDPG carries between iterations (a pytree; ``vmap`` adds a leading axis).

    Attributes:
      params: online actor and critic.
      target: their Polyak-averaged copies, used in the critic's target.
      actor_opt, critic_opt: Adam states.
      obs_stats: running observation statistics; frozen during an iteration, merged after it.
      buffer: the replay ring.
      rollout: the worlds, continued across iterations.
      noise: ``[B, A]`` the OU process of each world (zeros, unused, with Gaussian noise).
      hyper: traced hyper-parameters.
      iteration: ``[]`` int32 iterations done.
      env_steps: ``[]`` int32 env steps simulated.
      stopped: ``[]`` bool, always False (DDPG has no stopping rule; kept for the trainer's common metrics).
    """

    params: DDPGParams
    target: DDPGParams
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    obs_stats: RunningStats
    buffer: ReplayBuffer
    rollout: RolloutState
    noise: jax.Array
    hyper: DDPGHyper
    iteration: jax.Array
    env_steps: jax.Array
    stopped: jax.Array


def polyak(target: Any, online: Any, tau: jax.Array) -> Any:
    """``τ · online + (1 − τ) · target``, leaf by leaf."""
    return optax.incremental_update(online, target, tau)


@dataclasses.dataclass(frozen=True)
class DDPG(Learner[DDPGState]):
    """DDPG for one task and static configuration, a :class:`~wr2l_jax.learner.Learner` (its ``run`` and
    ``evaluate`` are the contract's own). Every method is pure and jittable; none closes over a model.

    Attributes:
      config: static fields (closed over) and the default hyper-parameters.
      task: the environment (continuous actions).
      networks: actor, critic and the action map.
      rollout: the ``B`` worlds, one step per call.
    """

    config: DDPGConfig
    task: Task
    networks: DDPGNetworks
    rollout: Rollout

    @property
    def static(self) -> DDPGStatic:
        return self.config.static

    def init(self, key: jax.Array, model: Any, hyper: DDPGHyper | None = None) -> DDPGState:
        """A fresh state: new networks (targets equal to them), Adam states, an empty buffer, worlds reset."""
        hyper = (self.config.hyper if hyper is None else hyper).validate().as_arrays()
        k_params, k_worlds = jax.random.split(key)
        params = self.networks.init(k_params, self.task.obs_size)
        # The PPO optimiser (global-norm clipping, then Adam's scaling) reads max_grad_norm and adam_eps only.
        optimizer = make_optimizer(hyper)
        zero = jnp.zeros((), jnp.int32)
        return DDPGState(
            params=params,
            target=params,
            actor_opt=optimizer.init(params.actor),
            critic_opt=optimizer.init(params.critic),
            obs_stats=init_stats(self.task.obs_size),
            buffer=replay.init_buffer(self.static.buffer_size, self.task.obs_size, self.task.action_size),
            rollout=self.rollout.reset(model, k_worlds),
            noise=jnp.zeros((self.static.num_envs, self.task.action_size), jnp.float32),
            hyper=hyper,
            iteration=zero,
            env_steps=zero,
            stopped=jnp.zeros((), bool),
        )

    def reset_worlds(self, state: DDPGState, model: Any, key: jax.Array) -> DDPGState:
        """Restart every world's episode under ``model``."""
        return state.replace(rollout=self.rollout.reset(model, key), noise=jnp.zeros_like(state.noise))

    def network_input(self, state: DDPGState, obs: jax.Array) -> jax.Array:
        return network_input(self.static, state.obs_stats, state.hyper, obs)

    def act_fn(self, state: DDPGState, deterministic: bool = True) -> Callable[[jax.Array, jax.Array], jax.Array]:
        """``(obs [N, obs_size], key) -> env action``: the actor, plus its Gaussian exploration noise when not
        ``deterministic``."""

        def act(obs: jax.Array, key: jax.Array) -> jax.Array:
            unit = self.networks.act(state.params.actor, self.network_input(state, obs))
            if not deterministic:
                unit = jnp.clip(unit + noise.gaussian(key, unit.shape, state.hyper.noise_std), -1.0, 1.0)
            return self.networks.env_action(unit)

        return act

    # The three pieces the action-robust variants replace.

    def behaviour(self, state: DDPGState, x: jax.Array, perturbation: jax.Array, key: jax.Array) -> jax.Array:
        """``[B, A]`` the exploring unit action at normalised observations ``x`` ``[B, obs_size]``."""
        del key  # DDPG's exploration is all in ``perturbation``
        return jnp.clip(self.networks.act(state.params.actor, x) + perturbation, -1.0, 1.0)

    def next_value(self, state: DDPGState, next_x: jax.Array) -> jax.Array:
        """``[M]`` the targets' value of the successors, ``Q'(s', μ'(s'))``."""
        return self.networks.q(state.target.critic, next_x, self.networks.act(state.target.actor, next_x))

    def actor_loss(self, actor: dict, state: DDPGState, x: jax.Array) -> jax.Array:
        """``[]`` ``−E[Q(s, μ(s))]`` under the (just updated) critic."""
        return -jnp.mean(self.networks.q(state.params.critic, x, self.networks.act(actor, x)))

    # Acting.

    def _perturbation(self, state_noise: jax.Array, hyper: DDPGHyper, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(noise state, perturbation)``, each ``[B, A]``: one OU step, or a fresh Gaussian draw."""
        if self.static.noise == "ou":
            moved = noise.ou_step(state_noise, key, hyper.noise_std, hyper.ou_theta, hyper.ou_dt)
            return moved, moved
        return state_noise, noise.gaussian(key, state_noise.shape, hyper.noise_std)

    def _behaviour_policy(self, state: DDPGState, perturbation: jax.Array) -> PolicyFn:
        """The rollout's policy: uniformly random during the warm-up, :meth:`behaviour` after it."""

        def policy(obs: jax.Array, key: jax.Array) -> PolicyStep:
            k_random, k_behave = jax.random.split(key)
            unit = self.behaviour(state, self.network_input(state, obs), perturbation, k_behave)
            random = jax.random.uniform(k_random, unit.shape, unit.dtype, -1.0, 1.0)
            unit = jnp.where(state.env_steps < state.hyper.warmup_steps, random, unit)
            unused = jnp.zeros(obs.shape[:1], jnp.float32)
            return PolicyStep(action=unit, env_action=self.networks.env_action(unit), log_prob=unused, value=unused)

        return policy

    def collect(self, state: DDPGState, model: Any, key: jax.Array) -> tuple[DDPGState, Experience, dict]:
        """``T`` steps of every world under ``model``: ``[T * B]`` transitions; the worlds and noise advance."""

        def env_step(carry: tuple[RolloutState, jax.Array], step_key: jax.Array):
            worlds, state_noise = carry
            k_noise, k_step = jax.random.split(step_key)
            state_noise, perturbation = self._perturbation(state_noise, state.hyper, k_noise)
            # Rollout records value(successor's observation); with the identity in the critic's place that record
            # is the successor's observation itself (the terminal one at an episode's end), which replay stores.
            worlds, batch, episodes = self.rollout.run(
                worlds, model, self._behaviour_policy(state, perturbation), lambda obs: obs, k_step
            )
            step = jax.tree.map(lambda x: x[0], batch)
            state_noise = jnp.where(step.done[:, None] > 0, 0.0, state_noise)  # each episode starts its own process
            experience = Experience(
                obs=step.obs,
                action=step.action,
                reward=step.reward,
                next_obs=step.next_value,
                terminated=step.terminated,
            )
            return (worlds, state_noise), (experience, episodes)

        keys = jax.random.split(key, self.static.num_steps)
        (worlds, state_noise), (experience, episodes) = jax.lax.scan(env_step, (state.rollout, state.noise), keys)
        episodes = jax.tree.map(jnp.sum, episodes)
        flat = jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), experience)
        metrics = {
            "episode_return": episodes.mean_return,
            "episode_length": episodes.mean_length,
            "episodes": episodes.count,
            "simulator_failures": episodes.simulator_failures,
        }
        return state.replace(rollout=worlds, noise=state_noise), flat, metrics

    # Learning.

    def _critic_loss(self, critic: dict, x: jax.Array, action: jax.Array, target: jax.Array):
        q = self.networks.q(critic, x, action)
        return 0.5 * jnp.mean((q - target) ** 2), jnp.mean(q)

    def gradient_step(self, state: DDPGState, key: jax.Array) -> tuple[DDPGState, dict]:
        """One minibatch: critic step, actor step (under the new critic), then both targets move by τ."""
        hyper = state.hyper
        batch = replay.sample(state.buffer, key, self.static.minibatch_size)
        x, next_x = self.network_input(state, batch.obs), self.network_input(state, batch.next_obs)
        target = batch.reward * hyper.reward_scale + hyper.gamma * (1.0 - batch.terminated) * self.next_value(
            state, next_x
        )
        optimizer = make_optimizer(hyper)
        (value_loss, q_mean), grads = jax.value_and_grad(self._critic_loss, has_aux=True)(
            state.params.critic, x, batch.action, jax.lax.stop_gradient(target)
        )
        critic, critic_opt = descend(optimizer, hyper.critic_lr, state.params.critic, grads, state.critic_opt)
        state = state.replace(params=state.params.replace(critic=critic), critic_opt=critic_opt)
        policy_loss, grads = jax.value_and_grad(self.actor_loss)(state.params.actor, state, x)
        actor, actor_opt = descend(optimizer, hyper.actor_lr, state.params.actor, grads, state.actor_opt)
        params = state.params.replace(actor=actor)
        state = state.replace(params=params, actor_opt=actor_opt, target=polyak(state.target, params, hyper.tau))
        return state, {"policy_loss": policy_loss, "value_loss": value_loss, "q_mean": q_mean}

    def updates(self, state: DDPGState, key: jax.Array) -> tuple[DDPGState, dict]:
        """``G`` gradient steps; metrics are their means."""
        keys = jax.random.split(key, self.static.updates_per_iteration)
        state, metrics = jax.lax.scan(self.gradient_step, state, keys)
        return state, jax.tree.map(jnp.mean, metrics)

    def _learn(self, state: DDPGState, key: jax.Array) -> tuple[DDPGState, dict]:
        """:meth:`updates` once the warm-up is over; before it the state is kept and the metrics are NaN."""
        shapes = jax.eval_shape(self.updates, state, key)[1]

        def skip(state: DDPGState, key: jax.Array) -> tuple[DDPGState, dict]:
            return state, {name: jnp.full(s.shape, jnp.nan, s.dtype) for name, s in shapes.items()}

        return jax.lax.cond(state.env_steps >= state.hyper.warmup_steps, self.updates, skip, state, key)

    def iteration(self, state: DDPGState, model: Any, key: jax.Array) -> tuple[DDPGState, dict]:
        """Collect ``B * T`` transitions under ``model`` into the buffer, then ``G`` gradient steps.

        ``metrics`` are ``[]`` scalars: ``episode_return`` (mean over episodes that ended in this iteration, NaN if
        none), ``episode_length``, ``episodes``, ``simulator_failures``, ``policy_loss``, ``value_loss``,
        ``q_mean`` (NaN during the warm-up), ``entropy`` (NaN: the policy is deterministic), ``buffer_size``,
        ``env_steps``, ``stopped``.
        """
        k_collect, k_learn = jax.random.split(key)
        state, experience, metrics = self.collect(state, model, k_collect)
        state = state.replace(
            buffer=replay.add(state.buffer, experience), env_steps=state.env_steps + self.static.steps_per_iteration
        )
        state, learn_metrics = self._learn(state, k_learn)
        obs_stats = update_stats(state.obs_stats, experience.obs) if self.static.normalize_obs else state.obs_stats
        state = state.replace(obs_stats=obs_stats, iteration=state.iteration + 1)
        return state, {
            **metrics,
            **learn_metrics,
            "entropy": jnp.asarray(jnp.nan, jnp.float32),
            "buffer_size": state.buffer.size,
            "env_steps": state.env_steps,
            "stopped": state.stopped,
        }


def check_continuous(task: Task, algo: str) -> None:
    if task.discrete_actions:
        raise ValueError(
            f"{algo} needs continuous actions; task {task.name!r} has discrete ones; allowed: a task "
            "with a continuous action box (e.g. cartpole rather than cartpole_discrete)"
        )


def make_ddpg_networks(static: DDPGStatic, task: Task) -> DDPGNetworks:
    return DDPGNetworks(
        actor=DeterministicActor(task.action_size, static.actor_hidden, static.activation),
        critic=QCritic(static.critic_hidden, static.activation),
        action_low=np.asarray(task.action_low, np.float32),
        action_high=np.asarray(task.action_high, np.float32),
    )


def ddpg_parts(config: DDPGConfig, task: Task, model_axes: Any, algo: str) -> dict:
    """The constructor arguments of :class:`DDPG` (and of its subclasses) for ``task``."""
    check_continuous(task, algo)
    return dict(
        config=config,
        task=task,
        networks=make_ddpg_networks(config.static, task),
        rollout=Rollout(task, config.static.num_envs, 1, model_axes),
    )


def make_ddpg(config: DDPGConfig, task: Task, model_axes: Any = None) -> DDPG:
    """DDPG for ``task``; ``model_axes`` is ``None`` (one model for all worlds) or ``0`` (one φ per world)."""
    return DDPG(**ddpg_parts(config, task, model_axes, "ddpg"))
