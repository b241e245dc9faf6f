"""Phase I of WR²L: with the policy fixed, move the dynamics towards the worst case inside the Wasserstein ball.

Each iteration linearises the sampled return J around the current x, takes the closed-form minimiser of the linear
model over the ellipsoid ``½ (x − x0)ᵀ H0 (x − x0) ≤ ε`` (paper, Eq. 6 and its appendix derivation),

    target = x0 − sqrt(2ε / gᵀH0⁻¹g) · H0⁻¹g,      p = target − x,      x ← x + α p,

and picks α by backtracking on the sampled objective with the Armijo condition. Where the physical bounds cut the
ellipsoid, the target is the minimiser over ellipsoid ∩ box instead (:func:`box_constrained_target`: an active-set
loop that fixes the coordinates that hit a bound and solves the ellipsoid step over the free ones). Because x and the
target both lie in the (convex) feasible set, every iterate does too. Everything is in normalised coordinates
(:mod:`wr2l_jax.coords`): x0 = 0 is the reference simulator, and σ, ε, H0 and the gradients are all per relative
change of φ.

The quadratic model is exact only near x0: W (a mean of squared successor differences) can grow far faster than
½xᵀH0x away from it (a short pole's dynamics scale like 1/length). Given the measured W (``wasserstein``), each
step is also held to the true ball: the direction is shortened to the largest fraction t ∈ [0, 1] with
W(x + t·p) ≤ ε (:func:`feasible_fraction`, bisection on one bucket simulation per probe) before the line search.

The trainer calls :func:`phase_one` (a ``lax.while_loop``) or :func:`adversary_step` inside ``jit``, with
``J(x, key) -> []`` closed over the current policy (see :func:`wr2l_jax.episodes.return_objective`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.coords import Coords
from wr2l_jax.estimators import (
    PositiveDefinite,
    check_sample_config,
    concrete_float,
    gradient_from_values,
    gradient_points,
)
from wr2l_jax.sharding import shard_batch

Objective = Callable[[jax.Array, jax.Array], jax.Array]  # J(x [d], episode key) -> [] mean return
Constraint = Callable[[jax.Array], jax.Array]  # W(x [d]) -> [] the measured Wasserstein distance to x0
PERTURBATIONS = ("isotropic", "ball")


@struct.dataclass
class AdversaryConfig:
    """Phase I settings. Float fields are traced (a sweep over ε is a ``vmap``); int/bool fields set shapes.

    Attributes:
      epsilon: radius ε ≥ 0 of the Wasserstein ball, in the W units of the normalised coordinates.
      sigma: perturbation size σ > 0 of the zero-order gradient (relative change of φ).
      grad_tol: stop once ‖g‖ ≤ grad_tol (a step is not taken from such a point).
      armijo: sufficient-decrease constant c1 ∈ (0, 1): accept α when J(x + αp) ≤ J(x) + c1 α gᵀp.
      backtrack: step-size ratio β ∈ (0, 1): candidate steps are 1, β, β², ...
      num_samples: J evaluations per gradient estimate (even when antithetic).
      max_iterations: iteration cap of the inner loop.
      num_step_sizes: how many candidate steps the line search tries (all in one batched evaluation).
      antithetic: antithetic pairs in the gradient estimate.
      perturbation: ``"isotropic"``: the gradient's samples are ``x + σu``, ``u ~ N(0, I)`` in normalised units;
        ``"ball"``: ``x + σ·√(2ε)·H0^{-1/2}·u``, σ then in units of the ball's own semi-axes (a sample at σ = 1 is
        as far as the ball reaches in its direction), so short and long axes are probed alike.
      max_halvings: bisection rounds of :func:`feasible_fraction` when the measured W constrains the step (the
        fraction is then known to within 2^-max_halvings).
    """

    epsilon: float
    sigma: float = 0.05
    grad_tol: float = 1e-6
    armijo: float = 1e-4
    backtrack: float = 0.5
    num_samples: int = struct.field(pytree_node=False, default=32)
    max_iterations: int = struct.field(pytree_node=False, default=10)
    num_step_sizes: int = struct.field(pytree_node=False, default=6)
    antithetic: bool = struct.field(pytree_node=False, default=True)
    perturbation: str = struct.field(pytree_node=False, default="isotropic")
    max_halvings: int = struct.field(pytree_node=False, default=10)

    def __post_init__(self):
        check_sample_config(sigma=self.sigma, num_samples=self.num_samples, antithetic=self.antithetic)
        if self.perturbation not in PERTURBATIONS:
            raise ValueError(f"perturbation = {self.perturbation!r}; allowed: {', '.join(PERTURBATIONS)}")
        checks = {
            "epsilon": (self.epsilon, lambda v: v >= 0.0, ">= 0"),
            "grad_tol": (self.grad_tol, lambda v: v >= 0.0, ">= 0"),
            "armijo": (self.armijo, lambda v: 0.0 < v < 1.0, "in (0, 1)"),
            "backtrack": (self.backtrack, lambda v: 0.0 < v < 1.0, "in (0, 1)"),
        }
        for name, (value, ok, rule) in checks.items():
            v = concrete_float(value)
            if v is not None and not ok(v):
                raise ValueError(f"{name} must be {rule}, got {value}")
        for name in ("max_iterations", "num_step_sizes", "max_halvings"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@struct.dataclass
class WassersteinBall:
    """The feasible set: ``½ (x − center)ᵀ H0 (x − center) ≤ ε`` within the box ``[low, high]``, normalised units.

    Attributes:
      center: ``[d]`` the reference x0 (0 in normalised coordinates); must lie inside the box.
      hessian: ``[d, d]`` positive-definite H0 (see :func:`wr2l_jax.estimators.make_positive_definite`).
      hessian_inv: ``[d, d]`` its inverse.
      low, high: ``[d]`` the physical bounds in normalised coordinates (may be ±inf).
    """

    center: jax.Array
    hessian: jax.Array
    hessian_inv: jax.Array
    low: jax.Array
    high: jax.Array

    @classmethod
    def from_coords(cls, h0: PositiveDefinite, coords: Coords) -> WassersteinBall:
        """The ball around the reference (x0 = 0) bounded by the coordinates' physical limits."""
        return cls(
            center=jnp.zeros_like(coords.reference),
            hessian=h0.matrix,
            hessian_inv=h0.inverse,
            low=coords.x_low,
            high=coords.x_high,
        )

    def quadratic_distance(self, x: jax.Array) -> jax.Array:
        """``[]`` the second-order model ½ δᵀH0δ of W at ``x`` ``[d]``, δ = x − center."""
        delta = x - self.center
        return 0.5 * delta @ self.hessian @ delta


@struct.dataclass
class AdversaryState:
    """Phase I iterate.

    Attributes:
      x: ``[d]`` current normalised parameters.
      objective: ``[]`` sampled J at ``x`` (with the last iteration's episode keys).
      grad_norm: ``[]`` ‖g‖ of the last gradient estimate (``inf`` before the first).
      step_size: ``[]`` α of the last step (0: no step satisfied Armijo, or no descent direction).
      wasserstein: ``[]`` ½ δᵀH0δ at ``x``.
      measured: ``[]`` W measured at ``x`` on the bucket (NaN when Phase I was given no measured W).
      iteration: ``[]`` int32 iterations done.
    """

    x: jax.Array
    objective: jax.Array
    grad_norm: jax.Array
    step_size: jax.Array
    wasserstein: jax.Array
    measured: jax.Array
    iteration: jax.Array


def closed_form_target(grad: jax.Array, ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d]`` argmin of ``gᵀx`` over the ellipsoid (box ignored): ``x0 − sqrt(2ε / gᵀH0⁻¹g) H0⁻¹g``.

    ``g`` is normalised first, so a tiny gradient gives the same (well-conditioned) point as a large one in its
    direction; ``g = 0`` (every point optimal) and ``ε = 0`` give the center.
    """
    norm = jnp.linalg.norm(grad)
    unit = grad / jnp.where(norm > 0.0, norm, 1.0)
    direction = ball.hessian_inv @ unit
    curvature = unit @ direction  # ≥ 1/λ_max(H0) > 0 for a unit vector, unless g = 0
    scale = jnp.sqrt(2.0 * epsilon / jnp.where(curvature > 0.0, curvature, 1.0))
    return ball.center - jnp.where(curvature > 0.0, scale, 0.0) * direction


class _ActiveSet(NamedTuple):
    """Coordinates held at a bound (``fixed`` ``[d]`` bool) and the offsets from the center they are held at."""

    fixed: jax.Array
    value: jax.Array


def _solve_free(grad: jax.Array, hessian: jax.Array, epsilon, active: _ActiveSet) -> tuple[jax.Array, jax.Array]:
    """The minimiser of ``gᵀδ`` over ``½ δᵀHδ ≤ ε`` with the fixed coordinates of ``δ`` at their values: ``[d]`` δ
    and ``[]`` the multiplier λ of the ellipsoid (``g_F + λ (Hδ)_F = 0``); ``docs/derivations.md``, "Bounds"."""
    free = (~active.fixed).astype(grad.dtype)
    system = hessian * free[:, None] * free[None, :] + jnp.diag(1.0 - free)
    a = jnp.where(active.fixed, active.value, 0.0)
    coupling = free * (hessian @ a)
    w = jnp.linalg.solve(system, coupling)
    g = free * grad
    norm = jnp.linalg.norm(g)
    unit = g / jnp.where(norm > 0.0, norm, 1.0)
    z = jnp.linalg.solve(system, unit)
    curvature = unit @ z
    budget = jnp.maximum(2.0 * epsilon - (a @ hessian @ a - coupling @ w), 0.0)
    scale = jnp.where(curvature > 0.0, jnp.sqrt(budget / jnp.where(curvature > 0.0, curvature, 1.0)), 0.0)
    delta = jnp.where(active.fixed, a, -scale * z - w)
    return delta, jnp.where(scale > 0.0, norm / jnp.where(scale > 0.0, scale, 1.0), 0.0)


def box_constrained_target(grad: jax.Array, ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d]`` argmin of ``gᵀx`` over the ellipsoid ∩ the box ``[low, high]``.

    Without binding bounds this is :func:`closed_form_target`. Otherwise a primal active-set loop (at most ``3d``
    rounds inside the jit, one change per round): if the current solution (:func:`_solve_free`) leaves the box,
    the bound that the segment from the center to it crosses first is fixed; else a fixed coordinate whose KKT
    multiplier has the wrong sign (the objective pulls it back inside) is freed; else the set is optimal and stays.
    A coordinate whose reference sits on its bound (a zero armature) therefore stays there while the others still
    reach the ellipsoid's surface. The result is finally clipped to the box and pulled into the ellipsoid (towards
    the center, which keeps it in the box) against rounding.
    """
    low, high = ball.low - ball.center, ball.high - ball.center
    d = grad.shape[0]

    def round_(_, active: _ActiveSet) -> _ActiveSet:
        delta, lam = _solve_free(grad, ball.hessian, epsilon, active)
        bound = jnp.where(delta > high, high, low)
        leaving = ~active.fixed & ((delta < low) | (delta > high))
        # Where the segment 0 → δ crosses each violated bound (the box holds the center, so t ∈ [0, 1)).
        crossing = jnp.where(leaving, bound / jnp.where(leaving, delta, 1.0), jnp.inf)
        first = jnp.argmin(crossing)
        pull = grad + lam * (ball.hessian @ delta)  # ≥ 0 at a held lower bound, ≤ 0 at a held upper one
        at_low = active.value <= low
        wrongness = jnp.where(active.fixed, jnp.where(at_low, -pull, pull), -jnp.inf)
        worst = jnp.argmax(wrongness)
        add = jnp.any(leaving)
        release = ~add & (wrongness[worst] > 0.0)
        fixed = active.fixed.at[first].set(active.fixed[first] | add)
        fixed = fixed.at[worst].set(fixed[worst] & ~release)
        value = jnp.where(add, active.value.at[first].set(bound[first]), active.value)
        return _ActiveSet(fixed=fixed, value=value)

    start = _ActiveSet(fixed=jnp.zeros(d, bool), value=jnp.zeros_like(grad))
    active = jax.lax.fori_loop(0, 3 * d, round_, start)
    delta = jnp.clip(_solve_free(grad, ball.hessian, epsilon, active)[0], low, high)
    quad = 0.5 * delta @ ball.hessian @ delta
    shrink = jnp.where(quad > epsilon, jnp.sqrt(epsilon / jnp.where(quad > 0.0, quad, 1.0)), 1.0)
    return ball.center + shrink * delta


def search_direction(grad: jax.Array, x: jax.Array, ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d]`` p = target − x, the target being the minimiser of the linear model over ellipsoid ∩ box."""
    return box_constrained_target(grad, ball, epsilon) - x


def _probe(wasserstein: Constraint, x: jax.Array, direction: jax.Array, epsilon, max_probes) -> tuple[jax.Array, ...]:
    """``([] t, [] W(x + p))``: the largest ``t ∈ [0, 1]`` found with ``W(x + t·p) ≤ ε`` in at most ``max_probes``
    measurements (traced: 1 measures ``x + p`` alone), and W at the first probe, ``x + p``. The full step is probed
    first; then bisection keeps the feasible end. One ``while_loop``, one bucket simulation per probe."""

    def unresolved(carry):
        i, low, high, _ = carry
        return (i < max_probes) & (low < high)

    def probe(carry):
        i, low, high, first = carry
        t = jnp.where(i == 0, 1.0, 0.5 * (low + high)).astype(x.dtype)
        w = wasserstein(x + t * direction)
        feasible = w <= epsilon
        first = jnp.where(i == 0, w.astype(x.dtype), first)
        return i + 1, jnp.where(feasible, t, low), jnp.where(feasible, high, t), first

    zero, one, nan = jnp.zeros((), x.dtype), jnp.ones((), x.dtype), jnp.full((), jnp.nan, x.dtype)
    _, low, _, first = jax.lax.while_loop(unresolved, probe, (jnp.zeros((), jnp.int32), zero, one, nan))
    return low, first


def feasible_fraction(wasserstein: Constraint, x: jax.Array, direction: jax.Array, epsilon, max_halvings: int):
    """``[]`` the largest t ∈ [0, 1] found with ``W(x + t·p) ≤ ε``, ``x`` and ``p`` ``[d]``.

    The full step is probed first (t = 1 when it is feasible: one W evaluation); otherwise ``max_halvings`` rounds
    of bisection keep the feasible end, so the returned t has been measured feasible. ``W(x) ≤ ε`` is assumed
    (t = 0); a probe whose W is NaN counts as infeasible.
    """
    return _probe(wasserstein, x, direction, epsilon, max_halvings + 1)[0]


def ball_metric(ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d, d]`` L = √(2ε)·H0^{-1/2}: maps the unit sphere onto the ellipsoid's surface (ε floored at 1e-12 so L
    stays invertible; at ε = 0 the target is the center anyway)."""
    eigenvalues, vectors = jnp.linalg.eigh(ball.hessian)
    return jnp.sqrt(2.0 * jnp.maximum(epsilon, 1e-12)) * (vectors / jnp.sqrt(eigenvalues)) @ vectors.T


class _GradientSamples(NamedTuple):
    """Where Proposition 1 evaluates J around ``x`` and how to read the values back (``to_gradient``)."""

    points: jax.Array  # [num_samples + 1, d]: the perturbed points, then x
    to_gradient: Callable[[jax.Array], jax.Array]  # values [num_samples + 1] -> ∇J [d]


def _gradient_samples(x: jax.Array, key: jax.Array, ball: WassersteinBall, config: AdversaryConfig) -> _GradientSamples:
    """Proposition 1's points around ``x``; with ``perturbation="ball"`` they are those of ``y ↦ J(x + Ly)`` at
    ``y = 0`` and the gradient is mapped back, ``∇_x = L^{-1} ∇_y`` (``L`` symmetric)."""
    sample = dict(sigma=config.sigma, num_samples=config.num_samples, antithetic=config.antithetic)
    if config.perturbation == "isotropic":
        points, u = gradient_points(x, key, **sample)
        return _GradientSamples(points, lambda values: gradient_from_values(u, values, config.sigma).grad)
    metric = ball_metric(ball, config.epsilon)
    y, u = gradient_points(jnp.zeros_like(x), key, **sample)
    points = jax.vmap(lambda row: x + metric @ row)(y)
    return _GradientSamples(
        points, lambda values: jnp.linalg.solve(metric, gradient_from_values(u, values, config.sigma).grad)
    )


def return_gradient(f, x: jax.Array, key: jax.Array, ball: WassersteinBall, config: AdversaryConfig) -> jax.Array:
    """``[d]`` Proposition 1's estimate of ∇J at ``x`` for ``f: [d] -> []`` in ``config.perturbation``'s metric, its
    samples in one vmapped call (Phase I's own estimate, outside its batched passes)."""
    samples = _gradient_samples(x, key, ball, config)
    return samples.to_gradient(jax.vmap(f)(shard_batch(samples.points)))


def evaluation_width(num_samples: int, num_step_sizes: int) -> int:
    """Points of every batched J evaluation of Phase I: the gradient's samples and x, or x and the line search's
    candidates, whichever is more (the other pass is padded with x)."""
    return max(num_samples, num_step_sizes) + 1


def _padded(points: jax.Array, x: jax.Array, width: int) -> jax.Array:
    """``points`` ``[n, d]`` followed by copies of ``x`` up to ``[width, d]``."""
    return jnp.concatenate([points, jnp.broadcast_to(x, (width - points.shape[0], x.shape[0]))])


class _Passes(NamedTuple):
    """What the two evaluation passes of one Phase I iteration hand on (every field ``[]`` unless shaped)."""

    grad_norm: jax.Array
    slope: jax.Array  # gᵀp of the (shortened) direction
    direction: jax.Array  # [d]
    x: jax.Array  # [d] the iterate after the line search
    objective: jax.Array  # J at that iterate
    step_size: jax.Array
    measured: jax.Array  # W measured at that iterate (NaN without a measured W)


def adversary_step(
    objective: Objective,
    ball: WassersteinBall,
    state: AdversaryState,
    key: jax.Array,
    config: AdversaryConfig,
    wasserstein: Constraint | None = None,
    constrain: bool = True,
) -> AdversaryState:
    """One Phase I iteration from ``state``: estimate g, take the closed-form direction, shorten it to the measured
    ball when ``wasserstein`` is given and ``constrain`` (:func:`feasible_fraction`), backtrack; with
    ``wasserstein``, W is measured at the new iterate too (``AdversaryState.measured``).

    ``key`` is split into the gradient's perturbation noise and one episode key shared by every evaluation of this
    iteration (common random numbers for the gradient and the line search). No step is taken when ‖g‖ ≤ grad_tol.

    Every J evaluation goes through one batched call of :func:`evaluation_width` points inside a two-pass
    ``lax.scan`` (the gradient's samples, then the line search's candidates), and every W measurement through one
    ``while_loop`` after it, so a compiled program holds one copy of each rollout (XLA inlines every call site).
    """
    grad_key, episode_key = jax.random.split(key)
    width = evaluation_width(config.num_samples, config.num_step_sizes)
    x = state.x
    samples = _gradient_samples(x, grad_key, ball, config)
    alphas = config.backtrack ** jnp.arange(config.num_step_sizes, dtype=x.dtype)

    def after_gradient(carry: _Passes, values: jax.Array) -> _Passes:
        grad = samples.to_gradient(values[: config.num_samples + 1])
        grad_norm = jnp.linalg.norm(grad)
        direction = jnp.where(grad_norm > config.grad_tol, search_direction(grad, x, ball, config.epsilon), 0.0)
        return carry._replace(grad_norm=grad_norm, slope=grad @ direction, direction=direction)

    def after_line_search(carry: _Passes, values: jax.Array) -> _Passes:
        current, trial = values[0], values[1 : config.num_step_sizes + 1]
        slope = carry.slope
        accepted = (trial <= current + config.armijo * alphas * slope) & (slope < 0.0)
        first, found = jnp.argmax(accepted), jnp.any(accepted)
        alpha = jnp.where(found, alphas[first], 0.0)
        return carry._replace(
            x=x + alpha * carry.direction, objective=jnp.where(found, trial[first], current), step_size=alpha
        )

    def measure(carry: _Passes, line_search: jax.Array) -> _Passes:
        # After the gradient: shorten the direction to the measured ball. After the line search: W at the new x.
        if wasserstein is None:
            return carry
        direction = jnp.where(line_search, carry.x - x, carry.direction)
        probes = jnp.where(line_search, 1, config.max_halvings + 1 if constrain else 0)
        t, w = _probe(wasserstein, x, direction, config.epsilon, probes)
        shortened = jnp.where(line_search | (not constrain), 1.0, t)
        # The slope scales with the direction: Armijo's test is on the shortened step.
        return carry._replace(
            direction=carry.direction * shortened,
            slope=carry.slope * shortened,
            measured=jnp.where(line_search, w, carry.measured),
        )

    def evaluation_pass(carry: _Passes, line_search: jax.Array) -> tuple[_Passes, None]:
        candidates = jnp.concatenate([x[None], x + alphas[:, None] * carry.direction])
        points = jnp.where(line_search, _padded(candidates, x, width), _padded(samples.points, x, width))
        values = jax.vmap(lambda p: objective(p, episode_key))(shard_batch(points))
        carry = jax.lax.cond(line_search, after_line_search, after_gradient, carry, values)
        return measure(carry, line_search), None

    zero = jnp.zeros((), x.dtype)
    start = _Passes(zero, zero, jnp.zeros_like(x), x, zero, zero, jnp.full((), jnp.nan, x.dtype))
    done, _ = jax.lax.scan(evaluation_pass, start, jnp.array([False, True]))
    return AdversaryState(
        x=done.x,
        objective=done.objective,
        grad_norm=done.grad_norm,
        step_size=done.step_size,
        wasserstein=ball.quadratic_distance(done.x),
        measured=done.measured,
        iteration=state.iteration + 1,
    )


def initial_state(x0: jax.Array, ball: WassersteinBall) -> AdversaryState:
    """The state before the first iteration at a feasible ``x0`` ``[d]`` (the reference, or last Phase I's result)."""
    zero = jnp.zeros((), x0.dtype)
    return AdversaryState(
        x=x0,
        objective=zero,
        grad_norm=jnp.full((), jnp.inf, x0.dtype),
        step_size=zero,
        wasserstein=ball.quadratic_distance(x0),
        measured=jnp.full((), jnp.nan, x0.dtype),
        iteration=jnp.zeros((), jnp.int32),
    )


def phase_one(
    objective: Objective,
    ball: WassersteinBall,
    x0: jax.Array,
    key: jax.Array,
    config: AdversaryConfig,
    wasserstein: Constraint | None = None,
    constrain: bool = True,
) -> AdversaryState:
    """Run Phase I from a feasible ``x0`` ``[d]`` until ``max_iterations`` or ‖g‖ ≤ ``grad_tol``; with
    ``wasserstein`` (the measured W) every step also stays where the measured W ≤ ε (unless ``constrain`` is off:
    then W is only measured at each iterate, for the record).

    A ``lax.while_loop`` of :func:`adversary_step`; iteration ``j`` uses ``fold_in(key, j)``. Returns the final
    state; ``state.x`` is the worst case found (normalised; ``coords.to_physical`` maps it back).
    """
    if x0.shape != ball.center.shape:
        raise ValueError(f"x0 has shape {x0.shape}; the ball has dimension {ball.center.shape}")

    def running(state):
        return (state.iteration < config.max_iterations) & (state.grad_norm > config.grad_tol)

    def advance(state):
        k = jax.random.fold_in(key, state.iteration)
        return adversary_step(objective, ball, state, k, config, wasserstein, constrain)

    return jax.lax.while_loop(running, advance, initial_state(x0, ball))
