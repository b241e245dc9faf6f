"""What a run carries between outer iterations, and the keys of one outer iteration (apart from the
:class:`~wr2l_jax.train.trainer.Trainer`, so that an algorithm's ``worlds`` can read the state without importing
the trainer)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
from flax import struct

from wr2l_jax.adversary import WassersteinBall
from wr2l_jax.wasserstein import Bucket


@struct.dataclass
class TrainerState:
    """Everything a run carries between outer iterations (a pytree of arrays: checkpointable, vmappable).

    Attributes:
      learner: the Phase II learner's state (:class:`~wr2l_jax.ppo.state.PPOState`, or a baseline learner's own:
        policy, optimiser, running worlds).
      x: ``[d]`` the adversary's current worst case in normalised coordinates (0 is φ0).
      ball: the Wasserstein ball (H0 at φ0, its inverse, physical bounds).
      bucket: the (s, a) pairs W is measured on (collected once at φ0).
      h0_floored: ``[]`` int32 eigenvalues of H0 raised to the positive-definite floor.
      probes: ``[2d + 1, d]`` the ball's fixed probe set (:func:`~wr2l_jax.adversary.probe_set`: the center and
        its semi-axis ends, held to the measured ball), where WR²L reports the return every outer iteration (the
        reference alone for algorithms that report none: ``Algorithm.uses_probes``).
      epsilon: ``[]`` radius ε (traced, so a sweep over ε is a ``vmap``).
      outer: ``[]`` int32 outer iterations done.
      key: the run's base key; outer iteration ``i`` uses ``fold_in(key, i)``.
    """

    learner: Any
    x: jax.Array
    ball: WassersteinBall
    bucket: Bucket
    h0_floored: jax.Array
    probes: jax.Array
    epsilon: jax.Array
    outer: jax.Array
    key: jax.Array


class IterationKeys(NamedTuple):
    """One outer iteration's keys: the algorithm's choice of worlds, Phase II (the learner), the return at φ0."""

    worlds: jax.Array
    learner: jax.Array
    nominal: jax.Array


def iteration_keys(state: TrainerState) -> IterationKeys:
    """The keys of outer iteration ``state.outer``: ``fold_in(state.key, state.outer)`` split three ways."""
    return IterationKeys(*jax.random.split(jax.random.fold_in(state.key, state.outer), 3))
