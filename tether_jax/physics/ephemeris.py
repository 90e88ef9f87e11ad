"""Analytic low-precision ephemeris of the Moon and the Sun, in JAX (MODEL.md section 9).

Differentiable and jit-able functions of time. Positions are geocentric, in the
mean equator and equinox of date (the frame of the series below; nutation,
at most 17 arcsec, is left out), and are turned into the Earth-fixed frame with
the Greenwich mean sidereal time. At the precision of these series that frame
is the ITRS (the true-equator, Earth-rotation-angle and polar-motion
corrections are all below 20 arcsec).

* Moon: Meeus, *Astronomical Algorithms* (2nd ed., 1998), chapter 47: the
  ELP-2000/82 main problem truncated to the 60 longitude/distance and 60
  latitude terms of his Tables 47.A and 47.B, with his additive terms (A1, A2,
  A3) and the eccentricity factor E. Meeus states about 10 arcsec in
  longitude and 4 arcsec in latitude.
* Sun: Meeus chapter 25, the low-accuracy solution (mean elements and the
  equation of the centre, about 0.01 deg): the geometric position, without
  aberration.
* Sidereal time: Meeus (12.4), the IAU 1982 GMST, with UT1 = UTC.

Time scales: the series take TT; :func:`utc_to_tt` converts a UTC date with
the leap-second table below (TT - UTC = 32.184 s + TAI - UTC). UT1 is taken
equal to UTC (|UT1 - UTC| < 0.9 s, 14 arcsec of Earth rotation).

The accuracy against astropy's built-in ephemeris at several dates is a test
(tests/test_ephemeris.py) and is stated in docs/perturbations.md.

Units: SI (m, s, rad), except where a name says otherwise (days, deg).
"""

from __future__ import annotations

import datetime as _dt

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = [
    "AU",
    "J2000_JD",
    "MU_MOON",
    "MU_SUN",
    "earth_fixed",
    "gmst",
    "mean_obliquity",
    "moon_ecliptic",
    "moon_position",
    "sun_ecliptic",
    "sun_position",
    "utc_to_tt",
]

#: Julian date of the epoch J2000.0 (2000-01-01 12:00 TT).
J2000_JD = 2451545.0
#: The astronomical unit (m, IAU 2012).
AU = 149_597_870_700.0
#: Gravitational parameters of the Moon and the Sun (m^3/s^2, MODEL.md 9).
MU_MOON = 4.9028e12
MU_SUN = 1.32712440018e20
_DEG = np.pi / 180.0
_ARCSEC = _DEG / 3600.0

# TAI - UTC (s) from each date on (IERS Bulletin C); valid from 1972 until the next leap second.
_LEAP_SECONDS = (
    ("1972-01-01", 10), ("1972-07-01", 11), ("1973-01-01", 12), ("1974-01-01", 13),
    ("1975-01-01", 14), ("1976-01-01", 15), ("1977-01-01", 16), ("1978-01-01", 17),
    ("1979-01-01", 18), ("1980-01-01", 19), ("1981-07-01", 20), ("1982-07-01", 21),
    ("1983-07-01", 22), ("1985-07-01", 23), ("1988-01-01", 24), ("1990-01-01", 25),
    ("1991-01-01", 26), ("1992-07-01", 27), ("1993-07-01", 28), ("1994-07-01", 29),
    ("1996-01-01", 30), ("1997-07-01", 31), ("1999-01-01", 32), ("2006-01-01", 33),
    ("2009-01-01", 34), ("2012-07-01", 35), ("2015-07-01", 36), ("2017-01-01", 37),
)  # fmt: skip


def utc_to_tt(epoch: str | _dt.datetime) -> tuple[float, float]:
    """(TT days since J2000.0, TT - UTC in s) of a UTC date, ISO text or a naive/UTC datetime.

    Plain Python, run once when a :class:`tether_jax.physics.tides.Tides` is built.
    Dates before 1972 are refused (no leap-second table there).
    """
    if isinstance(epoch, str):
        try:
            when = _dt.datetime.fromisoformat(epoch.strip().replace("Z", "+00:00"))
        except ValueError:
            raise ValueError(
                f"epoch = {epoch!r} is invalid: give an ISO 8601 UTC date, e.g. 2026-03-20T00:00"
            ) from None
    elif isinstance(epoch, _dt.datetime):
        when = epoch
    else:
        raise ValueError(f"epoch = {epoch!r} is invalid: give an ISO 8601 UTC date or a datetime")
    if when.tzinfo is not None:
        when = when.astimezone(_dt.UTC).replace(tzinfo=None)
    if when.year < 1972:
        raise ValueError(
            f"epoch = {epoch!r} is invalid: dates before 1972 (no leap-second table) are not supported"
        )
    tai_utc = 10
    for day, value in _LEAP_SECONDS:
        if when >= _dt.datetime.fromisoformat(day):
            tai_utc = value
    tt_utc = 32.184 + tai_utc
    # TT has no leap seconds: its date, written as a naive datetime, is the UTC
    # one plus TT - UTC, and naive differences of TT dates are exact.
    utc_days = (when - _dt.datetime(2000, 1, 1, 12, 0, 0)) / _dt.timedelta(days=1)
    return utc_days + tt_utc / 86400.0, tt_utc


# ---------------------------------------------------------------- the Moon (Meeus ch. 47)
# Table 47.A: multiples of (D, M, M', F); longitude (1e-6 deg, sine) and distance (1e-3 km, cosine).
_MOON_LR = np.array([
    [0, 0, 1, 0, 6288774, -20905355], [2, 0, -1, 0, 1274027, -3699111],
    [2, 0, 0, 0, 658314, -2955968], [0, 0, 2, 0, 213618, -569925],
    [0, 1, 0, 0, -185116, 48888], [0, 0, 0, 2, -114332, -3149],
    [2, 0, -2, 0, 58793, 246158], [2, -1, -1, 0, 57066, -152138],
    [2, 0, 1, 0, 53322, -170733], [2, -1, 0, 0, 45758, -204586],
    [0, 1, -1, 0, -40923, -129620], [1, 0, 0, 0, -34720, 108743],
    [0, 1, 1, 0, -30383, 104755], [2, 0, 0, -2, 15327, 10321],
    [0, 0, 1, 2, -12528, 0], [0, 0, 1, -2, 10980, 79661],
    [4, 0, -1, 0, 10675, -34782], [0, 0, 3, 0, 10034, -23210],
    [4, 0, -2, 0, 8548, -21636], [2, 1, -1, 0, -7888, 24208],
    [2, 1, 0, 0, -6766, 30824], [1, 0, -1, 0, -5163, -8379],
    [1, 1, 0, 0, 4987, -16675], [2, -1, 1, 0, 4036, -12831],
    [2, 0, 2, 0, 3994, -10445], [4, 0, 0, 0, 3861, -11650],
    [2, 0, -3, 0, 3665, 14403], [0, 1, -2, 0, -2689, -7003],
    [2, 0, -1, 2, -2602, 0], [2, -1, -2, 0, 2390, 10056],
    [1, 0, 1, 0, -2348, 6322], [2, -2, 0, 0, 2236, -9884],
    [0, 1, 2, 0, -2120, 5751], [0, 2, 0, 0, -2069, 0],
    [2, -2, -1, 0, 2048, -4950], [2, 0, 1, -2, -1773, 4130],
    [2, 0, 0, 2, -1595, 0], [4, -1, -1, 0, 1215, -3958],
    [0, 0, 2, 2, -1110, 0], [3, 0, -1, 0, -892, 3258],
    [2, 1, 1, 0, -810, 2616], [4, -1, -2, 0, 759, -1897],
    [0, 2, -1, 0, -713, -2117], [2, 2, -1, 0, -700, 2354],
    [2, 1, -2, 0, 691, 0], [2, -1, 0, -2, 596, 0],
    [4, 0, 1, 0, 549, -1423], [0, 0, 4, 0, 537, -1117],
    [4, -1, 0, 0, 520, -1571], [1, 0, -2, 0, -487, -1739],
    [2, 1, 0, -2, -399, 0], [0, 0, 2, -2, -381, -4421],
    [1, 1, 1, 0, 351, 0], [3, 0, -2, 0, -340, 0],
    [4, 0, -3, 0, 330, 0], [2, -1, 2, 0, 327, 0],
    [0, 2, 1, 0, -323, 1165], [1, 1, -1, 0, 299, 0],
    [2, 0, 3, 0, 294, 0], [2, 0, -1, -2, 0, 8752],
], dtype=np.float64)  # fmt: skip
# Table 47.B: multiples of (D, M, M', F); latitude (1e-6 deg, sine).
_MOON_B = np.array([
    [0, 0, 0, 1, 5128122], [0, 0, 1, 1, 280602], [0, 0, 1, -1, 277693],
    [2, 0, 0, -1, 173237], [2, 0, -1, 1, 55413], [2, 0, -1, -1, 46271],
    [2, 0, 0, 1, 32573], [0, 0, 2, 1, 17198], [2, 0, 1, -1, 9266],
    [0, 0, 2, -1, 8822], [2, -1, 0, -1, 8216], [2, 0, -2, -1, 4324],
    [2, 0, 1, 1, 4200], [2, 1, 0, -1, -3359], [2, -1, -1, 1, 2463],
    [2, -1, 0, 1, 2211], [2, -1, -1, -1, 2065], [0, 1, -1, -1, -1870],
    [4, 0, -1, -1, 1828], [0, 1, 0, 1, -1794], [0, 0, 0, 3, -1749],
    [0, 1, -1, 1, -1565], [1, 0, 0, 1, -1491], [0, 1, 1, 1, -1475],
    [0, 1, 1, -1, -1410], [0, 1, 0, -1, -1344], [1, 0, 0, -1, -1335],
    [0, 0, 3, 1, 1107], [4, 0, 0, -1, 1021], [4, 0, -1, 1, 833],
    [0, 0, 1, -3, 777], [4, 0, -2, 1, 671], [2, 0, 0, -3, 607],
    [2, 0, 2, -1, 596], [2, -1, 1, -1, 491], [2, 0, -2, 1, -451],
    [0, 0, 3, -1, 439], [2, 0, 2, 1, 422], [2, 0, -3, -1, 421],
    [2, 1, -1, 1, -366], [2, 1, 0, 1, -351], [4, 0, 0, 1, 331],
    [2, -1, 1, 1, 315], [2, -2, 0, -1, 302], [0, 0, 1, 3, -283],
    [2, 1, 1, -1, -229], [1, 1, 0, -1, 223], [1, 1, 0, 1, 223],
    [0, 1, -2, -1, -220], [2, 1, -1, -1, -220], [1, 0, 1, 1, -185],
    [2, -1, -2, -1, 181], [0, 1, 2, 1, -177], [4, 0, -2, -1, 176],
    [4, -1, -1, -1, 166], [1, 0, 1, -1, -164], [4, 0, 1, -1, 132],
    [1, 0, -1, -1, -119], [4, -1, 0, -1, 115], [2, -2, 0, 1, 107],
], dtype=np.float64)  # fmt: skip


def _poly(t, *c):
    """c0 + c1 t + c2 t^2 + ... (Horner)."""
    out = jnp.zeros_like(t) + c[-1]
    for ci in reversed(c[:-1]):
        out = out * t + ci
    return out


def _eccentricity_powers(m_multiple, e):
    """E^|m| for the multiples of the Sun's mean anomaly M in a table (Meeus 47.6)."""
    k = np.abs(m_multiple)
    return jnp.where(k == 1, e, jnp.where(k == 2, e * e, 1.0))


def moon_ecliptic(tt_days) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """(longitude, latitude, distance) of the Moon: rad, rad, m; mean ecliptic and equinox of date.

    ``tt_days``: TT days since J2000.0 (Meeus chapter 47, his Tables 47.A-B in full).
    """
    t = jnp.asarray(tt_days) / 36525.0
    lp = _poly(t, 218.3164477, 481267.88123421, -0.0015786, 1 / 538841, -1 / 65194000) * _DEG
    d = _poly(t, 297.8501921, 445267.1114034, -0.0018819, 1 / 545868, -1 / 113065000) * _DEG
    m = _poly(t, 357.5291092, 35999.0502909, -0.0001536, 1 / 24490000) * _DEG
    mp = _poly(t, 134.9633964, 477198.8675055, 0.0087414, 1 / 69699, -1 / 14712000) * _DEG
    f = _poly(t, 93.2720950, 483202.0175233, -0.0036539, -1 / 3526000, 1 / 863310000) * _DEG
    a1 = (119.75 + 131.849 * t) * _DEG
    a2 = (53.09 + 479264.290 * t) * _DEG
    a3 = (313.45 + 481266.484 * t) * _DEG
    e = 1.0 - 0.002516 * t - 0.0000074 * t * t
    args = jnp.stack([d, m, mp, f], axis=-1)  # (..., 4)

    arg_lr = args @ jnp.asarray(_MOON_LR[:, :4].T)
    ecc_lr = _eccentricity_powers(_MOON_LR[:, 1], e[..., None])
    sum_l = jnp.sum(ecc_lr * _MOON_LR[:, 4] * jnp.sin(arg_lr), axis=-1)
    sum_r = jnp.sum(ecc_lr * _MOON_LR[:, 5] * jnp.cos(arg_lr), axis=-1)
    arg_b = args @ jnp.asarray(_MOON_B[:, :4].T)
    ecc_b = _eccentricity_powers(_MOON_B[:, 1], e[..., None])
    sum_b = jnp.sum(ecc_b * _MOON_B[:, 4] * jnp.sin(arg_b), axis=-1)
    # Meeus's additive terms (Venus, Jupiter and the flattening of the Earth).
    sum_l = sum_l + 3958 * jnp.sin(a1) + 1962 * jnp.sin(lp - f) + 318 * jnp.sin(a2)
    sum_b = (
        sum_b
        - 2235 * jnp.sin(lp)
        + 382 * jnp.sin(a3)
        + 175 * jnp.sin(a1 - f)
        + 175 * jnp.sin(a1 + f)
        + 127 * jnp.sin(lp - mp)
        - 115 * jnp.sin(lp + mp)
    )
    longitude = lp + sum_l * 1e-6 * _DEG
    latitude = sum_b * 1e-6 * _DEG
    distance = (385000.56 + sum_r * 1e-3) * 1e3
    return longitude, latitude, distance


def sun_ecliptic(tt_days) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """(longitude, latitude = 0, distance) of the Sun: rad, rad, m; mean ecliptic and equinox of date.

    Meeus chapter 25, low accuracy (about 0.01 deg): the geometric position
    (no aberration), from the mean longitude, mean anomaly and the equation of
    the centre.
    """
    t = jnp.asarray(tt_days) / 36525.0
    l0 = _poly(t, 280.46646, 36000.76983, 0.0003032) * _DEG
    m = _poly(t, 357.52911, 35999.05029, -0.0001537) * _DEG
    ecc = _poly(t, 0.016708634, -0.000042037, -0.0000001267)
    centre = (
        _poly(t, 1.914602, -0.004817, -0.000014) * jnp.sin(m)
        + _poly(t, 0.019993, -0.000101) * jnp.sin(2 * m)
        + 0.000289 * jnp.sin(3 * m)
    ) * _DEG
    nu = m + centre
    distance = 1.000001018 * (1 - ecc * ecc) / (1 + ecc * jnp.cos(nu)) * AU
    return l0 + centre, jnp.zeros_like(t), distance


def mean_obliquity(tt_days) -> Float[Array, "..."]:
    """Mean obliquity of the ecliptic (rad), IAU 1980 (Meeus 22.2)."""
    t = jnp.asarray(tt_days) / 36525.0
    return _poly(t, 84381.448, -46.8150, -0.00059, 0.001813) * _ARCSEC


def _equatorial(longitude, latitude, distance, obliquity) -> Float[Array, "... 3"]:
    """Ecliptic (lon, lat, distance) to equatorial Cartesian coordinates of the same equinox."""
    cb = jnp.cos(latitude)
    x = cb * jnp.cos(longitude)
    y_ecl = cb * jnp.sin(longitude)
    z_ecl = jnp.sin(latitude)
    ce, se = jnp.cos(obliquity), jnp.sin(obliquity)
    return distance[..., None] * jnp.stack([x, ce * y_ecl - se * z_ecl, se * y_ecl + ce * z_ecl], axis=-1)


def moon_position(tt_days) -> Float[Array, "... 3"]:
    """Geocentric position of the Moon (m), mean equator and equinox of date."""
    return _equatorial(*moon_ecliptic(tt_days), mean_obliquity(tt_days))


def sun_position(tt_days) -> Float[Array, "... 3"]:
    """Geocentric position of the Sun (m), mean equator and equinox of date."""
    return _equatorial(*sun_ecliptic(tt_days), mean_obliquity(tt_days))


def gmst(ut1_days) -> Float[Array, "..."]:
    """Greenwich mean sidereal time (rad, not reduced) at UT1 days since J2000.0 (Meeus 12.4).

    The whole-turn part of 360.9856... deg/day is split off first, so the
    float64 angle keeps its precision decades from J2000.
    """
    d = jnp.asarray(ut1_days)
    t = d / 36525.0
    # 360.98564736629 d = 360 (d - floor(d)) + 0.98564736629 d + whole turns.
    frac = d - jnp.floor(d)
    deg = 280.46061837 + 360.0 * frac + 0.98564736629 * d + 0.000387933 * t * t - t * t * t / 38710000.0
    return deg * _DEG


def earth_fixed(position: Float[Array, "... 3"], angle) -> Float[Array, "... 3"]:
    """``position`` seen in a frame turned by ``angle`` (rad) about z: R_z(-angle) position."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y, z = position[..., 0], position[..., 1], position[..., 2]
    return jnp.stack([c * x + s * y, -s * x + c * y, z], axis=-1)
