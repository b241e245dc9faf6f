"""Phase I: the closed-form step, feasibility of every iterate, convergence on a toy problem, degenerate cases."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from wr2l_jax.adversary import (
    AdversaryConfig,
    Survey,
    WassersteinBall,
    adversary_step,
    ball_metric,
    boundary_candidates,
    box_constrained_target,
    closed_form_target,
    feasible_fraction,
    initial_state,
    phase_one,
    probe_set,
    return_gradient,
    search_direction,
    semi_axis_ends,
    survey_passes,
    survey_rides_the_line_search,
)
from wr2l_jax.coords import Coords
from wr2l_jax.envs import make
from wr2l_jax.estimators import make_positive_definite

H0 = jnp.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]])
EPSILON = 0.05


def ball_for(hessian, center=None, low=-jnp.inf, high=jnp.inf):
    d = hessian.shape[0]
    pd = make_positive_definite(hessian)
    center = jnp.zeros(d) if center is None else center
    return WassersteinBall(center, pd.matrix, pd.inverse, jnp.full(d, low), jnp.full(d, high))


def random_instance(seed, d):
    rng = np.random.default_rng(seed)
    root = rng.normal(size=(d, d))
    return root @ root.T + 0.1 * np.eye(d), rng.normal(size=d), rng.normal(size=d), rng.uniform(0.01, 1.0)


@pytest.mark.parametrize("seed, d", [(0, 2), (1, 3), (2, 5), (3, 8), (4, 4)])
def test_closed_form_target_equals_slsqp_minimiser(seed, d):
    hessian, grad, center, epsilon = random_instance(seed, d)
    constraint = {"type": "ineq", "fun": lambda phi: epsilon - 0.5 * (phi - center) @ hessian @ (phi - center)}
    result = scipy.optimize.minimize(
        lambda phi: grad @ phi, center, method="SLSQP", constraints=[constraint], options={"ftol": 1e-12}
    )
    assert result.success, result.message
    ball = ball_for(jnp.asarray(hessian, jnp.float32), center=jnp.asarray(center, jnp.float32))
    target = closed_form_target(jnp.asarray(grad, jnp.float32), ball, epsilon)
    np.testing.assert_allclose(target, result.x, atol=2e-3 * (1 + np.abs(result.x).max()))


def box_minimiser(hessian, grad, epsilon, low, high):
    """argmin gᵀx over ½ xᵀHx ≤ ε and the box, by scipy's interior-point trust-constr in float64 (the independent
    truth; SLSQP's line search stalls on some of these instances)."""
    hessian, grad = np.asarray(hessian, np.float64), np.asarray(grad, np.float64)
    low = np.array([-np.inf if v is None else v for v in low], np.float64)
    high = np.array([np.inf if v is None else v for v in high], np.float64)
    ellipsoid = scipy.optimize.NonlinearConstraint(
        lambda x: 0.5 * x @ hessian @ x, -np.inf, epsilon, jac=lambda x: hessian @ x, hess=lambda x, v: v[0] * hessian
    )
    start = np.clip(np.zeros(len(grad)), low, high)
    no_curvature = lambda x: np.zeros((len(x), len(x)))  # noqa: E731
    result = scipy.optimize.minimize(
        lambda x: grad @ x,
        start,
        jac=lambda x: grad,
        hess=no_curvature,
        method="trust-constr",
        bounds=scipy.optimize.Bounds(low, high),
        constraints=[ellipsoid],
        options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000},
    )
    assert result.status in (1, 2), result.message
    return result.x


def test_a_parameter_on_its_bound_stays_there_and_the_others_reach_the_surface():
    # Coordinate 0 sits on its lower bound (a zero armature): the linear model wants to lower it further.
    grad = jnp.array([1.0, 1.0, -0.5])
    low, high = jnp.array([0.0, -jnp.inf, -jnp.inf]), jnp.full(3, jnp.inf)
    ball = WassersteinBall(jnp.zeros(3), H0, jnp.linalg.inv(H0), low, high)
    target = box_constrained_target(grad, ball, EPSILON)
    assert float(target[0]) == 0.0
    np.testing.assert_allclose(ball.quadratic_distance(target), EPSILON, rtol=1e-5)
    expected = box_minimiser(np.asarray(H0, np.float64), np.asarray(grad), EPSILON, [0.0, None, None], [None] * 3)
    np.testing.assert_allclose(target, expected, atol=1e-4)
    # The old rule (shrink the whole step by the tightest coordinate) would have stalled at the center.
    assert float(jnp.linalg.norm(target)) > 0.1


@pytest.mark.parametrize("seed", range(8))
def test_box_constrained_target_equals_slsqp_when_bounds_bind(seed):
    d = 2 + seed % 4
    hessian, grad, _, epsilon = random_instance(seed + 10, d)
    reach = np.sqrt(2 * epsilon * np.diag(np.linalg.inv(hessian)))  # each coordinate's extent over the ellipsoid
    rng = np.random.default_rng(seed)
    low, high = -reach * rng.uniform(0.0, 1.2, d), reach * rng.uniform(0.0, 1.2, d)
    expected = box_minimiser(hessian, grad, epsilon, low, high)
    ball = WassersteinBall(
        jnp.zeros(d),
        jnp.asarray(hessian, jnp.float32),
        jnp.asarray(np.linalg.inv(hessian), jnp.float32),
        jnp.asarray(low, jnp.float32),
        jnp.asarray(high, jnp.float32),
    )
    target = np.asarray(jax.jit(box_constrained_target)(jnp.asarray(grad, jnp.float32), ball, epsilon))
    assert np.all(target >= low - 1e-5) and np.all(target <= high + 1e-5)
    assert 0.5 * target @ hessian @ target <= epsilon * (1 + 1e-4)
    np.testing.assert_allclose(grad @ target, grad @ expected, rtol=1e-3, atol=1e-5 * np.abs(grad).sum())


def test_ball_perturbation_maps_the_sphere_onto_the_ellipsoid_and_recovers_the_gradient():
    ball = ball_for(H0)
    metric = ball_metric(ball, EPSILON)
    u = jax.random.normal(jax.random.PRNGKey(0), (5, 3))
    u = u / jnp.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(jax.vmap(lambda v: ball.quadratic_distance(metric @ v))(u), EPSILON, rtol=1e-4)
    slope = jnp.array([1.0, -2.0, 0.5])
    f = lambda x: slope @ x + 3.0  # linear: the antithetic estimate is exact in any metric
    for perturbation in ("isotropic", "ball"):
        config = AdversaryConfig(epsilon=EPSILON, sigma=0.3, grad_samples=64, perturbation=perturbation)
        grad = return_gradient(f, jnp.array([0.01, 0.0, -0.02]), jax.random.PRNGKey(1), ball, config)
        # Exact up to the sample average of u uᵀ, which is not I at 32 pairs: compare through that average.
        assert float(jnp.dot(grad, slope) / (jnp.linalg.norm(grad) * jnp.linalg.norm(slope))) > 0.8, perturbation


def sampled_toy_objective(x, key):
    """A wiggly J with episode noise; common random numbers make it deterministic given the key."""
    noise = 0.01 * jax.random.normal(key, ())
    return jnp.sum(jnp.sin(3.0 * x)) + jnp.array([1.0, -2.0, 0.5]) @ x + noise


@functools.partial(jax.jit, static_argnames=("objective", "num_steps"))
def run_steps(objective, ball, key, config, *, num_steps):
    """``num_steps`` adversary steps from the center; the trajectory of states (leaves ``[num_steps, ...]``)."""

    def step(state, k):
        state = adversary_step(objective, ball, state, k, config)
        return state, state

    _, states = jax.lax.scan(step, initial_state(ball.center, ball), jax.random.split(key, num_steps))
    return states


def test_every_phase_one_iterate_stays_in_the_ball_and_the_box():
    ball = ball_for(H0, low=-0.08, high=0.3)
    config = AdversaryConfig(epsilon=EPSILON, sigma=0.05, grad_samples=16)
    states = run_steps(sampled_toy_objective, ball, jax.random.PRNGKey(0), config, num_steps=12)
    quad = jax.vmap(ball.quadratic_distance)(states.x)
    np.testing.assert_allclose(quad, states.wasserstein, rtol=1e-5)
    assert np.all(np.asarray(quad) <= EPSILON * (1 + 1e-5) + 1e-7), quad
    assert np.all(np.asarray(states.x) >= -0.08 - 1e-6) and np.all(np.asarray(states.x) <= 0.3 + 1e-6)
    assert float(jnp.max(states.step_size)) > 0  # it moved
    # It ends on the boundary of the feasible set (here the box's lower face binds before the ellipsoid does).
    assert float(quad[-1]) > 0.95 * EPSILON or float(jnp.min(states.x[-1])) < -0.08 + 1e-3, states.x[-1]
    assert float(states.objective[-1]) < float(sampled_toy_objective(jnp.zeros(3), jax.random.PRNGKey(9))) - 0.1


def ellipsoid_projection(a, hessian, epsilon):
    """argmin ½‖x − a‖² s.t. ½ xᵀHx ≤ ε, by bisection on the multiplier of x(λ) = (I + λH)⁻¹a (float64)."""
    x_of = lambda lam: np.linalg.solve(np.eye(len(a)) + lam * hessian, a)
    excess = lambda lam: 0.5 * x_of(lam) @ hessian @ x_of(lam) - epsilon
    return x_of(scipy.optimize.brentq(excess, 0.0, 1e6, xtol=1e-14))


def test_phase_one_converges_to_the_known_minimiser_on_the_ellipsoid():
    a = np.array([0.6, -0.4, 0.5])
    expected = ellipsoid_projection(a, np.asarray(H0, np.float64), EPSILON)
    objective = lambda x, key: 0.5 * jnp.sum((x - jnp.asarray(a, jnp.float32)) ** 2)
    config = AdversaryConfig(epsilon=EPSILON, sigma=0.05, grad_samples=256, adversary_iterations=40)
    state = jax.jit(phase_one, static_argnums=0)(objective, ball_for(H0), jnp.zeros(3), jax.random.PRNGKey(1), config)
    assert int(state.iteration) == 40
    np.testing.assert_allclose(state.x, expected, atol=0.01 * np.linalg.norm(expected))
    np.testing.assert_allclose(state.wasserstein, EPSILON, rtol=0.02)


def test_phase_one_vmaps_over_epsilon():
    epsilons = jnp.array([0.0, 0.01, 0.1])
    objective = lambda x, key: jnp.array([1.0, -1.0, 0.5]) @ x

    def solve(epsilon):
        config = AdversaryConfig(epsilon=epsilon, grad_samples=8, adversary_iterations=3)
        return phase_one(objective, ball_for(H0), jnp.zeros(3), jax.random.PRNGKey(2), config)

    states = jax.jit(jax.vmap(solve))(epsilons)
    # A linear J is minimised on the boundary in one full step.
    np.testing.assert_allclose(states.wasserstein, epsilons, rtol=1e-4, atol=1e-7)
    np.testing.assert_array_equal(states.x[0], jnp.zeros(3))


def test_degenerate_cases_are_finite():
    ball = ball_for(H0)
    x = jnp.array([0.05, 0.0, -0.02])
    for grad, epsilon in [(jnp.zeros(3), EPSILON), (jnp.full(3, 1e-30), EPSILON), (jnp.ones(3), 0.0)]:
        target = closed_form_target(grad, ball, epsilon)
        assert np.all(np.isfinite(target)) and np.all(np.isfinite(search_direction(grad, x, ball, epsilon)))
    np.testing.assert_array_equal(closed_form_target(jnp.zeros(3), ball, EPSILON), ball.center)
    np.testing.assert_array_equal(closed_form_target(jnp.ones(3), ball, 0.0), ball.center)
    # A constant J has g = 0: Phase I stops after one iteration without moving.
    constant = lambda x, key: jnp.zeros(())
    state = phase_one(constant, ball, x, jax.random.PRNGKey(0), AdversaryConfig(epsilon=EPSILON, grad_samples=4))
    assert int(state.iteration) == 1 and float(state.step_size) == 0.0
    np.testing.assert_array_equal(state.x, x)
    # Without a measured W nothing is measured: that field is NaN by definition, every other one finite.
    assert np.isnan(state.measured)
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(state.replace(measured=0.0)))
    # ε = 0 pins the adversary at the reference; a nearly singular H0 is floored and stays finite.
    zero_ball = phase_one(sampled_toy_objective, ball, jnp.zeros(3), jax.random.PRNGKey(0), AdversaryConfig(0.0))
    np.testing.assert_array_equal(zero_ball.x, jnp.zeros(3))
    flat = ball_for(jnp.diag(jnp.array([1.0, 1e-12, 0.0])))
    assert np.all(
        np.isfinite(
            phase_one(sampled_toy_objective, flat, jnp.zeros(3), jax.random.PRNGKey(0), AdversaryConfig(EPSILON)).x
        )
    )


def steep_w(x):
    """A W whose quadratic model at 0 is ½‖x‖² (H0 = I) but which grows much faster away from 0."""
    r2 = jnp.sum(x**2)
    return 0.5 * r2 + 50.0 * r2**2


def steep_w_root(epsilon):
    """The radius r with ½r² + 50r⁴ = ε (a quadratic in r²)."""
    return np.sqrt((-0.5 + np.sqrt(0.25 + 200.0 * epsilon)) / 100.0)


def test_feasible_fraction_stops_at_the_measured_boundary():
    epsilon, direction = 0.02, jnp.array([0.3, -0.4, 0.0])  # ‖p‖ = 0.5, beyond the true boundary (r* ≈ 0.136)
    t = float(feasible_fraction(steep_w, jnp.zeros(3), direction, epsilon, max_halvings=12))
    exact = steep_w_root(epsilon) / 0.5
    assert exact - 2.0**-12 <= t <= exact  # the measured-feasible end of the last bracket
    assert float(steep_w(t * direction)) <= epsilon
    # A full step inside the ball is taken whole.
    assert float(feasible_fraction(steep_w, jnp.zeros(3), 0.01 * direction, epsilon, max_halvings=12)) == 1.0
    # A probe that comes back NaN (a simulation that blew up) counts as outside.
    nan_beyond = lambda x: jnp.where(jnp.linalg.norm(x) > 0.1, jnp.nan, 0.0)
    t_nan = float(feasible_fraction(nan_beyond, jnp.zeros(3), direction, epsilon, max_halvings=12))
    assert 0.2 - 2.0**-12 <= t_nan <= 0.2


def test_phase_one_held_to_the_measured_w_ends_on_the_true_boundary():
    """J falls along −g without end; the model ball (H0 = I) reaches r = √(2ε) = 0.2, where the true W is 5ε. With
    the measured W Phase I ends inside the true ball, on its boundary (J pushes it outwards)."""
    epsilon, g = 0.02, jnp.array([1.0, 2.0, -2.0]) / 3.0
    objective = lambda x, key: g @ x
    config = AdversaryConfig(epsilon=epsilon, grad_samples=8, adversary_iterations=4)
    ball = ball_for(jnp.eye(3))
    model = phase_one(objective, ball, jnp.zeros(3), jax.random.PRNGKey(0), config)
    assert float(steep_w(model.x)) > 4 * epsilon  # the premise: the model alone leaves the true ball
    measured = jax.jit(phase_one, static_argnums=(0, 5))(
        objective, ball, jnp.zeros(3), jax.random.PRNGKey(0), config, steep_w
    )
    assert 0.99 * epsilon <= float(steep_w(measured.x)) <= epsilon
    np.testing.assert_allclose(jnp.linalg.norm(measured.x), steep_w_root(epsilon), rtol=3e-3)
    assert float(g @ measured.x) < 0.0


TWO_MINIMA_H0 = jnp.diag(jnp.array([1.0, 4.0]))  # ε = 0.5: semi-axes 1 (along x₁) and 0.5 (along x₂)
DEEP, SHALLOW = jnp.array([-1.0, 0.0]), jnp.array([0.0, 0.5])


def two_minima(x, key):
    """J with a deep minimum (−2) at the long axis's end and a shallow one (−1) at the short axis's end, where the
    gradient at the center points: compactly supported radial bumps, so each minimum's gradient is exactly 0."""
    bump = lambda centre, radius: jnp.maximum(0.0, 1.0 - jnp.sum((x - centre) ** 2) / radius**2) ** 2  # noqa: E731
    return -2.0 * bump(DEEP, 0.3) - 1.0 * bump(SHALLOW, 0.6)


def test_starts_find_the_global_minimum_where_the_papers_phase_one_finds_the_local_one():
    ball = ball_for(TWO_MINIMA_H0)
    run = jax.jit(phase_one, static_argnums=0)
    paper = run(two_minima, ball, jnp.zeros(2), jax.random.PRNGKey(0), AdversaryConfig(0.5, grad_samples=16))
    np.testing.assert_allclose(paper.x, SHALLOW, atol=0.02)
    assert float(paper.objective) == pytest.approx(-1.0, abs=0.01)
    wide = run(two_minima, ball, jnp.zeros(2), jax.random.PRNGKey(0), AdversaryConfig(0.5, grad_samples=16, starts=6))
    np.testing.assert_allclose(wide.x, DEEP, atol=0.02)
    assert float(wide.objective) == pytest.approx(-2.0, abs=0.01)
    assert float(wide.wasserstein) <= 0.5 * (1 + 1e-5)
    # The survey is one pass of the evaluation's width (17 ≥ 1 + 6), the iterations two each.
    assert int(wide.evaluations) == 1 + 2 * int(wide.iteration)
    assert int(paper.evaluations) == 2 * int(paper.iteration)


def test_a_candidate_start_whose_return_is_nan_is_passed_over():
    """A candidate where the simulation diverged (J NaN at the long axis's + end) is not taken as the start."""
    diverging = lambda x, key: jnp.where(x[0] > 0.8, jnp.nan, two_minima(x, key))  # noqa: E731
    config = AdversaryConfig(0.5, grad_samples=16, starts=6)
    wide = jax.jit(phase_one, static_argnums=0)(
        diverging, ball_for(TWO_MINIMA_H0), jnp.zeros(2), jax.random.PRNGKey(0), config
    )
    np.testing.assert_allclose(wide.x, DEEP, atol=0.02)
    assert float(wide.objective) == pytest.approx(-2.0, abs=0.01)


def test_a_start_outside_the_measured_ball_is_held_to_it_along_its_ray():
    ball, epsilon = ball_for(jnp.eye(3)), 0.02
    towards = jnp.array([1.0, 2.0, -2.0]) / 3.0
    objective = lambda x, key: towards @ x  # noqa: E731  the worst start is the surface point along −towards
    config = AdversaryConfig(epsilon=epsilon, grad_samples=8, adversary_iterations=1, starts=8)
    state = jax.jit(phase_one, static_argnums=(0, 5))(
        objective, ball, jnp.zeros(3), jax.random.PRNGKey(3), config, steep_w
    )
    assert float(steep_w(state.x)) <= epsilon
    assert float(steep_w(state.x)) >= 0.98 * epsilon
    assert float(state.measured) == pytest.approx(float(steep_w(state.x)), rel=1e-5)


def test_semi_axis_ends_and_candidates_lie_on_the_surface_and_in_the_box():
    ball = ball_for(H0, low=-0.3, high=0.12)
    ends = semi_axis_ends(ball_for(H0), EPSILON)
    np.testing.assert_allclose(jax.vmap(ball_for(H0).quadratic_distance)(ends), EPSILON, rtol=1e-4)
    lengths = np.linalg.norm(np.asarray(ends), axis=1)
    assert np.all(np.diff(lengths[::2]) <= 1e-6)  # longest semi-axis first
    eigenvalues = np.linalg.eigvalsh(np.asarray(H0))
    np.testing.assert_allclose(lengths[::2], np.sqrt(2 * EPSILON / eigenvalues), rtol=1e-4)
    candidates = boundary_candidates(ball, EPSILON, jax.random.PRNGKey(0), 11)
    assert candidates.shape == (11, 3)
    quad = np.asarray(jax.vmap(ball.quadratic_distance)(candidates))
    inside = np.all((np.asarray(candidates) >= -0.3 - 1e-6) & (np.asarray(candidates) <= 0.12 + 1e-6), axis=1)
    assert np.all(inside) and np.all(quad <= EPSILON * (1 + 1e-5))
    # Each candidate is on the ellipsoid's surface unless the box cut its ray short (then on the box's face).
    on_face = np.any(np.isclose(np.asarray(candidates), -0.3, atol=1e-5) | np.isclose(candidates, 0.12, atol=1e-5), 1)
    assert np.all(on_face | np.isclose(quad, EPSILON, rtol=1e-4))


def test_the_survey_returns_the_objective_at_its_points_and_leaves_the_search_unchanged():
    ball = ball_for(H0)
    probes = probe_set(ball, EPSILON)
    assert probes.shape == (7, 3)
    key = jax.random.PRNGKey(5)
    keys = jnp.stack([jax.random.PRNGKey(9)] * 7)
    modes = jnp.arange(7) == 0

    def moded(x, k, deterministic):
        return sampled_toy_objective(x, k) + jnp.where(deterministic, 100.0, 0.0)

    config = AdversaryConfig(epsilon=EPSILON, grad_samples=4, adversary_iterations=3)
    run = jax.jit(phase_one, static_argnums=0)
    with_survey = run(moded, ball, jnp.zeros(3), key, config, survey=Survey(probes, keys, modes))
    brute = jax.vmap(sampled_toy_objective)(probes, keys) + jnp.where(modes, 100.0, 0.0)
    np.testing.assert_allclose(with_survey.survey, brute, rtol=1e-6)
    assert int(jnp.argmin(with_survey.survey)) == int(jnp.argmin(brute))
    plain = run(sampled_toy_objective, ball, jnp.zeros(3), key, config)
    np.testing.assert_array_equal(with_survey.x, plain.x)
    assert int(with_survey.evaluations) == 1 + int(plain.evaluations)


def test_a_survey_that_fits_rides_the_first_line_search_with_the_same_returns():
    """17 lanes a pass, 5 of them the line search's: the 7 probes ride its first pass (no pass of their own), with
    the returns a brute-force evaluation gives them and the search's path unchanged."""
    ball = ball_for(H0)
    probes = probe_set(ball, EPSILON)
    keys = jax.random.split(jax.random.PRNGKey(9), 7)
    modes = jnp.arange(7) % 3 == 0

    def moded(x, k, deterministic):
        return sampled_toy_objective(x, k) + jnp.where(deterministic, 100.0, 0.0)

    config = AdversaryConfig(epsilon=EPSILON, grad_samples=16, num_step_sizes=4, adversary_iterations=3)
    assert survey_rides_the_line_search(7, config) and survey_passes(7, config) == 0
    assert survey_passes(7, config.replace(starts=2)) == 1  # candidates first: a pass of its own
    assert survey_passes(13, config) == 1  # 13 > 17 - 5 lanes
    run = jax.jit(phase_one, static_argnums=0)
    key = jax.random.PRNGKey(5)
    with_survey = run(moded, ball, jnp.zeros(3), key, config, survey=Survey(probes, keys, modes))
    brute = jax.vmap(sampled_toy_objective)(probes, keys) + jnp.where(modes, 100.0, 0.0)
    np.testing.assert_allclose(with_survey.survey, brute, rtol=1e-6)
    plain = run(sampled_toy_objective, ball, jnp.zeros(3), key, config)
    np.testing.assert_array_equal(with_survey.x, plain.x)
    np.testing.assert_array_equal(with_survey.objective, plain.objective)
    assert int(with_survey.evaluations) == int(plain.evaluations) == 2 * int(plain.iteration)


def test_the_probe_set_is_held_to_the_measured_ball():
    epsilon = 0.02
    probes = probe_set(ball_for(jnp.eye(3)), epsilon, steep_w, max_halvings=12)
    np.testing.assert_array_equal(probes[0], jnp.zeros(3))
    w = np.asarray(jax.vmap(steep_w)(probes[1:]))
    assert np.all(w <= epsilon) and np.all(w >= 0.99 * epsilon)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(probes[1:]), axis=1), steep_w_root(epsilon), rtol=1e-3)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(epsilon=-0.1), "epsilon"),
        (dict(epsilon=0.1, sigma=0.0), "sigma"),
        (dict(epsilon=0.1, grad_samples=7), "even"),
        (dict(epsilon=0.1, backtrack=1.0), "backtrack"),
        (dict(epsilon=0.1, armijo=0.0), "armijo"),
        (dict(epsilon=0.1, grad_tol=-1.0), "grad_tol"),
        (dict(epsilon=0.1, adversary_iterations=0), "adversary_iterations"),
        (dict(epsilon=0.1, num_step_sizes=0), "num_step_sizes"),
        (dict(epsilon=0.1, perturbation="sphere"), "perturbation"),
        (dict(epsilon=0.1, max_halvings=0), "max_halvings"),
        (dict(epsilon=0.1, starts=-1), "starts"),
    ],
)
def test_bad_configs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AdversaryConfig(**kwargs)


def test_x0_of_the_wrong_dimension_raises():
    with pytest.raises(ValueError, match="dimension"):
        phase_one(sampled_toy_objective, ball_for(H0), jnp.zeros(2), jax.random.PRNGKey(0), AdversaryConfig(0.1))


def test_coords_map_physical_and_normalised_parameters_and_bound_the_ball():
    params = make("cartpole").parameters("2d")
    coords = Coords.from_parameterization(params)
    phi = jnp.array([1.5, 0.8])
    np.testing.assert_allclose(coords.to_normalised(phi), [0.5, -0.2], rtol=1e-6)
    np.testing.assert_allclose(coords.to_physical(coords.to_normalised(phi)), phi, rtol=1e-6)
    np.testing.assert_allclose(
        coords.to_physical(coords.clip(jnp.array([-5.0, 50.0]))), params.low * [1, 0] + [0, 20], rtol=1e-6
    )
    ball = WassersteinBall.from_coords(make_positive_definite(jnp.eye(2)), coords)
    np.testing.assert_allclose(ball.low, coords.to_normalised(jnp.asarray(params.low, jnp.float32)))
    with pytest.raises(ValueError, match="positive"):
        Coords.from_parameterization(params, scale=[1.0, 0.0])
