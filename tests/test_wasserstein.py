"""The Wasserstein constraint: bucket, deterministic and stochastic W, Gaussian closed form, H0 cross-checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax import wasserstein as W
from wr2l_jax.coords import Coords
from wr2l_jax.envs import make
from wr2l_jax.estimators import smoothed_hessian

NUM_ENVS, NUM_STEPS = 16, 16


@pytest.fixture(scope="module")
def cartpole():
    task = make("cartpole")
    params = task.parameters("2d")
    coords = Coords.from_parameterization(params)
    bucket = W.collect_bucket(task, task.base_model, jax.random.PRNGKey(0), num_envs=NUM_ENVS, num_steps=NUM_STEPS)
    return task, params, coords, bucket, W.wasserstein_objective(task, params, coords, bucket)


def test_bucket_holds_live_states_of_a_random_policy(cartpole):
    task, _, _, bucket, _ = cartpole
    assert bucket.actions.shape == (NUM_ENVS * NUM_STEPS, 1)
    assert bucket.states.obs.shape == (NUM_ENVS * NUM_STEPS, 4)
    assert float(bucket.states.done.max()) == 0.0  # ended worlds were reset before being recorded
    assert float(jnp.abs(bucket.actions).max()) <= 1.0 and float(bucket.actions.std()) > 0.4  # uniform on [-1, 1]
    assert np.all(np.asarray(bucket.state_scale) > 0)
    assert int(bucket.states.steps.max()) > 5  # whole trajectories, not only reset states


@pytest.mark.parametrize("env", ["cartpole", "hopper"])
def test_an_empty_bucket_has_the_collected_buckets_layout_with_no_pairs(env):
    task, key = make(env), jax.random.PRNGKey(0)
    collected = jax.eval_shape(
        lambda k: W.collect_bucket(task, task.base_model, k, num_envs=NUM_ENVS, num_steps=NUM_STEPS), key
    )
    empty = W.empty_bucket(task, task.base_model, key)
    assert jax.tree.structure(empty) == jax.tree.structure(collected)
    pairs = lambda b: [*jax.tree.leaves(b.states), b.actions]  # noqa: E731
    for got, want in zip(pairs(empty), pairs(collected), strict=True):
        assert (got.dtype, got.shape) == (want.dtype, (0, *want.shape[1:]))
    scale, want = empty.state_scale, collected.state_scale
    assert (scale.dtype, scale.shape) == (want.dtype, want.shape)
    np.testing.assert_array_equal(empty.state_scale, 1.0)


def test_deterministic_w_vanishes_at_the_reference_and_grows_quadratically(cartpole):
    *_, w = cartpole
    w = jax.jit(w)
    assert float(w(jnp.zeros(2))) < 1e-10  # zero up to the rounding jit fusion changes
    direction = jnp.array([0.6, -0.8])
    ratio = float(w(0.02 * direction) / w(0.01 * direction))
    assert 3.8 < ratio < 4.2, ratio


def test_zero_order_h0_matches_autodiff_on_cartpole(cartpole):
    task, params, coords, bucket, w = cartpole
    exact = W.gauss_newton_hessian(task, params, coords, bucket)
    np.testing.assert_allclose(exact, jax.hessian(w)(jnp.zeros(2)), rtol=1e-3, atol=1e-6)
    estimate = jax.jit(lambda k: smoothed_hessian(w, jnp.zeros(2), k, sigma=0.05, num_samples=16384))(
        jax.random.PRNGKey(1)
    )
    # The estimator's own spread is ~4 % (Frobenius) at 16,384 samples; σ = 0.05 adds an O(σ²) smoothing bias.
    assert float(jnp.linalg.norm(estimate - exact) / jnp.linalg.norm(exact)) < 0.1, (estimate, exact)


@pytest.mark.compute_bound  # Sinkhorn's iterations: 66 s at XLA's level 0 on one core
def test_empirical_w2_of_gaussian_samples_matches_the_closed_form():
    m1, m2 = jnp.array([0.0, 0.0]), jnp.array([1.5, -1.0])
    c1, c2 = jnp.array([[1.0, 0.3], [0.3, 0.5]]), jnp.array([[0.4, -0.1], [-0.1, 1.2]])
    keys = jax.random.split(jax.random.PRNGKey(2), 8).reshape(4, 2, 2)

    def one(k):
        x = m1 + jax.random.normal(k[0], (512, 2)) @ jnp.linalg.cholesky(c1).T
        y = m2 + jax.random.normal(k[1], (512, 2)) @ jnp.linalg.cholesky(c2).T
        return W.empirical_w2_squared(x, y)

    empirical = float(jnp.mean(jax.jit(jax.vmap(one))(keys)))
    closed = float(W.gaussian_w2_squared(m1, c1, m2, c2))
    # Finite-sample W2² is biased upwards (~2 % at 512 points in 2-D).
    np.testing.assert_allclose(empirical, closed, rtol=0.05)


def test_gaussian_closed_form_special_cases():
    m1, m2 = jnp.array([1.0, 2.0]), jnp.array([0.0, 0.0])
    cov = jnp.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(W.gaussian_w2_squared(m1, cov, m2, cov), 5.0, rtol=1e-5)
    # One dimension: (m1 − m2)² + (s1 − s2)².
    np.testing.assert_allclose(
        W.gaussian_w2_squared(jnp.array([1.0]), jnp.array([[4.0]]), jnp.array([0.0]), jnp.array([[1.0]])),
        2.0,
        rtol=1e-5,
    )


@pytest.mark.parametrize("method", ["empirical", "gaussian"])
def test_stochastic_w_tracks_the_deterministic_one(cartpole, method):
    task, params, coords, bucket, w = cartpole
    small = jax.tree.map(lambda leaf: leaf[:32], bucket)
    # Raw states: the successors move ~0.04 at x below, so the noise is set beside that, not beside 1.
    noisy = W.stochastic_wasserstein_objective(
        task, params, coords, small, jax.random.PRNGKey(3), noise_std=0.005, num_samples=64, method=method
    )
    deterministic = W.wasserstein_objective(task, params, coords, small)
    x = jnp.array([0.3, -0.3])
    bias, value = jax.jit(jax.vmap(noisy))(jnp.stack([jnp.zeros(2), x]))
    # The exact W2² under additive noise is the deterministic one; finite samples add a small positive bias.
    assert 0.0 <= float(bias) < 0.2 * float(deterministic(x))
    np.testing.assert_allclose(value - bias, deterministic(x), rtol=0.25)


def test_stochastic_w_rejects_bad_options(cartpole):
    task, params, coords, bucket, _ = cartpole
    with pytest.raises(ValueError, match="method"):
        W.stochastic_wasserstein_objective(
            task, params, coords, bucket, jax.random.PRNGKey(0), noise_std=0.1, num_samples=4, method="sinkhorn"
        )


def test_gauss_newton_h0_matches_the_second_difference_of_w_on_inverted_pendulum():
    """The exact H0 through MJX (pole length, 1-D) against W's central second difference: W is smooth and
    O(h²)-close to its quadratic model, so at h = 0.02 the two agree to a fraction of a percent."""
    task = make("inverted_pendulum")
    params = task.parameters("1d")
    coords = Coords.from_parameterization(params)
    bucket = jax.jit(lambda k: W.collect_bucket(task, task.base_model, k, num_envs=2, num_steps=4))(
        jax.random.PRNGKey(0)
    )
    w = W.wasserstein_objective(task, params, coords, bucket)
    h = 0.02
    w_minus, w_zero, w_plus = jax.jit(jax.vmap(w))(jnp.array([[-h], [0.0], [h]]))
    second_difference = (w_plus + w_minus - 2.0 * w_zero) / h**2
    exact = jax.jit(lambda b: W.gauss_newton_hessian(task, params, coords, b))(bucket)
    assert float(exact[0, 0]) > 0
    np.testing.assert_allclose(float(exact[0, 0]), float(second_difference), rtol=0.01)


def _quadratic_residuals(d=21, batch=64, n=5, condition=30.0, seed=0):
    """Residuals linear in x whose W = mean_b ‖A_b x‖² has a Hessian of condition number ``condition``."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    target = q @ np.diag(np.geomspace(1.0, condition, d)) @ q.T  # the Hessian W should have
    blocks = rng.normal(size=(batch, n, d))
    gram = 2.0 * np.einsum("bni,bnj->ij", blocks, blocks) / batch
    # Whiten the blocks so that 2·mean(AᵀA) is exactly `target`.
    fix = np.linalg.cholesky(target) @ np.linalg.inv(np.linalg.cholesky(gram))
    a = jnp.asarray(np.einsum("bni,ji->bnj", blocks, fix), jnp.float32)
    return (lambda x: jnp.einsum("bnj,j->bn", a, x)), target


def test_gauss_newton_ball_is_the_ball_of_a_quadratic_w_in_21_dimensions():
    residuals, target = _quadratic_residuals()
    w = lambda x: jnp.mean(jnp.sum(residuals(x) ** 2, axis=-1))  # noqa: E731
    h0 = W.gauss_newton(residuals, jnp.zeros(21))
    np.testing.assert_allclose(h0, target, rtol=1e-4, atol=1e-4)
    epsilon = 0.01
    u = jax.random.normal(jax.random.PRNGKey(0), (256, 21))
    scale = jnp.sqrt(2.0 * epsilon / jnp.einsum("ki,ij,kj->k", u, h0, u))
    boundary = u * scale[:, None]  # ½ xᵀH0x = ε
    true_w = jax.vmap(w)(boundary)
    assert float(jnp.max(jnp.abs(true_w / epsilon - 1.0))) < 0.01


def test_measured_w_equals_epsilon_where_phase_one_stops_on_a_quadratic_w():
    """Phase I on the Gauss–Newton ball of a quadratic W, with a J it minimises on the boundary: the W measured at
    its result (not the model's ½xᵀH0x) is ε."""
    from wr2l_jax.adversary import AdversaryConfig, WassersteinBall, phase_one
    from wr2l_jax.estimators import make_positive_definite

    residuals, _ = _quadratic_residuals(d=6, seed=1)
    w = lambda x: jnp.mean(jnp.sum(residuals(x) ** 2, axis=-1))  # noqa: E731
    pd = make_positive_definite(W.gauss_newton(residuals, jnp.zeros(6)))
    ball = WassersteinBall(jnp.zeros(6), pd.matrix, pd.inverse, jnp.full(6, -jnp.inf), jnp.full(6, jnp.inf))
    slope = jnp.linspace(-1.0, 1.0, 6)
    for epsilon in (0.003, 0.05):
        state = phase_one(
            lambda x, key: slope @ x,
            ball,
            jnp.zeros(6),
            jax.random.PRNGKey(0),
            AdversaryConfig(epsilon=epsilon, grad_samples=8, adversary_iterations=2),
        )
        np.testing.assert_allclose(w(state.x), epsilon, rtol=1e-3)
