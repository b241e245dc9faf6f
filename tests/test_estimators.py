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


def test_the_opt_in_relative_floor_raises_the_small_eigenvalues_to_a_fraction_of_the_largest():
    # In float64: the floored matrix's condition number is 1,000, so in float32 inverse @ matrix is only good to
    # about 1,000 float32 epsilons (1.2e-4), and its last digits depend on how XLA orders the sums.
    with jax.enable_x64(True):
        q, _ = jnp.linalg.qr(jax.random.normal(jax.random.PRNGKey(1), (4, 4), jnp.float64))
        eigenvalues = jnp.array([2.0, 0.5, -0.1, 1e-6], jnp.float64)
        pd = make_positive_definite((q * eigenvalues) @ q.T, relative_floor=1e-3)
        floored = jnp.linalg.eigvalsh(pd.matrix)
        np.testing.assert_allclose(np.sort(floored), [2e-3, 2e-3, 0.5, 2.0], rtol=1e-10)
        np.testing.assert_allclose(pd.inverse @ pd.matrix, np.eye(4), atol=1e-10)
        assert int(pd.num_floored) == 2
    # A well-conditioned positive-definite input passes through unchanged.
    np.testing.assert_allclose(make_positive_definite(A).matrix, A, atol=1e-5)


def test_positive_definite_step_of_a_zero_matrix_is_finite():
    pd = make_positive_definite(jnp.zeros((2, 2)))
    assert np.all(np.isfinite(pd.inverse)) and float(jnp.min(jnp.linalg.eigvalsh(pd.matrix))) > 0


def _rotated(eigenvalues: np.ndarray, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``(q, q diag(eigenvalues) qᵀ)`` in float64 with a random orthogonal ``q`` (numpy, not the code under test)."""
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(len(eigenvalues), len(eigenvalues))))
    return q, (q * eigenvalues) @ q.T


def test_a_positive_semi_definite_spectrum_spanning_six_decades_is_kept_whole():
    """The absolute floor (1e-8) leaves every eigenvalue of 1e-6..1 as it is (in float64, where the arithmetic
    resolves them); the relative floor it replaced (1e-3 · λ_max) would have raised the two below 1e-3. No eigenvalue
    sits on that floor (an eigenvalue of 1e-3 met it to 3e-17, and rounding, not the code, decided its count)."""
    eigenvalues = np.logspace(-6, 0, 4)  # 1e-6, 1e-4, 1e-2, 1
    q, matrix = _rotated(eigenvalues)
    with jax.enable_x64(True):
        pd = make_positive_definite(jnp.asarray(matrix))
        kept = np.linalg.eigvalsh(np.asarray(pd.matrix))
        assert int(pd.num_floored) == 0
        np.testing.assert_allclose(kept, eigenvalues, rtol=1e-8)
        np.testing.assert_allclose(np.asarray(pd.matrix), matrix, rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.asarray(pd.inverse), np.linalg.inv(matrix), rtol=1e-8, atol=1e-8)
        assert int(make_positive_definite(jnp.asarray(matrix), relative_floor=1e-3).num_floored) == 2


def test_negative_eigenvalues_are_raised_to_the_floor_and_the_inverse_is_the_floored_matrix_inverse():
    eigenvalues = np.array([2.0, 0.5, -0.1, -1e-3])
    q, matrix = _rotated(eigenvalues)
    floored = (q * np.maximum(eigenvalues, 1e-8)) @ q.T  # the floored matrix built by hand
    with jax.enable_x64(True):
        pd = make_positive_definite(jnp.asarray(matrix), floor=1e-8)
        assert int(pd.num_floored) == 2
        np.testing.assert_allclose(np.linalg.eigvalsh(np.asarray(pd.matrix)), [1e-8, 1e-8, 0.5, 2.0], rtol=1e-6, atol=0)
        np.testing.assert_allclose(np.asarray(pd.matrix), floored, rtol=0, atol=1e-14)
        reference = np.linalg.inv(floored)  # entries up to 1e8
        np.testing.assert_allclose(np.asarray(pd.inverse), reference, rtol=1e-6, atol=1e-6 * np.abs(reference).max())
        # A larger floor is the floor: the two negative eigenvalues go to it, the positive ones stay.
        raised = make_positive_definite(jnp.asarray(matrix), floor=0.01)
        np.testing.assert_allclose(np.linalg.eigvalsh(np.asarray(raised.matrix)), [0.01, 0.01, 0.5, 2.0], rtol=1e-9)


def test_in_float32_eigenvalues_the_arithmetic_cannot_resolve_are_raised_to_its_resolution():
    """A rank-2 Gauss–Newton-like ``2 JᵀJ`` in d = 4 has two zero eigenvalues, which float32's ``eigh`` returns
    as ±rounding: they are raised to ``d · eps · λ_max`` (not the 1e-8 floor, far below float32's resolution at
    λ_max ≈ 50), so the ball's recomputed eigenvalues stay positive."""
    jac = np.random.default_rng(0).normal(size=(2, 4)) * 3.0
    gn = 2.0 * jac.T @ jac
    lam_max = np.linalg.eigvalsh(gn).max()
    pd = make_positive_definite(jnp.asarray(gn, jnp.float32))
    threshold = 4 * np.finfo(np.float32).eps * lam_max
    assert int(pd.num_floored) == 2
    recomputed = np.linalg.eigvalsh(np.asarray(pd.matrix, np.float64))
    np.testing.assert_allclose(np.sort(recomputed)[:2], threshold, rtol=0.05)
    np.testing.assert_allclose(np.sort(recomputed)[2:], np.linalg.eigvalsh(gn)[2:], rtol=1e-5)
    assert float(jnp.min(jnp.linalg.eigvalsh(pd.matrix))) > 0 and np.all(np.isfinite(pd.inverse))


def test_a_non_finite_estimate_counts_every_eigenvalue_as_floored():
    pd = make_positive_definite(jnp.full((3, 3), jnp.nan))
    assert int(pd.num_floored) == 3 and not np.any(np.isfinite(pd.matrix))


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
