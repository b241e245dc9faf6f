"""Sharding over 4 CPU devices: cart-pole training and evaluation split over the mesh equal the one-device run.

``XLA_FLAGS=--xla_force_host_platform_device_count=4`` only takes effect before jax is imported, so the work runs
in a fresh interpreter (``tests/sharded_equivalence.py``) and this test compares what it wrote. Tolerance: the
sharded program reorders float reductions (means over worlds, the gradient all-reduce), so values agree to
``rtol = atol = 1e-4`` (observed: ~3e-6 on world states, ~4e-7 on parameters, returns equal); integers, keys and
flags exactly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

WORKER = os.path.join(os.path.dirname(__file__), "sharded_equivalence.py")
TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    out = tmp_path_factory.mktemp("sharded")
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    # Four devices' collectives rendezvous on pool threads: the worker gets every core back (conftest pins this one).
    cores = os.environ.get("WR2L_TEST_CORES")
    every_core = None if cores is None else (lambda: os.sched_setaffinity(0, {int(c) for c in cores.split(",")}))
    proc = subprocess.run(
        [sys.executable, WORKER, str(out)], env=env, capture_output=True, text=True, timeout=600, preexec_fn=every_core
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    with open(out / "report.json") as f:
        report = json.load(f)
    return report, np.load(out / "single.npz"), np.load(out / "sharded.npz")


def test_sharded_training_and_evaluation_equal_one_device(outputs):
    _, single, sharded = outputs
    assert set(single.files) == set(sharded.files)
    assert {
        "eval.returns",
        "eval.nominal",
        "['state'].learner.params.actor['params']['MLP_0']['Dense_0']['kernel']",
    } <= set(single.files)
    for name in single.files:
        a, b = single[name], sharded[name]
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(b, a, rtol=TOLERANCE, atol=TOLERANCE, err_msg=name)
        else:
            np.testing.assert_array_equal(b, a, err_msg=name)
    assert single["eval.returns"].shape == (6, 3)


def test_batches_are_split_over_four_devices_and_parameters_replicated(outputs):
    report, _, _ = outputs
    assert report["devices"] == 4
    layouts = report["layouts"]
    for batch in ("worlds", "eval_systems", "eval_chunk"):
        assert layouts[batch] == {"devices": 4, "replicated": False}, batch
    for replicated in ("params", "x"):
        assert layouts[replicated] == {"devices": 4, "replicated": True}, replicated
    # 7 perturbed points (6 samples + baseline) of dimension 3 run as 2 per device (XLA pads 7 to 8).
    assert report["perturbation_shapes"] == ["f32[2,3]"]


def test_unsplittable_configurations_fail_clearly(outputs):
    errors = outputs[0]["errors"]
    assert "devices = 5" in errors["too_many_devices"] and "from 1 to 4" in errors["too_many_devices"]
    assert "num_envs (PPO worlds) = 8 is not divisible by the 3 devices" in errors["worlds_indivisible"]
    assert "chunk_size (systems per chunk) = 3 is not divisible by the 4 devices" in errors["chunk_indivisible"]
    assert errors["cli_rc"] == 2
