"""Functions traced once per process instead of once per call site.

JAX re-runs a function's Python each time a trace reaches it, and re-batches the result under every ``vmap`` and
every fixed-point pass of a batched ``scan`` or ``while_loop`` around it. MJX's step is thousands of lines of
Python, so tracing a training chunk, which reaches it from several rollouts nested in loops, was most of its
lowering time. A jitted function with a stable identity is traced once per input signature and batched once per
batching pattern (JAX caches both on the function), and lowers to one named StableHLO function that every call site
calls; XLA inlines the calls, so the compiled program is the same.

The cache is kept per owner object and per x64 setting: a trace shared across x64 settings hands float32 constants
to a float64 program.
"""

from __future__ import annotations

from collections.abc import Callable

import jax


def traced_once(owner: object, name: str, fn: Callable) -> Callable:
    """``fn`` jitted under the name ``name``, one per ``owner`` and x64 setting: repeated calls return the same
    jitted function, so its trace is shared. ``owner`` must hold a ``__dict__`` (a frozen dataclass does)."""
    cache = owner.__dict__.setdefault("_traced_once", {})
    key = (name, bool(jax.config.jax_enable_x64))
    if key not in cache:

        def named(*args):
            return fn(*args)

        named.__name__ = named.__qualname__ = name
        cache[key] = jax.jit(named)
    return cache[key]
