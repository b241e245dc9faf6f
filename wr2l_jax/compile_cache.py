"""JAX's persistent compilation cache, on by default for the command line, so a second run of the same shapes
skips XLA's compile (minutes for an MJX training chunk on a CPU).

The directory is ``$WR2L_COMPILE_CACHE`` if set, else ``$XDG_CACHE_HOME/wr2l_jax/xla`` (``~/.cache/wr2l_jax/xla``);
``WR2L_COMPILE_CACHE=off`` (or ``wr2l --no-compile-cache``) turns it off. Entries are keyed by the program, the
JAX version and the device, so a stale entry is never used; delete the directory to reclaim its space.
"""

from __future__ import annotations

import os

import jax

ENV = "WR2L_COMPILE_CACHE"


def default_dir() -> str | None:
    """The directory the cache uses, or None when ``WR2L_COMPILE_CACHE=off``."""
    value = os.environ.get(ENV)
    if value is not None:
        return None if value.strip().lower() in ("off", "0", "false", "") else value
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "wr2l_jax", "xla")


def enable(path: str | None = None) -> str | None:
    """Cache compiled programs in ``path`` (default :func:`default_dir`); returns the directory used, or None."""
    path = default_dir() if path is None else path
    if path is None:
        return None
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache every program that took a second or more to compile, whatever its size.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
