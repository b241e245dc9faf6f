"""wr2l_jax: Wasserstein Robust Reinforcement Learning on JAX and MuJoCo MJX.

The research entry points, imported on first use (``import wr2l_jax`` stays cheap)::

    from wr2l_jax import make_train, preset
    train = make_train(preset("cartpole", "smoke"))      # train(key, epsilon=None, hyper=None) -> (state, metrics)
    state, metrics = jax.jit(jax.vmap(train))(keys)       # seeds in one program

On a CPU-only machine importing the package keeps JAX to one core (:mod:`wr2l_jax.cpu_safety`: XLA:CPU's thread
pool can otherwise deadlock on vmapped programs); ``WR2L_CPU_PIN=off`` before the import keeps every core. It also
sets XLA:CPU's faster-compiling kernel emitters (:mod:`wr2l_jax.xla_cpu_options`; ``WR2L_XLA_CPU_OPTIONS=off``).
"""

import importlib

from wr2l_jax import cpu_safety, xla_cpu_options

__version__ = "0.1.0"

_EXPORTS = {
    "make_train": "wr2l_jax.train.trainer",
    "preset": "wr2l_jax.train.config",
    "TrainConfig": "wr2l_jax.train.config",
    "make": "wr2l_jax.envs",
    "evaluate": "wr2l_jax.evaluation",
}
__all__ = sorted(_EXPORTS)

cpu_safety.apply()
xla_cpu_options.apply()


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'wr2l_jax' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
