"""A run's ball in one loop: H0 (exact Gauss–Newton), the ball, and its probe set held to the measured W, and where
it pays the (s, a) bucket at φ0 too, with one copy of the MJX step in the program.

The bucket is a sequential rollout of random actions, H0 needs the successors' derivatives in φ at φ0 (forward
mode), the probe set needs W at bisection points of the semi-axes' rays; computed apart they are three simulations
(the rollout's step, the derivative's and the primal's), each traced, batched and compiled on its own: on the CPU,
compiling is most of a hopper run's init. Here every pass of one ``while_loop`` simulates the same ``[2d · B]``
lanes of ``jax.jvp`` of the step: given a :class:`BucketDraw`, the first ``num_steps`` passes at φ0 with zero
tangents step the bucket's ``num_envs`` worlds in their first lanes (the other lanes' steps are discarded: compute,
not samples, which :func:`collects_in_loop` weighs); then one pass at φ0 with the unit tangents (H0's Jacobian, and
the reference successors as its primal), and each later pass at the rays' bisection points with zero tangents (W
there). The result is :func:`~wr2l_jax.wasserstein.collect_bucket` (the same draws from the same key),
:func:`~wr2l_jax.wasserstein.gauss_newton_hessian`, :func:`~wr2l_jax.estimators.make_positive_definite` and
:func:`~wr2l_jax.adversary.probe_set` with the measured W, to float reordering (``tests/test_initial_ball.py``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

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
    bucket_scale,
    bucket_start,
    bucket_step_draws,
    check_state_scale,
    continued_worlds,
    gauss_newton_matrix,
    lane_steps,
    lane_vectors,
    mean_squared_distance,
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


CPU_COLLECTION_MAX_STEPS = 4096  # world-steps of the collection passes up to which they pay on the CPU, measured


class BucketDraw(NamedTuple):
    """A bucket for :func:`initial_ball` to collect in its first passes: :func:`~wr2l_jax.wasserstein.collect_bucket`'s
    draw at φ0 from ``key``."""

    key: jax.Array
    num_envs: int
    num_steps: int
    state_scale: Any = "raw"


def collects_in_loop(lanes: int, pairs: int, num_steps: int) -> bool:
    """Whether collecting a bucket of ``pairs`` in ``num_steps`` steps inside the loop of ``lanes`` lanes saves time
    over a rollout of its own: on an accelerator, where a pass of all lanes is one batched kernel, always; on the CPU,
    where every collection pass steps all ``lanes · pairs`` worlds to advance ``pairs / num_steps`` of them, while
    those passes' world-steps stay within :data:`CPU_COLLECTION_MAX_STEPS` (hopper ``high``, one core, level 0: at
    1,408 and 2,816 the loop's collection ran 2.4 and 7.8 s longer than the rollout, and init compiled 3–5 and 10 s
    shorter in all; ``docs/benchmarks.md``)."""
    return jax.default_backend() != "cpu" or num_steps * lanes * pairs <= CPU_COLLECTION_MAX_STEPS


class _Simulated(NamedTuple):
    """One pass's simulation, and the collection step's draws (used while the bucket is collected)."""

    after: EnvState  # [2d · B] the next states
    vectors: jax.Array  # [2d, B, n] their state vectors, unscaled
    derivatives: jax.Array  # [2d, B, n] those's derivatives along the pass's tangents
    actions: jax.Array | None  # [E, ...] the bucket's worlds' actions (None: no collection)
    reset_key: jax.Array | None  # resets the worlds that end


class _Pass(NamedTuple):
    """The loop's carry."""

    index: jax.Array  # int32 passes done
    worlds: EnvState | None  # [E] the bucket's worlds before their next step (None: no collection)
    bucket: Bucket  # [B] the pairs recorded so far; its scale from the Jacobian's pass on
    reference: jax.Array  # [B, n] the scaled successors at φ0 (from the Jacobian's pass)
    h0: PositiveDefinite
    rays: Probe  # leaves [2d]: one bisection per semi-axis end


def initial_ball(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    source: Bucket | BucketDraw,
    *,
    epsilon,
    max_halvings: int,
) -> InitialBall:
    """H0 of W at φ0 on a bucket, its ball and the ball's probe set at radius ``epsilon`` (each semi-axis end
    bisected ``max_halvings`` times against the measured W), in one loop over ``[2d]`` lanes of one simulation. The
    bucket is ``source`` itself, or the one ``collect_bucket`` draws as the :class:`BucketDraw` ``source`` says,
    collected in the loop's first passes."""
    d = coords.reference.shape[0]
    dtype = coords.reference.dtype
    lanes = 2 * d
    unit_tangents = jnp.concatenate([jnp.eye(d, dtype=dtype), jnp.zeros((d, d), dtype)])  # [2d, d]
    if isinstance(source, Bucket):
        num_envs, num_steps, state_scale, nominal = 0, 0, None, None
        first_worlds, step_keys, bucket = None, None, source
    else:
        num_envs, num_steps, state_scale = source.num_envs, source.num_steps, source.state_scale
        check_state_scale(state_scale)
        nominal = model_at(parameterization, coords, task.base_model, jnp.zeros((d,), dtype))
        first_worlds, step_keys = bucket_start(task, nominal, source.key, num_envs, num_steps)
        bucket = _unfilled_bucket(task, first_worlds, step_keys[0], num_steps)
    pairs = bucket.actions.shape[0]
    step = lane_steps(task, parameterization, coords, pairs)
    given_pairs = None if num_steps else tiled_pairs(bucket, lanes)  # a given bucket is tiled once, not per pass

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
        stepped = jax.tree.map(lambda leaf: leaf[:num_envs], sim.after)
        return carry._replace(
            index=t + 1,
            worlds=continued_worlds(task, nominal, carry.worlds, stepped, sim.reset_key),
            bucket=carry.bucket.replace(states=states, actions=at_t(carry.bucket.actions, sim.actions)),
        )

    def from_jacobian(carry: _Pass, sim: _Simulated) -> _Pass:
        bucket = carry.bucket
        if num_steps:  # the collected pairs' scale, by the draw's rule, now that they are all recorded
            bucket = bucket.replace(state_scale=bucket_scale(task, bucket.states, state_scale))
        scale = bucket.state_scale
        # Unclipped at φ0: a parameter whose reference sits on its bound gets its one-sided derivative.
        h0 = make_positive_definite(gauss_newton_matrix(jnp.moveaxis(sim.derivatives[:d] / scale, 0, -1)))
        ball = WassersteinBall.from_coords(h0, coords)
        ends = semi_axis_ends(ball, epsilon)
        rays = jax.vmap(lambda end: ray_probe(ball.center, end - ball.center, max_halvings + 1))(ends)
        return carry._replace(index=carry.index + 1, bucket=bucket, reference=sim.vectors[0] / scale, h0=h0, rays=rays)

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
        states, actions = tiled_pairs(carry.bucket, lanes) if num_steps else given_pairs
        now = reset_key = None
        if num_steps:
            now, reset_key = bucket_step_draws(task, step_keys[jnp.minimum(carry.index, num_steps - 1)], num_envs)
            # While collecting, the bucket's worlds step in the first lanes.
            head = lambda tiled, worlds: jnp.where(collecting, tiled.at[:num_envs].set(worlds), tiled)
            states, actions = jax.tree.map(head, states, carry.worlds), head(actions, now)
        sim = _Simulated(*simulate(points, states, actions, tangents, jnp.logical_not(jacobian)), now, reset_key)
        if not num_steps:
            return jax.lax.cond(jacobian, from_jacobian, bisected, carry, sim)
        kind = jnp.where(collecting, 0, jnp.where(jacobian, 1, 2))
        return jax.lax.switch(kind, (recorded, from_jacobian, bisected), carry, sim)

    def more(carry: _Pass) -> jax.Array:
        return (carry.index <= num_steps) | jnp.any(jax.vmap(probing)(carry.rays))

    zero = jnp.zeros((d,), dtype)
    start = _Pass(
        index=jnp.zeros((), jnp.int32),
        worlds=first_worlds,
        bucket=bucket,
        reference=_successors_shaped(task, bucket.states, pairs),
        h0=PositiveDefinite(jnp.eye(d, dtype=dtype), jnp.eye(d, dtype=dtype), jnp.zeros((), jnp.int32)),
        rays=jax.vmap(lambda _: ray_probe(zero, zero, 0))(jnp.arange(lanes)),
    )
    done = jax.lax.while_loop(more, one_pass, start)
    ends = done.rays.origin + done.rays.low[:, None] * done.rays.direction
    ball = WassersteinBall.from_coords(done.h0, coords)
    probes = jnp.concatenate([ball.center[None], ends])
    return InitialBall(ball=ball, h0=done.h0, probes=probes, bucket=done.bucket)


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


def _successors_shaped(task: Task, states: EnvState, pairs: int) -> jax.Array:
    """``[B, n]`` zeros shaped as the bucket's scaled successors, without simulating a step to learn the shape."""
    row = jax.eval_shape(task.state_vector, jax.tree.map(lambda leaf: leaf[0], states))
    return jnp.zeros((pairs, *row.shape), row.dtype)


def _zero_tangents(tree):
    """Zero tangents of ``tree``'s leaves, materialised (float0 for integer leaves)."""
    return jax.tree.map(
        lambda leaf: jnp.zeros_like(leaf) if jnp.issubdtype(leaf.dtype, jnp.inexact) else np.zeros(leaf.shape, float0),
        tree,
    )
