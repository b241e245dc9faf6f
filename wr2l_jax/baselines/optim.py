"""The optimiser step the baselines share: PPO's optimiser (global-norm clipping, then Adam's scaling;
:func:`wr2l_jax.ppo.state.make_optimizer`) moved by an explicit, possibly traced, step size."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax


def descend(
    optimizer: optax.GradientTransformation, step_size: jax.Array, params: Any, grads: Any, opt_state: optax.OptState
) -> tuple[Any, optax.OptState]:
    """One step down ``grads``: the optimiser scales them, ``step_size`` sets the length."""
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, jax.tree.map(lambda u: -jnp.asarray(step_size) * u, updates)), opt_state
