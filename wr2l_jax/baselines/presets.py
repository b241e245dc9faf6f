"""Per-task default configurations of the baselines, and where each number comes from.

The MuJoCo tasks get the published settings, with the budget of the PPO preset of the same task
(:mod:`wr2l_jax.ppo.presets`: 1M env steps on ``inverted_pendulum``, 2M on the locomotion tasks), so a figure
compares the algorithms at equal env steps:

- ``ddpg``, ``pr-mdp``, ``nr-mdp``: AR-DDPG's (Tessler et al. 2019, their code's defaults): 2×64 networks, Adam
  1e-4 (actors) and 1e-3 (critic), minibatches of 64, τ = 0.01, γ = 0.99, OU noise σ = 0.2 on the unit box,
  100 env steps then 50 gradient steps per cycle (here 4 worlds × 25 steps), replay 1M, α = 0.1, ten agent updates
  per adversary update. Their runs start learning after one minibatch; here 1,000 random steps.
- ``trpo``: PPO's paper preset (the same networks and 8 × 1,024 transitions per update, the same critic fit) with
  rllab's TRPO step: δ = 0.01, 10 CG iterations, damping 0.1, backtracking by 0.8 up to 10 times.
- ``rarl``: PPO's paper preset for both agents (RARL itself used TRPO; :mod:`wr2l_jax.baselines.rarl` says why
  PPO), RARL's alternation of one protagonist and one adversary iteration, the 5 N bound of RARL's environments,
  and half PPO's iterations: each RARL iteration simulates two rollouts.

``cartpole`` (the continuous one), measured on this package's 2-core CPU (one core, shared) for
``tests/test_baselines_learning.py``: greedy returns (16 episodes) at evaluation checkpoints; "sweep" seeds are
vmapped runs from ``split(key(0 or 7), n)``, "test" seeds the test's own per-seed runs.

- ``ddpg``: 4 worlds, two gradient steps per env step, minibatches of 128, 2×64 ReLU networks, Adam 1e-3, τ = 0.01,
  Gaussian noise 0.1, no observation normalisation (the cart-pole's observations are O(1); with running
  statistics the critic overestimated and the returns swung more), 50k env steps. γ = 0.995: at γ = 0.98 half the
  seeds plateaued near 150-200 steps (the cart drifting out, beyond the discount's horizon); at 0.995 all 8 sweep
  seeds were at >= 469 after 30k steps, three of them back at 138-425 5k steps later.
- ``pr-mdp``, ``nr-mdp``: the same with α = 0.1 and one adversary step per iteration. Within 30k steps PR-MDP
  reached 500 on 8/8 sweep seeds, NR-MDP >= 450 on 7/8 (and test seed 0 only 273), hence 50k: the test seeds
  reached 500 by 30k steps.
- ``trpo``: PPO's cart-pole preset (16 × 64 transitions, the critic's 8 epochs of 8 minibatches at 1e-3) for 120
  iterations (123k env steps); all 12 sweep seeds reached 500 at one of four checkpoints, 11 were there at the end.
- ``rarl``: PPO's cart-pole preset with an initial log-std of −0.5 (with 0, 2 of 4 sweep seeds reached 450 in 150
  iterations), a 1 N push on the cart against the motor's 10 N, 250 iterations (512k env steps, both agents'
  rollouts). At 150 iterations the 12 sweep seeds all reached 500 but test seed 0 peaked at 426.
"""

from __future__ import annotations

import dataclasses

from wr2l_jax import tasks
from wr2l_jax.baselines.config import (
    ActionRobustConfig,
    ActionRobustHyper,
    ActionRobustStatic,
    DDPGConfig,
    DDPGHyper,
    DDPGStatic,
    RARLConfig,
    TrajectoryCVaRConfig,
    TRPOConfig,
    TRPOHyper,
    TRPOStatic,
)
from wr2l_jax.ppo.presets import default_config as ppo_default

# The tasks with presets of their own (the discrete cart-pole takes the cart-pole's: its ``presets_of``).
TASKS = tuple(name for name, entry in tasks.TASKS.items() if entry.presets_of == name)

_AR_DDPG_STATIC = DDPGStatic(
    num_envs=4,
    num_steps=25,
    updates_per_iteration=50,
    minibatch_size=64,
    buffer_size=1_000_000,
    actor_hidden=(64, 64),
    critic_hidden=(64, 64),
    noise="ou",
)
_AR_DDPG_HYPER = DDPGHyper(actor_lr=1e-4, critic_lr=1e-3, tau=0.01, gamma=0.99, noise_std=0.2, warmup_steps=1000)

_DDPG = {
    "cartpole": DDPGConfig(
        DDPGStatic(
            num_envs=4,
            num_steps=1,
            updates_per_iteration=8,
            minibatch_size=128,
            buffer_size=100_000,
            num_iterations=12_500,
            actor_hidden=(64, 64),
            critic_hidden=(64, 64),
            normalize_obs=False,
        ),
        DDPGHyper(actor_lr=1e-3, critic_lr=1e-3, gamma=0.995, tau=0.01, noise_std=0.1, warmup_steps=1000),
    ),
    "inverted_pendulum": DDPGConfig(dataclasses.replace(_AR_DDPG_STATIC, num_iterations=10_000), _AR_DDPG_HYPER),
    **{
        task: DDPGConfig(dataclasses.replace(_AR_DDPG_STATIC, num_iterations=20_000), _AR_DDPG_HYPER)
        for task in ("hopper", "walker2d", "halfcheetah")
    },
}

_TRPO_HYPER = dict(max_kl=0.01, cg_damping=0.1, backtrack_ratio=0.8)

_TRPO_CARTPOLE = TRPOConfig(
    TRPOStatic(**dataclasses.asdict(dataclasses.replace(ppo_default("cartpole").static, num_iterations=120))),
    TRPOHyper(**dataclasses.asdict(ppo_default("cartpole").hyper), **_TRPO_HYPER),
)

_RARL_CARTPOLE = RARLConfig(
    dataclasses.replace(ppo_default("cartpole").static, num_iterations=250, init_log_std=-0.5),
    ppo_default("cartpole").hyper,
    adv_force=1.0,
)


def _check(algo: str, task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"no {algo} preset for task {task!r}; allowed: {', '.join(TASKS)}")


def ddpg(task: str) -> DDPGConfig:
    """DDPG's default on ``task`` (one of :data:`TASKS`)."""
    _check("ddpg", task)
    return _DDPG[task]


def _action_robust(task: str, kind: str) -> ActionRobustConfig:
    _check(f"{kind}-mdp", task)
    ddpg = _DDPG[task]
    adversary_updates = max(1, ddpg.static.updates_per_iteration // 10)
    static = ActionRobustStatic(**dataclasses.asdict(ddpg.static), kind=kind, adversary_updates=adversary_updates)
    return ActionRobustConfig(static, ActionRobustHyper(**dataclasses.asdict(ddpg.hyper), alpha=0.1))


def pr_mdp(task: str) -> ActionRobustConfig:
    """PR-MDP's default on ``task`` (one of :data:`TASKS`)."""
    return _action_robust(task, "pr")


def nr_mdp(task: str) -> ActionRobustConfig:
    """NR-MDP's default on ``task`` (one of :data:`TASKS`)."""
    return _action_robust(task, "nr")


def trpo(task: str) -> TRPOConfig:
    """TRPO's default on ``task`` (one of :data:`TASKS`)."""
    _check("trpo", task)
    if task == "cartpole":
        return _TRPO_CARTPOLE
    ppo = ppo_default(task)
    return TRPOConfig(
        TRPOStatic(**dataclasses.asdict(ppo.static)), TRPOHyper(**dataclasses.asdict(ppo.hyper), **_TRPO_HYPER)
    )


def rarl(task: str) -> RARLConfig:
    """RARL's default on ``task`` (one of :data:`TASKS`)."""
    _check("rarl", task)
    if task == "cartpole":
        return _RARL_CARTPOLE
    ppo = ppo_default(task)
    half = max(1, ppo.static.num_iterations // 2)
    return RARLConfig(dataclasses.replace(ppo.static, num_iterations=half), ppo.hyper, adv_force=5.0)


def trajectory_cvar(task: str) -> TrajectoryCVaRConfig:
    """EPOpt's trajectory-level CVaR on ``task`` (one of :data:`TASKS`): PPO's paper preset updating on the worst
    10 % of 160 whole episodes per iteration (EPOpt's ε = 0.1)."""
    _check("epopt-traj", task)
    ppo = ppo_default(task)
    steps = tasks.get(task).load_class().max_steps  # whole episodes: the task's episode limit
    static = dataclasses.replace(ppo.static, num_envs=160, num_steps=steps, num_minibatches=32)
    return TrajectoryCVaRConfig(static, ppo.hyper, fraction=0.1)
