"""Lunisolar tides: the third-body perturbation of MODEL.md section 9, off by default.

A :class:`Tides` module says which bodies pull, from which epoch, and where the
anchor meridian is on the real Earth. It travels in
``TetherParams.tides`` and ``TetherSystem.tides``, so every vector field built
from a system (the free tether today, the elevator's later) reaches the same
:meth:`Tides.acceleration`, and the one formula, :func:`tether_jax.physics.forces.third_body_tide`.

Time: the simulator's t (s) is counted from the epoch. The bodies' positions
come from :mod:`tether_jax.physics.ephemeris` at TT = epoch + t, in the mean equator
and equinox of date, and are turned into the model's rotating frame by the
angle ``GMST(epoch) + longitude + omega_E t``: the frame's x axis is the
anchor's meridian, at east longitude ``longitude`` (0: Greenwich), and the
frame turns at the model's omega_E, as the Earth does against inertial space;
the series' equinox of date precesses by 50 arcsec a year against that, so
the bodies drift by 4 arcsec in a month from where GMST would put them
(tested; the series themselves are good to about 10 arcsec).

Tides are a forcing, not part of the static balance: the equilibrium and the
modal analysis stay tide-free (the tidal acceleration, at most 2e-5 m/s^2 at
the counterweight, moves with the Moon and the Sun, so there is no static
state to linearise about); the simulator adds them to the vector field, which
then depends on time.
"""

from __future__ import annotations

import datetime as _dt
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_finite, check_positive, check_range
from . import ephemeris, forces
from .constants import Earth

__all__ = ["DEFAULT_EPOCH", "Tides"]

#: The default epoch of the studies: the March equinox of 2026 (UTC).
DEFAULT_EPOCH = "2026-03-20T00:00"


class Tides(eqx.Module):
    """Tidal forcing by the Moon and/or the Sun from an epoch (MODEL.md 9).

    Build it with :meth:`at` from a UTC date. Float fields are dynamic leaves
    (differentiable: the epoch, the longitude and the bodies' mu); which bodies
    pull is static, so each choice compiles its own vector field.

    Attributes:
        epoch_tt_days: TT days since J2000.0 at simulation time t = 0.
        tt_minus_ut1: TT - UT1 at the epoch (s); UT1 = UTC is assumed.
        longitude: east longitude of the anchor meridian, the frame's x axis (rad).
        mu_moon, mu_sun: gravitational parameters (m^3/s^2).
        moon, sun: which bodies pull (static).
        epoch_utc: the epoch as given (static; for output metadata).
    """

    epoch_tt_days: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    tt_minus_ut1: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=69.184)
    longitude: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)
    mu_moon: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=ephemeris.MU_MOON)
    mu_sun: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=ephemeris.MU_SUN)
    moon: bool = eqx.field(static=True, default=True)
    sun: bool = eqx.field(static=True, default=True)
    epoch_utc: str = eqx.field(static=True, default="")

    def __check_init__(self):
        check_finite("Tides.epoch_tt_days", self.epoch_tt_days, "days")
        check_finite("Tides.tt_minus_ut1", self.tt_minus_ut1, "s")
        check_finite("Tides.longitude", self.longitude, "rad")
        check_positive("Tides.mu_moon", self.mu_moon, "m^3/s^2")
        check_positive("Tides.mu_sun", self.mu_sun, "m^3/s^2")
        if not isinstance(self.moon, bool) or not isinstance(self.sun, bool):
            raise ValueError("Tides.moon and Tides.sun must be True or False")
        if not (self.moon or self.sun):
            raise ValueError("Tides with neither moon nor sun: use tides=None for no tides")

    @classmethod
    def at(
        cls,
        epoch: str | _dt.datetime = DEFAULT_EPOCH,
        *,
        moon: bool = True,
        sun: bool = True,
        longitude_deg: float = 0.0,
    ) -> Tides:
        """Tides from a UTC ``epoch`` (ISO 8601 text or datetime), anchor meridian at ``longitude_deg`` east."""
        check_range("longitude_deg", longitude_deg, -360.0, 360.0, "deg")
        tt_days, tt_utc = ephemeris.utc_to_tt(epoch)
        label = epoch if isinstance(epoch, str) else epoch.isoformat()
        return cls(
            epoch_tt_days=tt_days,
            tt_minus_ut1=tt_utc,
            longitude=math.radians(float(longitude_deg)),
            moon=moon,
            sun=sun,
            epoch_utc=label,
        )

    @property
    def bodies_label(self) -> str:
        return "+".join(name for name, on in (("moon", self.moon), ("sun", self.sun)) if on)

    def metadata(self) -> dict:
        """A JSON-ready description (for output files)."""
        return {
            "epoch_utc": self.epoch_utc,
            "epoch_tt_days_since_j2000": float(self.epoch_tt_days),
            "bodies": self.bodies_label,
            "anchor_longitude_deg": float(jnp.rad2deg(self.longitude)),
            "ephemeris": "Meeus ch. 47 Moon (60+60 terms), ch. 25 Sun; GMST (IAU 1982), UT1 = UTC",
        }

    def frame_angle(self, t, earth: Earth) -> Float[Array, ""]:
        """Angle (rad) from the equinox of date to the frame's x axis at time t (s)."""
        ut1_days = self.epoch_tt_days - self.tt_minus_ut1 / 86400.0
        return ephemeris.gmst(ut1_days) + self.longitude + earth.omega * t

    def body_positions(self, t, earth: Earth) -> list[tuple[Float[Array, ""], Float[Array, "3"]]]:
        """[(mu, position in the rotating frame (m))] of the bodies that pull, at time t (s)."""
        tt = self.epoch_tt_days + t / 86400.0
        angle = self.frame_angle(t, earth)
        out = []
        if self.moon:
            out.append((self.mu_moon, ephemeris.earth_fixed(ephemeris.moon_position(tt), angle)))
        if self.sun:
            out.append((self.mu_sun, ephemeris.earth_fixed(ephemeris.sun_position(tt), angle)))
        return out

    def acceleration(
        self, r: Float[Array, "... 3"], t, earth: Earth, axis: int = -1
    ) -> Float[Array, "... 3"]:
        """Sum of the bodies' tidal accelerations at positions ``r`` (rotating frame) and time t (m/s^2)."""
        total = None
        for mu, r_body in _materialised(self.body_positions(t, earth)):
            a = forces.third_body_tide(r, r_body, mu, axis)
            total = a if total is None else total + a
        return total


def _materialised(tree):
    """``tree``, computed once: XLA may not fuse its producers into its consumers.

    The bodies' positions are a few scalars made of some 250 sines; fused into
    the per-node loops of the vector field, XLA's CPU compiler evaluated them
    once per node (6x the cost of a step at n = 1000, measured). A conditional
    is a fusion boundary it keeps (as in :mod:`tether_jax.integrate.solvers`); both
    branches are the identity.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    flat = jnp.concatenate([jnp.ravel(x) for x in leaves])
    flat = jax.lax.cond(jnp.isnan(flat[0]), lambda x: x, lambda x: x, flat)
    out, i = [], 0
    for x in leaves:
        size = int(np.prod(jnp.shape(x)))
        out.append(jnp.reshape(flat[i : i + size], jnp.shape(x)))
        i += size
    return jax.tree_util.tree_unflatten(treedef, out)
