"""Earth constants (MODEL.md sections 1 and 9) as a validated, differentiable module."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._base.validate import check_finite, check_positive, check_range

#: Earth's sidereal rotation rate (rad/s).
OMEGA_EARTH = 7.2921150e-5
#: Earth's gravitational parameter (m^3/s^2).
MU_EARTH = 3.986004418e14
#: Equatorial radius of the spherical Earth (m).
RADIUS_EARTH = 6378.137e3
#: Earth's second zonal harmonic (oblateness), with RADIUS_EARTH as the reference radius
#: (MODEL.md section 9). Off by default: ``Earth(j2=J2_EARTH)`` switches it on.
J2_EARTH = 1.08263e-3
#: The physical range of J2 for an oblate body (MODEL.md 9): J2 = (C - A) / (M R^2) >= 0 (negative is a
#: prolate body), and for an axisymmetric body with its mass within R of the axis C - A <= C / 2
#: (A + B >= C with A = B) and C <= M R^2, so J2 <= 1/2. Over [0, 1/2] the synchronous radius exists
#: and is unique (omega^2 r^3 - mu - 1.5 mu J2 R^2 / r^2 increases with r from -inf to inf).
J2_RANGE = (0.0, 0.5)


def _optional_array(x):
    return None if x is None else jnp.asarray(x)


class Earth(eqx.Module):
    """The central body and the rotating frame.

    Every field is a dynamic float64 leaf, so results can be differentiated
    with respect to the constants too.

    Attributes:
        mu: gravitational parameter (m^3/s^2).
        omega: rotation rate of the frame about +Z (rad/s).
        radius: radius of the spherical Earth (m); the anchor sits on it, and it
            is the reference radius of ``j2``.
        j2: the second zonal harmonic J2 of the gravity field (dimensionless),
            z the rotation axis, in J2_RANGE = [0, 1/2] (an oblate body); ``J2_EARTH`` is the Earth's value. None (the
            default) is the paper's point-mass Earth, and the force functions
            then compile to the point-mass expressions alone. A number is a
            dynamic leaf (differentiable, vmappable): ``j2=0.0`` gives the
            point-mass results to the last bit through the J2 code path, so
            derivatives with respect to J2 at zero exist. (Why None and not a
            0.0 default: the J2 arithmetic doubled the cost of the equilibrium
            march's scan step; docs/perturbations.md.)
    """

    mu: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=MU_EARTH)
    omega: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=OMEGA_EARTH)
    radius: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=RADIUS_EARTH)
    j2: Float[Array, ""] | None = eqx.field(converter=_optional_array, default=None)

    def __check_init__(self):
        check_positive("Earth.mu", self.mu, "m^3/s^2")
        check_positive("Earth.omega", self.omega, "rad/s")
        check_positive("Earth.radius", self.radius, "m")
        if self.j2 is not None:
            check_finite("Earth.j2", self.j2)
            check_range("Earth.j2", self.j2, *J2_RANGE)

    @property
    def has_j2(self) -> bool:
        """Whether the J2 code path is on (``j2`` is a number, possibly 0)."""
        return self.j2 is not None

    @property
    def geo_radius(self) -> Float[Array, ""]:
        """Radius of the synchronous orbit in the equatorial plane (m).

        The root of omega^2 r = (mu / r^2) (1 + 1.5 J2 (R / r)^2); with J2 = 0
        it is (mu / omega^2)^(1/3) exactly. The fixed-point iteration contracts
        by about J2 (R / r)^2 per step (2.5e-5 for the Earth, 0.012 at J2 = 1/2,
        the top of J2_RANGE), so eight steps reach round-off over the range.
        """
        r = (self.mu / self.omega**2) ** (1.0 / 3.0)
        if self.j2 is None:
            return r
        for _ in range(8):
            r = (self.mu * (1.0 + 1.5 * self.j2 * (self.radius / r) ** 2) / self.omega**2) ** (1.0 / 3.0)
        return r
