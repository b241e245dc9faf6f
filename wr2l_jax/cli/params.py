"""``wr2l params ENV [--set NAME] [--json]``: a task's dynamics parameters and named sets."""

from __future__ import annotations

import argparse
import json

from wr2l_jax.tasks import TASK_NAMES


def _params_rows(task, set_name: str | None) -> list[dict]:
    spec = task.param_spec
    names = spec.resolve(set_name) if set_name else spec.names
    return [{**spec.entry(n).as_row(), "sets": spec.sets_of(n)} for n in names]


def format_params_table(task, set_name: str | None = None) -> str:
    """The parameter table of a task as aligned text (name, unit, reference, low, high, sets)."""
    rows = _params_rows(task, set_name)
    header = ("name", "unit", "reference", "low", "high", "sets")
    cells = [header] + [
        (r["name"], r["unit"], f"{r['reference']:.6g}", f"{r['low']:.6g}", f"{r['high']:.6g}", ",".join(r["sets"]))
        for r in rows
    ]
    widths = [max(len(c[i]) for c in cells) for i in range(len(header))]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(len(header))).rstrip() for c in cells]
    sets = "; ".join(f"{k} ({len(v)}): {', '.join(v)}" for k, v in task.param_spec.sets.items())
    return "\n".join([*lines, "", f"sets: {sets}"])


def cmd_params(args: argparse.Namespace) -> int:
    from wr2l_jax.envs import make

    task = make(args.env)
    if args.json:
        print(json.dumps(_params_rows(task, args.set), indent=2))
    else:
        print(format_params_table(task, args.set))
    return 0


def add_params(sub) -> None:
    p = sub.add_parser("params", help="list a task's dynamics parameters and named sets")
    p.add_argument("env", choices=TASK_NAMES)
    p.add_argument("--set", default=None, help="only the parameters of this named set (1d, 2d, high, all)")
    p.add_argument("--json", action="store_true", help="print a JSON list of {name, unit, reference, low, high, sets}")
    p.set_defaults(func=cmd_params)
