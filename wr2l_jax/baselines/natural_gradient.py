"""TRPO's numerics on flat parameter vectors ``[n]``: the KL between policy distributions, its Fisher-vector product
(forward-over-reverse autodiff, never a dense Fisher), conjugate gradients, and the backtracking line search
(Schulman et al. 2015, Appendix C)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax.ppo.distributions import Categorical, DiagGaussian


def kl_divergence(p: DiagGaussian | Categorical, q: DiagGaussian | Categorical) -> jax.Array:
    """``[...]`` ``KL(p ‖ q)`` of two distributions of the same kind, summed over action dimensions."""
    if isinstance(p, DiagGaussian):
        log_ratio = q.log_std - p.log_std
        mean_term = (jnp.exp(2.0 * p.log_std) + (p.mean - q.mean) ** 2) / (2.0 * jnp.exp(2.0 * q.log_std))
        return jnp.sum(jnp.broadcast_to(log_ratio + mean_term - 0.5, p.mean.shape), axis=-1)
    log_p, log_q = jax.nn.log_softmax(p.logits), jax.nn.log_softmax(q.logits)
    return jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=-1)


def fisher_vector_product(kl: Callable[[jax.Array], jax.Array], theta: jax.Array, v: jax.Array) -> jax.Array:
    """``[n]`` ``∇²KL(θ) · v``: at the old parameters, where the KL and its gradient vanish, its Hessian is the
    Fisher information of the policy. ``kl(θ) -> []`` is the mean ``KL(π_old ‖ π_θ)``."""
    return jax.jvp(jax.grad(kl), (theta,), (v,))[1]


def conjugate_gradient(
    matvec: Callable[[jax.Array], jax.Array], b: jax.Array, iterations: int, tol: float = 1e-10
) -> jax.Array:
    """``[n]`` ``x ≈ A⁻¹ b`` by ``iterations`` conjugate-gradient steps from ``x = 0``, for a symmetric positive
    definite ``A`` given as ``matvec(v) = A v``. Steps stop changing ``x`` once ``‖r‖² ≤ tol``."""

    def step(_, carry):
        x, r, p, rr = carry
        ap = matvec(p)
        live = rr > tol
        alpha = jnp.where(live, rr / jnp.where(live, p @ ap, 1.0), 0.0)
        x, r = x + alpha * p, r - alpha * ap
        rr_next = r @ r
        p = jnp.where(live, r + (rr_next / jnp.where(live, rr, 1.0)) * p, p)
        return x, r, p, jnp.where(live, rr_next, rr)

    return jax.lax.fori_loop(0, iterations, step, (jnp.zeros_like(b), b, b, b @ b))[0]


class LineSearch(NamedTuple):
    """The outcome of :func:`backtracking_line_search` (``[]`` each).

    Attributes:
      theta: ``[n]`` the accepted parameters (the old ones when no candidate was accepted).
      accepted: bool, whether a candidate was.
      fraction: ``β^j`` of the accepted candidate, 0 when none.
      objective: the surrogate at ``theta``.
      improvement: ``objective`` minus the surrogate at the old parameters (> 0 when accepted, else 0).
      kl: the mean KL from the old policy to ``theta``'s.
    """

    theta: jax.Array
    accepted: jax.Array
    fraction: jax.Array
    objective: jax.Array
    improvement: jax.Array
    kl: jax.Array


def backtracking_line_search(
    objective: Callable[[jax.Array], jax.Array],
    kl: Callable[[jax.Array], jax.Array],
    theta: jax.Array,
    step: jax.Array,
    max_kl: jax.Array,
    ratio: jax.Array,
    num_steps: int,
) -> LineSearch:
    """The first of ``θ + β^j · step`` (``j = 0 .. num_steps − 1``) whose mean KL is ``≤ max_kl`` and whose
    surrogate beats ``objective(θ)``; ``θ`` itself when none does. All candidates are evaluated in one batch."""
    fractions = ratio ** jnp.arange(num_steps, dtype=step.dtype)
    candidates = theta + fractions[:, None] * step
    objectives, kls = jax.vmap(lambda c: (objective(c), kl(c)))(candidates)
    base = objective(theta)
    ok = (kls <= max_kl) & (objectives > base)
    first, accepted = jnp.argmax(ok), jnp.any(ok)
    chosen = jnp.where(accepted, objectives[first], base)
    return LineSearch(
        theta=jnp.where(accepted, candidates[first], theta),
        accepted=accepted,
        fraction=jnp.where(accepted, fractions[first], 0.0),
        objective=chosen,
        improvement=chosen - base,
        kl=jnp.where(accepted, kls[first], 0.0),
    )
