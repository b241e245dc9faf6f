"""The typed PPO training state and the observation pipeline shared by acting and learning."""

from __future__ import annotations

import jax
import optax
from flax import struct

from wr2l_jax.ppo.config import PPOHyper, PPOStatic
from wr2l_jax.ppo.networks import ActorCriticParams
from wr2l_jax.ppo.normalization import RunningStats, normalize
from wr2l_jax.ppo.rollout import RolloutState


@struct.dataclass
class PPOState:
    """Everything PPO carries from one iteration to the next (a pytree; ``vmap`` adds a leading axis).

    Attributes:
      params: actor and critic parameters.
      opt_state: optimiser state of both.
      obs_stats: running observation statistics; frozen during an iteration's rollout and update, merged after.
      rollout: the worlds, continued across iterations.
      hyper: traced hyper-parameters.
      iteration: ``[]`` int32 PPO iterations applied.
      env_steps: ``[]`` int32 environment steps consumed.
      stopped: ``[]`` bool, set once the entropy stopping rule fired; later iterations are no-ops.
    """

    params: ActorCriticParams
    opt_state: optax.OptState
    obs_stats: RunningStats
    rollout: RolloutState
    hyper: PPOHyper
    iteration: jax.Array
    env_steps: jax.Array
    stopped: jax.Array


def network_input(static: PPOStatic, stats: RunningStats, hyper: PPOHyper, obs: jax.Array) -> jax.Array:
    """``[..., obs_size]`` what the networks see: normalised (and clipped) raw observations, or the raw ones."""
    if static.normalize_obs:
        return normalize(stats, obs, hyper.obs_clip)
    return obs


def make_optimizer(hyper: PPOHyper) -> optax.GradientTransformation:
    """Global-norm clipping then Adam's scaling; the (possibly annealed) step size is applied by the update.

    Built from traced values inside the compiled program, so its state structure never depends on them.
    """
    return optax.chain(optax.clip_by_global_norm(hyper.max_grad_norm), optax.scale_by_adam(eps=hyper.adam_eps))
