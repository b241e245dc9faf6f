"""What a run's ball holds, measured once after training for ``summary.json``: W at the adversary's final point on
a held-out bucket, and each parameter's reach in the measured ball.

Phase I keeps W ≤ ε on the bucket it is held to (``TrainerState.bucket``) by construction, so that number alone
cannot show whether the bound is one of the dynamics or of the bucket's draw. The held-out bucket is a fresh one of
the same size and state scale rule (:meth:`~wr2l_jax.train.trainer.Trainer.collect_bucket`), drawn with
:func:`held_out_key`, and W at the same point is measured on it by the same estimator. The measured reach is what
:func:`~wr2l_jax.ball_reach.measured_alone` measures on the run's own ball and bucket, beside the quadratic model's
reach.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.adversary import measured_rays
from wr2l_jax.ball_reach import MAX_HALVINGS, alone_ends, alone_physical
from wr2l_jax.train.state import TrainerState
from wr2l_jax.train.trainer import Trainer
from wr2l_jax.wasserstein import Bucket


@struct.dataclass
class BallCheck:
    """Attributes:
    wasserstein_held_out: ``[]`` W at ``state.x`` on the held-out bucket.
    measured_low, measured_high: ``[d]`` physical ends, per parameter alone, of the measured ball ``W ≤ ε`` on
      the run's own bucket.
    """

    wasserstein_held_out: jax.Array
    measured_low: jax.Array
    measured_high: jax.Array


def held_out_key(trainer: Trainer, seed: int) -> jax.Array:
    """The held-out bucket's key for the run of ``seed``: its ball key folded with 1, which differs from every key
    the run draws from (those are split from the ball key, or folded into another key)."""
    k_ball, _, _ = trainer.init_keys(jax.random.PRNGKey(seed))
    return jax.random.fold_in(k_ball, 1)


def ball_check(trainer: Trainer, state: TrainerState, held_out: Bucket) -> BallCheck:
    """The :class:`BallCheck` of ``state`` with ``held_out`` the held-out bucket (``trainer.collect_bucket`` of
    :func:`held_out_key`: the program that collected init's bucket); traceable (one jitted call per run, vmappable
    over runs trained together).

    The ends' bisections on the run's own bucket and W at ``state.x`` on the held-out one (a ray of one probe) are
    one :func:`~wr2l_jax.adversary.measured_rays`: the program holds one copy of the bucket's simulation."""
    ball, epsilon = state.ball, state.epsilon
    ends = alone_ends(ball, epsilon)  # [2d, d]
    rays = ends.shape[0]
    budgets = jnp.concatenate([jnp.full(rays, MAX_HALVINGS + 1, jnp.int32), jnp.ones(1, jnp.int32)])
    on_held_out = jnp.arange(rays + 1) == rays

    def constraint_of(held):
        bucket = jax.tree.map(lambda own, other: jnp.where(held, other, own), state.bucket, held_out)
        return trainer.wasserstein(bucket)

    points = jnp.concatenate([ends, state.x[None]])
    t, w = measured_rays(constraint_of, ball.center, points, epsilon, budgets, on_held_out)
    low, high = alone_physical(trainer.coords, ball.center + t[:rays, None] * (ends - ball.center))
    return BallCheck(w[rays], low, high)
