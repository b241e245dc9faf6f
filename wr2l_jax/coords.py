"""Normalised coordinates for the dynamics parameters φ.

Physical parameters live on very different scales (a torso density of ~10³ kg/m³ next to a friction of ~1), so one
perturbation size σ cannot serve them all. The estimators and the adversary therefore work on

    x = (φ − φ_ref) / scale,        φ = φ_ref + scale · x,

where ``scale`` defaults to ``|φ_ref|``: ``x`` is the relative change from the reference, ``x = 0`` is the reference
simulator and ``σ = 0.05`` means "about 5 % of every parameter". A parameter whose reference is 0 falls back to its
physical range (``high − low``) as its scale. H0, gradients, ε and σ are all expressed in these coordinates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wr2l_jax.envs.params import Parameterization


@struct.dataclass
class Coords:
    """The affine map between physical φ ``[d]`` and normalised x ``[d]``, and the physical bounds.

    Attributes:
      reference: ``[d]`` φ_ref, the physical reference (``x = 0``).
      scale: ``[d]`` physical units per normalised unit (positive).
      low, high: ``[d]`` physical bounds of φ.
    """

    reference: jax.Array
    scale: jax.Array
    low: jax.Array
    high: jax.Array

    @classmethod
    def from_parameterization(cls, parameterization: Parameterization, scale=None, reference=None) -> Coords:
        """Coordinates relative to the parameterisation's reference, or to a validated ``reference`` ``[d]`` φ0 of
        a run (e.g. the paper's torso density 1750); ``scale`` ``[d]`` overrides the default ``|reference|``."""
        if reference is None:
            reference = parameterization.reference
        reference = parameterization.validate(np.asarray(reference, dtype=np.float64))
        if scale is None:
            scale = np.where(reference != 0.0, np.abs(reference), parameterization.high - parameterization.low)
        scale = np.asarray(scale, dtype=np.float64)
        if scale.shape != reference.shape or not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
            raise ValueError(f"scale must be {reference.shape} finite and positive, got {scale}")
        f32 = lambda v: jnp.asarray(v, dtype=jnp.float32)
        return cls(
            reference=f32(reference), scale=f32(scale), low=f32(parameterization.low), high=f32(parameterization.high)
        )

    def to_physical(self, x: jax.Array) -> jax.Array:
        """``[..., d]`` normalised x → physical φ."""
        return self.reference + self.scale * x

    def to_normalised(self, phi: jax.Array) -> jax.Array:
        """``[..., d]`` physical φ → normalised x."""
        return (phi - self.reference) / self.scale

    @property
    def x_low(self) -> jax.Array:
        """``[d]`` the physical lower bounds in normalised coordinates."""
        return self.to_normalised(self.low)

    @property
    def x_high(self) -> jax.Array:
        """``[d]`` the physical upper bounds in normalised coordinates."""
        return self.to_normalised(self.high)

    def clip(self, x: jax.Array) -> jax.Array:
        """``[..., d]`` x moved into the physical bounds, so perturbed samples never build an invalid model."""
        return jnp.clip(x, self.x_low, self.x_high)


def model_at(parameterization: Parameterization, coords: Coords, base_model, x: jax.Array):
    """The model at normalised parameters ``x`` ``[d]``, clipped into the physical bounds first so that perturbed
    samples of an estimator never build an invalid model."""
    return parameterization.apply(base_model, coords.to_physical(coords.clip(x)))
