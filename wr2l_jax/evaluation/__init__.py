"""Robustness evaluation: returns of a policy on many test systems, their summary, and the files ``wr2l eval``
writes. See :mod:`~wr2l_jax.evaluation.systems` (which systems), :mod:`~wr2l_jax.evaluation.core` (the batched
returns), :mod:`~wr2l_jax.evaluation.runs` (policies from run directories), :mod:`~wr2l_jax.evaluation.report`,
:mod:`~wr2l_jax.evaluation.figures` (the paper figures' runs, evaluation cache and tables).
"""

from wr2l_jax.evaluation.core import EvalResult, Evaluator, evaluate, summarize
from wr2l_jax.evaluation.runs import LoadedRun, deterministic_act, load_run
from wr2l_jax.evaluation.stats import SeedSummary, WelchTest, bootstrap_interval, seed_summary, welch
from wr2l_jax.evaluation.systems import (
    Sweep,
    TestSystems,
    grid_systems,
    parse_sweep,
    random_systems,
    sweep_systems,
)

__all__ = [
    "EvalResult",
    "Evaluator",
    "LoadedRun",
    "SeedSummary",
    "Sweep",
    "TestSystems",
    "WelchTest",
    "bootstrap_interval",
    "deterministic_act",
    "evaluate",
    "grid_systems",
    "load_run",
    "parse_sweep",
    "random_systems",
    "seed_summary",
    "summarize",
    "sweep_systems",
    "welch",
]
