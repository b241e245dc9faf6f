"""PPO as pure functions of a typed state and an explicit model (the dynamics φ is data).

``make_ppo(config, task)`` bundles the compiled pieces. WR²L calls :meth:`PPO.iteration` (one rollout + update)
under the worst-case model of each outer iteration; the PPO baseline is :func:`make_ppo_train`::

    ppo = make_ppo(config, task)
    state = ppo.init(key, model)                       # params, optimiser, worlds reset under `model`
    state, metrics = ppo.iteration(state, model, key)  # one PPO iteration under `model`
    train = jax.jit(make_ppo_train(config, task))      # train(key, model) -> (state, metrics [num_iterations])
    states, metrics = jax.vmap(train, in_axes=(0, None))(jax.random.split(key, 3), model)   # three seeds
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from wr2l_jax.envs.base import Task
from wr2l_jax.learner import Learner
from wr2l_jax.ppo.config import PPOConfig, PPOHyper
from wr2l_jax.ppo.networks import ActorCritic, make_actor_critic
from wr2l_jax.ppo.normalization import init_stats, update_stats
from wr2l_jax.ppo.rollout import PolicyFn, PolicyStep, Rollout, Transition, ValueFn
from wr2l_jax.ppo.state import PPOState, make_optimizer, network_input
from wr2l_jax.ppo.update import UpdateFn, make_ppo_update
from wr2l_jax.traced import traced_once


@dataclasses.dataclass(frozen=True)
class PPO(Learner[PPOState]):
    """PPO for one task and static configuration, a :class:`~wr2l_jax.learner.Learner` (its ``run`` and
    ``evaluate`` are the contract's own). Every method is pure and jittable; none closes over a model.

    Attributes:
      config: static fields (closed over) and the default hyper-parameters.
      task: the environment.
      networks: actor and critic.
      rollout: B worlds for T steps.
      update: ``ppo_update(train_state, batch, key) -> (train_state, metrics)``.
    """

    config: PPOConfig
    task: Task
    networks: ActorCritic
    rollout: Rollout
    update: UpdateFn

    def init(self, key: jax.Array, model: Any, hyper: PPOHyper | None = None) -> PPOState:
        """A fresh state: new parameters and optimiser, every world reset under ``model``."""
        hyper = (self.config.hyper if hyper is None else hyper).validate().as_arrays()
        k_params, k_worlds = jax.random.split(key)
        params = self.networks.init(k_params, self.task.obs_size)
        return PPOState(
            params=params,
            opt_state=make_optimizer(hyper).init(params),
            obs_stats=init_stats(self.task.obs_size),
            rollout=self.rollout.reset(model, k_worlds),
            hyper=hyper,
            iteration=jnp.zeros((), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            stopped=jnp.zeros((), bool),
        )

    def reset_worlds(self, state: PPOState, model: Any, key: jax.Array) -> PPOState:
        """Restart every world's episode under ``model`` (otherwise episodes continue across a change of φ)."""
        return state.replace(rollout=self.rollout.reset(model, key))

    def policy_fn(self, state: PPOState) -> PolicyFn:
        """The stochastic behaviour policy of ``state`` (observations normalised with its frozen statistics)."""
        static = self.config.static

        def policy(obs: jax.Array, key: jax.Array) -> PolicyStep:
            x = network_input(static, state.obs_stats, state.hyper, obs)
            dist = self.networks.policy(state.params, x)
            action = dist.sample(key)
            return PolicyStep(
                action=action,
                env_action=self.networks.env_action(action),
                log_prob=dist.log_prob(action),
                value=self.networks.value(state.params, x),
            )

        return policy

    def value_fn(self, state: PPOState) -> ValueFn:
        static = self.config.static
        return lambda obs: self.networks.value(state.params, network_input(static, state.obs_stats, state.hyper, obs))

    def act_fn(self, state: PPOState, deterministic=True) -> Callable[[jax.Array, jax.Array], jax.Array]:
        """``(obs [N, obs_size], key) -> env action``: the policy's mode, or a sample when not ``deterministic``
        (a bool, or a traced ``[]`` bool: one program then plays either)."""
        static = self.config.static

        def act(obs: jax.Array, key: jax.Array) -> jax.Array:
            dist = self.networks.policy(state.params, network_input(static, state.obs_stats, state.hyper, obs))
            if isinstance(deterministic, bool):
                return self.networks.env_action(dist.mode() if deterministic else dist.sample(key))
            return self.networks.env_action(jnp.where(deterministic, dist.mode(), dist.sample(key)))

        return act

    def collect(self, state: PPOState, model: Any, key: jax.Array) -> tuple[PPOState, Transition, dict]:
        """One ``[T, B]`` rollout under ``model`` with the current policy; the worlds advance, nothing else."""
        rollout, batch, episodes = self.rollout.run(
            state.rollout, model, self.policy_fn(state), self.value_fn(state), key
        )
        metrics = {
            "episode_return": episodes.mean_return,
            "episode_length": episodes.mean_length,
            "episodes": episodes.count,
            "simulator_failures": episodes.simulator_failures,
        }
        return state.replace(rollout=rollout), batch, metrics

    def _active_iteration(self, state: PPOState, model: Any, key: jax.Array) -> tuple[PPOState, dict]:
        k_rollout, k_update = jax.random.split(key)
        state, batch, rollout_metrics = self.collect(state, model, k_rollout)
        state, metrics = self.update(state, batch, k_update)
        obs_stats = update_stats(state.obs_stats, batch.obs) if self.config.static.normalize_obs else state.obs_stats
        stopped = metrics["entropy"] < state.hyper.entropy_threshold
        state = state.replace(
            obs_stats=obs_stats,
            env_steps=state.env_steps + self.config.static.batch_size,
            stopped=stopped,
        )
        return state, {**rollout_metrics, **metrics, "env_steps": state.env_steps, "stopped": stopped}

    def iteration(self, state: PPOState, model: Any, key: jax.Array) -> tuple[PPOState, dict]:
        """One PPO iteration under ``model``: rollout, update, then the observation statistics absorb the batch.

        Once ``state.stopped`` (the entropy rule fired) it returns ``state`` unchanged, with NaN metrics apart
        from ``env_steps``, ``stopped`` and the counts (0). ``metrics`` are ``[]`` scalars: ``episode_return``
        (mean over episodes that ended in this rollout, NaN if none), ``episode_length``, ``episodes``,
        ``simulator_failures`` (steps undone as unstable), the loss terms, ``entropy``, ``approx_kl``,
        ``clip_fraction``, ``grad_norm``, ``learning_rate``, ``env_steps``, ``stopped``.
        """
        # Traced once for both its output's shapes and the branch that runs it.
        active = traced_once(self, "ppo_iteration", self._active_iteration)
        shapes = jax.eval_shape(active, state, model, key)[1]

        def frozen(state: PPOState) -> tuple[PPOState, dict]:
            none = {k: jnp.zeros((), shapes[k].dtype) for k in ("episodes", "simulator_failures")}
            kept = {**none, "env_steps": state.env_steps}
            metrics = {k: jnp.full(s.shape, jnp.nan, s.dtype) for k, s in shapes.items() if k not in (*kept, "stopped")}
            return state, {**metrics, **kept, "stopped": state.stopped}

        return jax.lax.cond(state.stopped, frozen, lambda s: active(s, model, key), state)


def make_ppo(config: PPOConfig, task: Task, model_axes: Any = None) -> PPO:
    """PPO for ``task``; ``model_axes`` is ``None`` (one model for all worlds) or ``0`` (one φ per world)."""
    static = config.static
    networks = make_actor_critic(static, task)
    return PPO(
        config=config,
        task=task,
        networks=networks,
        rollout=Rollout(task, static.num_envs, static.num_steps, model_axes),
        update=make_ppo_update(networks, static),
    )


def make_ppo_train(config: PPOConfig, task: Task, model_axes: Any = None) -> Callable[..., tuple[PPOState, dict]]:
    """``train(key, model, hyper=None) -> (state, metrics)``: ``config.static.num_iterations`` PPO iterations
    under a fixed ``model`` (the PPO baseline), metrics ``[num_iterations]``. Jit it; ``vmap`` it over keys
    (seeds) or over ``hyper`` (a :class:`PPOHyper` of arrays)."""
    ppo = make_ppo(config, task, model_axes)

    def train(key: jax.Array, model: Any, hyper: PPOHyper | None = None) -> tuple[PPOState, dict]:
        k_init, k_run = jax.random.split(key)
        state = ppo.init(k_init, model, hyper)
        return ppo.run(state, model, k_run, config.static.num_iterations)

    return train
