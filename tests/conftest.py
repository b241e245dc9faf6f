"""Shared test settings: CPU, full-precision matmuls, quiet MuJoCo import."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
