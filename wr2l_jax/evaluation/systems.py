"""Test systems: the φ a policy is evaluated on, built from sweeps, explicit grids or random draws around φ0.

Every builder returns :class:`TestSystems`: ``phis`` ``[S, d]`` in physical units over an evaluation
parameterisation whose names are the parameters the systems name, followed by the run's φ0 overrides (e.g. the
paper's hopper torso density 1750). A parameter a system does not name stays at φ0: the run's reference where the
run sets one, the task model's value otherwise.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from wr2l_jax.envs.base import Task
from wr2l_jax.envs.params import Parameterization

KINDS = ("sweep", "grid", "random")


class Sweep(NamedTuple):
    """``num`` evenly spaced values of parameter ``name`` from ``low`` to ``high`` (both included)."""

    name: str
    low: float
    high: float
    num: int

    @property
    def values(self) -> np.ndarray:
        return np.linspace(self.low, self.high, self.num)


@dataclasses.dataclass(frozen=True)
class TestSystems:
    """``phis`` ``[S, d]`` over ``parameterization.names``; ``reference`` ``[d]`` is φ0.

    Attributes:
      kind: ``sweep``, ``grid`` or ``random`` (it picks the plot).
      sweeps: for ``kind == "sweep"``, the swept axes; systems are their full grid in row-major order (the first
        sweep varies slowest), so ``phis`` reshapes to ``[n_1, ..., n_k, d]``.
      named: the parameters the systems vary (the others in ``parameterization`` are φ0 overrides held fixed).
    """

    __test__ = False  # not a pytest class despite the name

    parameterization: Parameterization
    reference: np.ndarray
    phis: np.ndarray
    kind: str
    named: tuple[str, ...]
    sweeps: tuple[Sweep, ...] = ()

    def __len__(self) -> int:
        return len(self.phis)

    def params(self, i: int) -> dict[str, float]:
        """System ``i`` by name, every coordinate of the evaluation parameterisation included."""
        return self.parameterization.to_dict(self.phis[i])


def evaluation_parameterization(
    task: Task, named: Sequence[str], phi0: Mapping[str, float] | None = None
) -> tuple[Parameterization, np.ndarray]:
    """The parameterisation over ``named`` then the remaining φ0 overrides, and its reference ``[d]`` (φ0)."""
    phi0 = dict(phi0 or {})
    names = list(dict.fromkeys([*named, *phi0]))
    parameterization = task.parameters(names)
    return parameterization, parameterization.vector(phi0)


_SWEEP = re.compile(r"^([^=\s]+)=([^:]+):([^:]+):([^:]+)$")


def parse_sweep(text: str) -> Sweep:
    """``"NAME=LO:HI:N"`` -> :class:`Sweep`, e.g. ``"torso.density=500:3000:11"``."""
    match = _SWEEP.match(text.strip())
    if not match:
        raise ValueError(f"--sweep {text!r} is not NAME=LO:HI:N (e.g. torso.density=500:3000:11)")
    name, lo, hi, n = match.groups()
    try:
        low, high = float(lo), float(hi)
    except ValueError:
        raise ValueError(f"--sweep {text!r}: LO and HI must be numbers, got {lo!r} and {hi!r}") from None
    try:
        num = int(n)
    except ValueError:
        raise ValueError(f"--sweep {text!r}: N must be an integer >= 1, got {n!r}") from None
    return Sweep(name, low, high, num)


def _check_sweep(sweep: Sweep) -> None:
    if not (math.isfinite(sweep.low) and math.isfinite(sweep.high)):
        raise ValueError(f"sweep of {sweep.name}: LO = {sweep.low}, HI = {sweep.high}; allowed: finite numbers")
    if sweep.low > sweep.high:
        raise ValueError(f"sweep of {sweep.name}: LO = {sweep.low:g} > HI = {sweep.high:g}; allowed: LO <= HI")
    if isinstance(sweep.num, bool) or not isinstance(sweep.num, int | np.integer) or sweep.num < 1:
        raise ValueError(f"sweep of {sweep.name}: N = {sweep.num!r}; allowed: an integer >= 1")
    if sweep.num == 1 and sweep.low != sweep.high:
        raise ValueError(
            f"sweep of {sweep.name}: N = 1 with LO = {sweep.low:g} != HI = {sweep.high:g}; "
            f"allowed: N >= 2, or LO == HI for a single value"
        )


def sweep_systems(task: Task, sweeps: Sequence[Sweep], phi0: Mapping[str, float] | None = None) -> TestSystems:
    """The full grid of one or more sweeps (``prod(n_i)`` systems), every other parameter at φ0."""
    if not sweeps:
        raise ValueError("a sweep needs at least one NAME=LO:HI:N")
    for s in sweeps:
        _check_sweep(s)
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter is swept twice: {names}; allowed: each name once")
    parameterization, reference = evaluation_parameterization(task, names, phi0)
    points = np.array(list(itertools.product(*(s.values for s in sweeps))), dtype=np.float64)
    phis = np.tile(reference, (len(points), 1))
    phis[:, : len(names)] = points  # the named parameters come first in the evaluation parameterisation
    parameterization.validate(phis)
    return TestSystems(parameterization, reference, phis, "sweep", tuple(names), tuple(sweeps))


def grid_systems(task: Task, entries: Any, phi0: Mapping[str, float] | None = None) -> TestSystems:
    """Explicit systems: a list of ``{name: value}`` objects (a ``--grid`` JSON file); unnamed parameters at φ0."""
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"a grid is {str(entries)[:80]!r}; allowed: a non-empty JSON list of {{name: value}} objects")
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ValueError(f"grid entry {i} is {entry!r}; allowed: an object {{name: value}}")
        for k, v in entry.items():
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"grid entry {i}: {k} = {v!r}; allowed: a number")
    named = list(dict.fromkeys(k for entry in entries for k in entry))
    parameterization, reference = evaluation_parameterization(task, named, phi0)
    base = parameterization.to_dict(reference)
    phis = np.array([parameterization.vector({**base, **entry}) for entry in entries])
    return TestSystems(parameterization, reference, phis, "grid", tuple(named))


def random_systems(
    task: Task,
    num: int,
    set_name: str | Sequence[str],
    scale: float,
    seed: int = 0,
    phi0: Mapping[str, float] | None = None,
) -> TestSystems:
    """``num`` systems drawn independently per coordinate: ``φ_i = φ0_i · (1 + scale · u_i)``, ``u_i ~ U[-1, 1]``,
    then clipped to the parameter's physical bounds; ``set_name`` is a named set or a list of names.

    The draw is relative, so a coordinate whose φ0 is 0 (e.g. a zero armature) stays 0. ``seed`` fixes ``u``:
    runs with the same φ0 are tested on the same systems.
    """
    if isinstance(num, bool) or not isinstance(num, int | np.integer) or num < 1:
        raise ValueError(f"--random N = {num!r}; allowed: an integer >= 1")
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not math.isfinite(scale) or scale <= 0:
        raise ValueError(f"--scale = {scale!r}; allowed: a finite number > 0 (relative half-width around φ0)")
    named = task.param_spec.resolve(set_name)
    parameterization, reference = evaluation_parameterization(task, named, phi0)
    d = len(named)
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(num, d))
    phis = np.tile(reference, (num, 1))
    phis[:, :d] = np.clip(reference[:d] * (1.0 + scale * u), parameterization.low[:d], parameterization.high[:d])
    return TestSystems(parameterization, reference, phis, "random", tuple(named))
