"""Checkpoints across state layouts: a state of another layout is refused with a message naming it; a leaf the
current layout holds empty (an algorithm without a ball: its bucket) may have been written non-empty before."""

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.train.run_dir import RunDir, restore_checkpoint


class Old(NamedTuple):
    outer: jax.Array
    x: jax.Array


class New(NamedTuple):
    outer: jax.Array
    x: jax.Array
    simulator_failed: jax.Array


def test_a_checkpoint_of_another_state_layout_is_refused_with_a_message(tmp_path):
    RunDir(str(tmp_path)).save_checkpoint(Old(jnp.asarray(3), jnp.ones(2)))
    restored = restore_checkpoint(str(tmp_path), Old(jnp.asarray(0), jnp.zeros(2)))
    np.testing.assert_array_equal(restored.x, 1.0)
    with pytest.raises(ValueError, match="outer iteration 3 does not have this version's state layout"):
        restore_checkpoint(str(tmp_path), New(jnp.asarray(0), jnp.zeros(2), jnp.zeros(())))


def test_a_leaf_written_before_the_layout_held_it_empty_is_left_out(tmp_path):
    """A ball-less run's bucket had pairs before 2026-12-18: its checkpoint restores into today's empty bucket;
    any other change of a leaf's shape is still refused."""
    out = str(tmp_path)
    RunDir(out).save_checkpoint(Old(jnp.asarray(3), jnp.ones(2)))
    restored = restore_checkpoint(out, Old(jnp.asarray(0), jnp.zeros((0,))))
    assert int(restored.outer) == 3 and restored.x.shape == (0,)
    with pytest.raises(ValueError, match="stored shape: \\(2,\\)"):  # orbax's own refusal names both shapes
        restore_checkpoint(out, Old(jnp.asarray(0), jnp.zeros(3)))
    with pytest.raises(ValueError, match="does not have this version's state layout"):
        restore_checkpoint(out, (jnp.zeros(()),))  # a written leaf past the template's: another layout


def test_a_checkpoint_saved_on_devices_this_machine_lacks_restores_here(tmp_path):
    """A run trained on a GPU is evaluated on a laptop: its checkpoint names devices this process does not have
    (here: written by a process with one CPU device more than this one, on that extra device). It restores onto
    this process's device, from an abstract template (what ``load_run`` and a resume pass) as from a concrete one."""
    import subprocess
    import sys

    write = (
        "import jax, jax.numpy as jnp\n"
        "from typing import NamedTuple\n"
        "from wr2l_jax.train.run_dir import RunDir\n"
        "class Old(NamedTuple):\n"
        "    outer: jax.Array\n"
        "    x: jax.Array\n"
        "extra = jax.devices()[-1]\n"
        f"RunDir({str(tmp_path)!r}).save_checkpoint(Old(jax.device_put(jnp.asarray(3), extra),"
        " jax.device_put(jnp.arange(2.0), extra)))\n"
    )
    count = f"--xla_force_host_platform_device_count={len(jax.devices('cpu')) + 1}"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": count}
    subprocess.run([sys.executable, "-c", write], check=True, env=env, timeout=300)
    abstract = jax.eval_shape(lambda: Old(jnp.asarray(0), jnp.zeros(2)))
    for template in (abstract, Old(jnp.asarray(0), jnp.zeros(2))):
        restored = restore_checkpoint(str(tmp_path), template)
        assert int(restored.outer) == 3 and restored.x.devices() == {jax.devices()[0]}
        np.testing.assert_array_equal(restored.x, [0.0, 1.0])
