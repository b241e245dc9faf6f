"""The task table: each entry builds its task, and the table itself loads without JAX."""

import subprocess
import sys

import pytest

from wr2l_jax import tasks
from wr2l_jax.envs import make
from wr2l_jax.envs.mjx_tasks import DEFAULT_PROFILE
from wr2l_jax.train.config import preset


@pytest.mark.parametrize("name", tasks.TASK_NAMES)
def test_each_entry_builds_the_task_it_names(name):
    entry = tasks.get(name)
    task = make(name, profile="gym")
    assert task.name == name and type(task) is entry.load_class()
    assert task.discrete_actions == entry.discrete_actions
    # The profile reaches the tasks with a solver and only those.
    assert getattr(task, "profile", None) == ("gym" if entry.solver_profiles else None)
    assert set(entry.paper_phi0) <= set(task.param_spec.names)
    assert entry.paper_params in task.param_spec.sets


def test_a_task_with_a_solver_takes_the_default_profile_when_none_is_asked():
    assert make("inverted_pendulum").profile == DEFAULT_PROFILE


def test_an_unknown_task_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown task 'ant'; allowed: cartpole, cartpole_discrete"):
        tasks.get("ant")


def test_the_paper_preset_reads_the_entry():
    hopper = preset("hopper", "paper")
    assert hopper.params == "2d" and dict(hopper.phi0) == {"torso.density": 1750.0}
    assert hopper.wr2l.epsilon == tasks.get("hopper").paper_epsilon
    assert preset("cartpole_discrete", "paper").params == "1d"


def test_the_table_loads_without_jax():
    probe = "import sys, wr2l_jax.tasks; print(sorted(m for m in ('jax', 'mujoco', 'numpy') if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr
