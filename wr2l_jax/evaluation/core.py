"""Undiscounted returns of one policy on many test systems at once, and the robustness summary over them.

The systems are cut into fixed-size chunks (one compile, a host loop with a progress bar between chunks); within a
chunk :func:`wr2l_jax.episodes.play_episodes` is ``vmap``-ped over the batched models of
:meth:`Parameterization.batch`, so a chunk of ``C`` systems × ``K`` episodes is ``C·K`` worlds stepped together
until the chunk's longest episode ends. Worlds whose episode ended earlier are still stepped (their results
discarded) while the others run: :attr:`EvalResult.stepped_world_steps` counts that work.
Every system uses the same key: common random numbers (the same reset states and policy noise on every system),
so differences between systems are the dynamics' alone. With a device mesh each chunk's systems are split over its
devices (:mod:`wr2l_jax.sharding`) and the policy is replicated.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from tqdm.auto import tqdm

from wr2l_jax.envs.base import Task
from wr2l_jax.envs.params import Parameterization
from wr2l_jax.episodes import Episodes, PolicyFn, play_episodes
from wr2l_jax.sharding import check_divides, replicate, shard_batch, use_mesh

# Worlds (systems × episodes) per chunk. Episodes carry only their state (no trajectory), so memory is this many
# world states; 8,192 sits in the batch range where MJX throughput on one GPU saturates (DESIGN §3) and keeps
# 1,000 systems × 20 episodes within a few chunks.
MAX_WORLDS_PER_CHUNK = 8192
CVAR_FRACTION = 0.1

# (params, obs [obs_size], key) -> action: a policy whose parameters are an argument, so evaluating several
# policies of one architecture (seeds, algorithms) reuses one compiled program.
ActFn = Callable[[Any, jax.Array, jax.Array], jax.Array]


class EvalResult(NamedTuple):
    """``K`` episodes on each of ``S`` systems and at φ0.

    Attributes:
      returns: ``[S, K]`` undiscounted returns.
      nominal: ``[K]`` returns at φ0.
      lengths: ``[S, K]`` steps each episode played.
      nominal_lengths: ``[K]`` at φ0.
      stepped_world_steps: world-steps the device simulated: each chunk runs all its worlds until its longest
        episode ends (chunk worlds × that length, summed over chunks, φ0 and padding included); the live ones are
        ``lengths.sum() + nominal_lengths.sum()``.
    """

    returns: np.ndarray
    nominal: np.ndarray
    lengths: np.ndarray
    nominal_lengths: np.ndarray
    stepped_world_steps: int

    @property
    def mean(self) -> np.ndarray:
        """``[S]`` mean return per system."""
        return self.returns.mean(axis=1)

    @property
    def std(self) -> np.ndarray:
        """``[S]`` standard deviation over the episodes of each system."""
        return self.returns.std(axis=1)


def summarize(result: EvalResult, fraction: float = CVAR_FRACTION) -> dict[str, float]:
    """Robustness over the systems' mean returns: at φ0, mean, worst case, and the mean of the lowest
    ``ceil(fraction · S)`` systems (CVaR at ``fraction``); ``worst_index`` names the worst system."""
    means = result.mean
    lowest = np.sort(means)[: max(1, math.ceil(fraction * len(means)))]
    return {
        "nominal": float(result.nominal.mean()),
        "mean": float(means.mean()),
        "worst": float(means.min()),
        "cvar10": float(lowest.mean()),
        "worst_index": int(means.argmin()),
        "num_systems": len(means),
        "episodes": int(result.returns.shape[1]),
    }


def chunk_size_for(num_systems: int, episodes: int, max_worlds: int = MAX_WORLDS_PER_CHUNK) -> int:
    """Systems per chunk: at most ``max_worlds`` worlds, with chunks of balanced size (little padding)."""
    cap = max(1, max_worlds // episodes)
    return math.ceil(num_systems / math.ceil(num_systems / cap))


@dataclasses.dataclass(frozen=True)
class Evaluator:
    """One compiled evaluation program for a task, parameterisation, policy architecture and episode shape.

    ``evaluator(params, phis, reference, key)`` runs it; build it once and call it for every policy of the same
    architecture (its ``params`` are traced). With ``mesh`` each chunk's systems are split over its devices.
    """

    task: Task
    parameterization: Parameterization
    act: ActFn
    episodes: int = 20
    max_steps: int = 1000
    mesh: Mesh | None = None

    def __post_init__(self):
        for name in ("episodes", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} = {value!r}; allowed: an integer >= 1")
        object.__setattr__(self, "_chunk", jax.jit(self._episodes))

    def _episodes(self, params: Any, phis: jax.Array, key: jax.Array) -> Episodes:
        """``[C, K]`` returns and lengths on the systems ``phis`` ``[C, d]``, all with ``key``."""
        models, axes = self.parameterization.batch(self.task.base_model, phis)
        policy = lambda obs, k: self.act(params, obs, k)  # noqa: E731
        run = lambda model: play_episodes(
            self.task,
            model,
            policy,
            key,
            num_episodes=self.episodes,  # noqa: E731
            max_steps=self.max_steps,
        )
        return jax.vmap(run, in_axes=(axes,))(models)

    def __call__(
        self,
        params: Any,
        phis: Any,
        reference: Any,
        key: jax.Array,
        *,
        chunk_size: int | None = None,
        progress: bool = False,
        desc: str | None = None,
    ) -> EvalResult:
        """Returns on ``phis`` ``[S, d]`` and at ``reference`` ``[d]`` (φ0), in chunks of ``chunk_size`` systems."""
        phis = self.parameterization.validate(np.atleast_2d(phis))
        reference = self.parameterization.validate(reference).reshape(1, -1)
        rows = np.concatenate([reference, phis])  # φ0 rides in the first chunk: no separate compile
        devices = 1 if self.mesh is None else self.mesh.size
        if chunk_size:
            check_divides(self.mesh, chunk_size, "chunk_size (systems per chunk)")
        # The default chunk is rounded up to a multiple of the devices: the padding rows are φ0 again.
        size = chunk_size or math.ceil(chunk_size_for(len(rows), self.episodes) / devices) * devices
        padded = np.concatenate([rows, np.repeat(reference, -len(rows) % size, axis=0)])
        dtype = jnp.result_type(float)
        with use_mesh(self.mesh):
            # A restored policy (or a key) may sit on one device; the compiled chunks run on all of them.
            params, key = replicate((params, key))
            returns, lengths = [], []
            for start in tqdm(range(0, len(padded), size), disable=not progress, desc=desc, unit="chunk"):
                # Placed before the call: the compiled chunk takes the layout of its input.
                chunk = shard_batch(jnp.asarray(padded[start : start + size], dtype))
                episodes = jax.device_get(self._chunk(params, chunk, key))
                returns.append(episodes.returns)
                lengths.append(episodes.lengths)
        stepped = sum(int(chunk.size * chunk.max()) for chunk in lengths)
        returns, lengths = np.concatenate(returns)[: len(rows)], np.concatenate(lengths)[: len(rows)]
        return EvalResult(
            returns=returns[1:],
            nominal=returns[0],
            lengths=lengths[1:],
            nominal_lengths=lengths[0],
            stepped_world_steps=stepped,
        )


def evaluate(
    policy_fn: PolicyFn,
    task: Task,
    parameterization: Parameterization,
    phis: Any,
    key: jax.Array,
    *,
    reference: Any = None,
    episodes: int = 20,
    max_steps: int = 1000,
    chunk_size: int | None = None,
    progress: bool = False,
    mesh: Mesh | None = None,
) -> EvalResult:
    """Undiscounted returns of ``policy_fn(obs, key) -> action`` on the systems ``phis`` ``[S, d]``.

    ``episodes`` whole episodes of at most ``max_steps`` steps (and the task's own limit) per system; ``reference``
    (default ``parameterization.reference``) is φ0, evaluated alongside. One-off use; for many policies of one
    architecture build an :class:`Evaluator` once. ``mesh`` splits the systems over its devices.
    """
    evaluator = Evaluator(task, parameterization, lambda _, obs, k: policy_fn(obs, k), episodes, max_steps, mesh)
    reference = parameterization.reference if reference is None else reference
    return evaluator((), phis, reference, key, chunk_size=chunk_size, progress=progress)
