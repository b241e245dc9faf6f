"""What a Wasserstein ball reaches in parameter units, so a user picks ε by what it allows.

For the ball ``½ xᵀH0x ≤ ε`` in normalised coordinates (:mod:`wr2l_jax.coords`), coordinate ``i`` reaches

- ``alone``: ``x_i = ±√(2ε / H0_ii)`` with every other parameter at φ0 (the ball's cut through that axis);
- ``anywhere``: ``x_i = ±√(2ε (H0⁻¹)_ii)``, its extreme over the whole ellipsoid (the others moving too);

each mapped to physical units and clipped to the physical bounds. For one parameter the two agree.

Both describe the quadratic model of W. :func:`measured_reach` gives, per parameter alone, where the *measured* W
reaches ε on the way to those ends: what Phase I with ``constraint="measured"`` can reach (W grows faster than its
model away from φ0, so this is the shorter reach wherever the model is off). :func:`measured_alone` is the same
inside a traced program (``summary.json``'s ``measured_alone``, from the run's own ball and bucket).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax.adversary import Constraint, WassersteinBall, measured_rays
from wr2l_jax.coords import Coords

MAX_HALVINGS = 12  # bisection rounds of the measured reach: its ends to within 2^-12 of the model's segment


class Reach(NamedTuple):
    """Per parameter, physical ``[d]`` arrays: ``reference`` (φ0), ``alone_low``/``alone_high`` and
    ``anywhere_low``/``anywhere_high`` (see the module doc)."""

    reference: np.ndarray
    alone_low: np.ndarray
    alone_high: np.ndarray
    anywhere_low: np.ndarray
    anywhere_high: np.ndarray


def _alone(ball: WassersteinBall, epsilon) -> jax.Array:
    """``[d]`` each coordinate's offset to the model ball's surface along its own axis, the others at the center."""
    return jnp.sqrt(2.0 * epsilon / jnp.diag(ball.hessian))


def ball_reach(ball: WassersteinBall, coords: Coords, epsilon: float) -> Reach:
    """The reach of the ball of radius ``epsilon`` around ``ball.center`` in every coordinate."""
    alone = _alone(ball, epsilon)
    anywhere = jnp.sqrt(2.0 * epsilon * jnp.diag(ball.hessian_inv))

    def physical(offset):
        return np.asarray(coords.to_physical(jnp.clip(ball.center + offset, ball.low, ball.high)), np.float64)

    return Reach(
        reference=np.asarray(coords.to_physical(ball.center), np.float64),
        alone_low=physical(-alone),
        alone_high=physical(alone),
        anywhere_low=physical(-anywhere),
        anywhere_high=physical(anywhere),
    )


def alone_ends(ball: WassersteinBall, epsilon) -> jax.Array:
    """``[2d, d]`` the ends of :func:`ball_reach`'s ``alone`` segments in normalised coordinates, clipped to the
    box: each axis the low way (rows ``0..d-1``), then the high way (rows ``d..2d-1``)."""
    d = ball.center.shape[0]
    axes = jnp.concatenate([-jnp.eye(d), jnp.eye(d)])
    return jnp.clip(ball.center + axes * _alone(ball, epsilon), ball.low, ball.high)


def alone_physical(coords: Coords, points: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Physical ``[d]`` low and high ends from ``[2d, d]`` points ordered as :func:`alone_ends`' rows."""
    d = points.shape[1]
    physical = jax.vmap(coords.to_physical)(points)
    index = jnp.arange(d)
    return physical[index, index], physical[d + index, index]


def measured_alone(
    wasserstein: Constraint, ball: WassersteinBall, coords: Coords, epsilon, max_halvings: int = MAX_HALVINGS
) -> tuple[jax.Array, jax.Array]:
    """The physical ``[d]`` low and high ends, per parameter alone, of the measured ball ``W ≤ ε``: each of
    :func:`alone_ends` pulled in along its axis to where the measured W (``wasserstein(x) -> []``) reaches ε, to
    within 2^-max_halvings of the segment (:func:`~wr2l_jax.adversary.measured_rays`, one end at a time). Traceable:
    ``ball`` and ``epsilon`` may be traced, so a run's own ball is measured inside one jitted call."""
    ends = alone_ends(ball, epsilon)
    rays = ends.shape[0]
    t, _ = measured_rays(
        lambda _: wasserstein,
        ball.center,
        ends,
        epsilon,
        jnp.full(rays, max_halvings + 1, jnp.int32),
        jnp.zeros(rays, bool),
    )
    return alone_physical(coords, ball.center + t[:, None] * (ends - ball.center))


def measured_reach(
    wasserstein: Constraint,
    ball: WassersteinBall,
    coords: Coords,
    epsilons: Sequence[float],
    max_halvings: int = MAX_HALVINGS,
) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Per ε of ``epsilons``, :func:`measured_alone`'s physical ``[d]`` low and high ends. One compile serves
    every ε."""
    ends = jax.jit(lambda epsilon: measured_alone(wasserstein, ball, coords, epsilon, max_halvings))
    return {epsilon: tuple(np.asarray(end, np.float64) for end in ends(jnp.float32(epsilon))) for epsilon in epsilons}


def format_reach(
    reach: Reach,
    names: Sequence[str],
    units: Sequence[str],
    epsilon: float,
    measured: tuple[np.ndarray, np.ndarray] | None = None,
) -> str:
    """A text table: one row per parameter, what ε reaches alone and anywhere in the ball, and, given
    :func:`measured_reach`'s ends, alone in the measured ball."""
    header = ("parameter", "φ0", f"ε = {epsilon:g}: alone", "anywhere in the ball")
    header += ("measured W ≤ ε, alone",) * (measured is not None) + ("unit",)
    rows = [header] + [
        (
            name,
            f"{reach.reference[i]:.4g}",
            f"{reach.alone_low[i]:.4g} – {reach.alone_high[i]:.4g}",
            f"{reach.anywhere_low[i]:.4g} – {reach.anywhere_high[i]:.4g}",
        )
        + ((f"{measured[0][i]:.4g} – {measured[1][i]:.4g}",) if measured is not None else ())
        + (units[i],)
        for i, name in enumerate(names)
    ]
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]
    return "\n".join("  ".join(r[c].ljust(widths[c]) for c in range(len(header))).rstrip() for r in rows)


def reach_sentence(reach: Reach, names: Sequence[str], units: Sequence[str], epsilon: float) -> str:
    """One line, e.g. ``ε = 0.01: the model ½xᵀH0x reaches pole.length 0.53–0.67 m``, the others at φ0."""
    parts = [f"{n} {reach.alone_low[i]:.4g}–{reach.alone_high[i]:.4g} {units[i]}" for i, n in enumerate(names)]
    alone = " (each alone, the others at φ0)" if len(names) > 1 else ""
    return f"ε = {epsilon:g}: the model ½xᵀH0x reaches " + "; ".join(parts) + alone
