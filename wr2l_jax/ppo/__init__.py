"""PPO (the policy learner of WR²L's Phase II) as jittable pure functions of a typed state and an explicit model."""

from wr2l_jax.ppo.config import PPOConfig, PPOHyper, PPOStatic
from wr2l_jax.ppo.presets import default_config
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.ppo.state import PPOState
from wr2l_jax.ppo.train import PPO, make_ppo, make_ppo_train

__all__ = [
    "PPO",
    "PPOConfig",
    "PPOHyper",
    "PPOStatic",
    "PPOState",
    "Transition",
    "default_config",
    "make_ppo",
    "make_ppo_train",
]
