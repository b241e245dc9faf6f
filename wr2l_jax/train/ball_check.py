"""What a run's ball holds, measured once after training for ``summary.json``: W at the adversary's final point on
a held-out bucket, and each parameter's reach in the measured ball.

Phase I keeps W ≤ ε on the bucket it is held to (``TrainerState.bucket``) by construction, so that number alone
cannot show whether the bound is one of the dynamics or of the bucket's draw. The held-out bucket is a fresh one of
the same size and state scale rule (:meth:`~wr2l_jax.train.trainer.Trainer.collect_bucket`), drawn with
:func:`held_out_key`, and W at the same point is measured on it by the same estimator. The measured reach is
:func:`~wr2l_jax.ball_reach.measured_alone` of the run's own ball and bucket, beside the quadratic model's reach.
"""

from __future__ import annotations

import jax
from flax import struct

from wr2l_jax.ball_reach import measured_alone
from wr2l_jax.train.state import TrainerState
from wr2l_jax.train.trainer import Trainer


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


def ball_check(trainer: Trainer, state: TrainerState, key: jax.Array) -> BallCheck:
    """The :class:`BallCheck` of ``state`` with the held-out bucket drawn from ``key``; traceable (one jitted call
    per run, vmappable over runs trained together)."""
    held_out = trainer.collect_bucket(key)
    low, high = measured_alone(trainer.wasserstein(state.bucket), state.ball, trainer.coords, state.epsilon)
    return BallCheck(trainer.wasserstein(held_out)(state.x), low, high)
