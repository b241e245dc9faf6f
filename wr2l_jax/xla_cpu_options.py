"""XLA:CPU compiles this package's programs with its legacy kernel emitters: on the CPU, compiling is most of a run.

Every program here is large (one MJX step is ~13k StableHLO ops) and, on the CPU, compiled for longer than it
runs. jaxlib 0.10's XLA:CPU emits fused kernels with its MLIR fusion emitters by default; with
``--xla_cpu_use_fusion_emitters=false`` it uses its older LLVM emitters, which compile the same programs 1.5–3×
faster on one core, measured (``docs/benchmarks.md``): hopper's WR²L init 320.5 → 147.3 s cold, its PPO chunk
169.1 → 91.7 s, its WR²L chunk 287.8 → 188.2 s, a hopper rollout 71.4 → 23.5 s. MJX programs run as fast or
faster (that rollout 15.2 → 11.8 s), so MJX runs gain minutes. Small pure-JAX programs can run slower: the
cart-pole's paper-preset PPO chunk took 0.70 s a call against 0.38 s (its compile 12.6 s against 16.8 s), so a
30-iteration cart-pole PPO run comes out about even. Numbers differ from the default's by float reordering.

``import wr2l_jax`` calls :func:`apply`. It adds the option to ``XLA_FLAGS`` only where it was measured and is known
to exist: JAX on the CPU alone, jaxlib 0.10 (XLA aborts the process on a flag it does not know, and later jaxlibs
are not measured here), ``XLA_FLAGS`` not naming the option already, ``WR2L_XLA_CPU_OPTIONS`` not ``off``, and
JAX's backend not yet started (XLA reads ``XLA_FLAGS`` once, when it starts).

Programs that run once (a run's ``init``: bucket, H0, probe set; its closing ball check) are compiled at LLVM
optimisation level 0 on the CPU (:func:`run_once_options`) while their buckets are small: hopper's smoke init
(16 pairs) compiled in 69.9 s against 119.3 s and ran in 6.0 s against 2.2 s, the same H0 to float reordering. The
run grows with the bucket and level 0 runs it ~3× slower: at 256 pairs the two levels came out even (bucket and
init 92.0 s at level 0, 93.5 s at the default: init ran 50.4 s against 17.3 s), and six runs of 1,024 pairs spent
46 minutes in init at level 0, 10 at the default (``docs/benchmarks.md``). So level 0 is kept to programs of at most
:data:`RUN_ONCE_MAX_PAIRS` bucket pairs over all their runs. Training chunks, which run many times, keep the
default level.
"""

from __future__ import annotations

import importlib.metadata
import os

from wr2l_jax.cpu_safety import backend_started, cpu_only, opted_out

ENV = "WR2L_XLA_CPU_OPTIONS"  # "off" keeps XLA:CPU's own defaults
OPTION = "--xla_cpu_use_fusion_emitters"
RUN_ONCE = {"xla_backend_optimization_level": 0}  # compiler options of programs that run once, on the CPU
RUN_ONCE_MAX_PAIRS = 256  # bucket pairs (summed over a program's runs) up to which level 0 saves time, measured
MEASURED_JAXLIB = (0, 10)  # the jaxlib minor release these options were measured on


def _jaxlib_release() -> tuple[int, ...] | None:
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return None
    return tuple(int(part) for part in version.split(".")[:2] if part.isdigit())


def apply() -> str | None:
    """Add ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` where the module docstring says; returns the
    flag added, or None if nothing was done. Idempotent."""
    flags = os.environ.get("XLA_FLAGS", "")
    if opted_out(ENV) or OPTION in flags:
        return None
    if not cpu_only() or _jaxlib_release() != MEASURED_JAXLIB or backend_started():
        return None
    flag = f"{OPTION}=false"
    os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()
    return flag


def run_once_options(bucket_pairs: int) -> dict[str, int]:
    """XLA compiler options for a program that runs once (``jax.jit(f).lower(...).compile(compiler_options=...)``)
    and simulates ``bucket_pairs`` (s, a) pairs of buckets in all its runs: :data:`RUN_ONCE` where JAX computes on
    the CPU and ``bucket_pairs <= RUN_ONCE_MAX_PAIRS``; ``{}`` otherwise, elsewhere, or with
    ``WR2L_XLA_CPU_OPTIONS=off``."""
    import jax

    small = bucket_pairs <= RUN_ONCE_MAX_PAIRS
    return dict(RUN_ONCE) if small and jax.default_backend() == "cpu" and not opted_out(ENV) else {}
