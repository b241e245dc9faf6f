"""Nested configuration dataclasses changed by dotted path: ``{"wr2l.epsilon": 0.05, "ppo.hyper.learning_rate": 1e-3}``.

Each level is a (frozen) dataclass, a ``flax.struct`` dataclass or a mapping (``phi0``, whose keys are parameter
names and may contain dots themselves: ``phi0.torso.density``). Values given as strings (the command line's
``--set KEY=VALUE``) are converted to the type of the value they replace; the dataclasses' own validation then
runs as for any other construction, so a bad value gets the same error a constructor gives.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from typing import Any


def paths(obj: Any, prefix: str = "") -> list[str]:
    """Every settable dotted path under ``obj`` (leaves only; a mapping counts as one leaf)."""
    if not dataclasses.is_dataclass(obj):
        return [prefix.rstrip(".")]
    out = []
    for field in dataclasses.fields(obj):
        out += paths(getattr(obj, field.name), f"{prefix}{field.name}.")
    return out


def get(obj: Any, path: str) -> Any:
    """The value at dotted ``path`` in ``obj`` (a mapping level takes the rest of the path as one key: ``phi0``)."""
    keys = path.split(".")
    while keys:
        if isinstance(obj, Mapping):
            return obj.get(".".join(keys))
        obj, keys = getattr(obj, keys[0]), keys[1:]
    return obj


def _unknown(path: str, obj: Any) -> ValueError:
    known = paths(obj)
    close = difflib.get_close_matches(path, known, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return ValueError(f"unknown config key {path!r}{hint} (allowed: {', '.join(known)})")


def _parse_bool(text: str) -> bool:
    if text.lower() not in ("true", "false", "1", "0"):
        raise ValueError(text)
    return text.lower() in ("true", "1")


def coerce(value: Any, current: Any, path: str) -> Any:
    """``value`` as the type of ``current``; strings are parsed (``true``/``false``, numbers, ``a,b`` tuples)."""
    if not isinstance(value, str) or isinstance(current, str):
        return value
    text = value.strip()
    if isinstance(current, bool):
        parse, kind = _parse_bool, "bool (true or false)"
    elif isinstance(current, int):
        parse, kind = int, "integer"
    elif current is None:  # an optional count or value left unset (e.g. EPOpt's warm-up): the number given
        parse, kind = (lambda t: int(t) if t.lstrip("+-").isdigit() else float(t)), "number"
    elif isinstance(current, tuple):
        parse, kind = (lambda t: tuple(int(v) for v in t.split(",") if v.strip())), "comma-separated integers"
    else:  # floats, and traced hyper-parameters held as arrays
        parse, kind = float, "float"
    try:
        return parse(text)
    except ValueError:
        raise ValueError(f"{path} = {value!r}; allowed: a {kind}") from None


def _set(obj: Any, keys: list[str], value: Any, path: str, root: Any) -> Any:
    if isinstance(obj, Mapping):  # phi0: the rest of the path is one parameter name
        name = ".".join(keys)
        if not name:
            raise ValueError(f"{path}: give a parameter name after it, e.g. {path}.torso.density=1750")
        return {**obj, name: float(value)}
    if not dataclasses.is_dataclass(obj) or not keys:
        raise _unknown(path, root)
    names = {f.name for f in dataclasses.fields(obj)}
    if keys[0] not in names:
        raise _unknown(path, root)
    current = getattr(obj, keys[0])
    if len(keys) == 1 and not isinstance(current, Mapping):
        if dataclasses.is_dataclass(current):
            raise _unknown(path, root)
        new = coerce(value, current, path)
    else:
        new = _set(current, keys[1:], value, path, root)
    return dataclasses.replace(obj, **{keys[0]: new})


def override(obj: Any, changes: Mapping[str, Any]) -> Any:
    """``obj`` with every ``path: value`` of ``changes`` applied (dataclasses rebuilt, so validation reruns)."""
    for path, value in changes.items():
        obj = _set(obj, path.split("."), value, path, obj)
    return obj


def parse_assignments(items: list[str] | None) -> dict[str, str]:
    """``["wr2l.epsilon=0.05", ...]`` (the command line's ``--set``) as ``{path: text}``."""
    out = {}
    for item in items or []:
        path, sep, value = item.partition("=")
        if not sep or not path.strip():
            raise ValueError(f"--set {item!r}; allowed: KEY=VALUE, e.g. --set wr2l.epsilon=0.05")
        out[path.strip()] = value
    return out
