"""Dynamics parameters φ addressable by name: units, reference values, physical bounds, named sets.

A task's :class:`ParamSpec` lists every parameter the adversary may move. :meth:`ParamSpec.select` picks an ordered
subset (a named set such as ``"1d"``/``"2d"``/``"high"`` or explicit names) and returns a :class:`Parameterization`,
whose :meth:`~Parameterization.apply` maps a vector ``phi`` of that subset onto the task's base model. ``apply`` is
pure and vmappable over ``phi``; parameters outside the subset keep their base-model values.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.core import Literal


@dataclasses.dataclass(frozen=True)
class ParamEntry:
    """One physical parameter.

    Attributes:
      name: dotted address, ``"<element>.<quantity>"``, e.g. ``"torso.density"``, ``"thigh_joint.damping"``.
      quantity: what is changed: ``density``, ``mass``, ``damping``, ``armature``, ``friction`` or ``length``.
      element: the body, joint or geom the quantity belongs to (``"ground"`` for the ground contact).
      unit: SI unit of the value.
      reference: the value in the task's base model.
      low, high: physical bounds (inclusive); values outside are rejected.
    """

    name: str
    quantity: str
    element: str
    unit: str
    reference: float
    low: float
    high: float

    def as_row(self) -> dict[str, Any]:
        return {"name": self.name, "unit": self.unit, "reference": self.reference, "low": self.low, "high": self.high}


# apply_fn(model, values) -> model, where values maps entry names to traced scalars (only the selected entries).
ApplyFn = Callable[[Any, Mapping[str, jax.Array]], Any]


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """All parameters of one task, its named sets, and the function that writes values into a model."""

    task: str
    entries: tuple[ParamEntry, ...]
    sets: Mapping[str, tuple[str, ...]]
    apply_fn: ApplyFn = dataclasses.field(repr=False, compare=False)

    def __post_init__(self):
        names = [e.name for e in self.entries]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate parameter names in the spec of {self.task!r}: {names}")
        for set_name, members in self.sets.items():
            unknown = [m for m in members if m not in names]
            if unknown:
                raise ValueError(f"set {set_name!r} of {self.task!r} names unknown parameters {unknown}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def entry(self, name: str) -> ParamEntry:
        for e in self.entries:
            if e.name == name:
                return e
        raise ValueError(
            f"unknown parameter {name!r} for task {self.task!r}{_did_you_mean(name, self.names)}; "
            f"allowed: {', '.join(self.names)}"
        )

    def resolve(self, names: str | Sequence[str]) -> tuple[str, ...]:
        """Names of a named set, or an explicit list checked against the spec.

        ``"all"`` is every parameter except the masses of bodies that also have a density or length: such a
        mass addresses the same quantity, so the two cannot be moved together; name masses explicitly to use them.
        """
        if isinstance(names, str):
            if names == "all":
                shaped = {e.element for e in self.entries if e.quantity in ("density", "length")}
                return tuple(e.name for e in self.entries if not (e.quantity == "mass" and e.element in shaped))
            if names in self.sets:
                return tuple(self.sets[names])
            if "." not in names and "," not in names:
                choices = [*self.sets, "all"]
                raise ValueError(
                    f"unknown parameter set {names!r} for task {self.task!r}"
                    f"{_did_you_mean(names, choices)}; allowed: {', '.join(choices)}, or parameter "
                    f"names such as {self.names[0]!r}"
                )
            names = names.split(",")  # one parameter name, or several joined by commas
        names = tuple(n.strip() for n in names)
        if not names:
            raise ValueError(f"an explicit parameter list for {self.task!r} must name at least one parameter")
        for n in names:
            self.entry(n)
        if len(set(names)) != len(names):
            raise ValueError(f"parameter list names a parameter twice: {list(names)}")
        return names

    def select(self, names: str | Sequence[str]) -> Parameterization:
        resolved = self.resolve(names)
        entries = tuple(self.entry(n) for n in resolved)
        _check_no_conflicts(self.task, entries)
        return Parameterization(spec=self, entries=entries)

    def sets_of(self, name: str) -> list[str]:
        """The named sets a parameter belongs to."""
        return [s for s, members in self.sets.items() if name in members]


def _did_you_mean(name: str, choices) -> str:
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def _depends_on_input(fn: Callable, x: jax.Array) -> Any:
    """A pytree of booleans shaped like ``fn(x)``: which output leaves depend on ``x`` (forward data flow)."""
    closed = jax.make_jaxpr(fn)(x)
    jaxpr = closed.jaxpr
    dependent = set(map(id, jaxpr.invars))
    for eqn in jaxpr.eqns:
        if any(not isinstance(v, Literal) and id(v) in dependent for v in eqn.invars):
            dependent.update(map(id, eqn.outvars))
    flags = [not isinstance(v, Literal) and id(v) in dependent for v in jaxpr.outvars]
    return jax.tree.unflatten(jax.tree.structure(jax.eval_shape(fn, x)), flags)


def _check_no_conflicts(task: str, entries: Sequence[ParamEntry]) -> None:
    """A body's mass set directly leaves no room for its density or length: allowing both would make φ ambiguous."""
    by_element: dict[str, list[ParamEntry]] = {}
    for e in entries:
        if e.quantity in ("density", "mass", "length"):
            by_element.setdefault(e.element, []).append(e)
    clashes = {
        el: [e.name for e in es]
        for el, es in by_element.items()
        if len(es) > 1 and any(e.quantity == "mass" for e in es)
    }
    if clashes:
        raise ValueError(f"parameters {clashes} of {task!r} set the same mass twice; choose one per body")


@dataclasses.dataclass(frozen=True)
class Parameterization:
    """An ordered subset of a task's parameters: the coordinates of φ.

    ``phi`` is a float vector ``[d]`` in the order of :attr:`names`, in physical units.
    """

    spec: ParamSpec
    entries: tuple[ParamEntry, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    @property
    def size(self) -> int:
        return len(self.entries)

    @property
    def reference(self) -> np.ndarray:
        """``[d]`` base-model values."""
        return np.array([e.reference for e in self.entries], dtype=np.float64)

    @property
    def low(self) -> np.ndarray:
        return np.array([e.low for e in self.entries], dtype=np.float64)

    @property
    def high(self) -> np.ndarray:
        return np.array([e.high for e in self.entries], dtype=np.float64)

    def vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """``[d]`` φ with the named values set and every other coordinate at its reference; validated."""
        values = dict(values or {})
        unknown = [k for k in values if k not in self.names]
        if unknown:
            raise ValueError(f"parameters {unknown} are not in this parameterisation; allowed: {', '.join(self.names)}")
        phi = np.array([values.get(e.name, e.reference) for e in self.entries], dtype=np.float64)
        self.validate(phi)
        return phi

    def to_dict(self, phi: Any) -> dict[str, float]:
        phi = np.asarray(phi, dtype=np.float64).reshape(-1)
        return {n: float(v) for n, v in zip(self.names, phi, strict=True)}

    def validate(self, phi: Any) -> np.ndarray:
        """Check a concrete ``[d]`` or ``[n, d]`` φ: length, finiteness, physical bounds. Returns it as float64.

        A φ in less than float64 may pass a bound by ``4 · eps(its dtype) · max(|low|, |high|)``: computed from
        normalised coordinates (``Coords.to_physical`` of the box's ends, where the adversary may stop), a float32 φ
        rounds past the bound it stands for (torso.density 10 kg/m^3 came out below 10)."""
        given = np.asarray(phi)
        precision = given.dtype if np.issubdtype(given.dtype, np.floating) else np.dtype(np.float64)
        arr = given.astype(np.float64)
        if arr.ndim == 0 or arr.shape[-1] != self.size:
            raise ValueError(
                f"phi has shape {arr.shape}; expected last axis {self.size} for parameters {list(self.names)}"
            )
        rows = arr.reshape(-1, self.size)
        for row in rows:
            for e, v in zip(self.entries, row, strict=True):
                if not np.isfinite(v):
                    raise ValueError(f"{e.name} = {v} is not finite; allowed: [{e.low:g}, {e.high:g}] {e.unit}")
                slack = 0.0 if precision == np.float64 else 4 * np.finfo(precision).eps * max(abs(e.low), abs(e.high))
                if v < e.low - slack or v > e.high + slack:
                    shown = np.format_float_positional(precision.type(v), trim="-")  # as given, e.g. float32's
                    bounds = f"[{e.low:g}, {e.high:g}]"
                    raise ValueError(f"{e.name} = {shown} {e.unit} is outside its physical bounds {bounds}")
        return arr

    def batch(self, model: Any, phis: jax.Array) -> tuple[Any, Any]:
        """A batch of models for ``phis`` ``[n, d]``, and the ``in_axes`` pytree to ``vmap`` over it.

        Only the fields that φ writes carry the batch axis (their ``in_axes`` leaf is 0; every other leaf is
        ``None`` and shared), so ``n`` perturbed models cost the perturbed fields alone.
        """
        if not isinstance(phis, jax.core.Tracer):
            self.validate(phis)
        phis = jnp.asarray(phis)
        axes = jax.tree.map(lambda d: 0 if d else None, _depends_on_input(lambda p: self.apply(model, p), phis[0]))
        models = jax.vmap(lambda p: self.apply(model, p), out_axes=axes)(phis)
        return models, axes

    def apply(self, model: Any, phi: jax.Array) -> Any:
        """The base ``model`` with φ written in. Pure and vmappable over ``phi`` (``[d]``).

        Concrete inputs are validated (a clear ``ValueError`` for bad length, non-finite or out-of-bounds values);
        traced inputs are not, so validate φ where it enters the program (configs, CLIs).
        """
        if not isinstance(phi, jax.core.Tracer):
            self.validate(phi)
        phi = jnp.asarray(phi)
        values = {e.name: phi[i] for i, e in enumerate(self.entries)}
        return self.spec.apply_fn(model, values)
