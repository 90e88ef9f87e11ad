"""Validated parameter modules (MODEL.md sections 2 and 8).

Physical numbers are dynamic float64 leaves (differentiable, vmappable); the
number of segments fixes array shapes and is static.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._base.validate import check_int, check_nonnegative, check_positive
from .constants import Earth
from .tides import Tides

MAX_SEGMENTS = 1_000_000


class TetherParams(eqx.Module):
    """A uniform-stress tether of equal unstrained segments.

    The defaults are the paper's case (MODEL.md section 8).

    Attributes:
        design_stress: sigma0, the stress of every spring at equilibrium (Pa).
        youngs_modulus: E (Pa).
        density: material density (kg/m^3).
        anchor_area: A_1, cross-section at the anchor (m^2).
        length: L, unstrained tether length (m).
        n_segments: n, number of segments (static; state has n + 1 moving nodes).
        damping_time: eta, Kelvin-Voigt retardation time (s): each spring's
            damping coefficient is C_j = eta * K_j. Zero is the undamped case.
        earth: the central body and rotating frame (its ``j2`` switches J2 on).
        tides: the lunisolar forcing of the time simulation (None, the default:
            none). The equilibrium and the modal analysis ignore it: tides
            are a forcing, not part of the static balance.
    """

    design_stress: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=60e9)
    youngs_modulus: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1000e9)
    density: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1100.0)
    anchor_area: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=5e-6)
    length: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1.0e8)
    n_segments: int = eqx.field(static=True, default=1000)
    damping_time: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)
    # A fresh Earth per instance: a shared default built at class creation would keep
    # tracers if the class is first imported inside a trace (issue 22).
    earth: Earth = eqx.field(default_factory=Earth)
    tides: Tides | None = None

    def __check_init__(self):
        check_positive("TetherParams.design_stress", self.design_stress, "Pa")
        check_positive("TetherParams.youngs_modulus", self.youngs_modulus, "Pa")
        check_positive("TetherParams.density", self.density, "kg/m^3")
        check_positive("TetherParams.anchor_area", self.anchor_area, "m^2")
        check_positive("TetherParams.length", self.length, "m")
        check_int("TetherParams.n_segments", self.n_segments, 2, MAX_SEGMENTS)
        check_nonnegative("TetherParams.damping_time", self.damping_time, "s")
        if not isinstance(self.earth, Earth):
            raise ValueError(f"TetherParams.earth must be an Earth, got {type(self.earth).__name__}")
        if self.tides is not None and not isinstance(self.tides, Tides):
            raise ValueError(f"TetherParams.tides must be a Tides or None, got {type(self.tides).__name__}")

    @classmethod
    def paper(cls, **overrides) -> TetherParams:
        """The paper's defaults (MODEL.md section 8), with optional overrides."""
        return cls(**overrides)

    @property
    def strain(self) -> Float[Array, ""]:
        """Design strain sigma0 / E."""
        return self.design_stress / self.youngs_modulus

    @property
    def segment_lengths(self) -> Float[Array, " n"]:
        """Unstrained segment lengths l_i (m), equal."""
        return jnp.full((self.n_segments,), self.length / self.n_segments)

    @property
    def spring_rest_lengths(self) -> Float[Array, " n+1"]:
        """Unstrained spring lengths L_j: l_1/2, (l_{j-1}+l_j)/2, l_n/2 (m)."""
        seg = self.segment_lengths
        return jnp.concatenate([seg[:1] / 2, (seg[:-1] + seg[1:]) / 2, seg[-1:] / 2])
