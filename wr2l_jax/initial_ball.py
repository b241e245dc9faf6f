"""A run's bucket and ball in one loop: the (s, a) bucket at φ0, H0 (exact Gauss–Newton), the ball, and its probe
set held to the measured W, with one copy of the MJX step in the program.

The bucket is a sequential rollout of random actions, H0 needs the successors' derivatives in φ at φ0 (forward
mode), the probe set needs W at bisection points of the semi-axes' rays; computed apart they are three simulations
(the rollout's step, the derivative's and the primal's), each traced, batched and compiled on its own: on the CPU,
compiling is most of a hopper run's init. Here every pass of one ``while_loop`` simulates the same ``[2d · B]``
lanes of ``jax.jvp`` of the step: the first ``num_steps`` passes at φ0 with zero tangents step the bucket's
``num_envs`` worlds in their first lanes (the other lanes' steps are discarded: compute, not samples), the next
pass at φ0 with the unit tangents (H0's Jacobian, and the reference successors as its primal), each later pass at
the rays' bisection points with zero tangents (W there). The result is
:func:`~wr2l_jax.wasserstein.collect_bucket` (the same draws from the same key),
:func:`~wr2l_jax.wasserstein.gauss_newton_hessian`, :func:`~wr2l_jax.estimators.make_positive_definite` and
:func:`~wr2l_jax.adversary.probe_set` with the measured W, to float reordering (``tests/test_initial_ball.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.dtypes import float0

from wr2l_jax.adversary import Probe, WassersteinBall, probe_fraction, probed, probing, ray_probe, semi_axis_ends
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization
from wr2l_jax.estimators import PositiveDefinite, make_positive_definite
from wr2l_jax.wasserstein import (
    Bucket,
    bucket_start,
    bucket_step_draws,
    check_state_scale,
    continued_worlds,
    gauss_newton_matrix,
    lane_steps,
    lane_vectors,
    mean_squared_distance,
    scale_of_bucket,
    tiled_pairs,
)


class InitialBall(NamedTuple):
    """Attributes:
    ball: the ball around φ0 of H0 made positive definite.
    h0: that positive-definite H0 (``num_floored``: how many eigenvalues were raised).
    probes: ``[2d + 1, d]`` the center and the semi-axis ends held to the measured ball along their rays.
    bucket: the ``[B]`` pairs H0 and the probes were measured on.
    """

    ball: WassersteinBall
    h0: PositiveDefinite
    probes: jax.Array
    bucket: Bucket


class _Simulated(NamedTuple):
    """One pass's simulation, and the collection step's draws (used while the bucket is collected)."""

    after: EnvState  # [2d · B] the next states
    vectors: jax.Array  # [2d, B, n] their state vectors, unscaled
    derivatives: jax.Array  # [2d, B, n] those's derivatives along the pass's tangents
    actions: jax.Array  # [E, ...] the bucket's worlds' actions
    reset_key: jax.Array  # resets the worlds that end


class _Pass(NamedTuple):
    """The loop's carry."""

    index: jax.Array  # int32 passes done
    worlds: EnvState  # [E] the bucket's worlds before its next step (while the bucket is collected)
    bucket: Bucket  # [B] the pairs recorded so far; its scale once they all are
    reference: jax.Array  # [B, n] the scaled successors at φ0 (from the Jacobian's pass)
    h0: PositiveDefinite
    rays: Probe  # leaves [2d]: one bisection per semi-axis end


def initial_ball(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    key: jax.Array,
    *,
    num_envs: int,
    num_steps: int,
    state_scale,
    epsilon,
    max_halvings: int,
) -> InitialBall:
    """The bucket of ``num_envs · num_steps`` pairs at φ0 that ``collect_bucket(..., key, ...)`` collects (its
    ``state_scale`` rule), H0 of W at φ0 on it, its ball and the ball's probe set at radius ``epsilon`` (each
    semi-axis end bisected ``max_halvings`` times against the measured W), in one loop over ``[2d]`` lanes of one
    simulation."""
    check_state_scale(state_scale)
    d = coords.reference.shape[0]
    dtype = coords.reference.dtype
    lanes, pairs = 2 * d, num_envs * num_steps
    unit_tangents = jnp.concatenate([jnp.eye(d, dtype=dtype), jnp.zeros((d, d), dtype)])  # [2d, d]
    nominal = model_at(parameterization, coords, task.base_model, jnp.zeros((d,), dtype))
    first_worlds, step_keys = bucket_start(task, nominal, key, num_envs, num_steps)
    step = lane_steps(task, parameterization, coords, pairs)

    def simulate(points, states, actions, tangents, clip):
        """``[2d, d]`` points and tangents, ``[2d · B]`` pairs -> the next states, their state vectors and those's
        derivatives."""

        def stepped(x, s):
            after = step(x, s, actions, clip)
            return after, lane_vectors(task, after, lanes)

        (after, vectors), (_, derivatives) = jax.jvp(stepped, (points, states), (tangents, _zero_tangents(states)))
        return after, vectors, derivatives

    def recorded(carry: _Pass, sim: _Simulated) -> _Pass:
        t = carry.index
        at_t = lambda buffer, now: jax.lax.dynamic_update_slice_in_dim(buffer, now, t * num_envs, axis=0)
        states = jax.tree.map(at_t, carry.bucket.states, carry.worlds)
        last = t == num_steps - 1
        scale = jnp.where(last, _scale(task, states, state_scale), carry.bucket.state_scale)
        stepped = jax.tree.map(lambda leaf: leaf[:num_envs], sim.after)
        return carry._replace(
            index=t + 1,
            worlds=continued_worlds(task, nominal, carry.worlds, stepped, sim.reset_key),
            bucket=Bucket(states=states, actions=at_t(carry.bucket.actions, sim.actions), state_scale=scale),
        )

    def from_jacobian(carry: _Pass, sim: _Simulated) -> _Pass:
        scale = carry.bucket.state_scale
        # Unclipped at φ0: a parameter whose reference sits on its bound gets its one-sided derivative.
        h0 = make_positive_definite(gauss_newton_matrix(jnp.moveaxis(sim.derivatives[:d] / scale, 0, -1)))
        ball = WassersteinBall.from_coords(h0, coords)
        ends = semi_axis_ends(ball, epsilon)
        rays = jax.vmap(lambda end: ray_probe(ball.center, end - ball.center, max_halvings + 1))(ends)
        return carry._replace(index=carry.index + 1, reference=sim.vectors[0] / scale, h0=h0, rays=rays)

    def bisected(carry: _Pass, sim: _Simulated) -> _Pass:
        values = sim.vectors / carry.bucket.state_scale
        w = jax.vmap(mean_squared_distance, in_axes=(0, None))(values, carry.reference)
        rays = jax.vmap(lambda ray, w_ray: _advanced(ray, w_ray, epsilon))(carry.rays, w)
        return carry._replace(index=carry.index + 1, rays=rays)

    def one_pass(carry: _Pass) -> _Pass:
        collecting, jacobian = carry.index < num_steps, carry.index == num_steps
        at_phi0 = collecting | jacobian
        along = carry.rays.origin + jax.vmap(probe_fraction)(carry.rays)[:, None] * carry.rays.direction
        points = jnp.where(at_phi0, jnp.zeros_like(along), along)
        tangents = jnp.where(jacobian, unit_tangents, jnp.zeros_like(unit_tangents))
        states, actions = tiled_pairs(carry.bucket, lanes)
        now, reset_key = bucket_step_draws(task, step_keys[jnp.minimum(carry.index, num_steps - 1)], num_envs)
        # While collecting, the bucket's worlds step in the first lanes.
        head = lambda tiled, worlds: jnp.where(collecting, tiled.at[:num_envs].set(worlds), tiled)
        states, actions = jax.tree.map(head, states, carry.worlds), head(actions, now)
        sim = _Simulated(*simulate(points, states, actions, tangents, jnp.logical_not(jacobian)), now, reset_key)
        kind = jnp.where(collecting, 0, jnp.where(jacobian, 1, 2))
        return jax.lax.switch(kind, (recorded, from_jacobian, bisected), carry, sim)

    def more(carry: _Pass) -> jax.Array:
        return (carry.index <= num_steps) | jnp.any(jax.vmap(probing)(carry.rays))

    zero = jnp.zeros((d,), dtype)
    start = _Pass(
        index=jnp.zeros((), jnp.int32),
        worlds=first_worlds,
        bucket=_unfilled_bucket(task, first_worlds, step_keys[0], num_steps),
        reference=_successors_shaped(task, first_worlds, pairs),
        h0=PositiveDefinite(jnp.eye(d, dtype=dtype), jnp.eye(d, dtype=dtype), jnp.zeros((), jnp.int32)),
        rays=jax.vmap(lambda _: ray_probe(zero, zero, 0))(jnp.arange(lanes)),
    )
    done = jax.lax.while_loop(more, one_pass, start)
    ends = done.rays.origin + done.rays.low[:, None] * done.rays.direction
    ball = WassersteinBall.from_coords(done.h0, coords)
    probes = jnp.concatenate([ball.center[None], ends])
    return InitialBall(ball=ball, h0=done.h0, probes=probes, bucket=done.bucket)


def _scale(task: Task, states: EnvState, state_scale) -> jax.Array:
    """``[n]`` the scale of the bucket of ``states`` ``[B]`` by the rule ``state_scale``."""
    return scale_of_bucket(jax.vmap(task.state_vector)(states), state_scale)


def _unfilled_bucket(task: Task, worlds: EnvState, step_key: jax.Array, num_steps: int) -> Bucket:
    """The bucket before its pairs are recorded: the first worlds and actions repeated (valid pairs for the lanes
    the collection's passes do not use), scale 1."""
    actions, _ = bucket_step_draws(task, step_key, worlds.done.shape[0])
    repeat = lambda leaf: jnp.concatenate([leaf] * num_steps)
    states = jax.tree.map(repeat, worlds)
    vector = jax.eval_shape(task.state_vector, jax.tree.map(lambda leaf: leaf[0], worlds))
    return Bucket(states=states, actions=repeat(actions), state_scale=jnp.ones(vector.shape, vector.dtype))


def _advanced(ray: Probe, w: jax.Array, epsilon) -> Probe:
    """``ray`` after W = ``w`` at its next point, or as it was once it is resolved or out of measurements."""
    return jax.tree.map(lambda new, old: jnp.where(probing(ray), new, old), probed(ray, w, epsilon), ray)


def _successors_shaped(task: Task, worlds: EnvState, pairs: int) -> jax.Array:
    """``[B, n]`` zeros shaped as the bucket's scaled successors, without simulating a step to learn the shape."""
    row = jax.eval_shape(task.state_vector, jax.tree.map(lambda leaf: leaf[0], worlds))
    return jnp.zeros((pairs, *row.shape), row.dtype)


def _zero_tangents(tree):
    """Zero tangents of ``tree``'s leaves, materialised (float0 for integer leaves)."""
    return jax.tree.map(
        lambda leaf: jnp.zeros_like(leaf) if jnp.issubdtype(leaf.dtype, jnp.inexact) else np.zeros(leaf.shape, float0),
        tree,
    )
