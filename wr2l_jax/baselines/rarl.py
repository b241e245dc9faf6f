"""RARL (Pinto et al. 2017): a protagonist and an adversary, two PPO agents, in a zero-sum game on the same worlds.

The adversary pushes named bodies with bounded forces (:mod:`wr2l_jax.baselines.forces`); its reward is the
negated protagonist's. Training alternates as RARL's Algorithm 1: each iteration runs ``N_μ`` protagonist PPO
iterations (a joint rollout of both policies, then a PPO update of the protagonist alone), then ``N_ν`` adversary
iterations (a joint rollout, then an update of the adversary alone). At test time the adversary is off: acting and
evaluation use the protagonist on the task without forces::

    rarl = make_rarl(config, task)
    state = rarl.init(key, model)
    state, metrics = rarl.run(state, model, key, num_iterations)
    returns = rarl.evaluate(state, model, key, num_episodes=16)       # the protagonist alone

:class:`RARL` is a :class:`~wr2l_jax.ppo.train.PPO` (the protagonist's networks, update and acting) whose iteration
is the alternation; its state is the protagonist's :class:`~wr2l_jax.ppo.state.PPOState` plus the adversary's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.baselines.config import RARLConfig
from wr2l_jax.baselines.forces import adversary_space, forced_task
from wr2l_jax.envs.base import Task
from wr2l_jax.ppo.config import PPOConfig, PPOHyper
from wr2l_jax.ppo.networks import make_actor_critic
from wr2l_jax.ppo.normalization import update_stats
from wr2l_jax.ppo.rollout import PolicyFn, PolicyStep, Rollout, Transition, ValueFn
from wr2l_jax.ppo.state import PPOState
from wr2l_jax.ppo.train import PPO
from wr2l_jax.ppo.update import make_ppo_update


@struct.dataclass
class AgentPair:
    """One value per agent (a pytree: the rollout records both agents' actions, log-probabilities and values)."""

    protagonist: Any
    adversary: Any


@struct.dataclass
class RARLState(PPOState):
    """The protagonist's PPO state (its ``rollout`` holds the shared, forced worlds; ``env_steps`` counts every
    simulated step of both agents' rollouts) plus ``adversary``, the adversary's PPO state with ``rollout=None``."""

    adversary: PPOState


def agent_batch(batch: Transition, agent: str, sign: float) -> Transition:
    """One agent's ``[T, B]`` transitions out of a joint rollout; ``sign`` −1 gives the adversary its zero-sum
    reward."""
    pick = lambda pair: getattr(pair, agent)  # noqa: E731
    return batch.replace(
        action=pick(batch.action),
        log_prob=pick(batch.log_prob),
        value=pick(batch.value),
        next_value=pick(batch.next_value),
        reward=sign * batch.reward,
    )


@dataclasses.dataclass(frozen=True)
class RARL(PPO):
    """The protagonist (this PPO's ``networks``, ``update``; ``task`` is the task without forces, ``rollout`` runs
    the forced one) and the ``adversary`` (a PPO over the same forced rollout, acting on the adversary's box).

    ``config.static.num_iterations`` counts RARL iterations; each agent anneals its learning rate over its own
    PPO iterations (``N_μ`` or ``N_ν`` times as many).
    """

    config: RARLConfig
    adversary: PPO

    def init(self, key: jax.Array, model: Any, hyper: PPOHyper | None = None) -> RARLState:
        """Fresh protagonist and adversary (both with ``hyper``), every world reset under ``model``."""
        k_protagonist, k_adversary = jax.random.split(key)
        state = super().init(k_protagonist, model, hyper)
        adversary = self.adversary.init(k_adversary, model, hyper).replace(rollout=None)
        return RARLState(**{f.name: getattr(state, f.name) for f in dataclasses.fields(state)}, adversary=adversary)

    def policy_fn(self, state: RARLState) -> PolicyFn:
        """The behaviour policy in the forced worlds: both agents sample (each field of the
        :class:`~wr2l_jax.ppo.rollout.PolicyStep` an :class:`AgentPair`, the env action the two concatenated), so
        :meth:`collect` records a joint rollout whose ``reward`` is the protagonist's."""
        protagonist, adversary = super().policy_fn(state), self.adversary.policy_fn(state.adversary)

        def policy(obs: jax.Array, key: jax.Array) -> PolicyStep:
            k_protagonist, k_adversary = jax.random.split(key)
            p, a = protagonist(obs, k_protagonist), adversary(obs, k_adversary)
            return PolicyStep(
                action=AgentPair(p.action, a.action),
                env_action=jnp.concatenate([p.env_action, a.env_action], axis=-1),
                log_prob=AgentPair(p.log_prob, a.log_prob),
                value=AgentPair(p.value, a.value),
            )

        return policy

    def value_fn(self, state: RARLState) -> ValueFn:
        protagonist, adversary = super().value_fn(state), self.adversary.value_fn(state.adversary)
        return lambda obs: AgentPair(protagonist(obs), adversary(obs))

    def _protagonist_iteration(self, state: RARLState, model: Any, key: jax.Array) -> tuple[RARLState, dict]:
        k_rollout, k_update = jax.random.split(key)
        state, batch, metrics = self.collect(state, model, k_rollout)
        state, update_metrics = self.update(state, agent_batch(batch, "protagonist", 1.0), k_update)
        state = state.replace(
            obs_stats=self._merge_obs(state.obs_stats, batch), env_steps=state.env_steps + self.config.static.batch_size
        )
        return state, {**metrics, **update_metrics}

    def _adversary_iteration(self, state: RARLState, model: Any, key: jax.Array) -> tuple[RARLState, dict]:
        k_rollout, k_update = jax.random.split(key)
        state, batch, metrics = self.collect(state, model, k_rollout)
        adversary, update_metrics = self.adversary.update(
            state.adversary, agent_batch(batch, "adversary", -1.0), k_update
        )
        adversary = adversary.replace(obs_stats=self._merge_obs(adversary.obs_stats, batch))
        force = self.rollout.task.max_force * jnp.mean(jnp.abs(jnp.clip(batch.action.adversary, -1.0, 1.0)))
        state = state.replace(adversary=adversary, env_steps=state.env_steps + self.config.static.batch_size)
        return state, {**metrics, **update_metrics, "force": force}

    def _merge_obs(self, stats, batch: Transition):
        return update_stats(stats, batch.obs) if self.config.static.normalize_obs else stats

    def _active_iteration(self, state: RARLState, model: Any, key: jax.Array) -> tuple[RARLState, dict]:
        """``N_μ`` protagonist iterations then ``N_ν`` adversary ones; :meth:`PPO.iteration` freezes the state
        once the protagonist's entropy rule fired.

        ``metrics``: the protagonist's PPO metrics (means over its ``N_μ`` iterations; ``episode_return`` is under
        the adversary's forces), the same prefixed ``adversary_`` for the adversary's (``adversary_episode_return``
        is the protagonist's return in those rollouts), ``adversary_force`` (mean |force component|, newtons),
        ``episodes`` and ``simulator_failures`` summed (the latter over both agents' rollouts), ``env_steps``,
        ``stopped``.
        """
        k_protagonist, k_adversary = jax.random.split(key)
        protagonist_step = lambda s, k: self._protagonist_iteration(s, model, k)  # noqa: E731
        adversary_step = lambda s, k: self._adversary_iteration(s, model, k)  # noqa: E731
        state, protagonist = jax.lax.scan(
            protagonist_step, state, jax.random.split(k_protagonist, self.config.protagonist_iterations)
        )
        stopped = protagonist["entropy"][-1] < state.hyper.entropy_threshold
        state, adversary = jax.lax.scan(
            adversary_step, state, jax.random.split(k_adversary, self.config.adversary_iterations)
        )
        state = state.replace(stopped=stopped)
        # nanmean: an iteration in which no episode ended has a NaN episode_return.
        counts = ("episodes", "simulator_failures")
        metrics = {**jax.tree.map(jnp.nanmean, protagonist), **{k: jnp.sum(protagonist[k]) for k in counts}}
        metrics.update({f"adversary_{k}": jnp.nanmean(v) for k, v in adversary.items()})
        metrics["simulator_failures"] += jnp.sum(adversary["simulator_failures"])
        return state, {**metrics, "env_steps": state.env_steps, "stopped": stopped}


def _agent_config(config: RARLConfig, iterations: int) -> PPOConfig:
    static = dataclasses.replace(config.static, num_iterations=config.static.num_iterations * iterations)
    return PPOConfig(static, config.hyper)


def make_rarl(config: RARLConfig, task: Task, model_axes: Any = None) -> RARL:
    """RARL for ``task`` (continuous actions; bodies and bound from ``config``); ``model_axes`` as in
    :func:`wr2l_jax.ppo.make_ppo`."""
    forced = forced_task(task, config.bodies, config.adv_force)
    static = config.static
    rollout = Rollout(forced, static.num_envs, static.num_steps, model_axes)
    protagonist_config = _agent_config(config, config.protagonist_iterations)
    adversary_config = _agent_config(config, config.adversary_iterations)
    protagonist = make_actor_critic(static, task)
    adversary = make_actor_critic(static, adversary_space(forced))
    return RARL(
        config=config,
        task=task,
        networks=protagonist,
        rollout=rollout,
        update=make_ppo_update(protagonist, protagonist_config.static),
        adversary=PPO(
            config=adversary_config,
            task=forced,
            networks=adversary,
            rollout=rollout,
            update=make_ppo_update(adversary, adversary_config.static),
        ),
    )
