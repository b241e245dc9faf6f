"""Phase I's J evaluations and W probes through one loop of one batched step: one copy of the simulator per program.

:func:`wr2l_jax.adversary.phase_one` calls a vmapped ``J`` and ``W`` (each a rollout with its own copy of the
step once compiled: on hopper each copy costs about 20 s of XLA:CPU compile). :func:`phase_one_simulator` runs
both kinds of :class:`~wr2l_jax.adversary.Pass` on the same ``L = width · episodes`` lanes:

- **J** at ``width`` points: lane ``l`` plays episode ``l mod episodes`` at point ``l // episodes``, with the keys
  :func:`wr2l_jax.episodes.play_episodes` would draw (the same returns), until every lane's episode has ended or
  played ``max_steps`` steps: a pass costs its longest episode, not ``max_steps`` (an ended lane adds nothing to
  its return, so the returns are those of ``max_steps`` steps). On a GPU a pass is a sequence of small batched
  steps, so its length, not its width, sets Phase I's time.
- **W** at ``at``: the first ``L // 2`` lanes step the bucket's pairs under the reference, the next ``L // 2``
  under ``at``, ``L // 2`` pairs a step, so a probe takes ``ceil(B / (L // 2))`` steps of the same loop (the
  paired measurement of :func:`wr2l_jax.wasserstein.paired_wasserstein_objective`).

Every step is one ``vmap`` of ``task.step`` over the lanes, whichever kind of pass it serves.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from wr2l_jax.adversary import Pass, PassResult, Simulate
from wr2l_jax.coords import Coords, model_at
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import Parameterization
from wr2l_jax.episodes import freeze_where_done
from wr2l_jax.sharding import shard_batch
from wr2l_jax.wasserstein import Bucket, mean_squared_distance


class _Loop(NamedTuple):
    state: EnvState  # [L] the episodes' worlds
    total: jax.Array  # [L] their returns so far
    successors: jax.Array  # [steps_w, L, n] scaled successor vectors of a W pass, by step
    t: jax.Array  # int32 steps done


def _lane_keys(keys: jax.Array, episodes: int, max_steps: int) -> tuple[jax.Array, jax.Array]:
    """``([L] reset keys, [L, max_steps] step keys)`` from a pass's ``[width]`` episode keys, as
    :func:`~wr2l_jax.episodes.play_episodes` splits them."""
    per_episode = jax.vmap(lambda k: jax.random.split(k, episodes))(keys)
    per_lane = per_episode.reshape((-1,) + per_episode.shape[2:])
    reset, policy = jnp.moveaxis(jax.vmap(jax.random.split)(per_lane), 1, 0)
    return reset, jax.vmap(lambda k: jax.random.split(k, max_steps))(policy)


def phase_one_simulator(
    task: Task,
    parameterization: Parameterization,
    coords: Coords,
    bucket: Bucket,
    act_fn,
    *,
    width: int,
    episodes: int,
    max_steps: int,
) -> Simulate:
    """A :data:`~wr2l_jax.adversary.Simulate` for :func:`~wr2l_jax.adversary.phase_one_passes`.

    ``act_fn(deterministic) -> (obs, key) -> action``: the policy (its mode where ``deterministic``, a traced bool);
    J is the mean return of ``episodes`` whole episodes of at most ``max_steps`` steps, W the mean over ``bucket``
    of the squared scaled successor distance to the reference's; ``steps`` the steps the pass took (a J pass's
    longest episode)."""
    lanes = width * episodes
    half = lanes // 2
    if half < 1:
        raise ValueError(f"width · episodes = {lanes}; a W probe needs at least 2 lanes")
    pairs = bucket.actions.shape[0]
    steps_w = -(-pairs // half)
    lane = jnp.arange(lanes)
    # Lane l of a W pass takes pair (t · half + l mod half) at step t: the reference's in the first half, at's in
    # the second; a last odd lane idles on the reference.
    offset = jnp.where(lane < 2 * half, lane % half, 0)
    under_at = (lane >= half) & (lane < 2 * half)

    def model(x: jax.Array) -> Any:
        return model_at(parameterization, coords, task.base_model, x)

    def simulate(p: Pass) -> PassResult:
        dtype = p.points.dtype
        j_params = jnp.repeat(p.points, episodes, axis=0)
        w_params = jnp.where(under_at[:, None], p.at, jnp.zeros_like(p.at))
        models = jax.vmap(model)(shard_batch(jnp.where(p.measure, w_params, j_params)))
        reset_keys, step_keys = _lane_keys(p.keys, episodes, max_steps)
        modes = jnp.repeat(p.deterministic, episodes)
        start = jax.vmap(task.reset)(models, reset_keys)
        n = task.state_vector(jax.tree.map(lambda leaf: leaf[0], bucket.states)).shape[0]

        def act(mode, obs, key):
            return act_fn(mode)(obs, key)

        def step(c: _Loop) -> _Loop:
            pair = jnp.minimum(c.t * half + offset, pairs - 1)
            from_bucket = jax.tree.map(lambda leaf: leaf[pair], bucket.states)
            state = jax.tree.map(lambda b, s: jnp.where(p.measure, b, s), from_bucket, c.state)
            played = jax.vmap(act)(modes, state.obs, step_keys[:, jnp.minimum(c.t, max_steps - 1)])
            action = jnp.where(p.measure, bucket.actions[pair].astype(played.dtype), played)
            after = jax.vmap(task.step)(models, state, action)
            vectors = jax.vmap(task.state_vector)(after) / bucket.state_scale
            row = jnp.minimum(c.t, steps_w - 1)
            kept = jnp.where(p.measure, vectors, c.successors[row])
            live = 1.0 - c.state.done
            return _Loop(
                jax.vmap(freeze_where_done)(c.state, after),
                c.total + live * after.reward,
                c.successors.at[row].set(kept),
                c.t + 1,
            )

        steps = jnp.where(p.measure, steps_w, max_steps)
        first = _Loop(
            start, jnp.zeros_like(start.reward), jnp.zeros((steps_w, lanes, n), dtype), jnp.zeros((), jnp.int32)
        )

        def more(c: _Loop) -> jax.Array:
            return (c.t < steps) & (p.measure | jnp.any(c.state.done == 0))

        done = jax.lax.while_loop(more, step, first)
        by_pair = lambda rows: rows.reshape(-1, n)[:pairs]  # step-major: pair t · half + j
        reference, at = by_pair(done.successors[:, :half]), by_pair(done.successors[:, half : 2 * half])
        wasserstein = mean_squared_distance(at, reference).astype(dtype)
        values = jnp.mean(done.total.reshape(width, episodes), axis=1).astype(dtype)
        return PassResult(values, wasserstein, done.t)

    return simulate
