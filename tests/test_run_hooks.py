"""The host loop's hooks: a user callback sees every outer iteration's metrics."""

from __future__ import annotations

import json
import os

import pytest

from wr2l_jax.train.config import preset
from wr2l_jax.train.hooks import ChunkDone
from wr2l_jax.train.run import train_run

CONFIG = preset("cartpole", "smoke", outer_iterations=4, chunk=2)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A WR²L cart-pole run of two chunks and what its callback saw."""
    out = str(tmp_path_factory.mktemp("runs") / "cartpole")
    seen: list[ChunkDone] = []
    train_run(CONFIG, out, progress=False, callbacks=[seen.append])
    return out, seen


def test_a_user_callback_sees_every_outer_iterations_metrics(run):
    out, seen = run
    with open(os.path.join(out, "metrics.jsonl")) as f:
        written = [json.loads(line) for line in f]
    assert [len(done.rows) for done in seen] == [2, 2]  # once per chunk
    assert [row for done in seen for row in done.rows] == written
    assert [r["outer"] for r in written] == [1, 2, 3, 4]
    assert [int(done.state.outer) for done in seen] == [2, 4] and {done.index for done in seen} == {0}
    assert all(done.run.path == out for done in seen)
