"""Shared test settings: CPU, full-precision matmuls, no persistent compilation cache."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
os.environ.setdefault("WR2L_COMPILE_CACHE", "off")  # hermetic: no test reads what another run compiled
