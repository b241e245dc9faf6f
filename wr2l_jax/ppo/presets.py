"""Per-task default PPO configurations, and where each number comes from.

Two scales per task:

- ``"paper"``: the WR²L paper's setting (Abdullah et al. 2019, §6): 2×64 tanh actor and critic, 5,000–10,000
  transitions per update (here ``num_envs * num_steps`` = 8,192 for the MuJoCo tasks), PPO + GAE. The paper gives
  no other PPO numbers, so the rest are the standard PPO MuJoCo settings (Schulman et al. 2017, Table 3;
  CleanRL's ``ppo_continuous_action``): lr 3e-4 annealed, γ 0.99, λ 0.95, clip 0.2, 10 epochs, minibatches of
  256, no entropy bonus, gradient norm 0.5, observation normalisation.
- ``"gpu"``: many parallel worlds with short unrolls for accelerator throughput, in the style of brax's and
  MuJoCo Playground's PPO settings (2,048–4,096 worlds, unrolls of 16–32, 32 minibatches, a few epochs, reward
  scaling, small entropy bonus). These are starting points for the GPU benchmarks of issue 3, not yet tuned
  values: tune them there and record the outcome in ``docs/benchmarks.md``.

``cartpole`` / ``cartpole_discrete`` (both scales the same): CleanRL's CartPole settings (γ 0.99, λ 0.95, clip 0.2,
value clipping, lr annealing, the paper's network) changed for speed after a sweep on this package (8 seeds each,
greedy return over 16 episodes): 16 worlds × 64 steps, 8 epochs of 8 minibatches, lr 1e-3, no entropy bonus, 200
iterations (~205k steps). It reached ≥ 486 of 500 on 8/8 seeds for ``cartpole_discrete``; CleanRL's own setting
(4 × 128, 4 epochs, lr 2.5e-4) was still near 300 at 100k steps, and lr 3e-3 or 300 iterations were less reliable
(greedy returns of some seeds fell back late). The continuous ``cartpole`` is less reliable with it (6/8 seeds at
500 for 4 epochs of 4 minibatches).
"""

from __future__ import annotations

import dataclasses

from wr2l_jax.ppo.config import PPOConfig, PPOHyper, PPOStatic
from wr2l_jax.tasks import TASK_NAMES, TASKS

SCALES = ("paper", "gpu")

_CARTPOLE = PPOConfig(
    PPOStatic(num_envs=16, num_steps=64, num_minibatches=8, update_epochs=8, num_iterations=200, anneal_lr=True),
    PPOHyper(learning_rate=1e-3, ent_coef=0.0),
)

# Gymnasium-scale MuJoCo tasks at the paper's scale: 8 worlds x 1,024 steps = 8,192 transitions per update.
_MUJOCO_PAPER = PPOStatic(num_envs=8, num_steps=1024, num_minibatches=32, update_epochs=10, anneal_lr=True)
_MUJOCO_PAPER_HYPER = PPOHyper(learning_rate=3e-4, gamma=0.99, gae_lambda=0.95, ent_coef=0.0)

_GPU = PPOStatic(num_envs=2048, num_steps=32, num_minibatches=32, update_epochs=4, anneal_lr=False)

_PRESETS: dict[tuple[str, str], PPOConfig] = {
    ("cartpole", "paper"): _CARTPOLE,
    ("cartpole", "gpu"): _CARTPOLE,
    # 1M env steps: InvertedPendulum-v5 is solved (1,000) well within it by standard PPO.
    ("inverted_pendulum", "paper"): PPOConfig(
        dataclasses.replace(_MUJOCO_PAPER, num_iterations=122), _MUJOCO_PAPER_HYPER
    ),
    ("inverted_pendulum", "gpu"): PPOConfig(
        dataclasses.replace(_GPU, num_envs=1024, num_steps=16, num_iterations=300),
        PPOHyper(learning_rate=3e-4, gamma=0.99, ent_coef=1e-3, reward_scale=0.1),
    ),
    # 2M env steps each at the paper's scale (CleanRL's 1M is short of the returns issue 3 asks for).
    ("hopper", "paper"): PPOConfig(dataclasses.replace(_MUJOCO_PAPER, num_iterations=244), _MUJOCO_PAPER_HYPER),
    ("walker2d", "paper"): PPOConfig(dataclasses.replace(_MUJOCO_PAPER, num_iterations=244), _MUJOCO_PAPER_HYPER),
    ("halfcheetah", "paper"): PPOConfig(dataclasses.replace(_MUJOCO_PAPER, num_iterations=244), _MUJOCO_PAPER_HYPER),
    # ~50M env steps (2,048 worlds x 32 steps x 763 iterations) at GPU scale.
    ("hopper", "gpu"): PPOConfig(
        dataclasses.replace(_GPU, num_iterations=763),
        PPOHyper(learning_rate=3e-4, gamma=0.99, ent_coef=1e-3, reward_scale=0.1),
    ),
    ("walker2d", "gpu"): PPOConfig(
        dataclasses.replace(_GPU, num_iterations=763),
        PPOHyper(learning_rate=3e-4, gamma=0.99, ent_coef=1e-3, reward_scale=0.1),
    ),
    ("halfcheetah", "gpu"): PPOConfig(
        dataclasses.replace(_GPU, num_iterations=763, update_epochs=8),
        PPOHyper(learning_rate=3e-4, gamma=0.99, ent_coef=1e-3, reward_scale=0.1),
    ),
}


def default_config(task_name: str, scale: str = "paper") -> PPOConfig:
    """The default configuration of ``task_name`` at ``scale`` (one of :data:`SCALES`)."""
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; allowed: {', '.join(SCALES)}")
    # A task that takes another's presets (the discrete cart-pole) is looked up under that one.
    owner = TASKS[task_name].presets_of if task_name in TASKS else task_name
    if (owner, scale) not in _PRESETS:
        raise ValueError(f"no PPO preset for task {task_name!r}; allowed: {', '.join(TASK_NAMES)}")
    return _PRESETS[(owner, scale)]
