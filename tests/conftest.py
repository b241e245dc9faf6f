"""Shared test settings: CPU, full-precision matmuls, and one persistent compilation cache per test run.

The cache lives in a fresh directory that the run's workers share (they inherit this process's environment) and
that is removed when the run ends: a program that several tests compile is compiled once, and no run reads what
an earlier run compiled.
"""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
# XLA:CPU's multi-threaded Eigen pool can wedge (no CPU used, the result never ready) on vmapped programs, as two
# runs of this suite did; one thread per op costs little beside one worker per core.
if "--xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
if "WR2L_COMPILE_CACHE" not in os.environ:
    os.environ["WR2L_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="wr2l-test-xla-")
    os.environ["WR2L_TEST_CACHE_OWNER"] = str(os.getpid())

from wr2l_jax import compile_cache  # noqa: E402  (after the environment it reads)

compile_cache.enable()


def pytest_unconfigure(config):
    if os.environ.get("WR2L_TEST_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["WR2L_COMPILE_CACHE"], ignore_errors=True)
