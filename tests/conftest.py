"""Shared test settings: CPU, full-precision matmuls, XLA:CPU's LLVM level 0, and one persistent compilation cache
per test run.

The cache lives in a fresh directory that the run's workers share (they inherit this process's environment) and
that is removed when the run ends: a program that several tests compile is compiled once, and no run reads what
an earlier run compiled.
"""

import gc
import os
import shutil
import tempfile

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
# XLA:CPU's intra-op pool can wedge (no CPU used, the result never ready) on vmapped programs when every pool thread
# waits inside a batched kernel for pieces no thread is left to run; two runs of this suite did. Each xdist worker
# keeps to one core (a pool of one thread, sized from the affinity when jax starts) and Eigen to one thread per op.
# The cores are recorded before `import wr2l_jax` pins this process (wr2l_jax.cpu_safety): the workers inherit the
# controller's pinned mask, so each one takes its own core from this list instead (and a subprocess that needs them
# all, tests/test_cpu_safety.py, finds them here).
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if hasattr(os, "sched_setaffinity"):
    os.environ.setdefault("WR2L_TEST_CORES", ",".join(map(str, sorted(os.sched_getaffinity(0)))))
    if _worker.startswith("gw"):
        _cores = [int(c) for c in os.environ["WR2L_TEST_CORES"].split(",")]
        os.sched_setaffinity(0, {_cores[int(_worker[2:]) % len(_cores)]})


def _default_xla_flag(option: str, value: str) -> None:
    """``--option=value`` added to ``XLA_FLAGS`` unless the caller's flags name ``option`` already."""
    flags = os.environ.get("XLA_FLAGS", "")
    if f"--{option}" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --{option}={value}".strip()


_default_xla_flag("xla_cpu_multi_thread_eigen", "false")
# Most tests compile far more than they run: at LLVM's level 0 the docs' API examples took 141 s against 282 s on
# one core (docs/benchmarks.md), the programs computing the same numbers up to float reordering. The tests that run
# far longer than they compile (markers `slow`, `compute_bound`) ran 3-4x slower there, so `make test` runs them in a
# pass of their own with WR2L_TEST_XLA_LEVEL=default (XLA's own level). Users' programs keep XLA's default level
# except those that run once (wr2l_jax.xla_cpu_options).
_xla_level = os.environ.get("WR2L_TEST_XLA_LEVEL", "0")
if _xla_level != "default":
    _default_xla_flag("xla_backend_optimization_level", _xla_level)
if "WR2L_COMPILE_CACHE" not in os.environ:
    os.environ["WR2L_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="wr2l-test-xla-")
    os.environ["WR2L_TEST_CACHE_OWNER"] = str(os.getpid())

from wr2l_jax import compile_cache  # noqa: E402  (after the environment it reads)

compile_cache.enable()


def pytest_unconfigure(config):
    if os.environ.get("WR2L_TEST_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["WR2L_COMPILE_CACHE"], ignore_errors=True)


@pytest.fixture(scope="module", autouse=True)
def _freeze_what_earlier_modules_left():
    """Moves every object alive between test modules out of the cyclic garbage collector's reach (``gc.freeze``).

    A worker accumulates ~1.4M tracked objects over the suite (imports, compiled programs, module caches), and every
    full collection walks all of them: in `make test`'s second pass the two workers spent 68 s in collections, 35 s
    with this (one pass each, docs/benchmarks.md). What a test module drops is still freed by reference counting;
    only frozen objects that later become unreachable cycles stay until the process ends."""
    gc.collect()
    gc.freeze()
    yield
