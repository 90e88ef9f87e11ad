"""Earth constants (MODEL.md section 1) as a validated, differentiable module."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._validate import check_positive

#: Earth's sidereal rotation rate (rad/s).
OMEGA_EARTH = 7.2921150e-5
#: Earth's gravitational parameter (m^3/s^2).
MU_EARTH = 3.986004418e14
#: Equatorial radius of the spherical Earth (m).
RADIUS_EARTH = 6378.137e3


class Earth(eqx.Module):
    """The central body and the rotating frame.

    Every field is a dynamic float64 leaf, so results can be differentiated
    with respect to the constants too.

    Attributes:
        mu: gravitational parameter (m^3/s^2).
        omega: rotation rate of the frame about +Z (rad/s).
        radius: radius of the spherical Earth (m); the anchor sits on it.
    """

    mu: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=MU_EARTH)
    omega: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=OMEGA_EARTH)
    radius: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=RADIUS_EARTH)

    def __check_init__(self):
        check_positive("Earth.mu", self.mu, "m^3/s^2")
        check_positive("Earth.omega", self.omega, "rad/s")
        check_positive("Earth.radius", self.radius, "m")

    @property
    def geo_radius(self) -> Float[Array, ""]:
        """Radius of the geostationary orbit, (mu / omega^2)^(1/3) (m)."""
        return (self.mu / self.omega**2) ** (1.0 / 3.0)
