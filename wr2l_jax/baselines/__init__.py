"""The paper's other baselines on the same machinery as PPO: DDPG, the action-robust PR-/NR-MDP (AR-DDPG), TRPO,
RARL and EPOpt's trajectory-level CVaR. Each learner mirrors :class:`wr2l_jax.ppo.train.PPO`: ``init(key, model,
hyper=None)``, ``run(state, model, key, num_iterations)`` (one ``lax.scan``), ``act_fn(state, deterministic=True)``
(the test-time policy: no adversary) and ``evaluate(state, model, key, num_episodes)``, all pure and jittable with
the model an argument; ``make_<algo>(config, task, model_axes=None)`` builds one, :mod:`~wr2l_jax.baselines.presets`
gives per-task settings (one function per baseline).
"""

from wr2l_jax.baselines.action_robust import ActionRobustDDPG, ActionRobustState, make_action_robust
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
from wr2l_jax.baselines.ddpg import DDPG, DDPGState, make_ddpg
from wr2l_jax.baselines.epopt import TrajectoryCVaR, make_trajectory_cvar
from wr2l_jax.baselines.presets import TASKS
from wr2l_jax.baselines.rarl import RARL, RARLState, make_rarl
from wr2l_jax.baselines.trpo import TRPO, make_trpo

__all__ = [
    "DDPG",
    "RARL",
    "TASKS",
    "TRPO",
    "ActionRobustConfig",
    "ActionRobustDDPG",
    "ActionRobustHyper",
    "ActionRobustState",
    "ActionRobustStatic",
    "DDPGConfig",
    "DDPGHyper",
    "DDPGState",
    "DDPGStatic",
    "RARLConfig",
    "RARLState",
    "TRPOConfig",
    "TRPOHyper",
    "TRPOStatic",
    "TrajectoryCVaR",
    "TrajectoryCVaRConfig",
    "make_action_robust",
    "make_ddpg",
    "make_rarl",
    "make_trajectory_cvar",
    "make_trpo",
]
