"""A run's ball from its bucket in one loop: H0 (exact Gauss–Newton), the ball, and its probe set held to the
measured W, with one copy of the bucket's simulation in the program.

H0 needs the successors' derivatives in φ at φ0 (forward mode), the probe set needs W at bisection points of the
semi-axes' rays; computed apart they are two simulations of the bucket (the derivative's and the primal's), each
traced, batched and compiled on its own, which was two thirds of a hopper run's init on the CPU. Here every pass of
one ``while_loop`` simulates the same ``[2d]`` lanes of ``jax.jvp`` of the successors: the first pass at φ0 with
the unit tangents (H0's Jacobian, and the reference successors as its primal), each later pass at the rays'
bisection points with zero tangents (W there). The result is :func:`~wr2l_jax.wasserstein.gauss_newton_hessian`,
:func:`~wr2l_jax.estimators.make_positive_definite` and :func:`~wr2l_jax.adversary.probe_set` with the measured W,
to float reordering (``tests/test_initial_ball.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.dtypes import float0

from wr2l_jax.adversary import Probe, WassersteinBall, probe_fraction, probed, probing, ray_probe, semi_axis_ends
from wr2l_jax.coords import Coords
from wr2l_jax.envs.base import Task
from wr2l_jax.envs.params import Parameterization
from wr2l_jax.estimators import PositiveDefinite, make_positive_definite
from wr2l_jax.wasserstein import Bucket, gauss_newton_matrix, lane_successors, mean_squared_distance, tiled_pairs


class InitialBall(NamedTuple):
    """Attributes:
    ball: the ball around φ0 of H0 made positive definite.
    h0: that positive-definite H0 (``num_floored``: how many eigenvalues were raised).
    probes: ``[2d + 1, d]`` the center and the semi-axis ends held to the measured ball along their rays.
    """

    ball: WassersteinBall
    h0: PositiveDefinite
    probes: jax.Array


class _Pass(NamedTuple):
    """The loop's carry."""

    index: jax.Array  # int32 passes done
    reference: jax.Array  # [B, n] the scaled successors at φ0 (from the first pass)
    h0: PositiveDefinite
    rays: Probe  # leaves [2d]: one bisection per semi-axis end


def initial_ball(
    task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket, epsilon, max_halvings: int
) -> InitialBall:
    """H0 of W at φ0 on ``bucket``, its ball and the ball's probe set at radius ``epsilon`` (each semi-axis end
    bisected ``max_halvings`` times against the measured W), in one loop over ``[2d]`` lanes of one simulation."""
    d = coords.reference.shape[0]
    dtype = coords.reference.dtype
    unit_tangents = jnp.concatenate([jnp.eye(d, dtype=dtype), jnp.zeros((d, d), dtype)])  # [2d, d]
    states, actions = tiled_pairs(bucket, 2 * d)
    at = lane_successors(task, parameterization, coords, bucket)

    def simulate(points, tangents, clip):
        """``[2d, d]`` points and tangents -> ``([2d, B, n], [2d, B, n])`` successors and their derivatives."""
        return jax.jvp(lambda x, s: at(x, s, actions, clip), (points, states), (tangents, _zero_tangents(states)))

    def from_jacobian(carry: _Pass, values, derivatives) -> _Pass:
        # Unclipped at φ0: a parameter whose reference sits on its bound gets its one-sided derivative.
        h0 = make_positive_definite(gauss_newton_matrix(jnp.moveaxis(derivatives[:d], 0, -1)))
        ball = WassersteinBall.from_coords(h0, coords)
        ends = semi_axis_ends(ball, epsilon)
        rays = jax.vmap(lambda end: ray_probe(ball.center, end - ball.center, max_halvings + 1))(ends)
        return _Pass(carry.index + 1, values[0], h0, rays)

    def bisected(carry: _Pass, values, derivatives) -> _Pass:
        w = jax.vmap(mean_squared_distance, in_axes=(0, None))(values, carry.reference)
        rays = jax.vmap(lambda ray, w_ray: _advanced(ray, w_ray, epsilon))(carry.rays, w)
        return carry._replace(index=carry.index + 1, rays=rays)

    def one_pass(carry: _Pass) -> _Pass:
        first = carry.index == 0
        along = carry.rays.origin + jax.vmap(probe_fraction)(carry.rays)[:, None] * carry.rays.direction
        points = jnp.where(first, jnp.zeros_like(along), along)
        tangents = jnp.where(first, unit_tangents, jnp.zeros_like(unit_tangents))
        values, derivatives = simulate(points, tangents, jnp.logical_not(first))
        return jax.lax.cond(first, from_jacobian, bisected, carry, values, derivatives)

    def more(carry: _Pass) -> jax.Array:
        return (carry.index == 0) | jnp.any(jax.vmap(probing)(carry.rays))

    zero = jnp.zeros((d,), dtype)
    start = _Pass(
        index=jnp.zeros((), jnp.int32),
        reference=_successors_shaped(task, bucket),
        h0=PositiveDefinite(jnp.eye(d, dtype=dtype), jnp.eye(d, dtype=dtype), jnp.zeros((), jnp.int32)),
        rays=jax.vmap(lambda _: ray_probe(zero, zero, 0))(jnp.arange(2 * d)),
    )
    done = jax.lax.while_loop(more, one_pass, start)
    ends = done.rays.origin + done.rays.low[:, None] * done.rays.direction
    ball = WassersteinBall.from_coords(done.h0, coords)
    return InitialBall(ball=ball, h0=done.h0, probes=jnp.concatenate([ball.center[None], ends]))


def _advanced(ray: Probe, w: jax.Array, epsilon) -> Probe:
    """``ray`` after W = ``w`` at its next point, or as it was once it is resolved or out of measurements."""
    return jax.tree.map(lambda new, old: jnp.where(probing(ray), new, old), probed(ray, w, epsilon), ray)


def _successors_shaped(task: Task, bucket: Bucket) -> jax.Array:
    """``[B, n]`` zeros shaped as the bucket's scaled successors, without simulating a step to learn the shape."""
    one = jax.tree.map(lambda leaf: leaf[0], bucket.states)
    row = jax.eval_shape(lambda: task.state_vector(one) / bucket.state_scale)
    return jnp.zeros((bucket.actions.shape[0], *row.shape), row.dtype)


def _zero_tangents(tree):
    """Zero tangents of ``tree``'s leaves, materialised (float0 for integer leaves)."""
    return jax.tree.map(
        lambda leaf: jnp.zeros_like(leaf) if jnp.issubdtype(leaf.dtype, jnp.inexact) else np.zeros(leaf.shape, float0),
        tree,
    )
