"""What a ball reaches: the quadratic model's closed forms, the measured ball's ends, and ``wr2l ball``."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.adversary import WassersteinBall
from wr2l_jax.ball_reach import ball_reach, measured_reach
from wr2l_jax.cli import main
from wr2l_jax.coords import Coords
from wr2l_jax.envs import make

HESSIAN = np.array([[4.0, 1.0], [1.0, 2.0]])


@pytest.fixture(scope="module")
def coords():
    return Coords.from_parameterization(make("cartpole").parameters("2d"))


def unbounded_ball(hessian):
    d = hessian.shape[0]
    h = jnp.asarray(hessian, jnp.float32)
    return WassersteinBall(jnp.zeros(d), h, jnp.linalg.inv(h), jnp.full(d, -jnp.inf), jnp.full(d, jnp.inf))


def test_model_reach_is_the_axis_cut_and_the_ellipsoids_extent(coords):
    epsilon = 0.01
    reach = ball_reach(unbounded_ball(HESSIAN), coords, epsilon)
    alone = np.sqrt(2 * epsilon / np.diag(HESSIAN))
    anywhere = np.sqrt(2 * epsilon * np.diag(np.linalg.inv(HESSIAN)))
    reference, scale = np.asarray(coords.reference), np.asarray(coords.scale)
    np.testing.assert_allclose(reach.alone_high, reference + scale * alone, rtol=1e-5)
    np.testing.assert_allclose(reach.alone_low, reference - scale * alone, rtol=1e-5)
    np.testing.assert_allclose(reach.anywhere_high, reference + scale * anywhere, rtol=1e-5)
    assert np.all(anywhere > alone)  # the others moving too lets each go further


def test_measured_reach_is_where_the_true_w_meets_epsilon(coords):
    """W = ½‖x‖² + 50‖x‖⁴ has the model H0 = I: the measured ends sit at ½r² + 50r⁴ = ε on each axis; a W that is its
    own quadratic model leaves the model's ends where they are."""
    epsilon = 0.02
    steep = lambda x: 0.5 * jnp.sum(x**2) + 50.0 * jnp.sum(x**2) ** 2
    root = np.sqrt((-0.5 + np.sqrt(0.25 + 200.0 * epsilon)) / 100.0)
    low, high = measured_reach(steep, unbounded_ball(np.eye(2)), coords, [epsilon])[epsilon]
    reference, scale = np.asarray(coords.reference), np.asarray(coords.scale)
    model_end = np.sqrt(2 * epsilon)
    np.testing.assert_allclose((high - reference) / scale, root, atol=model_end * 2.0**-12, rtol=1e-5)
    np.testing.assert_allclose((reference - low) / scale, root, atol=model_end * 2.0**-12, rtol=1e-5)
    quadratic = lambda x: 0.5 * x @ jnp.asarray(HESSIAN, jnp.float32) @ x
    reach = ball_reach(unbounded_ball(HESSIAN), coords, epsilon)
    low, high = measured_reach(quadratic, unbounded_ball(HESSIAN), coords, [epsilon])[epsilon]
    # The model's ends lie on W = ε itself, where rounding can put the full step just outside: one bisection step.
    resolution = scale * np.sqrt(2 * epsilon / np.diag(HESSIAN)) * 2.0**-12
    assert np.all(np.abs(low - reach.alone_low) <= resolution * (1 + 1e-3)), (low, reach.alone_low)
    assert np.all(np.abs(high - reach.alone_high) <= resolution * (1 + 1e-3)), (high, reach.alone_high)


def test_wr2l_ball_prints_the_measured_reach_inside_the_model_reach(capsys):
    assert main(["--no-compile-cache", "ball", "cartpole", "--epsilon", "0.12", "--json"]) == 0
    reach = json.loads(capsys.readouterr().out)["reach"]["0.12"]
    # The model reaches the pole's bound of 0.05 m; W grows like 1/length², so the measured ball stops well above it.
    assert reach["alone_low"][0] == pytest.approx(0.05, rel=1e-4)
    assert 0.1 < reach["measured_low"][0] < 0.9
    assert reach["measured_high"][0] == pytest.approx(reach["alone_high"][0], rel=1e-4)
    assert main(["--no-compile-cache", "ball", "cartpole", "--epsilon", "0.12"]) == 0
    assert "measured W ≤ ε, alone" in capsys.readouterr().out
