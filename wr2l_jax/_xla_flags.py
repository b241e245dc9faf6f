"""XLA flags this package needs, set before JAX starts a backend.

XLA's CPU backend can wedge while it materialises the result of a large vmapped program when its Eigen thread pool
runs multi-threaded: every thread parks on a futex and the process waits forever. A WR²L run on the CPU hit it in
the zero-order H0 estimate (a vmap over thousands of perturbed simulators). Single-threaded Eigen avoids it; the
flag touches only the CPU backend's Eigen kernels (matrix products), which are small in this workload.

It is set only where the CPU runs the programs (``JAX_PLATFORMS=cpu``, or no NVIDIA device on the machine), so a
GPU run's flags are left exactly as the user gave them; a value the user set in ``XLA_FLAGS`` always wins.
"""

import os

_EIGEN_FLAG = "--xla_cpu_multi_thread_eigen"


def _cpu_runs_the_programs() -> bool:
    return os.environ.get("JAX_PLATFORMS", "").strip().lower() == "cpu" or not os.path.exists("/dev/nvidiactl")


def apply() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if _EIGEN_FLAG not in flags and _cpu_runs_the_programs():
        os.environ["XLA_FLAGS"] = f"{flags} {_EIGEN_FLAG}=false".strip()
