"""``mujoco.mjx``, imported once with its stdout silenced.

Without the optional Warp backend MJX prints "Failed to import warp" on stdout at import, which would corrupt
machine-readable output such as ``wr2l params --json``; the JAX backend this package uses is unaffected.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

__all__ = ["mjx"]
