"""wr2l_jax: Wasserstein Robust Reinforcement Learning on JAX and MuJoCo MJX."""

__version__ = "0.1.0"
