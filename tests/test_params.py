"""Parameter specs: the paper's Table 1 sets, references read from the models, and clear errors for bad input."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.cli import main
from wr2l_jax.coords import Coords
from wr2l_jax.envs import make


@pytest.fixture(scope="module")
def hopper():
    return make("hopper")


@pytest.mark.parametrize(
    "task,set_name,size",
    [
        ("hopper", "1d", 1),
        ("hopper", "2d", 2),
        ("hopper", "high", 11),
        ("walker2d", "high", 20),
        ("halfcheetah", "high", 21),
        ("halfcheetah", "2d", 2),
        ("walker2d", "1d", 1),
        ("inverted_pendulum", "1d", 1),
        ("cartpole", "1d", 1),
    ],
)
def test_paper_sets(task, set_name, size):
    param = make(task).parameters(set_name)
    assert param.size == size
    if set_name == "high":
        quantities = [e.quantity for e in param.entries]
        joints = {"hopper": 3, "walker2d": 6, "halfcheetah": 6}[task]
        assert quantities.count("density") == size - 2 * joints - 1
        assert quantities.count("armature") == quantities.count("damping") == joints
        assert quantities.count("friction") == 1


def test_references_read_from_models(hopper):
    spec = hopper.param_spec
    assert spec.entry("torso.density").reference == pytest.approx(1000.0)
    assert spec.entry("torso.mass").reference == pytest.approx(float(hopper.mj_model.body_mass[1]))
    assert spec.entry("thigh_joint.damping").reference == 1.0
    assert spec.entry("ground.friction").reference == 2.0  # the foot's, which binds at the foot contact
    cheetah = make("halfcheetah").param_spec
    # settotalmass=14 rescales HalfCheetah's densities: the reference is the compiled one.
    assert cheetah.entry("torso.density").reference == pytest.approx(660.885, rel=1e-5)
    assert make("inverted_pendulum").param_spec.entry("pole.length").reference == pytest.approx(0.6, rel=1e-5)


def test_vector_and_to_dict_round_trip(hopper):
    param = hopper.parameters("2d")
    phi = param.vector({"torso.density": 1750.0})
    np.testing.assert_allclose(phi, [1750.0, 2.0])
    assert param.to_dict(phi) == {"torso.density": 1750.0, "ground.friction": 2.0}


def test_density_scales_mass_and_inertia(hopper):
    model = hopper.parameters("1d").apply(hopper.base_model, jnp.array([1750.0]))
    np.testing.assert_allclose(model.body_mass[1], 1.75 * hopper.mj_model.body_mass[1], rtol=1e-6)
    np.testing.assert_allclose(model.body_inertia[1], 1.75 * hopper.mj_model.body_inertia[1], rtol=1e-6)
    np.testing.assert_allclose(model.body_mass[2:], hopper.mj_model.body_mass[2:], rtol=1e-6)


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda t: make("humanoid"), "unknown task 'humanoid'"),
        (lambda t: make("hopper", profile="turbo"), "unknown solver profile 'turbo'"),
        (lambda t: t.parameters("3d"), "unknown parameter set '3d'.*allowed: 1d, 2d, high, all"),
        (lambda t: t.parameters(["torso.density", "tail.density"]), "unknown parameter 'tail.density'"),
        (lambda t: t.parameters("torso.densty"), r"unknown parameter 'torso.densty' .*did you mean 'torso.density'"),
        (lambda t: t.parameters("hihg"), r"unknown parameter set 'hihg' .*did you mean 'high'"),
        (lambda t: t.parameters(["torso.density", "torso.mass"]), "set the same mass twice"),
        (lambda t: t.parameters(["torso.density", "torso.density"]), "names a parameter twice"),
        (lambda t: t.parameters([]), "at least one parameter"),
        (lambda t: t.parameters("2d").apply(t.base_model, jnp.array([1000.0])), r"phi has shape \(1,\); expected"),
        (lambda t: t.parameters("1d").apply(t.base_model, jnp.array([jnp.nan])), "torso.density = nan is not finite"),
        (lambda t: t.parameters("1d").apply(t.base_model, jnp.array([-5.0])), "torso.density = -5 kg/m\\^3 is outside"),
        (
            lambda t: t.parameters(["ground.friction"]).apply(t.base_model, jnp.array([-0.1])),
            "ground.friction = -0.1 1 is outside",
        ),
        (
            lambda t: t.parameters(["foot_joint.damping"]).apply(t.base_model, jnp.array([-1.0])),
            "foot_joint.damping = -1 .* is outside",
        ),
        (lambda t: t.parameters("2d").vector({"tail.density": 1.0}), "not in this parameterisation"),
    ],
)
def test_bad_input_raises_clear_error(hopper, call, match):
    with pytest.raises(ValueError, match=match):
        call(hopper)


@pytest.mark.parametrize("task", ["hopper", "walker2d", "halfcheetah", "inverted_pendulum", "cartpole"])
def test_all_set_is_valid_and_leaves_out_masses(task):
    spec = make(task).param_spec
    names = set(spec.select("all").names)
    masses = {e.name for e in spec.entries if e.quantity == "mass"}
    assert names == set(spec.names) - masses if task != "cartpole" else names == set(spec.names)


def test_pole_length_and_mass_conflict():
    with pytest.raises(ValueError, match="set the same mass twice"):
        make("inverted_pendulum").parameters(["pole.length", "pole.mass"])
    with pytest.raises(ValueError, match=r"pole.length = 0 m is outside"):
        make("cartpole").parameters("1d").validate([0.0])


def test_cli_params_json(capsys):
    assert main(["params", "hopper", "--set", "high", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 11
    assert set(rows[0]) == {"name", "unit", "reference", "low", "high", "sets"}
    assert rows[0]["name"] == "torso.density" and rows[0]["sets"] == ["1d", "2d", "high"]


def test_cli_params_table_and_error(capsys):
    assert main(["params", "walker2d"]) == 0
    out = capsys.readouterr().out
    assert "torso.density" in out and "sets: 1d (1)" in out
    assert main(["params", "hopper", "--set", "nope"]) == 2
    assert "unknown parameter set 'nope'" in capsys.readouterr().err


def test_brax_adapter_drives_a_fixed_phi_task():
    from brax.envs import get_environment

    from wr2l_jax.envs.brax_adapter import register

    assert "wr2l_cartpole" in register()
    env = get_environment("wr2l_cartpole", phi={"pole.length": 2.0})
    state = env.reset(jnp.zeros(2, jnp.uint32))
    state = env.step(state, jnp.array([0.5]))
    assert state.obs.shape == (env.observation_size,) and env.action_size == 1
    assert float(env.model.pole_half_length) == 1.0


def test_hopper_stays_finite_at_the_lowest_ground_friction(hopper):
    """MJX in float32 turned NaN within 200 random steps at ground friction <= 1e-3 (C MuJoCo stayed finite down to
    1e-6): the parameter's lower bound keeps every admissible friction simulable."""
    param = hopper.parameters(["ground.friction"])
    model = jax.jit(param.apply)(hopper.base_model, param.low)  # 1.8 s; eagerly, one op at a time, 7.6-8.2 s
    step = jax.jit(hopper.step)
    state = hopper.reset(model, jax.random.PRNGKey(0))
    actions = np.random.default_rng(7).uniform(-1.0, 1.0, size=(200, hopper.action_size)).astype(np.float32)
    for a in actions:
        state = step(model, state, jnp.asarray(a))
    assert state.physics.qpos.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(state.physics.qpos))), param.low


@pytest.mark.parametrize("task,set_name", [("hopper", "high"), ("walker2d", "high"), ("halfcheetah", "high")])
def test_the_boxs_ends_in_float32_are_valid_and_past_them_is_not(task, set_name):
    """The adversary may stop at the box's ends (``Coords.clip``); mapped back to physical units in float32 they
    round past the bound they stand for (torso.density 10 kg/m^3 came out below 10), which ``validate`` allows,
    while a float32 value 1 % past a bound is still refused with its value in the message."""
    param = make(task).parameters(set_name)
    coords = Coords.from_parameterization(param)
    for end in (coords.x_low, coords.x_high):
        phi = coords.to_physical(end)
        assert phi.dtype == jnp.float32
        param.validate(phi)
    outside = np.asarray(param.low, np.float32).copy()
    i = int(np.argmax(outside > 0))
    outside[i] *= 0.99
    with pytest.raises(ValueError, match=rf"{param.names[i]} = .* is outside its physical bounds"):
        param.validate(outside)
