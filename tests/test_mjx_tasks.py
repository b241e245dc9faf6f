"""MJX tasks against independent truths: Gymnasium's own v5 environments and CPU MuJoCo's compiler.

Everything here runs in float64 (``jax.enable_x64``) so that differences are the implementation's, not rounding
amplified by contacts. One jitted step per task is shared by every test of the module (each compile costs ~30 s).
"""

from __future__ import annotations

import copy
import os

import chex
import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from tests.mujoco_oracle import compiled_model, rollout
from wr2l_jax.envs import make
from wr2l_jax.envs.mjx_tasks import ASSETS, load_mj_model, set_profile
from wr2l_jax.tasks import TASKS

# The MJX tasks, each against the Gymnasium environment its table entry names (the id exported policies drive).
GYM_IDS = {name: entry.gym_id for name, entry in TASKS.items() if entry.solver_profiles}
STEPS = 120
# float64 on both sides. Observed: ~1e-13 on the locomotion tasks; up to ~1.4e-6 on the pendulum resting on its
# joint limit, where both solvers stop at opt.tolerance (1e-8 on the cost) with slightly different iterates.
TOL_OBS = 1e-5


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def tasks(x64):
    out = {}
    for name in GYM_IDS:
        task = make(name, profile="gym")
        out[name] = (task, jax.jit(task.step), jax.jit(task.reset_to))
    return out


def _actions(task, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(np.asarray(task.action_low), np.asarray(task.action_high), size=(n, task.action_size))


# Free-running horizons: roundoff differences double every ~2.5 steps on a tumbling HalfCheetah (measured: 1e-15
# at step 0, 1e-7 at step 70, 1e-1 at step 100), so its free run is compared over 60 steps; every task is also
# compared over 120 steps re-synchronised to Gymnasium's state before each step.
FREE_RUN_STEPS = {"hopper": STEPS, "walker2d": STEPS, "halfcheetah": 60, "inverted_pendulum": STEPS}


def _sync(reset_to, model, env):
    """Our state at Gymnasium's current simulator state, solver warm start included."""
    state = reset_to(model, jnp.asarray(env.data.qpos), jnp.asarray(env.data.qvel))
    return state.replace(physics=state.physics.replace(qacc_warmstart=jnp.asarray(env.data.qacc_warmstart)))


@pytest.mark.parametrize("resync", [False, True], ids=["free-running", "resynchronised"])
@pytest.mark.parametrize("name", list(GYM_IDS))
def test_tracks_gymnasium_v5(tasks, name, resync):
    """(a) Same initial state, same random actions: observations, rewards and terminations agree every step."""
    task, step, reset_to = tasks[name]
    env = gymnasium.make(GYM_IDS[name]).unwrapped
    obs, _ = env.reset(seed=3)
    model = task.base_model
    state = _sync(reset_to, model, env)
    np.testing.assert_allclose(state.obs, obs, atol=TOL_OBS)
    for i, a in enumerate(_actions(task, STEPS if resync else FREE_RUN_STEPS[name], seed=4)):
        if resync:
            state = _sync(reset_to, model, env)
        obs, reward, terminated, _, _ = env.step(a)
        state = step(model, state, jnp.asarray(a))
        np.testing.assert_allclose(state.obs, obs, atol=TOL_OBS, err_msg=f"step {i}")
        np.testing.assert_allclose(float(state.reward), reward, atol=TOL_OBS, err_msg=f"step {i}")
        assert bool(state.terminated) == terminated, f"termination differs at step {i}"


@pytest.mark.parametrize("name", ["hopper", "halfcheetah"])  # the rolled RK4 step and mjx.step's Euler
def test_a_reset_without_forward_steps_as_set_state_does(tasks, name):
    """A reset takes no ``forward`` (Gymnasium's ``set_state`` runs one): from the same state with the derived
    quantities ``forward`` fills in, the episode is the same to the bit, in the same compiled step."""
    from wr2l_jax.envs._mjx import mjx

    task, step, reset_to = tasks[name]
    model = task.base_model
    rng = np.random.default_rng(7)
    qpos = task.mj_model.qpos0 + rng.uniform(-0.05, 0.05, task.mj_model.nq)
    qvel = rng.uniform(-0.5, 0.5, task.mj_model.nv)
    bare = reset_to(model, jnp.asarray(qpos), jnp.asarray(qvel))
    forwarded = bare.replace(physics=jax.jit(mjx.forward)(model, bare.physics))
    assert float(jnp.max(jnp.abs(forwarded.physics.xpos - bare.physics.xpos))) > 0.1  # forward did fill them in
    for i, a in enumerate(_actions(task, 20, seed=8)):
        bare, forwarded = step(model, bare, jnp.asarray(a)), step(model, forwarded, jnp.asarray(a))
        for field in ("obs", "reward", "terminated"):
            np.testing.assert_array_equal(getattr(bare, field), getattr(forwarded, field), err_msg=f"{field}, step {i}")
        np.testing.assert_array_equal(bare.physics.qacc_warmstart, forwarded.physics.qacc_warmstart)


def _random_values(param, rng):
    """In-bounds values within ±40% of the reference (zero references drawn in [0, 1])."""
    ref = param.reference
    lo = np.where(ref > 0, 0.6 * ref, 0.0)
    hi = np.where(ref > 0, 1.4 * ref, 1.0)
    return rng.uniform(lo, hi)


ORACLE_CASES = [
    ("hopper", "high"),
    ("walker2d", "high"),
    ("halfcheetah", "high"),
    ("inverted_pendulum", "1d"),
    ("hopper", ["torso.mass", "foot.mass", "ground.friction"]),
]


@pytest.mark.parametrize("name,names", ORACLE_CASES)
def test_tracks_cpu_mujoco_at_random_phi(tasks, name, names):
    """(b) At random in-bounds φ, MJX follows CPU MuJoCo compiled from the edited XML."""
    task, step, reset_to = tasks[name]
    param = task.parameters(names)
    rng = np.random.default_rng(7)
    phi = _random_values(param, rng)
    model = jax.jit(param.apply)(task.base_model, jnp.asarray(phi))
    ref_model = compiled_model(task, param.to_dict(phi))
    qpos = task.mj_model.qpos0 + rng.uniform(-0.005, 0.005, task.mj_model.nq)
    qvel = rng.uniform(-0.005, 0.005, task.mj_model.nv)
    actions = _actions(task, 100, seed=8)
    expected = rollout(ref_model, qpos, qvel, actions, task.spec.frame_skip)
    state = reset_to(model, jnp.asarray(qpos), jnp.asarray(qvel))
    got = []
    for a in actions:
        state = step(model, state, jnp.asarray(a))
        got.append(np.asarray(task.state_vector(state)))
    np.testing.assert_allclose(np.array(got), expected, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("name", ["hopper", "halfcheetah", "inverted_pendulum"])
def test_derived_constants_match_mj_setconst(tasks, name):
    """Our mass properties written into MjModel + mj_setConst give the constants apply() computes, and both
    agree with MuJoCo's own compiler for the same parameters."""
    task, _, _ = tasks[name]
    spec = task.param_spec
    param = task.parameters([n for n in spec.names if not n.endswith(".mass")])
    phi = _random_values(param, np.random.default_rng(11))
    model = jax.jit(param.apply)(task.base_model, jnp.asarray(phi))  # eagerly, op by op: 3-4x the seconds
    written = copy.copy(task.mj_model)
    for field in (
        "body_mass",
        "body_inertia",
        "body_ipos",
        "body_iquat",
        "dof_armature",
        "dof_damping",
        "geom_size",
        "geom_pos",
    ):
        getattr(written, field)[:] = np.asarray(getattr(model, field))
    mujoco.mj_setConst(written, mujoco.MjData(written))
    compiled = compiled_model(task, param.to_dict(phi))
    for field in ("body_subtreemass", "body_invweight0", "dof_invweight0"):
        np.testing.assert_allclose(
            getattr(model, field), getattr(written, field), rtol=1e-9, atol=1e-12, err_msg=f"{field} vs mj_setConst"
        )
    for field in ("body_mass", "body_subtreemass", "body_invweight0", "dof_invweight0"):
        np.testing.assert_allclose(
            getattr(model, field), getattr(compiled, field), rtol=1e-9, atol=1e-12, err_msg=f"{field} vs the compiler"
        )


def test_ground_friction_changes_hopper_motion(tasks):
    """(c) The foot binds the contact friction (2.0 > floor 1.0): lowering ground.friction must change motion."""
    task, step, reset_to = tasks["hopper"]
    param = task.parameters(["ground.friction"])
    trajectories = []
    for mu in (2.0, 0.3):
        model = param.apply(task.base_model, jnp.array([mu]))
        state = reset_to(model, jnp.asarray(task.mj_model.qpos0), jnp.zeros(task.mj_model.nv))
        xs = []
        for a in _actions(task, 60, seed=5):
            state = step(model, state, jnp.asarray(a))
            xs.append(float(state.physics.qpos[0]))
        trajectories.append(np.array(xs))
    assert np.max(np.abs(trajectories[0] - trajectories[1])) > 1e-2


def test_vmap_over_phi_equals_separate_calls(tasks):
    """(d) A batch of 8 perturbed models stepped under vmap equals 8 separate calls."""
    task, step, reset_to = tasks["hopper"]
    param = task.parameters("high")
    rng = np.random.default_rng(0)
    phis = jnp.asarray(np.stack([_random_values(param, rng) for _ in range(8)]))
    state0 = reset_to(task.base_model, jnp.asarray(task.mj_model.qpos0), jnp.zeros(task.mj_model.nv))
    actions = jnp.asarray(_actions(task, 8, seed=1))

    def run(model, action):
        return jax.lax.fori_loop(0, 5, lambda _, s: task.step(model, s, action), state0)

    # The models are built inside the programs, as a run builds them: eagerly, `batch` and `apply` dispatched one
    # small op at a time took about 16 of the test's 32 s (alone, one core).
    @jax.jit
    def batched_run(phis, actions):
        models, axes = param.batch(task.base_model, phis)
        return jax.vmap(run, in_axes=(axes, 0))(models, actions)

    batched = batched_run(phis, actions)
    apply = jax.jit(param.apply)
    for i in range(8):
        single = apply(task.base_model, phis[i])
        s = state0
        for _ in range(5):
            s = step(single, s, actions[i])
        np.testing.assert_allclose(batched.obs[i], s.obs, atol=1e-9)


def test_changing_phi_does_not_retrace(tasks):
    """(e) φ is data: a jitted apply-and-step is traced once for any number of φ values."""
    task, _, _ = tasks["inverted_pendulum"]
    param = task.parameters("1d")
    state0 = task.reset(task.base_model, jax.random.PRNGKey(0))

    @jax.jit
    @chex.assert_max_traces(n=1)
    def apply_and_step(phi):
        return task.step(param.apply(task.base_model, phi), state0, jnp.zeros(1))

    chex.clear_trace_counter()
    for length in (0.4, 0.6, 1.2, 2.5):
        apply_and_step(jnp.array([length]))


@pytest.mark.parametrize("name", sorted(GYM_IDS))
def test_the_xml_loads_without_settotalmass_into_the_same_model(name, capfd):
    # halfcheetah's XML sets `settotalmass`, which MuJoCo 4 deprecates with a warning at every compile.
    task_class = type(make(name))
    capfd.readouterr()
    loaded = load_mj_model(task_class.spec.xml, "gym")
    assert "settotalmass" not in "".join(capfd.readouterr())
    direct = set_profile(mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task_class.spec.xml)), "gym")
    fields = [f for f in dir(direct) if not f.startswith("_") and isinstance(getattr(direct, f), np.ndarray)]
    assert len(fields) > 100
    for field in fields:
        np.testing.assert_array_equal(getattr(loaded, field), getattr(direct, field), err_msg=field)
    for field in ("timestep", "iterations", "ls_iterations", "integrator", "cone", "solver"):
        assert getattr(loaded.opt, field) == getattr(direct.opt, field), field
