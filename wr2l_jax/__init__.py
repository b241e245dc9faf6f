"""wr2l_jax: Wasserstein Robust Reinforcement Learning on JAX and MuJoCo MJX."""

from wr2l_jax import _xla_flags

_xla_flags.apply()  # before anything imports jax and starts a backend

__version__ = "0.1.0"
