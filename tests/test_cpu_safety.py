"""The library's CPU safety measure (:mod:`wr2l_jax.cpu_safety`): the ``docs/api.md`` vmap idiom must finish on a
multi-core CPU without the caller pinning anything, where XLA:CPU's thread pool deadlocked before."""

import os
import subprocess
import sys

import pytest

# Five calls of the API's idiom in one process, each with fresh keys: a deadlock shows as a run that never ends.
IDIOM = """
import time
import jax
import wr2l_jax
from wr2l_jax import make_train, preset

train = jax.jit(jax.vmap(make_train(preset("cartpole", "smoke"))))
for i in range(5):
    start = time.perf_counter()
    state, metrics = train(jax.random.split(jax.random.PRNGKey(i), 2))
    jax.block_until_ready(metrics)
    print(f"call {i}: {time.perf_counter() - start:.1f} s", flush=True)
print("affinity", sorted(__import__("os").sched_getaffinity(0)))
"""


def _all_cores() -> set[int]:
    """Every core the test run may use (the suite's workers are pinned to one each, as wr2l_jax pins a CPU-only
    process: conftest and cpu_safety record what they were given)."""
    from wr2l_jax import cpu_safety

    recorded = os.environ.get("WR2L_TEST_CORES")
    if recorded:
        return {int(c) for c in recorded.split(",")}
    return set(cpu_safety.given_cores or os.sched_getaffinity(0))


def _run(env: dict, timeout: float) -> subprocess.CompletedProcess:
    cores = _all_cores()
    return subprocess.run(
        [sys.executable, "-c", IDIOM],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=lambda: os.sched_setaffinity(0, cores),
    )


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux-only")
def test_api_vmap_idiom_completes_on_all_cores():
    if len(_all_cores()) < 2:
        pytest.skip("needs a machine with at least two cores, where the deadlock can happen")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PYTEST_XDIST_WORKER")}
    env["JAX_PLATFORMS"] = "cpu"
    env.pop("WR2L_CPU_PIN", None)
    done = _run(env, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("call ") == 5, done.stdout
    # The measure itself: the process kept JAX to one core of the several it was given.
    assert done.stdout.strip().splitlines()[-1] in (f"affinity [{c}]" for c in _all_cores()), done.stdout


def test_apply_leaves_accelerators_and_opt_out_alone(monkeypatch):
    from wr2l_jax import cpu_safety

    monkeypatch.setenv(cpu_safety.ENV, "off")
    assert cpu_safety.apply() is None
    monkeypatch.delenv(cpu_safety.ENV)
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    assert cpu_safety.cpu_only() is False
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    assert cpu_safety.cpu_only() is True
