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

A linearisation finds the minimum of the basin it starts in. Wide before deep: with ``AdversaryConfig.starts = K``
the current point competes with K points on the ball's surface (its semi-axis ends, then random directions) in one
batched evaluation before the first iteration, and the worst starts the iterations (K = 0 is the paper's Phase I).
A :class:`Survey` of further points (a fixed probe set, the policy's return at φ0) rides in that batch, or, without
starts, in the lanes the first line search leaves free where it fits (:func:`survey_rides_the_line_search`).

:func:`phase_one` is one ``lax.while_loop`` over passes: each pass is a batched J evaluation of
:func:`evaluation_width` points or one W probe of a bisection, so a program holds one copy of J's rollout and one
of W's bucket simulation. Call it (or :func:`adversary_step`) inside ``jit`` with ``J(x, key) -> []`` closed over
the current policy (see :func:`wr2l_jax.episodes.return_objective`). The trainer calls :func:`phase_one_passes`
with its own :data:`Simulate` (:func:`wr2l_jax.train.passes.phase_one_simulator`), which runs both kinds of
pass through one loop of one batched step: one copy of the simulator in all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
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
      grad_samples: J evaluations per gradient estimate (even when antithetic).
      adversary_iterations: iteration cap of the inner loop (it stops sooner once ‖g‖ ≤ grad_tol).
      num_step_sizes: how many candidate steps the line search tries (all in one batched evaluation).
      antithetic: antithetic pairs in the gradient estimate.
      perturbation: ``"isotropic"``: the gradient's samples are ``x + σu``, ``u ~ N(0, I)`` in normalised units;
        ``"ball"``: ``x + σ·√(2ε)·H0^{-1/2}·u``, σ then in units of the ball's own semi-axes (a sample at σ = 1 is
        as far as the ball reaches in its direction), so short and long axes are probed alike.
      max_halvings: bisection rounds of :func:`feasible_fraction` when the measured W constrains the step (the
        fraction is then known to within 2^-max_halvings).
      starts: K ≥ 0 candidate starts on the ball's surface evaluated beside the current point before the first
        iteration, the worst starting it (:func:`phase_one`); 0 is the paper's Phase I.
    """

    epsilon: float
    sigma: float = 0.05
    grad_tol: float = 1e-6
    armijo: float = 1e-4
    backtrack: float = 0.5
    grad_samples: int = struct.field(pytree_node=False, default=32)
    adversary_iterations: int = struct.field(pytree_node=False, default=10)
    num_step_sizes: int = struct.field(pytree_node=False, default=6)
    antithetic: bool = struct.field(pytree_node=False, default=True)
    perturbation: str = struct.field(pytree_node=False, default="isotropic")
    max_halvings: int = struct.field(pytree_node=False, default=10)
    starts: int = struct.field(pytree_node=False, default=0)

    def __post_init__(self):
        check_sample_config(sigma=self.sigma, num_samples=self.grad_samples, antithetic=self.antithetic)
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
        for name in ("adversary_iterations", "num_step_sizes", "max_halvings"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if int(self.starts) < 0:
            raise ValueError(f"starts must be >= 0, got {self.starts}")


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
      survey: ``[n]`` J at the points of :func:`phase_one`'s ``survey`` (empty without one).
      evaluations: ``[]`` int32 batched J evaluations done (each of :func:`evaluation_width` points).
      lane_steps: ``[]`` int32 steps each lane of those evaluations was stepped, summed over them, as their
        simulator reports them (:attr:`PassResult.steps`: the trainer's passes stop once every episode of a pass
        has ended; :func:`phase_one`'s closures report none, 0).
      first_lane_steps: ``[]`` int32 of those, the pass's that carried the survey's first point (its first pass, or
        the first line search's where the survey rides it), where :func:`phase_one`'s caller may play a metric of
        its own as lanes: the trainer's return at φ0).
    """

    x: jax.Array
    objective: jax.Array
    grad_norm: jax.Array
    step_size: jax.Array
    wasserstein: jax.Array
    measured: jax.Array
    iteration: jax.Array
    survey: jax.Array
    evaluations: jax.Array
    lane_steps: jax.Array
    first_lane_steps: jax.Array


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


def ball_metric(ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d, d]`` L = √(2ε)·H0^{-1/2}: maps the unit sphere onto the ellipsoid's surface (ε floored at 1e-12 so L
    stays invertible; at ε = 0 the target is the center anyway)."""
    eigenvalues, vectors = jnp.linalg.eigh(ball.hessian)
    return jnp.sqrt(2.0 * jnp.maximum(epsilon, 1e-12)) * (vectors / jnp.sqrt(eigenvalues)) @ vectors.T


class _GradientSamples(NamedTuple):
    """Where Proposition 1 evaluates J around ``x`` and how to read the values back (``to_gradient``)."""

    points: jax.Array  # [grad_samples + 1, d]: the perturbed points, then x
    to_gradient: Callable[[jax.Array], jax.Array]  # values [grad_samples + 1] -> ∇J [d]


def _gradient_samples(x: jax.Array, key: jax.Array, ball: WassersteinBall, config: AdversaryConfig) -> _GradientSamples:
    """Proposition 1's points around ``x``; with ``perturbation="ball"`` they are those of ``y ↦ J(x + Ly)`` at
    ``y = 0`` and the gradient is mapped back, ``∇_x = L^{-1} ∇_y`` (``L`` symmetric)."""
    sample = dict(sigma=config.sigma, num_samples=config.grad_samples, antithetic=config.antithetic)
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


def evaluation_width(grad_samples: int, num_step_sizes: int) -> int:
    """Points of every batched J evaluation of Phase I: the gradient's samples and x, or x and the line search's
    candidates, whichever is more (the other pass is padded with x; a survey is cut into passes of this width)."""
    return max(grad_samples, num_step_sizes) + 1


def survey_passes(survey_size: int, config) -> int:
    """Batched evaluations of their own the survey takes before the first iteration: its ``survey_size`` points, and
    with ``config.starts`` the current x and the candidate starts, :func:`evaluation_width` points a pass. None
    where nothing has to come first (no starts) and the survey fits the lanes the first line search leaves free
    (:func:`survey_rides_the_line_search`). ``config``: an :class:`AdversaryConfig` or a config with its fields."""
    if survey_rides_the_line_search(survey_size, config):
        return 0
    lanes = survey_size + (config.starts + 1 if config.starts else 0)
    return -(-lanes // evaluation_width(config.grad_samples, config.num_step_sizes))


def survey_rides_the_line_search(survey_size: int, config) -> bool:
    """Whether a survey of ``survey_size`` points (the return at φ0 and the probe set, no starts) is evaluated in
    the first line search's pass, in the lanes its ``num_step_sizes + 1`` points leave free: the policy is fixed
    through Phase I and every point has its own key, so its returns are the same in whichever pass it runs, and a
    pass of its own (a rollout in sequence, the GPU's cost) is saved."""
    free = evaluation_width(config.grad_samples, config.num_step_sizes) - (config.num_step_sizes + 1)
    return 0 < survey_size <= free and not config.starts


def _padded(points: jax.Array, x: jax.Array, width: int) -> jax.Array:
    """``points`` ``[n, d]`` followed by copies of ``x`` up to ``[width, d]``."""
    return jnp.concatenate([points, jnp.broadcast_to(x, (width - points.shape[0], x.shape[0]))])


def _into_box(ball: WassersteinBall, delta: jax.Array) -> jax.Array:
    """``[d]`` the offset ``delta`` from the center shortened along its ray until center + delta is in the box (the
    center is, so the shortened point stays in the ellipsoid too)."""
    room = jnp.where(delta > 0.0, ball.high - ball.center, ball.low - ball.center)
    ratio = jnp.where(delta != 0.0, room / jnp.where(delta != 0.0, delta, 1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio)) * delta


def semi_axis_ends(ball: WassersteinBall, epsilon) -> jax.Array:
    """``[2d, d]`` the ends ``center ± √(2ε/λᵢ)·vᵢ`` of the ellipsoid's principal semi-axes (H0's eigenpairs),
    longest axis first (``+`` then ``−`` end), each pulled along its ray into the box."""
    eigenvalues, vectors = jnp.linalg.eigh(ball.hessian)  # ascending: the longest semi-axis first
    axes = (jnp.sqrt(2.0 * epsilon / eigenvalues) * vectors).T
    ends = jnp.stack([axes, -axes], axis=1).reshape(-1, axes.shape[1])
    return ball.center + jax.vmap(lambda delta: _into_box(ball, delta))(ends)


def boundary_candidates(ball: WassersteinBall, epsilon, key: jax.Array, count: int) -> jax.Array:
    """``[count, d]`` points on the ellipsoid's surface (pulled into the box): its semi-axis ends
    (:func:`semi_axis_ends`, longest first), then uniformly random directions mapped onto the surface."""
    d = ball.center.shape[0]
    ends = semi_axis_ends(ball, epsilon)[: min(count, 2 * d)]
    directions = jax.random.normal(key, (count - ends.shape[0], d), ball.center.dtype)
    directions = directions / jnp.linalg.norm(directions, axis=1, keepdims=True)
    metric = ball_metric(ball, epsilon)
    randoms = jax.vmap(lambda u: ball.center + _into_box(ball, metric @ u))(directions)
    return jnp.concatenate([ends, randoms])


def probe_set(ball: WassersteinBall, epsilon, wasserstein: Constraint | None = None, max_halvings: int = 10):
    """``[2d + 1, d]``: the center and the semi-axis ends (:func:`semi_axis_ends`), each end held to the measured
    ball along its ray when ``wasserstein`` is given (:func:`feasible_fraction`): a fixed set of feasible points
    whose worst return bounds from above what Phase I should find."""
    ends = semi_axis_ends(ball, epsilon)
    if wasserstein is not None:
        t = jax.vmap(lambda end: feasible_fraction(wasserstein, ball.center, end - ball.center, epsilon, max_halvings))(
            ends
        )
        ends = ball.center + t[:, None] * (ends - ball.center)
    return jnp.concatenate([ball.center[None], ends])


class Survey(NamedTuple):
    """Points Phase I evaluates in the batched evaluations its own points go through (one copy of the rollout in a
    program): a fixed probe set, the policy's return at φ0, ... Before the first iteration, with the candidate
    starts; without starts, in the first line search's free lanes where it fits (:func:`survey_passes`).

    Attributes:
      points: ``[n, d]`` normalised parameters.
      keys: ``[n, ...]`` one episode key per point.
      deterministic: ``[n]`` bool, evaluate the policy's mode there (the objective is then called as
        ``J(x, key, deterministic)`` at every point), or None (``J(x, key)``, a sample of the policy everywhere).
    """

    points: jax.Array
    keys: jax.Array
    deterministic: jax.Array | None = None


class Pass(NamedTuple):
    """One simulation of Phase I's loop: J at ``points`` (``measure`` false) or W at ``at`` (``measure`` true).

    Attributes:
      points: ``[width, d]`` normalised parameters (:func:`evaluation_width`).
      keys: ``[width, ...]`` one episode key per point.
      deterministic: ``[width]`` bool, the policy's mode at a point rather than a sample.
      measure: ``[]`` bool.
      at: ``[d]`` where W is measured.
    """

    points: jax.Array
    keys: jax.Array
    deterministic: jax.Array
    measure: jax.Array
    at: jax.Array


class PassResult(NamedTuple):
    """What a :class:`Pass` simulated: ``values`` ``[width]`` J at its points, ``wasserstein`` ``[]`` W at its
    ``at`` (each meaningful only for its kind of pass), ``steps`` ``[]`` int32 the steps its lanes were stepped
    (0 where the simulator does not count them)."""

    values: jax.Array
    wasserstein: jax.Array
    steps: jax.Array


Simulate = Callable[[Pass], PassResult]


_UNCOUNTED = np.zeros((), np.int32)  # the steps of a closure's pass: it does not say


def closure_passes(objective: Objective, wasserstein: Constraint | None, with_modes: bool) -> Simulate:
    """A :data:`Simulate` from ``J(x, key[, deterministic]) -> []`` (vmapped over a pass's points) and ``W(x) -> []``
    (``None``: no pass measures). The two are branches of a ``cond``, each with its own copy of whatever they
    simulate; a caller that wants one copy writes its own (:func:`wr2l_jax.train.passes.phase_one_simulator`)."""

    def evaluate(p: Pass) -> PassResult:
        args = (shard_batch(p.points), p.keys) + ((p.deterministic,) if with_modes else ())
        values = jax.vmap(objective)(*args)
        return PassResult(values, jnp.full((), jnp.nan, values.dtype), _UNCOUNTED)

    if wasserstein is None:
        return evaluate

    def measure(p: Pass) -> PassResult:
        w = wasserstein(p.at).astype(p.points.dtype)
        return PassResult(jnp.full(p.points.shape[:1], jnp.nan, w.dtype), w, _UNCOUNTED)

    return lambda p: jax.lax.cond(p.measure, measure, evaluate, p)


_SURVEY, _GRADIENT, _LINE_SEARCH = 0, 1, 2


class Probe(NamedTuple):
    """A W measurement in progress: the largest ``t ∈ [0, 1]`` with ``W(origin + t·direction) ≤ ε`` within
    ``budget`` probes (the full step first, then bisection keeping the feasible end), and W at the full step."""

    origin: jax.Array  # [d]
    direction: jax.Array  # [d]
    budget: jax.Array  # int32 probes allowed (0: nothing to measure)
    done: jax.Array  # int32 probes taken
    low: jax.Array  # the largest t measured feasible
    high: jax.Array  # the smallest t measured infeasible (1 before any)
    first: jax.Array  # W at the full step (NaN before it)
    after: jax.Array  # int32 the kind of evaluation that asked for it
    shorten: jax.Array  # bool: hold the step (or the start) to the measured ball
    from_center: jax.Array  # bool: along the chosen start's ray from the center


def start_probe(origin, direction, budget, after, shorten, from_center) -> Probe:
    dtype = origin.dtype
    zero, one, nan = jnp.zeros((), dtype), jnp.ones((), dtype), jnp.full((), jnp.nan, dtype)
    return Probe(origin, direction, budget, jnp.zeros((), jnp.int32), zero, one, nan, after, shorten, from_center)


def ray_probe(origin: jax.Array, direction: jax.Array, budget) -> Probe:
    """A bisection from ``origin`` along ``direction`` (``[d]`` each) in at most ``budget`` W measurements, asked
    for by no evaluation of Phase I's own (a probe set's, a ball check's ray)."""
    false = jnp.zeros((), bool)
    return start_probe(origin, direction, jnp.asarray(budget, jnp.int32), jnp.zeros((), jnp.int32), false, false)


def probing(p: Probe) -> jax.Array:
    return (p.done < p.budget) & (p.low < p.high)


def _spending(p: Probe) -> jax.Array:
    """Phase I's own measurements take their whole budget: once resolved (``low == high``) a probe measures a point
    already measured feasible and changes nothing, and every measurement of a kind takes the same number of passes,
    so runs ``vmap``-ped together (seeds, radii) stay in step through the loop's passes."""
    return p.done < p.budget


def probe_fraction(p: Probe) -> jax.Array:
    """``[]`` the t the next probe measures."""
    return jnp.where(p.done == 0, 1.0, 0.5 * (p.low + p.high)).astype(p.origin.dtype)


def probed(p: Probe, w: jax.Array, epsilon) -> Probe:
    """``p`` after W = ``w`` at :func:`probe_fraction`; a NaN W counts as infeasible."""
    t = probe_fraction(p)
    feasible = w <= epsilon
    return p._replace(
        done=p.done + 1,
        low=jnp.where(feasible, t, p.low),
        high=jnp.where(feasible, p.high, t),
        first=jnp.where(p.done == 0, w.astype(p.first.dtype), p.first),
    )


def _probe(wasserstein: Constraint, x: jax.Array, direction: jax.Array, epsilon, max_probes) -> tuple[jax.Array, ...]:
    """``([] t, [] W(x + p))``: the largest ``t ∈ [0, 1]`` found with ``W(x + t·p) ≤ ε`` in at most ``max_probes``
    measurements (traced: 1 measures ``x + p`` alone), and W at the first probe, ``x + p``. The full step is probed
    first; then bisection keeps the feasible end. One ``while_loop``, one bucket simulation per probe."""
    measure = lambda p: probed(p, wasserstein(x + probe_fraction(p) * direction), epsilon)
    done = jax.lax.while_loop(probing, measure, ray_probe(x, direction, max_probes))
    return done.low, done.first


def feasible_fraction(wasserstein: Constraint, x: jax.Array, direction: jax.Array, epsilon, max_halvings: int):
    """``[]`` the largest t ∈ [0, 1] found with ``W(x + t·p) ≤ ε``, ``x`` and ``p`` ``[d]``.

    The full step is probed first (t = 1 when it is feasible: one W evaluation); otherwise ``max_halvings`` rounds
    of bisection keep the feasible end, so the returned t has been measured feasible. ``W(x) ≤ ε`` is assumed
    (t = 0); a probe whose W is NaN counts as infeasible.
    """
    return _probe(wasserstein, x, direction, epsilon, max_halvings + 1)[0]


def measured_rays(
    constraint_of: Callable[[jax.Array], Constraint],
    origin: jax.Array,
    ends: jax.Array,
    epsilon,
    budgets: jax.Array,
    which: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """``([P] t, [P] W)``: per ray ``p`` from ``origin`` ``[d]`` to ``ends[p]`` (``[P, d]``), the largest t found
    with ``W(origin + t·(end − origin)) ≤ ε`` in at most ``budgets[p]`` probes (``[P]`` int; 1 measures the end
    alone, 0 nothing: t = 0, W NaN) and W at the end, under the constraint ``W = constraint_of(which[p])``
    (``which`` ``[P]``, e.g. a flag choosing between two buckets), as :func:`feasible_fraction` measures it.

    One ray at a time (a ``lax.map``): a program holds one copy of the constraints' simulation however many rays and
    constraints it measures, and the memory of one bucket simulation at a time."""

    def ray(args):
        end, budget, chosen = args
        return _probe(constraint_of(chosen), origin, end - origin, epsilon, budget)

    return jax.lax.map(ray, (ends, budgets, which))


class _Search(NamedTuple):
    """The carry of Phase I's loop over passes (every field ``[]`` unless shaped)."""

    state: AdversaryState
    direction: jax.Array  # [d] the step from state.x that the line search tries (shortened to the measured ball)
    slope: jax.Array  # gᵀ direction
    survey: jax.Array  # [max(passes, 1) · width] J at the survey's lanes
    evaluation: jax.Array  # int32 batched evaluations done
    probe: Probe  # the W measurement the next passes take, if any


def _search(
    simulate: Simulate,
    measured: bool,
    ball: WassersteinBall,
    first: AdversaryState,
    iteration_key: Callable[[jax.Array], jax.Array],
    config: AdversaryConfig,
    constrain: bool,
    survey: Survey | None,
    until: jax.Array,
) -> AdversaryState:
    """Phase I from ``first`` as one ``while_loop`` over passes, each one call of ``simulate``: a batched J
    evaluation of :func:`evaluation_width` points (the survey's passes, then per iteration the gradient's samples
    and the line search's candidates), or one W probe of the measurement that follows an evaluation (when
    ``measured``), so a program holds one copy of whatever ``simulate`` simulates. Iterations stop at ``until`` or
    once ‖g‖ ≤ grad_tol; iteration ``j`` draws its perturbations and its episode key (shared by its two
    evaluations) from ``iteration_key(j)``."""
    x0 = first.x
    d, dtype = x0.shape[0], x0.dtype
    width = evaluation_width(config.grad_samples, config.num_step_sizes)
    alphas = config.backtrack ** jnp.arange(config.num_step_sizes, dtype=dtype)
    grad_key0, episode_key0 = jax.random.split(iteration_key(first.iteration))
    if survey is None:
        survey = Survey(jnp.zeros((0, d), dtype), jnp.zeros((0,) + episode_key0.shape, episode_key0.dtype))
    lanes_of_survey = survey.points.shape[0]
    passes = survey_passes(lanes_of_survey, config)
    riding = survey_rides_the_line_search(lanes_of_survey, config)  # then the first line search carries the survey
    trials = config.num_step_sizes + 1  # the line search's own points: x and its candidates
    survey_points, survey_keys = survey.points, survey.keys
    survey_modes = jnp.zeros(lanes_of_survey, bool) if survey.deterministic is None else survey.deterministic
    if config.starts:
        candidates = boundary_candidates(ball, config.epsilon, jax.random.fold_in(grad_key0, 1), config.starts)
        survey_points = jnp.concatenate([survey_points, x0[None], candidates])
        repeated = jnp.broadcast_to(episode_key0, (config.starts + 1,) + episode_key0.shape)
        survey_keys = jnp.concatenate([survey_keys, repeated])
    lanes = max(passes, 1) * width  # one pass's worth at least, so the survey's slices exist without a survey
    survey_points = _padded(survey_points, x0, lanes)
    survey_keys = jnp.concatenate(
        [survey_keys, jnp.broadcast_to(episode_key0, (lanes - survey_keys.shape[0],) + episode_key0.shape)]
    )
    survey_modes = jnp.concatenate([survey_modes, jnp.zeros(lanes - survey_modes.shape[0], bool)])

    def after_survey(c: _Search, values: jax.Array) -> _Search:
        found = jax.lax.dynamic_update_slice(c.survey, values, (c.evaluation * width,))
        c = c._replace(survey=found)
        if not config.starts:
            return c
        # The last survey pass starts Phase I at the worst of the current x and the candidates.
        options = jax.lax.dynamic_slice(found, (lanes_of_survey,), (config.starts + 1,))
        # A NaN return (the simulation diverged there) is no start: argmin would take it, and the objective with it.
        best = jnp.argmin(jnp.where(jnp.isnan(options), jnp.inf, options))
        start = survey_points[lanes_of_survey + best]
        last = c.evaluation == passes - 1
        state = c.state.replace(
            x=jnp.where(last, start, c.state.x), objective=jnp.where(last, options[best], c.state.objective)
        )
        return c._replace(state=state, direction=jnp.where(last, start - ball.center, 0.0))

    def after_gradient(c: _Search, values: jax.Array, samples: _GradientSamples) -> _Search:
        grad = samples.to_gradient(values[: config.grad_samples + 1])
        grad_norm = jnp.linalg.norm(grad)
        x = c.state.x
        direction = jnp.where(grad_norm > config.grad_tol, search_direction(grad, x, ball, config.epsilon), 0.0)
        return c._replace(state=c.state.replace(grad_norm=grad_norm), slope=grad @ direction, direction=direction)

    def after_line_search(c: _Search, values: jax.Array) -> _Search:
        current, trial = values[0], values[1:trials]
        if riding:
            carried = c.state.iteration == first.iteration
            found = jnp.where(carried, values[trials : trials + lanes_of_survey], c.survey[:lanes_of_survey])
            c = c._replace(survey=c.survey.at[:lanes_of_survey].set(found))
        accepted = (trial <= current + config.armijo * alphas * c.slope) & (c.slope < 0.0)
        first_accepted, found = jnp.argmax(accepted), jnp.any(accepted)
        alpha = jnp.where(found, alphas[first_accepted], 0.0)
        state = c.state.replace(
            x=c.state.x + alpha * c.direction,
            objective=jnp.where(found, trial[first_accepted], current),
            step_size=alpha,
            iteration=c.state.iteration + 1,
        )
        return c._replace(state=state)

    def start_measuring(c: _Search, kind: jax.Array) -> _Search:
        # After the survey's last pass: hold the chosen start to the measured ball along its ray from the center.
        # After the gradient: shorten the direction to the measured ball. After the line search: W at the new x.
        from_center = (kind == _SURVEY) & (c.evaluation == passes - 1) & bool(config.starts)
        shorten = (kind == _GRADIENT) | from_center
        shorten = shorten & (constrain and measured)
        probes = jnp.where(shorten, config.max_halvings + 1, jnp.where(kind == _LINE_SEARCH, 1, 0))
        probe = start_probe(
            origin=jnp.where(from_center, ball.center, c.state.x),
            direction=jnp.where(kind == _LINE_SEARCH, 0.0, c.direction),
            budget=(probes if measured else jnp.zeros_like(probes)).astype(jnp.int32),
            after=kind.astype(jnp.int32),
            shorten=shorten,
            from_center=from_center,
        )
        return c._replace(probe=probe)

    def finish_measuring(c: _Search) -> _Search:
        p = c.probe
        t = jnp.where(p.shorten, p.low, 1.0)
        state = c.state.replace(x=jnp.where(p.from_center & p.shorten, ball.center + t * c.direction, c.state.x))
        if measured:
            state = state.replace(measured=jnp.where(p.after == _LINE_SEARCH, p.first, state.measured))
        # The slope scales with the direction: Armijo's test is on the shortened step.
        scale = jnp.where(p.after == _GRADIENT, t, 1.0)
        done = p._replace(budget=jnp.zeros_like(p.budget))
        return c._replace(state=state, direction=c.direction * scale, slope=c.slope * scale, probe=done)

    def finish_if_resolved(c: _Search) -> _Search:
        return jax.lax.cond(_spending(c.probe), lambda c: c, finish_measuring, c)

    def after_evaluation(c: _Search, kind, values, samples) -> _Search:
        branches = (after_survey, lambda c, v: after_gradient(c, v, samples), after_line_search)
        c = start_measuring(jax.lax.switch(kind, branches, c, values), kind)
        return finish_if_resolved(c._replace(evaluation=c.evaluation + 1))

    def after_probe(c: _Search, w: jax.Array) -> _Search:
        return finish_if_resolved(c._replace(probe=probed(c.probe, w, config.epsilon)))

    def running(c: _Search) -> jax.Array:
        in_survey = c.evaluation < passes
        mid_iteration = (c.evaluation - passes) % 2 == 1
        more = (c.state.iteration < until) & (c.state.grad_norm > config.grad_tol)
        return _spending(c.probe) | in_survey | (~in_survey & (mid_iteration | more))

    def step(c: _Search) -> _Search:
        k = c.evaluation - passes
        kind = jnp.where(k < 0, _SURVEY, jnp.where(k % 2 == 0, _GRADIENT, _LINE_SEARCH))
        grad_key, episode_key = jax.random.split(iteration_key(c.state.iteration))
        x = c.state.x
        samples = _gradient_samples(x, grad_key, ball, config)
        candidates = jnp.concatenate([x[None], x + alphas[:, None] * c.direction])
        chunk = jnp.maximum(c.evaluation, 0) * width
        points = jnp.where(
            kind == _SURVEY,
            jax.lax.dynamic_slice(survey_points, (chunk, 0), (width, d)),
            jnp.where(kind == _GRADIENT, _padded(samples.points, x, width), _padded(candidates, x, width)),
        )
        keys = jnp.where(
            kind == _SURVEY,
            jax.lax.dynamic_slice_in_dim(survey_keys, chunk, width),
            jnp.broadcast_to(episode_key, (width,) + episode_key.shape),
        )
        modes = (kind == _SURVEY) & jax.lax.dynamic_slice(survey_modes, (chunk,), (width,))
        if riding:  # the first line search's free lanes play the survey's points, with their keys and modes
            lane = jnp.arange(width)
            carries = (kind == _LINE_SEARCH) & (c.state.iteration == first.iteration)
            carried = carries & (lane >= trials) & (lane < trials + lanes_of_survey)
            of = jnp.clip(lane - trials, 0, lanes_of_survey - 1)
            points = jnp.where(carried[:, None], survey_points[of], points)
            keys = jnp.where(carried.reshape((width,) + (1,) * (keys.ndim - 1)), survey_keys[of], keys)
            modes = jnp.where(carried, survey_modes[of], modes)
        measuring = _spending(c.probe)
        at = c.probe.origin + probe_fraction(c.probe) * c.probe.direction
        result = simulate(Pass(points, keys, modes, measuring, at))
        counted = jnp.where(measuring, 0, result.steps).astype(jnp.int32)
        # The return at φ0 is the survey's first lane: the first pass, or the first line search when it rides there.
        very_first = (first.evaluations == 0) & (c.evaluation == (1 if riding else 0)) & ~measuring
        state = c.state.replace(
            lane_steps=c.state.lane_steps + counted,
            first_lane_steps=jnp.where(very_first, counted, c.state.first_lane_steps),
        )
        c = c._replace(state=state)
        return jax.lax.cond(
            measuring,
            lambda c: after_probe(c, result.wasserstein),
            lambda c: after_evaluation(c, kind, result.values, samples),
            c,
        )

    zero = jnp.zeros((), dtype)
    false = jnp.zeros((), bool)
    start = _Search(
        state=first.replace(grad_norm=jnp.full((), jnp.inf, dtype)),
        direction=jnp.zeros_like(x0),
        slope=zero,
        survey=jnp.zeros(lanes, dtype),
        evaluation=jnp.zeros((), jnp.int32),
        probe=start_probe(x0, jnp.zeros_like(x0), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), false, false),
    )
    done = jax.lax.while_loop(running, step, start)
    return done.state.replace(
        wasserstein=ball.quadratic_distance(done.state.x),
        survey=done.survey[:lanes_of_survey],
        evaluations=first.evaluations + done.evaluation,
    )


def _closures(objective: Objective, wasserstein: Constraint | None, survey: Survey | None) -> Simulate:
    return closure_passes(objective, wasserstein, with_modes=survey is not None and survey.deterministic is not None)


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
    Both evaluations go through one batched call of :func:`evaluation_width` points (see :func:`phase_one`).
    """
    simulate = _closures(objective, wasserstein, None)
    measured = wasserstein is not None
    return _search(simulate, measured, ball, state, lambda _: key, config, constrain, None, until=state.iteration + 1)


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
        survey=jnp.zeros((0,), x0.dtype),
        evaluations=jnp.zeros((), jnp.int32),
        lane_steps=jnp.zeros((), jnp.int32),
        first_lane_steps=jnp.zeros((), jnp.int32),
    )


def phase_one(
    objective: Objective,
    ball: WassersteinBall,
    x0: jax.Array,
    key: jax.Array,
    config: AdversaryConfig,
    wasserstein: Constraint | None = None,
    constrain: bool = True,
    survey: Survey | None = None,
) -> AdversaryState:
    """Run Phase I from a feasible ``x0`` ``[d]`` until ``adversary_iterations`` or ‖g‖ ≤ ``grad_tol``; with
    ``wasserstein`` (the measured W) every step also stays where the measured W ≤ ε (unless ``constrain`` is off:
    then W is only measured at each iterate, for the record).

    With ``config.starts = K`` the current ``x0`` competes with K points on the ball's surface
    (:func:`boundary_candidates`), evaluated in one batch before the first iteration; the worst, held to the
    measured ball along its ray from the center, starts the iterations (``K = 0``: the paper's Phase I from
    ``x0``). ``survey`` points are evaluated in the same batch (without starts, in the first line search's pass
    where they fit its free lanes); their returns are ``AdversaryState.survey``.

    One ``lax.while_loop`` over passes (the survey's evaluations, then two per iteration, each followed by the
    W probes it needs); iteration ``j`` uses ``fold_in(key, j)``. Returns the final state; ``state.x`` is the worst
    case found (normalised; ``coords.to_physical`` maps it back). :func:`phase_one_passes` is the same search
    over a caller's own :data:`Simulate`.
    """
    simulate = _closures(objective, wasserstein, survey)
    return phase_one_passes(simulate, ball, x0, key, config, wasserstein is not None, constrain, survey)


def phase_one_passes(
    simulate: Simulate,
    ball: WassersteinBall,
    x0: jax.Array,
    key: jax.Array,
    config: AdversaryConfig,
    measured: bool = True,
    constrain: bool = True,
    survey: Survey | None = None,
) -> AdversaryState:
    """:func:`phase_one` with every J evaluation and W probe a :class:`Pass` of ``simulate`` (``measured``: W is
    measured, and with ``constrain`` it bounds the steps), for a caller that simulates both in one loop (one copy
    of the step in its program: :func:`wr2l_jax.train.passes.phase_one_simulator`)."""
    if x0.shape != ball.center.shape:
        raise ValueError(f"x0 has shape {x0.shape}; the ball has dimension {ball.center.shape}")

    def iteration_key(j):
        return jax.random.fold_in(key, j)

    first = initial_state(x0, ball)
    until = config.adversary_iterations
    return _search(simulate, measured, ball, first, iteration_key, config, constrain, survey, until=until)
