"""Zero-order gradient and Hessian estimates on functions whose derivatives are known exactly."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.estimators import make_positive_definite, smoothed_gradient, smoothed_hessian

D = 3
A = jnp.array([[2.0, 0.5, 0.0], [0.5, 1.0, -0.3], [0.0, -0.3, 0.5]])
B = jnp.array([0.5, -1.0, 0.25])
X0 = jnp.array([0.2, -0.1, 0.3])


def linear(x):
    return B @ x + 3.0


def quadratic(x):
    return 0.5 * x @ A @ x + B @ x + 0.3


@functools.partial(jax.jit, static_argnames=("f", "estimator", "num_samples", "antithetic", "repeats"))
def estimates(f, estimator, x, sigma, *, num_samples, antithetic, repeats):
    """``[repeats, ...]`` independent estimates (one key each)."""
    keys = jax.random.split(jax.random.PRNGKey(0), repeats)
    run = lambda k: estimator(f, x, k, sigma=sigma, num_samples=num_samples, antithetic=antithetic)
    return jax.vmap(run)(keys)


def rms_error(est, truth):
    return float(jnp.sqrt(jnp.mean(jnp.sum((est - truth) ** 2, axis=tuple(range(1, est.ndim))))))


def assert_root_n(f, estimator, truth, sigma, antithetic, small=256, large=4096):
    """The RMS error over 64 independent estimates falls by about √(large/small) = 4."""
    errors = [
        rms_error(estimates(f, estimator, X0, sigma, num_samples=n, antithetic=antithetic, repeats=64), truth)
        for n in (small, large)
    ]
    ratio = errors[0] / errors[1]
    assert 2.5 < ratio < 6.5, (errors, ratio)
    return errors[1]


@pytest.mark.parametrize("antithetic", [True, False])
def test_gradient_of_linear_function_converges_as_root_n(antithetic):
    err = assert_root_n(linear, smoothed_gradient, B, 0.1, antithetic)
    assert err < 0.05 * float(jnp.linalg.norm(B))


@pytest.mark.parametrize("antithetic", [True, False])
def test_gradient_of_quadratic_converges_as_root_n(antithetic):
    truth = A @ X0 + B
    err = assert_root_n(quadratic, smoothed_gradient, truth, 0.1, antithetic)
    assert err < 0.05 * float(jnp.linalg.norm(truth))


def test_antithetic_gradient_has_lower_variance_on_a_curved_function():
    truth = A @ X0 + B
    errs = [
        rms_error(estimates(quadratic, smoothed_gradient, X0, 1.0, num_samples=512, antithetic=a, repeats=64), truth)
        for a in (True, False)
    ]
    assert errs[0] < 0.8 * errs[1], errs


@pytest.mark.parametrize("antithetic", [True, False])
def test_hessian_of_quadratic_converges_to_the_true_matrix(antithetic):
    err = assert_root_n(quadratic, smoothed_hessian, A, 0.5, antithetic, small=4096, large=65536)
    # Even for an exact quadratic, (uᵀAu)(uuᵀ − I) has a per-entry spread of order ‖A‖: 5 % at 65,536 samples.
    assert err < 0.08 * float(jnp.linalg.norm(A)), err


def test_hessian_estimate_is_symmetric_and_variance_reduction_helps():
    plain, reduced = (
        estimates(quadratic, smoothed_hessian, X0, 0.1, num_samples=1024, antithetic=a, repeats=64)
        for a in (False, True)
    )
    np.testing.assert_array_equal(reduced, jnp.swapaxes(reduced, 1, 2))
    # At small σ the plain estimator's f(x0)/σ² and gradient/σ terms dominate; the baseline and the pairs remove them.
    assert rms_error(reduced, A) < 0.1 * rms_error(plain, A)


def test_positive_definite_step_floors_only_the_small_eigenvalues():
    q, _ = jnp.linalg.qr(jax.random.normal(jax.random.PRNGKey(1), (4, 4)))
    eigenvalues = jnp.array([2.0, 0.5, -0.1, 1e-6])
    pd = make_positive_definite((q * eigenvalues) @ q.T, relative_floor=1e-3)
    floored = jnp.linalg.eigvalsh(pd.matrix)
    np.testing.assert_allclose(np.sort(floored), [2e-3, 2e-3, 0.5, 2.0], rtol=1e-4)
    np.testing.assert_allclose(pd.inverse @ pd.matrix, jnp.eye(4), atol=1e-4)
    assert int(pd.num_floored) == 2
    # A well-conditioned positive-definite input passes through unchanged.
    np.testing.assert_allclose(make_positive_definite(A).matrix, A, atol=1e-5)


def test_positive_definite_step_of_a_zero_matrix_is_finite():
    pd = make_positive_definite(jnp.zeros((2, 2)))
    assert np.all(np.isfinite(pd.inverse)) and float(jnp.min(jnp.linalg.eigvalsh(pd.matrix))) > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(sigma=0.0, num_samples=4), "sigma"),
        (dict(sigma=-1.0, num_samples=4), "sigma"),
        (dict(sigma=0.1, num_samples=5), "even"),
        (dict(sigma=0.1, num_samples=0), "positive"),
    ],
)
def test_bad_sample_configs_raise(kwargs, match):
    for estimator in (smoothed_gradient, smoothed_hessian):
        with pytest.raises(ValueError, match=match):
            estimator(linear, X0, jax.random.PRNGKey(0), **kwargs)


def test_hessian_in_batches_equals_one_batch():
    """``batch_size`` bounds memory without changing the estimate (padding points are dropped)."""
    a = jnp.array([[2.0, 0.3], [0.3, 1.0]])
    f = lambda x: 0.5 * x @ a @ x + jnp.sin(x[0])
    key = jax.random.PRNGKey(5)
    whole = smoothed_hessian(f, jnp.zeros(2), key, sigma=0.1, num_samples=64)
    batched = smoothed_hessian(f, jnp.zeros(2), key, sigma=0.1, num_samples=64, batch_size=7)
    np.testing.assert_allclose(batched, whole, rtol=1e-5, atol=1e-6)
