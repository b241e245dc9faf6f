"""A learner built on PPO's networks and rollouts (TRPO, RARL, trajectory-EPOpt) on the shapes of a PPO config.

Each function takes the learner's config, the PPO config it is compared with and that PPO's env steps per
iteration (``budget``), and returns the learner's config on PPO's network and update shapes and PPO's
hyper-parameters, keeping only what is its own: the comparison with PPO is then at the same batch or budget.
"""

from __future__ import annotations

import dataclasses
import math

from wr2l_jax.baselines.config import RARLConfig, TrajectoryCVaRConfig, TRPOConfig, TRPOHyper, TRPOStatic
from wr2l_jax.ppo.config import PPOConfig, PPOHyper, PPOStatic


def same_shapes(learner: RARLConfig, ppo: PPOConfig, budget: int) -> RARLConfig:
    """RARL: both agents on PPO's shapes; its forces and alternation are its own."""
    return dataclasses.replace(learner, static=ppo.static, hyper=ppo.hyper)


def whole_episodes(learner: TrajectoryCVaRConfig, ppo: PPOConfig, budget: int) -> TrajectoryCVaRConfig:
    """Trajectory-EPOpt: its whole-episode rollouts (the episode limit) in as many worlds as spend ``budget`` env
    steps in one iteration, so one of its iterations is one outer iteration."""
    steps, split = learner.static.num_steps, ppo.static.num_minibatches
    multiple = split // math.gcd(split, steps)  # worlds in steps of this keep the batch divisible
    worlds = max(multiple, multiple * round(budget / steps / multiple))
    return dataclasses.replace(
        learner, static=dataclasses.replace(ppo.static, num_envs=worlds, num_steps=steps), hyper=ppo.hyper
    )


def _own(learner_part, kind: type, ppo_kind: type) -> dict:
    ppo_names = {f.name for f in dataclasses.fields(ppo_kind)}
    return {f.name: getattr(learner_part, f.name) for f in dataclasses.fields(kind) if f.name not in ppo_names}


def trpo(learner: TRPOConfig, ppo: PPOConfig, budget: int) -> TRPOConfig:
    """TRPO: its trust region is its own."""
    return TRPOConfig(
        TRPOStatic(**dataclasses.asdict(ppo.static), **_own(learner.static, TRPOStatic, PPOStatic)),
        TRPOHyper(**dataclasses.asdict(ppo.hyper), **_own(learner.hyper, TRPOHyper, PPOHyper)),
    )
