"""A PPO state's policy as a :class:`~wr2l_jax.export.NumpyPolicy`: the same weights, observation statistics and
action transform, evaluated in numpy."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from wr2l_jax.export import Layers, NumpyPolicy
from wr2l_jax.ppo.normalization import VAR_EPS
from wr2l_jax.ppo.state import PPOState
from wr2l_jax.ppo.train import PPO


def _dense_layers(module_params: dict) -> Layers:
    mlp = module_params["params"]["MLP_0"]
    names = sorted(mlp, key=lambda n: int(n.split("_")[1]))  # Dense_0, Dense_1, ... in call order (not Dense_10)
    return tuple((np.asarray(mlp[n]["kernel"], np.float32), np.asarray(mlp[n]["bias"], np.float32)) for n in names)


def numpy_policy(ppo: PPO, state: PPOState, meta: Mapping[str, Any] | None = None) -> NumpyPolicy:
    """The deterministic policy of ``ppo.act_fn(state)`` (and the critic) in numpy; ``meta`` is carried along.

    Learners built on PPO (``wr2l``, ``ppo``, ``dr``, ``epopt``, ``trpo``, ``rarl``'s protagonist) export; the
    deterministic actors of the DDPG family raise a ``ValueError`` (not supported yet)."""
    if not isinstance(ppo, PPO):
        raise ValueError(
            f"exporting a {type(ppo).__name__} policy is not supported; allowed: runs of algorithms "
            f"trained with PPO's networks (wr2l, ppo, dr, epopt, trpo, rarl)"
        )
    state = jax.device_get(state)
    static, networks = ppo.config.static, ppo.networks
    stats = state.obs_stats if static.normalize_obs else None
    actor = state.params.actor["params"]
    return NumpyPolicy(
        actor=_dense_layers(state.params.actor),
        critic=_dense_layers(state.params.critic),
        activation=static.activation,
        discrete=networks.discrete,
        log_std=None if networks.discrete else np.asarray(actor["log_std"], np.float32),
        obs_mean=None if stats is None else np.asarray(stats.mean, np.float32),
        obs_var=None if stats is None else np.asarray(stats.var, np.float32),
        obs_eps=VAR_EPS,
        obs_clip=float(state.hyper.obs_clip),
        action_low=np.asarray(networks.action_low, np.float32),
        action_high=np.asarray(networks.action_high, np.float32),
        meta=dict(meta or {}),
    )
