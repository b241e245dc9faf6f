"""What several commands share. Nothing here imports JAX at module level: the parser is built from it, and
``wr2l --help`` or a mistyped command must answer before JAX (seconds) would have loaded."""

from __future__ import annotations

import argparse
import functools
import math


def epsilon(text: str) -> float:
    """argparse type of a Wasserstein radius: a finite number ε ≥ 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"ε = {text}; allowed: a finite number ε ≥ 0")
    return value


def add_devices_option(parser: argparse.ArgumentParser) -> None:
    """``--devices N`` of ``wr2l train`` and ``wr2l eval``: the value :func:`wr2l_jax.sharding.make_mesh` takes.
    (Defined here, not taken from :mod:`wr2l_jax.sharding`, which imports JAX.)"""
    parser.add_argument(
        "--devices",
        type=int,
        default=None,
        metavar="N",
        help="split the worlds, perturbations and test systems over the first N devices "
        "(default: all; several hosts: docs/multi_gpu.md)",
    )


@functools.cache
def _budget(env: str, name: str, algo: str) -> tuple[int, int]:
    from wr2l_jax.train.config import preset

    config = preset(env, name, algo=algo)
    return config.outer_iterations, config.env_steps_per_outer


def preset_of(config) -> str:
    """The preset whose budget ``config`` trains at (``smoke``, ``paper``), or, for a run whose budget was
    changed, the budget itself (``1,024 env steps``). A config does not record its preset; its budget tells."""
    from wr2l_jax.train.config import PRESETS

    budget = (config.outer_iterations, config.env_steps_per_outer)
    for name in PRESETS:
        if _budget(config.env, name, config.algo) == budget:
            return name
    return f"{budget[0] * budget[1]:,} env steps"
