"""XLA:CPU's compile options (:mod:`wr2l_jax.xla_cpu_options`): set on import where they were measured, never over a
user's own ``XLA_FLAGS``, and never where XLA might not know them (an unknown flag aborts the process)."""

import os
import subprocess
import sys

from wr2l_jax import xla_cpu_options

CHILD = """
import os
import wr2l_jax
import jax.numpy as jnp
print(float(jnp.arange(4.0).sum()))
print("XLA_FLAGS=" + os.environ.get("XLA_FLAGS", ""))
"""


def _child(**env_changes) -> list[str]:
    """``[the child's sum, its XLA_FLAGS after import wr2l_jax]``."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", xla_cpu_options.ENV)}
    env.update(JAX_PLATFORMS="cpu", **env_changes)
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    value, flags = done.stdout.strip().splitlines()[-2:]
    return [value, flags.removeprefix("XLA_FLAGS=")]


def test_import_sets_the_option_on_the_measured_jaxlib_and_xla_accepts_it():
    out = _child()
    assert out[0] == "6.0"  # XLA started with the flags and computed
    expected = xla_cpu_options._jaxlib_release() == xla_cpu_options.MEASURED_JAXLIB
    assert (f"{xla_cpu_options.OPTION}=false" in out[1].split()) == expected, out


def test_a_users_flags_and_the_opt_out_are_kept():
    out = _child(XLA_FLAGS=f"{xla_cpu_options.OPTION}=true")
    assert out[1] == f"{xla_cpu_options.OPTION}=true"
    out = _child(**{xla_cpu_options.ENV: "off"})
    assert xla_cpu_options.OPTION not in out[1]


def test_nothing_is_set_off_the_cpu_on_another_jaxlib_or_after_the_backend_started(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(xla_cpu_options, "backend_started", lambda: False)
    monkeypatch.setattr(xla_cpu_options, "_jaxlib_release", lambda: xla_cpu_options.MEASURED_JAXLIB)
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    assert xla_cpu_options.apply() is None
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setattr(xla_cpu_options, "_jaxlib_release", lambda: (0, 11))
    assert xla_cpu_options.apply() is None
    monkeypatch.setattr(xla_cpu_options, "_jaxlib_release", lambda: xla_cpu_options.MEASURED_JAXLIB)
    assert xla_cpu_options.apply() == f"{xla_cpu_options.OPTION}=false"
    assert os.environ["XLA_FLAGS"] == f"{xla_cpu_options.OPTION}=false"
    assert xla_cpu_options.apply() is None  # idempotent
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setattr(xla_cpu_options, "backend_started", lambda: True)
    assert xla_cpu_options.apply() is None


def test_programs_that_run_once_compile_at_level_0_on_the_cpu_and_compute_the_same(monkeypatch):
    import jax
    import jax.numpy as jnp
    import numpy as np

    options = xla_cpu_options.run_once_options(xla_cpu_options.RUN_ONCE_MAX_PAIRS)
    assert options == {"xla_backend_optimization_level": 0}  # the suite computes on the CPU
    # a larger bucket runs long enough at level 0 to lose what its compile saves
    assert xla_cpu_options.run_once_options(xla_cpu_options.RUN_ONCE_MAX_PAIRS + 1) == {}
    x = jnp.linspace(-1.0, 1.0, 64).reshape(8, 8)
    lowered = jax.jit(lambda a: jnp.tanh(a @ a.T).sum(axis=0)).lower(x)
    a = np.asarray(x, np.float64)
    truth = np.tanh(a @ a.T).sum(axis=0)
    # float32 over 8 terms of size <= 1 (the levels differ by float reordering, a few ulps of 1)
    for compiled in (lowered.compile(compiler_options=options), lowered.compile()):
        np.testing.assert_allclose(compiled(x), truth, atol=1e-6)
    monkeypatch.setenv(xla_cpu_options.ENV, "off")
    assert xla_cpu_options.run_once_options(1) == {}
