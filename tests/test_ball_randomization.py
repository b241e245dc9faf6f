"""Domain randomisation over WR²L's own ball (``algo="dr-ball"``): every draw lies in the ball and the box, the
draws fill the ball uniformly, and the trainer's worlds run under such draws."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax.train.config import preset
from wr2l_jax.train.randomization import RandomizedTask, ball_axes, sample_in_ball
from wr2l_jax.train.trainer import make_train

H0 = np.array([[4.0, 1.5], [1.5, 1.0]])  # eigenvalues 4.6 and 0.4: an ellipse tilted off the axes
EPSILON = 0.02


def _model(x: np.ndarray) -> np.ndarray:
    """``[n]`` the second-order model ½ xᵀ H0 x of each row of ``x`` ``[n, 2]``."""
    return 0.5 * np.einsum("ni,ij,nj->n", x, H0, x)


def test_the_axes_span_the_ball():
    axes = np.asarray(ball_axes(jnp.asarray(H0), EPSILON))
    # {A u : |u| <= 1} = {x : ½ xᵀH0x <= ε}  <=>  A Aᵀ = 2ε H0⁻¹.
    np.testing.assert_allclose(axes @ axes.T, 2 * EPSILON * np.linalg.inv(H0), rtol=1e-5)


def test_draws_lie_in_the_ball_and_fill_it_uniformly():
    axes = ball_axes(jnp.asarray(H0), EPSILON)
    unbounded = np.full(2, np.inf)
    x = np.asarray(sample_in_ball(jax.random.PRNGKey(0), 20_000, axes, -unbounded, unbounded))
    w = _model(x)
    assert np.all(w <= EPSILON * (1 + 1e-5))
    assert w.max() > 0.999 * EPSILON  # they reach the boundary
    # Uniform in a 2-D ellipse: the inner ellipse of half the size (½xᵀH0x <= ε/4) holds a quarter of the area.
    assert abs(np.mean(w <= EPSILON / 4) - 0.25) < 0.015
    # Both ends of the long axis are reached (the ball is symmetric about φ0).
    long_axis = np.linalg.eigh(H0)[1][:, 0]
    reach = np.sqrt(2 * EPSILON / np.linalg.eigvalsh(H0)[0])
    assert (x @ long_axis).max() > 0.95 * reach and (x @ long_axis).min() < -0.95 * reach


def test_a_box_that_cuts_the_ball_bounds_the_draws_too():
    axes = ball_axes(jnp.asarray(H0), EPSILON)
    low, high = jnp.array([-0.05, -np.inf]), jnp.array([0.05, 0.1])
    x = np.asarray(sample_in_ball(jax.random.PRNGKey(1), 5_000, axes, low, high))
    assert np.all(_model(x) <= EPSILON * (1 + 1e-5))
    assert np.all(x >= np.asarray(low) - 1e-7) and np.all(x <= np.asarray(high) + 1e-7)
    assert x[:, 0].max() > 0.049 and x[:, 1].max() > 0.099  # the box's faces are reached, not avoided


def test_a_randomized_task_over_the_ball_resets_inside_it_and_at_phi0_before_it_has_one():
    config = preset("cartpole", "smoke", algo="dr-ball")
    trainer = make_train(config)
    task = trainer.learner.task
    assert isinstance(task, RandomizedTask) and task.over_ball
    keys = jax.random.split(jax.random.PRNGKey(2), 512)
    reset = jax.jit(jax.vmap(task.reset, in_axes=(None, 0)))
    np.testing.assert_array_equal(reset(task.base_model, keys).physics.x, 0.0)  # the zero-size ball: φ0
    h0 = jnp.array([[50.0]])
    systems = task.base_model.replace(axes=ball_axes(h0, 0.01))
    x = np.asarray(reset(systems, keys).physics.x)[:, 0]
    half = np.sqrt(2 * 0.01 / 50.0)  # the 1-D ball is the interval ±√(2ε/h)
    assert np.all(np.abs(x) <= half * (1 + 1e-5)) and x.min() < -0.9 * half and x.max() > 0.9 * half
    assert np.all(x >= np.asarray(task.coords.x_low)) and np.all(x <= np.asarray(task.coords.x_high))
    # DR ±50 % keeps its own source distribution: no ball.
    assert make_train(dataclasses.replace(config, algo="dr")).learner.task.base_model.axes is None


def test_the_trainer_trains_dr_ball_under_draws_from_its_own_ball():
    config = preset("cartpole", "smoke", algo="dr-ball")
    trainer = make_train(config)
    state = trainer.init(jax.random.PRNGKey(0))
    state, metrics = jax.jit(trainer.train_chunk)(state)
    x = np.asarray(state.learner.rollout.env.physics.x)  # [worlds, d]: each world's current episode's system
    ball = state.ball
    model = np.array([float(ball.quadratic_distance(jnp.asarray(xi))) for xi in x])
    assert np.all(model <= float(state.epsilon) * (1 + 1e-4))
    assert np.any(np.abs(x) > 0), "episodes that started after the first outer iteration draw from the ball"
    assert np.isnan(metrics["return_worst"]).all()
    np.testing.assert_array_equal(metrics["phi_distance"], 0.0)  # the reported system stays at φ0
