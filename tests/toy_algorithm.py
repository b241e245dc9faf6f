"""A toy algorithm, as a contributor would add one: this module and one registration line (tests/test_toy_algorithm.py
registers it): PPO trained at 0.9 × every reference parameter."""

import jax.numpy as jnp

from wr2l_jax.train.algorithms import Algorithm, Worlds


def _shorter(context, state, key):
    x = jnp.full_like(state.x, -0.1)  # normalised: φ0 · (1 - 0.1)
    return Worlds(
        model=context.model_at(x),
        x=x,
        worst_return=jnp.asarray(jnp.nan),
        metrics={"adversary_env_steps": jnp.asarray(0, jnp.int32)},
    )


TOY = Algorithm(_shorter, detail=lambda config: "×0.9")
