"""The rolled RK4 step (``wr2l_jax.envs.rk4``) against MJX's own ``mjx.step``: the same numbers, one copy of
``forward`` in the program instead of four. (CPU MuJoCo checks the tasks' steps too: ``test_mjx_tasks``.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.bench.compile_report import program_size
from wr2l_jax.envs import make
from wr2l_jax.envs._mjx import mjx
from wr2l_jax.envs.rk4 import rolled_rk4_step, supports_rolled_rk4

STEPS = 10


def _trajectories(task, data, stepper):
    """``(qpos, qvel, qacc, qacc_warmstart, time)``, each ``[STEPS, ...]``: ``stepper`` under random controls."""
    controls = jax.random.uniform(jax.random.PRNGKey(1), (STEPS, task.action_size), minval=-1.0, maxval=1.0)

    def body(d, ctrl):
        d = stepper(task.base_model, d.replace(ctrl=ctrl))
        return d, (d.qpos, d.qvel, d.qacc, d.qacc_warmstart, d.time)

    return jax.jit(lambda d: jax.lax.scan(body, d, controls)[1])(data)


@pytest.fixture(scope="module", params=["inverted_pendulum", "hopper"])
def stepped(request):
    """A task, and its trajectories under MJX's step and the rolled one from a state in contact (hopper: the
    foot pressed 1 cm into the ground, so the constraint solver works from the first step)."""
    task = make(request.param)
    qpos = task.base_model.qpos0
    if request.param == "hopper":
        qpos = qpos.at[1].add(-0.05)
    data = task.reset_to(task.base_model, qpos, jnp.zeros(task.base_model.nv)).physics
    return task, _trajectories(task, data, mjx.step), _trajectories(task, data, rolled_rk4_step)


def test_the_first_step_is_mjx_steps_up_to_float_rounding(stepped):
    _, reference, rolled = stepped
    # Bitwise in some programs, an ulp apart in others: XLA orders the float sums of the two programs differently.
    for name, r, n in zip(("qpos", "qvel", "qacc", "qacc_warmstart", "time"), reference, rolled, strict=True):
        np.testing.assert_allclose(np.asarray(n[0]), np.asarray(r[0]), rtol=1e-6, atol=1e-6, err_msg=name)


def test_later_steps_differ_from_mjx_steps_by_float_reordering_only(stepped):
    _, reference, rolled = stepped
    for name, r, n in zip(("qpos", "qvel"), reference[:2], rolled[:2], strict=True):
        np.testing.assert_allclose(np.asarray(n), np.asarray(r), rtol=1e-5, atol=1e-6, err_msg=name)


def test_the_rolled_steps_program_is_under_half_of_mjx_steps(stepped):
    task, _, _ = stepped
    data = mjx.make_data(task.base_model)
    sizes = [
        program_size(jax.jit(step).lower(task.base_model, data).as_text()).ops for step in (mjx.step, rolled_rk4_step)
    ]
    # mjx.step: four copies of forward (the state's and three RK4 stages, unrolled); rolled: one, in a loop.
    assert sizes[1] < 0.5 * sizes[0], sizes


def test_only_linear_joint_rk4_models_take_the_rolled_step():
    assert [supports_rolled_rk4(make(n).mj_model) for n in ("inverted_pendulum", "hopper", "walker2d")] == [True] * 3
    halfcheetah = make("halfcheetah")  # Euler in its XML
    assert not supports_rolled_rk4(halfcheetah.mj_model) and halfcheetah.physics_step is mjx.step
    assert make("hopper").physics_step is rolled_rk4_step
