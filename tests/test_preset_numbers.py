"""Every preset's resolved numbers, pinned: ``preset(env, name, algo=algo)`` for every task, preset and algorithm
must give the values in ``tests/data/preset_numbers.json`` (the runs already made depend on them). A renamed
setting changes a key there, never a value; a new setting adds the value it had before it could be set.

After a deliberate change of a preset, rewrite the file: ``python tests/test_preset_numbers.py`` (and say why in
the commit).
"""

import json
import pathlib

from wr2l_jax import algorithm_table
from wr2l_jax.envs import TASK_NAMES
from wr2l_jax.train.config import PRESETS, preset

PINNED = pathlib.Path(__file__).parent / "data" / "preset_numbers.json"


def _flat(tree, prefix: str = "") -> dict:
    """``{dotted.path: leaf}`` of a config's JSON."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    return {k: v for name, sub in tree.items() for k, v in _flat(sub, f"{prefix}{name}.").items()}


def resolved() -> dict[str, dict]:
    """``{"env/preset/algo": {dotted.path: value}}`` of every combination."""
    return {
        f"{env}/{name}/{algo}": {k.rstrip("."): v for k, v in _flat(preset(env, name, algo=algo).to_json()).items()}
        for env in TASK_NAMES
        for name in PRESETS
        for algo in algorithm_table.ENTRIES
    }


def test_every_preset_resolves_to_its_pinned_numbers():
    pinned, now = json.loads(PINNED.read_text()), resolved()
    assert sorted(now) == sorted(pinned)
    for run, values in pinned.items():
        assert json.loads(json.dumps(now[run])) == values, run


if __name__ == "__main__":
    PINNED.write_text(json.dumps(resolved(), indent=1, sort_keys=True) + "\n")
