"""The bucket, H0, the ball and its measured probe set built in one loop equal the four built one after the other
(each checked against its own truth in tests/test_wasserstein.py and tests/test_adversary.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax import wasserstein as W
from wr2l_jax.adversary import WassersteinBall, probe_set, semi_axis_ends
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs import make
from wr2l_jax.estimators import make_positive_definite
from wr2l_jax.initial_ball import BucketDraw, initial_ball

MAX_HALVINGS = 10


def _apart(task, params, coords, bucket, epsilon):
    """``(H0 made positive definite, probe set)`` the way a run built them before they shared a loop."""
    h0 = make_positive_definite(W.gauss_newton_hessian(task, params, coords, bucket))
    ball = WassersteinBall.from_coords(h0, coords)
    measured = W.paired_wasserstein_objective(task, params, coords, bucket)
    return h0, probe_set(ball, epsilon, measured, MAX_HALVINGS), semi_axis_ends(ball, epsilon)


def _case(name, param_set, num_envs, num_steps, state_scale="raw"):
    """The task, its parameters and coordinates, the bucket ``collect_bucket`` collects at φ0 from key 0, and
    ``(ε, source) -> initial_ball``, collecting from the same key (``source = "draw"``) or given that bucket."""
    task = make(name)
    params = task.parameters(param_set)
    coords = Coords.from_parameterization(params)
    key = jax.random.PRNGKey(0)
    nominal = model_at(params, coords, task.base_model, jnp.zeros(params.size))
    collect = lambda k: W.collect_bucket(
        task, nominal, k, num_envs=num_envs, num_steps=num_steps, state_scale=state_scale
    )
    bucket = jax.jit(collect)(key)
    draw = BucketDraw(key, num_envs, num_steps, state_scale)
    loop = lambda source, eps: initial_ball(task, params, coords, source, epsilon=eps, max_halvings=MAX_HALVINGS)
    from_draw, given = jax.jit(lambda eps: loop(draw, eps)), jax.jit(lambda b, eps: loop(b, eps))
    return (
        task,
        params,
        coords,
        bucket,
        lambda eps, source="draw": from_draw(eps) if source == "draw" else given(bucket, eps),
    )


def _assert_same_bucket(found, bucket):
    """The loop's bucket is ``collect_bucket``'s: the same states, actions and scale (float reordering)."""
    for got, want in zip(jax.tree.leaves(found), jax.tree.leaves(bucket), strict=True):
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def cartpole():
    return _case("cartpole", "2d", 8, 8)


@pytest.mark.parametrize("source", ["draw", "bucket"])
@pytest.mark.parametrize("epsilon", [1e-4, 0.05])
def test_the_one_loop_ball_is_h0_its_ball_and_probe_set_built_apart(cartpole, epsilon, source):
    task, params, coords, bucket, loop = cartpole
    eps = jnp.float32(epsilon)
    h0, probes, ends = jax.jit(lambda b: _apart(task, params, coords, b, eps))(bucket)
    found = loop(eps, source)
    _assert_same_bucket(found.bucket, bucket)
    np.testing.assert_allclose(found.h0.matrix, h0.matrix, rtol=1e-5)
    np.testing.assert_allclose(found.h0.inverse, h0.inverse, rtol=1e-5)
    assert int(found.h0.num_floored) == int(h0.num_floored)
    np.testing.assert_allclose(found.ball.hessian, h0.matrix, rtol=1e-5)
    np.testing.assert_allclose(found.probes, probes, rtol=1e-5, atol=1e-6)
    # The larger radius reaches where W outgrows its quadratic model: some ends are bisected, not all kept.
    kept = np.isclose(np.asarray(probes[1:]), np.asarray(ends), rtol=1e-6).all(axis=1)
    assert kept.any() if epsilon < 1e-3 else not kept.all(), kept


def test_the_one_loop_h0_is_one_sided_at_a_bound_on_mjx():
    """inverted_pendulum's ``all`` set: both armatures sit on their lower bound (0), where a clip would halve the
    derivative; the loop's first pass is unclipped, as :func:`~wr2l_jax.wasserstein.gauss_newton_hessian` is. Several
    of its H0's eigenvalues are floored to one value, so the semi-axes there are any basis of that eigenspace: the
    probe set is compared with :func:`probe_set` on the loop's own ball."""
    task, params, coords, bucket, loop = _case("inverted_pendulum", "all", 2, 4, state_scale="bucket_std")
    assert np.any(np.asarray(coords.reference) == np.asarray(coords.low))
    eps = jnp.float32(0.01)
    found = loop(eps)
    _assert_same_bucket(found.bucket, bucket)
    h0 = jax.jit(lambda b: make_positive_definite(W.gauss_newton_hessian(task, params, coords, b)))(bucket)
    np.testing.assert_allclose(found.h0.matrix, h0.matrix, rtol=1e-4, atol=1e-7 * float(jnp.abs(h0.matrix).max()))
    assert int(found.h0.num_floored) == int(h0.num_floored)
    measured = W.paired_wasserstein_objective(task, params, coords, bucket)
    probes = jax.jit(lambda ball: probe_set(ball, eps, measured, MAX_HALVINGS))(found.ball)
    np.testing.assert_allclose(found.probes, probes, rtol=1e-4, atol=1e-5)
