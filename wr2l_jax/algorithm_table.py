"""The table of algorithms by name: what the command line offers, before JAX loads.

Each row names an algorithm, says what it does in one line, which of ``wr2l train``'s own flags set its
settings, and where its :class:`wr2l_jax.train.algorithms.Algorithm` (what it does between two Phase II phases,
its learner, config type, per-task default and label) lives. This module imports nothing heavy, so ``--help`` and
argument errors answer at once; :func:`load` imports the ``Algorithm`` itself when it is first asked for (so
``wr2l_jax.train.config`` reaches the algorithms through this table, not by importing them).

A new algorithm is one module defining its ``Algorithm`` plus one row: ``register(AlgorithmEntry(...))``, or a
line in :data:`ENTRIES` for a built-in one.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class Flag:
    """A ``wr2l train`` flag that sets one config field: ``--{dest with - for _}``, parsed with ``type``."""

    dest: str
    path: str
    type: Callable[[str], object]
    help: str


@dataclasses.dataclass(frozen=True)
class AlgorithmEntry:
    """One row.

    Attributes:
      name: what ``TrainConfig.algo`` and ``--algo`` call it.
      ref: ``"module:attribute"`` of its ``Algorithm``, imported on first use.
      description: one line for ``--help`` and the docs.
      flags: the flags of ``wr2l train`` that set its own settings (any other algorithm's are refused with it).
    """

    name: str
    ref: str
    description: str
    flags: tuple[Flag, ...] = ()


_BUILT_IN = "wr2l_jax.train.algorithms"
_RANDOMIZE = Flag(
    "randomize",
    "randomization.half_width",
    float,
    "half-width of the box of random phi, relative to phi0 (default 0.5)",
)
_CANDIDATES = Flag(
    "epopt_candidates", "randomization.candidates", int, "random systems scored per outer iteration (default 64)"
)
_FRACTION_HELP = "the worst fraction of the candidates PPO trains on (default 0.1)"
_ALPHA = Flag(
    "alpha", "learner.hyper.alpha", float, "the adversary's probability (PR) or mixture weight (NR) (default 0.1)"
)

ENTRIES: dict[str, AlgorithmEntry] = {}


def register(entry: AlgorithmEntry) -> AlgorithmEntry:
    """Add ``entry`` to the table (``TrainConfig(algo=entry.name)`` and ``--algo`` then accept it); returns it."""
    ENTRIES[entry.name] = entry
    return entry


for _entry in (
    AlgorithmEntry(
        "wr2l",
        f"{_BUILT_IN}:WR2L",
        "Phase I moves phi to the worst case inside the Wasserstein ball, PPO trains there",
    ),
    AlgorithmEntry("ppo", f"{_BUILT_IN}:PPO_AT_PHI0", "PPO at phi0 (no adversary)"),
    AlgorithmEntry(
        "dr",
        f"{_BUILT_IN}:DOMAIN_RANDOMIZATION",
        "domain randomisation: every episode under its own random phi",
        (_RANDOMIZE,),
    ),
    AlgorithmEntry(
        "epopt",
        f"{_BUILT_IN}:EPOPT",
        "EPOpt: episodes under the worst-scoring fraction of random systems",
        (_RANDOMIZE, Flag("epopt_fraction", "randomization.fraction", float, _FRACTION_HELP), _CANDIDATES),
    ),
    AlgorithmEntry(
        "dr-ball",
        f"{_BUILT_IN}:DR_OVER_BALL",
        "domain randomisation over WR2L's ball: every episode under its own phi, uniform in the ball",
    ),
    AlgorithmEntry(
        "epopt-traj",
        f"{_BUILT_IN}:EPOPT_TRAJECTORY",
        "EPOpt's trajectory-level CVaR: whole episodes under random systems, PPO on the worst fraction",
        # Its CVaR fraction belongs to its learner, which ranks whole episodes.
        (_RANDOMIZE, Flag("epopt_fraction", "learner.fraction", float, _FRACTION_HELP)),
    ),
    AlgorithmEntry(
        "trpo",
        f"{_BUILT_IN}:TRPO",
        "TRPO at phi0 (natural gradient by conjugate gradients, KL-constrained line search)",
    ),
    AlgorithmEntry(
        "rarl",
        f"{_BUILT_IN}:RARL",
        "RARL at phi0: a PPO adversary pushes named bodies with bounded forces, zero-sum",
        (
            Flag(
                "adv_force",
                "learner.adv_force",
                float,
                "the bound of every force component the adversary applies, in newtons (default 5)",
            ),
        ),
    ),
    AlgorithmEntry("ddpg", f"{_BUILT_IN}:DDPG", "DDPG at phi0 (replay buffer on the device, target networks)"),
    AlgorithmEntry(
        "pr-mdp",
        f"{_BUILT_IN}:PR_MDP",
        "PR-MDP (AR-DDPG): with probability alpha an adversary's action replaces the agent's",
        (_ALPHA,),
    ),
    AlgorithmEntry(
        "nr-mdp",
        f"{_BUILT_IN}:NR_MDP",
        "NR-MDP (AR-DDPG): the executed action is (1 - alpha) a + alpha a_adversary",
        (_ALPHA,),
    ),
):
    register(_entry)


def get(name: str) -> AlgorithmEntry:
    """The row called ``name``; a ``ValueError`` naming the known ones otherwise."""
    if name not in ENTRIES:
        raise ValueError(f"algo = {name!r}; allowed: {', '.join(ENTRIES)}")
    return ENTRIES[name]


def resolve(ref: str) -> Any:
    """The attribute ``"module:attribute"`` names, importing its module."""
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def load(name: str) -> Any:
    """The :class:`~wr2l_jax.train.algorithms.Algorithm` of the row called ``name`` (imported on first use); a
    ``ValueError`` naming the known ones for an unknown name."""
    return resolve(get(name).ref)


def learner_configs() -> dict[str, type]:
    """The learner config types of every registered algorithm by class name (what a run's ``config.json``
    names)."""
    types = (load(name).learner_config for name in ENTRIES)
    return {t.__name__: t for t in types if t is not None}
