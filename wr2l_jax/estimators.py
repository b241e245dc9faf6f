"""Zero-order (function-value only) estimates of gradients and Hessians, Propositions 1 and 2 of the paper.

Both estimate derivatives of the Gaussian-smoothed function ``f_σ(x) = E_{u~N(0,I)} f(x + σu)``; for smooth ``f`` and
small σ these approach the derivatives of ``f``. ``f: [d] -> []`` is called as a plain ``f(x)`` and ``vmap``-ped over
the samples, so all perturbations are one batched call; common random numbers (the same episode keys for every
perturbation) are the caller's to arrange by closing ``f`` over one key.

Use them on normalised parameters (:mod:`wr2l_jax.coords`, x = relative change from the reference), so a single σ is
a sensible perturbation size in every dimension.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax.sharding import shard_batch

ScalarFn = Callable[[jax.Array], jax.Array]


class ValueAndGradient(NamedTuple):
    """``value``: ``[]`` estimate of ``f_σ(x)`` (mean over the perturbed evaluations); ``grad``: ``[d]``."""

    value: jax.Array
    grad: jax.Array


class PositiveDefinite(NamedTuple):
    """A symmetric positive-definite matrix ``[d, d]``, its inverse ``[d, d]`` and how many eigenvalues were floored."""

    matrix: jax.Array
    inverse: jax.Array
    num_floored: jax.Array


def concrete_float(value) -> float | None:
    """``value`` as a float when it is known at trace time, else ``None`` (traced values cannot be validated)."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def check_sample_config(*, sigma, num_samples: int, antithetic: bool) -> None:
    """Raise ``ValueError`` for a σ that is not positive or a sample count that is unusable."""
    value = concrete_float(sigma)
    if value is not None and not value > 0.0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    if int(num_samples) < 1 or (antithetic and int(num_samples) % 2):
        raise ValueError(
            f"num_samples must be positive{' and even (antithetic pairs)' if antithetic else ''}, got {num_samples}"
        )


def _directions(key: jax.Array, num_samples: int, d: int, antithetic: bool, dtype) -> jax.Array:
    """``[num_samples, d]`` standard normal directions; antithetic rows come as ``(u, −u)`` halves."""
    if antithetic:
        half = jax.random.normal(key, (num_samples // 2, d), dtype)
        return jnp.concatenate([half, -half])
    return jax.random.normal(key, (num_samples, d), dtype)


def _perturbed_values(
    f: ScalarFn, x: jax.Array, u: jax.Array, sigma, batch_size: int | None = None
) -> tuple[jax.Array, jax.Array]:
    """``f`` at ``x + σu`` ``[n]`` and at ``x`` ``[]``: one vmapped call split over the active mesh, or, with
    ``batch_size``, a sequential ``lax.map`` over vmapped batches of that many points (memory: each point of the
    Wasserstein term simulates a whole bucket of worlds)."""
    points = jnp.concatenate([x + sigma * u, x[None]])
    if batch_size is None or batch_size >= points.shape[0]:
        return _split(jax.vmap(f)(shard_batch(points)))
    n = points.shape[0]
    padded = jnp.concatenate([points, jnp.broadcast_to(x, (-n % batch_size, x.shape[0]))])
    batches = padded.reshape(-1, batch_size, x.shape[0])
    values = jax.lax.map(lambda b: jax.vmap(f)(shard_batch(b)), batches).reshape(-1)[:n]
    return _split(values)


def _split(values: jax.Array) -> tuple[jax.Array, jax.Array]:
    return values[:-1], values[-1]


def gradient_points(
    x: jax.Array, key: jax.Array, *, sigma, num_samples: int, antithetic: bool = True
) -> tuple[jax.Array, jax.Array]:
    """Where Proposition 1's estimate at ``x`` ``[d]`` evaluates ``f``: ``[num_samples + 1, d]`` points (``x + σu``
    for each direction, then ``x`` itself, the baseline) and the ``[num_samples, d]`` directions ``u``. For a caller
    that evaluates the points itself (in a batch shared with other evaluations); see
    :func:`gradient_from_values`."""
    check_sample_config(sigma=sigma, num_samples=num_samples, antithetic=antithetic)
    u = _directions(key, num_samples, x.shape[0], antithetic, x.dtype)
    return jnp.concatenate([x + sigma * u, x[None]]), u


def gradient_from_values(u: jax.Array, values: jax.Array, sigma) -> ValueAndGradient:
    """Proposition 1's estimate from ``f`` at :func:`gradient_points` (``values`` ``[num_samples + 1]``, in order)."""
    values, at_x = _split(values)
    grad = jnp.mean(u * (values - at_x)[:, None], axis=0) / sigma
    return ValueAndGradient(value=jnp.mean(values), grad=grad)


def smoothed_value_and_gradient(
    f: ScalarFn, x: jax.Array, key: jax.Array, *, sigma, num_samples: int, antithetic: bool = True
) -> ValueAndGradient:
    """Proposition 1: ``∇f_σ(x) = (1/σ) E_u[u (f(x + σu) − b)]``, with ``x`` ``[d]`` normalised parameters.

    The baseline ``b = f(x)`` leaves the estimate unbiased (``E[u] = 0`` and ``b`` does not depend on ``u``) while
    removing the ``f(x)·u/σ`` term that dominates the variance of the plain (``antithetic=False``) estimator. With
    ``antithetic`` (the default) the ``num_samples`` evaluations form ``num_samples/2`` pairs ``x ± σu``; within a
    pair the baseline cancels and so does every even-order term of ``f``, so the estimate is unbiased for the true
    gradient of a quadratic and its variance does not grow with the curvature. ``num_samples + 1`` evaluations, in
    one vmapped call split over the active mesh.
    """
    points, u = gradient_points(x, key, sigma=sigma, num_samples=num_samples, antithetic=antithetic)
    return gradient_from_values(u, jax.vmap(f)(shard_batch(points)), sigma)


def smoothed_gradient(
    f: ScalarFn, phi: jax.Array, key: jax.Array, *, sigma, num_samples: int, antithetic: bool = True
) -> jax.Array:
    """``[d]`` Proposition 1 estimate at normalised ``phi`` ``[d]``; see :func:`smoothed_value_and_gradient`."""
    return smoothed_value_and_gradient(f, phi, key, sigma=sigma, num_samples=num_samples, antithetic=antithetic).grad


def smoothed_hessian(
    f: ScalarFn,
    phi0: jax.Array,
    key: jax.Array,
    *,
    sigma,
    num_samples: int,
    antithetic: bool = True,
    batch_size: int | None = None,
) -> jax.Array:
    """``[d, d]`` Proposition 2: ``∇²f_σ(x0) = (1/σ²) E_u[(f(x0 + σu) − b)(u uᵀ − I)]`` at normalised ``phi0`` ``[d]``.

    ``antithetic=False`` is the paper's estimator as written (``b = 0``), ``num_samples`` evaluations. The default
    is its variance-reduced form: antithetic pairs ``x0 ± σu`` (the odd-order terms of ``f``, the gradient among
    them, cancel within a pair) and the baseline ``b = f(x0)`` (unbiased since ``E[u uᵀ − I] = 0``), ``num_samples
    + 1`` evaluations. Both are unbiased for the smoothed Hessian and exact in expectation for quadratics. The result
    is symmetric but, being an estimate, may be indefinite: see :func:`make_positive_definite`. ``batch_size``
    evaluates ``f`` that many points at a time (same result, bounded memory).
    """
    check_sample_config(sigma=sigma, num_samples=num_samples, antithetic=antithetic)
    d = phi0.shape[0]
    u = _directions(key, num_samples, d, antithetic, phi0.dtype)
    values, at_x = _perturbed_values(f, phi0, u, sigma, batch_size)
    weights = values - at_x if antithetic else values
    outer = jnp.einsum("n,ni,nj->ij", weights, u, u) / num_samples
    hessian = (outer - jnp.mean(weights) * jnp.eye(d, dtype=phi0.dtype)) / sigma**2
    # Mirror the upper triangle: averaging H and Hᵀ is not bit-symmetric once XLA fuses and reorders the sums.
    return jnp.triu(hessian) + jnp.triu(hessian, 1).T


def make_positive_definite(hessian: jax.Array, *, floor=1e-8, relative_floor=0.0) -> PositiveDefinite:
    """Raise the eigenvalues of a symmetric ``[d, d]`` H0 that are below a floor, so it can be inverted.

    Every eigenvalue below ``threshold = max(floor, relative_floor · |λ|_max, d · eps · |λ|_max)`` is raised to
    ``threshold``, keeping the eigenvectors; every eigenvalue at or above it is kept as it is.

    - ``floor`` is absolute, in the units of H0 in normalised coordinates: W per (relative change of φ)², W in the
      bucket's (scaled) state units. ``½ · 1e-8 · x²`` is W at ``x`` along a floored direction, so the default
      1e-8 leaves such a direction constrained only by the box (``√(2ε / 1e-8)`` is 1,400 relative units at ε = 0.01).
      The exact (Gauss–Newton) H0 is positive semi-definite and keeps its spectrum: on walker2d's ``high`` set
      its eigenvalues span 0.0012–58, where the earlier relative floor ``1e-3 · λ_max`` raised 8 of 20 and made
      the weakest axis 6.9× shorter than the exact ball.
    - Negative eigenvalues (a zero-order estimate is indefinite: Proposition 2 with few samples) are raised to
      ``threshold`` too: that direction is then weakly constrained, bounded by the box.
    - ``d · eps · |λ|_max`` (``eps`` of H0's dtype: 2.4e-6 relative for d = 20 in float32) is the guard the
      arithmetic needs: eigenvalues below it are zero to ``eigh`` (numpy's ``matrix_rank`` tolerance), a PSD
      matrix's rounding can make them slightly negative, and the ball recomputes the floored matrix's
      eigenvalues (:func:`wr2l_jax.adversary.ball_metric`), which must stay positive.
    - ``relative_floor`` (off by default) restores a condition-number bound ``1 / relative_floor`` for a noisy
      zero-order estimate whose small positive eigenvalues are noise too (the ellipsoid's longest axis is then at
      most ``relative_floor^{-1/2}`` times its shortest).

    ``num_floored`` counts the eigenvalues raised; a non-finite H0 has non-finite eigenvalues, gives a non-finite
    matrix and counts all ``d`` as floored.
    """
    eigenvalues, vectors = jnp.linalg.eigh(0.5 * (hessian + hessian.T))
    scale = jnp.max(jnp.abs(eigenvalues))
    resolution = eigenvalues.shape[0] * jnp.finfo(eigenvalues.dtype).eps
    threshold = jnp.maximum(floor, jnp.maximum(relative_floor, resolution) * scale)
    raised = jnp.maximum(eigenvalues, threshold)
    return PositiveDefinite(
        matrix=(vectors * raised) @ vectors.T,
        inverse=(vectors / raised) @ vectors.T,
        num_floored=jnp.sum(~(eigenvalues >= threshold)),
    )
