"""RARL pushes the bodies its paper names per task (Pinto et al. 2017, §5), 2-D each, bounded by 5 N."""

import pytest

from wr2l_jax.baselines.forces import forced_task
from wr2l_jax.envs import make
from wr2l_jax.tasks import TASKS

# The paper's adversaries: InvertedPendulum a 2-D force on the pole; Hopper on the foot; Walker2d on both feet;
# HalfCheetah on the torso and both feet.
PAPER = {
    "inverted_pendulum": (("pole",), 2),
    "hopper": (("foot",), 2),
    "walker2d": (("foot", "foot_left"), 4),
    "halfcheetah": (("torso", "bfoot", "ffoot"), 6),
}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_the_default_forces_are_the_papers(name):
    bodies, size = PAPER[name]
    assert TASKS[name].force_bodies == bodies
    forced = forced_task(make(name), None, 5.0)
    assert forced.bodies == bodies and forced.adversary_size == size
    assert forced.action_size == make(name).action_size + size
