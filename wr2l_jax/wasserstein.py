"""The constraint W(φ): the mean squared 2-Wasserstein distance between successor distributions under φ and φ0.

    W(φ) = E_{(s,a) ~ bucket} [ W2²( P_φ(·|s,a), P_φ0(·|s,a) ) ]

The bucket of (s, a) pairs is collected once at φ0 with a uniformly random policy (:func:`collect_bucket`); it keeps
the full simulator states, so every successor is computed from exactly the same state under φ and under φ0.
Distances are measured in the task's ``state_vector`` space (``qpos, qvel`` for MJX), each dimension divided by a
per-dimension scale: ``"raw"`` (the paper's definition: every scale 1, so W is in squared state units and ε means
what the paper's ε means) or ``"bucket_std"`` (each dimension's spread over the bucket, so positions, angles and
velocities weigh alike; W is then dimensionless but depends on the bucket's draw).

- Deterministic dynamics (:func:`wasserstein_objective`): each P is a Dirac, W2² is the squared scaled distance of
  the two successors.
- Stochastic dynamics (:func:`stochastic_wasserstein_objective`): additive Gaussian transition noise on the scaled
  successor; W2² between successor samples, exactly (ott-jax's optimal matching) or by the Gaussian closed form.

All objectives take normalised parameters ``x`` ``[d]`` (:mod:`wr2l_jax.coords`). H0 is their Hessian at ``x = 0``:
exactly the Gauss–Newton matrix of the successors (:func:`gauss_newton_hessian`, forward-mode autodiff through the
simulator step), or the paper's zero-order estimate (``estimators.smoothed_hessian``, Proposition 2).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.coords import Coords
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization

STATE_SCALES = ("raw", "bucket_std")


@struct.dataclass
class Bucket:
    """``B`` state–action pairs visited at φ0 by a uniformly random policy.

    Attributes:
      states: the simulator states, an :class:`EnvState` whose leaves carry a leading ``[B]`` axis.
      actions: ``[B, action_size]`` (``[B]`` int32 for discrete tasks).
      state_scale: ``[n]`` the per-dimension scale distances are measured in (divided by).
    """

    states: EnvState
    actions: jax.Array
    state_scale: jax.Array


def _uniform_actions(task: Task, key: jax.Array, num: int) -> jax.Array:
    if task.discrete_actions:
        return jax.random.randint(key, (num,), 0, task.num_actions)
    return jax.random.uniform(key, (num, task.action_size), minval=task.action_low, maxval=task.action_high)


def collect_bucket(
    task: Task, model: Any, key: jax.Array, *, num_envs: int, num_steps: int, state_scale="raw", min_scale=1e-3
) -> Bucket:
    """Roll ``num_envs`` worlds for ``num_steps`` uniformly random actions under the reference ``model``.

    Returns all ``B = num_envs · num_steps`` (state, action) pairs, step-major (pair ``t · num_envs + e``: world
    ``e`` before step ``t``). A world that ends is reset in place, so every recorded state is a live pre-step state
    and the bucket's size is fixed. ``state_scale``: ``"raw"`` (every dimension 1: the paper's W), ``"bucket_std"``
    (the standard deviation of each state-vector dimension over the bucket, floored at ``min_scale`` times the
    largest one so a dimension that never moves is not blown up), or an explicit ``[n]`` array.
    :func:`~wr2l_jax.initial_ball.initial_ball` collects the same bucket from the same key inside its own loop.
    """
    check_state_scale(state_scale)
    initial, step_keys = bucket_start(task, model, key, num_envs, num_steps)
    step = jax.vmap(task.step, in_axes=(None, 0, 0))

    def advance(states, step_key):
        actions, reset_key = bucket_step_draws(task, step_key, num_envs)
        return continued_worlds(task, model, states, step(model, states, actions), reset_key), (states, actions)

    _, (states, actions) = jax.lax.scan(advance, initial, step_keys)
    flatten = lambda leaf: leaf.reshape((num_envs * num_steps,) + leaf.shape[2:])
    states, actions = jax.tree.map(flatten, states), flatten(actions)
    return Bucket(states=states, actions=actions, state_scale=bucket_scale(task, states, state_scale, min_scale))


def check_state_scale(state_scale) -> None:
    """Raise on a ``state_scale`` that names no rule of :data:`STATE_SCALES` (an array is taken as it is)."""
    if isinstance(state_scale, str) and state_scale not in STATE_SCALES:
        raise ValueError(f"state_scale = {state_scale!r}; allowed: {', '.join(STATE_SCALES)} or an [n] array")


def bucket_start(task: Task, model: Any, key: jax.Array, num_envs: int, num_steps: int) -> tuple[EnvState, jax.Array]:
    """A bucket collection's ``[num_envs]`` first worlds (reset under ``model``) and its ``[num_steps]`` step keys
    (for :func:`bucket_step_draws`), from its ``key``."""
    reset_key, run_key = jax.random.split(key)
    return _reset_worlds(task, model, reset_key, num_envs), jax.random.split(run_key, num_steps)


def bucket_step_draws(task: Task, step_key: jax.Array, num_envs: int) -> tuple[jax.Array, jax.Array]:
    """``([num_envs, ...] uniform random actions, the key that resets the worlds that end)`` of one collection
    step."""
    action_key, reset_key = jax.random.split(step_key)
    return _uniform_actions(task, action_key, num_envs), reset_key


def continued_worlds(task: Task, model: Any, states: EnvState, after: EnvState, reset_key: jax.Array) -> EnvState:
    """The ``[N]`` worlds ``states`` after their step ``after``, each that ended reset in place under ``model``."""
    # The reset's metrics are kept so the carry has one structure (a step may add metric keys).
    after = after.replace(metrics=states.metrics)
    fresh = _reset_worlds(task, model, reset_key, after.done.shape[0])
    return jax.tree.map(lambda f, a: jnp.where(_expand(after.done, a), f, a), fresh, after)


def bucket_scale(task: Task, states: EnvState, state_scale, min_scale=1e-3) -> jax.Array:
    """``[n]`` the scale of a bucket of the ``[B]`` pre-step ``states``, by the rule ``state_scale``
    (:func:`collect_bucket`)."""
    vectors = jax.vmap(task.state_vector)(states)
    if isinstance(state_scale, str) and state_scale == "raw":
        return jnp.ones(vectors.shape[1:], vectors.dtype)
    if isinstance(state_scale, str):
        spread = jnp.std(vectors, axis=0)
        return jnp.maximum(spread, min_scale * jnp.max(spread))
    return jnp.asarray(state_scale)


def _reset_worlds(task: Task, model: Any, key: jax.Array, num: int) -> EnvState:
    return jax.vmap(task.reset, in_axes=(None, 0))(model, jax.random.split(key, num))


def empty_bucket(task: Task, model: Any, key: jax.Array) -> Bucket:
    """A bucket of no pairs, shaped as :func:`collect_bucket`'s with a leading ``[0]`` axis: for a run that measures
    no W on a bucket (``Algorithm.uses_bucket``), so that its programs hold no bucket simulation to compile."""
    state = jax.eval_shape(task.reset, model, key)
    vector = jax.eval_shape(task.state_vector, state)
    action = jax.eval_shape(lambda k: _uniform_actions(task, k, 1), key)  # [1, ...]
    states = jax.tree.map(lambda leaf: jnp.zeros((0, *leaf.shape), leaf.dtype), state)
    actions = jnp.zeros((0, *action.shape[1:]), action.dtype)
    return Bucket(states=states, actions=actions, state_scale=jnp.ones(vector.shape, vector.dtype))


def _expand(done: jax.Array, leaf: jax.Array) -> jax.Array:
    """``done`` ``[N]`` broadcast against a ``[N, ...]`` leaf."""
    return done.reshape(done.shape + (1,) * (leaf.ndim - done.ndim))


def scaled_successors(task: Task, model: Any, bucket: Bucket) -> jax.Array:
    """``[B, n]`` the successor state vector of every bucket pair under ``model``, divided by the bucket's scale."""
    successor = lambda s, a: _scaled_successor(task, model, s, a, bucket.state_scale)
    return jax.vmap(successor)(bucket.states, bucket.actions)


def _scaled_successor(task: Task, model: Any, state, action, state_scale: jax.Array) -> jax.Array:
    """``[n]`` one pair's successor state vector under ``model``, divided by ``state_scale``."""
    return task.state_vector(task.step(model, state, action)) / state_scale


def _model_at(task: Task, parameterization: Parameterization, coords: Coords, x: jax.Array, clip) -> Any:
    """The model at normalised ``x`` ``[d]``, clipped into the physical bounds first where ``clip``."""
    inside = jnp.where(clip, coords.clip(x), x)
    return parameterization.apply(task.base_model, coords.to_physical(inside))


def tiled_pairs(bucket: Bucket, lanes: int) -> tuple[Any, jax.Array]:
    """The bucket's states and actions repeated ``lanes`` times, ``[lanes · B]`` (lane-major): the pairs of
    :func:`lane_successors`."""
    tile = lambda leaf: jnp.broadcast_to(leaf, (lanes, *leaf.shape)).reshape((lanes * leaf.shape[0], *leaf.shape[1:]))
    return jax.tree.map(tile, bucket.states), tile(bucket.actions)


def lane_steps(task: Task, parameterization: Parameterization, coords: Coords, pairs: int):
    """``(x [L, d], states [L·P], actions [L·P], clip) -> [L·P]``: the next states of ``P`` pairs per lane, each
    pair of lane ``l`` (lane-major, :func:`tiled_pairs`) stepped under the model at ``x[l]`` (clipped where
    ``clip``).

    The ``L · P`` steps are one batch, each pair with its lane's model, rather than a batch of lanes of batches of
    pairs: JAX traces and batches the step (and its JVP) once per ``vmap`` level, so one level halves a program's
    trace. Each pair builds its lane's model itself; inside the one ``vmap`` the model's fields that do not depend
    on ``x`` stay unbatched, where a batch of lane models repeated per pair would hold ``L · P`` copies."""

    def one(x, state, action, clip):
        return task.step(_model_at(task, parameterization, coords, x, clip), state, action)

    def at(x, states, actions, clip):
        return jax.vmap(one, in_axes=(0, 0, 0, None))(jnp.repeat(x, pairs, axis=0), states, actions, clip)

    return at


def lane_vectors(task: Task, states: EnvState, lanes: int) -> jax.Array:
    """``[L, P, n]`` the state vectors of ``[L·P]`` lane-major states."""
    flat = jax.vmap(task.state_vector)(states)
    return flat.reshape((lanes, flat.shape[0] // lanes, *flat.shape[1:]))


def lane_successors(task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket):
    """``(x [L, d], states [L·B], actions [L·B], clip) -> [L, B, n]``: the bucket's scaled successors under each of
    ``L`` normalised points (clipped where ``clip``), given the bucket's pairs tiled ``L`` times
    (:func:`tiled_pairs`; arguments, so a ``jvp`` can take the states' tangents), as one batch
    (:func:`lane_steps`)."""
    step = lane_steps(task, parameterization, coords, bucket.actions.shape[0])

    def at(x, states, actions, clip):
        return lane_vectors(task, step(x, states, actions, clip), x.shape[0]) / bucket.state_scale

    return at


def _successors_at(task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket, clip=True):
    """``x [d] -> [B, n]`` scaled successors at normalised parameters, clipped into the physical bounds first where
    ``clip``; unclipped for derivatives at a bound, where a clip would halve them."""
    return lambda x: scaled_successors(task, _model_at(task, parameterization, coords, x, clip), bucket)


def mean_squared_distance(successors: jax.Array, reference: jax.Array) -> jax.Array:
    """``[]`` W from ``[B, n]`` scaled successors and the reference's: the mean over pairs of the squared distance."""
    return jnp.mean(jnp.sum((successors - reference) ** 2, axis=-1))


def wasserstein_objective(
    task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket
) -> Callable[[jax.Array], jax.Array]:
    """``W(x) -> []`` for deterministic dynamics: the mean over the bucket of the squared scaled distance between the
    successor under ``x`` and under the reference (``x = 0``); ``W(0) = 0`` up to rounding.

    The reference successors go through the same ``apply`` path as every perturbed one, so no constant that
    ``apply`` recomputes can leave an offset at ``x = 0``. They are simulated once, when this is built: a program
    then holds two copies of the bucket's step (one here, one per call site of ``W``);
    :func:`paired_wasserstein_objective` holds one.
    """
    successors = _successors_at(task, parameterization, coords, bucket)
    reference = successors(jnp.zeros_like(coords.reference))
    return lambda x: mean_squared_distance(successors(x), reference)


def paired_wasserstein_objective(
    task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket
) -> Callable[[jax.Array], jax.Array]:
    """The same ``W(x) -> []`` as :func:`wasserstein_objective`, with the reference successors simulated beside
    those at ``x`` in one batch of two models at every call: twice the bucket simulation per call, but one copy of
    the step in a compiled program (for programs whose compile time matters more than a bucket step: the trainer)."""
    at = lane_successors(task, parameterization, coords, bucket)
    states, actions = tiled_pairs(bucket, 2)

    def objective(x: jax.Array) -> jax.Array:
        reference, at_x = at(jnp.stack([jnp.zeros_like(x), x]), states, actions, True)
        return mean_squared_distance(at_x, reference)

    return objective


def gaussian_w2_squared(mean1: jax.Array, cov1: jax.Array, mean2: jax.Array, cov2: jax.Array) -> jax.Array:
    """``[]`` closed-form W2² between N(mean1 ``[n]``, cov1 ``[n, n]``) and N(mean2, cov2):
    ``‖m1 − m2‖² + tr(C1 + C2 − 2 (C2^½ C1 C2^½)^½)``."""
    root2 = _psd_sqrt(cov2)
    cross = _psd_sqrt(root2 @ cov1 @ root2)
    return jnp.sum((mean1 - mean2) ** 2) + jnp.trace(cov1 + cov2 - 2.0 * cross)


def _psd_sqrt(matrix: jax.Array) -> jax.Array:
    # Clipping at 0 absorbs the tiny negative eigenvalues rounding gives a PSD matrix.
    eigenvalues, vectors = jnp.linalg.eigh(0.5 * (matrix + matrix.T))
    return (vectors * jnp.sqrt(jnp.maximum(eigenvalues, 0.0))) @ vectors.T


def empirical_w2_squared(samples1: jax.Array, samples2: jax.Array) -> jax.Array:
    """``[]`` exact W2² between two uniform empirical measures of ``[m, n]`` samples each (ott-jax optimal matching)."""
    # Imported here: importing ott-jax (and the jaxopt and scipy.stats it pulls in) took longer than importing jax
    # itself, on every start of the CLI, for the one estimator that uses it.
    from ott.geometry import pointcloud
    from ott.tools import unreg

    cost, _ = unreg.hungarian(pointcloud.PointCloud(samples1, samples2))
    return cost


def _sample_moments(samples: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean ``[n]`` and covariance ``[n, n]`` of ``[m, n]`` samples."""
    mean = jnp.mean(samples, axis=0)
    centred = samples - mean
    return mean, centred.T @ centred / (samples.shape[0] - 1)


def stochastic_wasserstein_objective(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    bucket: Bucket,
    key: jax.Array,
    *,
    noise_std,
    num_samples: int,
    method: str = "empirical",
) -> Callable[[jax.Array], jax.Array]:
    """``W(x) -> []`` for stochastic dynamics ``P_x(·|s,a) = N(successor_x(s,a), noise_std² I)`` in the bucket's state
    units (raw, or per-dimension scaled: :func:`collect_bucket`'s ``state_scale``).

    Each bucket pair draws ``num_samples`` successors under ``x`` and, independently, under the reference; the
    noise is drawn once from ``key`` (common random numbers), so W is a deterministic function of ``x``.
    ``method="empirical"``: exact W2² of the two sample sets (optimal matching, O(num_samples³) per pair).
    ``method="gaussian"``: the closed form between Gaussians fitted to the two sample sets.
    Both estimate from finite samples, so ``W(0)`` is a small positive bias (it falls as the sample count grows);
    the baseline of the variance-reduced Hessian estimate removes it. With this additive noise the exact W2² is the
    deterministic one; the option exists for dynamics whose noise is not a pure translation.
    """
    if method not in ("empirical", "gaussian"):
        raise ValueError(f"method must be 'empirical' or 'gaussian', got {method!r}")
    if int(num_samples) < 2:
        raise ValueError(f"num_samples must be at least 2, got {num_samples}")
    successors = _successors_at(task, parameterization, coords, bucket)
    reference = successors(jnp.zeros_like(coords.reference))
    shape = (2, reference.shape[0], num_samples, reference.shape[1])
    noise = noise_std * jax.random.normal(key, shape, reference.dtype)
    reference_samples = reference[:, None, :] + noise[1]

    def pair_distance(samples, ref_samples):
        if method == "empirical":
            return empirical_w2_squared(samples, ref_samples)
        return gaussian_w2_squared(*_sample_moments(samples), *_sample_moments(ref_samples))

    def objective(x: jax.Array) -> jax.Array:
        samples = successors(x)[:, None, :] + noise[0]
        return jnp.mean(jax.vmap(pair_distance)(samples, reference_samples))

    return objective


def gauss_newton(residuals: Callable[[jax.Array], jax.Array], x0: jax.Array) -> jax.Array:
    """``[d, d]`` ``2·mean_b J_bᵀJ_b`` of ``residuals: [d] -> [B, n]`` at ``x0`` (forward mode, ``d`` tangents):
    the Hessian at ``x0`` of ``mean_b ‖r_b(x) − r_b(x0)‖²``, exactly (the second-order terms carry the residual,
    which vanishes there)."""
    return gauss_newton_matrix(jax.jacfwd(residuals)(x0))


def gauss_newton_matrix(jacobians: jax.Array) -> jax.Array:
    """``[d, d]`` ``2·mean_b J_bᵀJ_b`` of the residuals' Jacobians ``[B, n, d]``."""
    return 2.0 * jnp.einsum("bni,bnj->ij", jacobians, jacobians) / jacobians.shape[0]


def gauss_newton_hessian(task: Task, parameterization: Parameterization, coords: Coords, bucket: Bucket) -> jax.Array:
    """``[d, d]`` H0 of :func:`wasserstein_objective` at ``x = 0``, exactly: :func:`gauss_newton` of the scaled
    successors (positive semi-definite by construction; derivation in ``docs/derivations.md``).

    Forward mode, because MJX's constraint solver is a ``while_loop`` that reverse mode cannot differentiate. The
    derivative is taken without the bound clip, so a parameter whose reference sits on its bound (a zero
    armature) gets its one-sided derivative, not half of it.
    """
    successors = _successors_at(task, parameterization, coords, bucket, clip=False)
    return gauss_newton(successors, jnp.zeros_like(coords.reference))
