"""The analytic Moon and Sun of tether_jax.physics.ephemeris against Meeus's worked examples and astropy.

Stated accuracy (docs/perturbations.md), held here at 1990-2035:
- Moon against astropy's get_body (built-in ephemeris, the apparent position
  in the ITRS): direction within 15 arcsec, distance within 50 km. astropy's
  built-in Moon is ERFA's moon98, the same Meeus series: this checks our
  implementation, time scales and frame rotations; the series' own error
  (Meeus: about 10 arcsec, 4 arcsec in latitude) is on top.
- Sun against astropy's get_body: direction within 60 arcsec (astropy's is
  the apparent direction, 20.5 arcsec of aberration behind our geometric
  one), against its geometric position (ERFA epv00, VSOP87-based, an
  independent theory) within 30 arcsec; distance within 1e-4 relative.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tether_jax.physics import ephemeris as ep

DATES = (
    "1990-06-01T00:00",
    "2000-01-01T12:00",
    "2010-03-15T06:00",
    "2020-09-30T18:30",
    "2026-03-20T00:00",
    "2035-07-04T12:00",
)


def _deg(x):
    return float(np.rad2deg(float(x))) % 360.0


def test_moon_meeus_example_47a():
    """1992 April 12, 0h TD: lambda 133.162655 deg, beta -3.229126 deg, Delta 368409.7 km."""
    lon, lat, dist = ep.moon_ecliptic(2448724.5 - ep.J2000_JD)
    assert _deg(lon) == pytest.approx(133.162655, abs=2e-6)
    assert float(np.rad2deg(float(lat))) == pytest.approx(-3.229126, abs=2e-6)
    assert float(dist) / 1e3 == pytest.approx(368409.7, abs=0.1)


def test_sun_meeus_example_25a():
    """1992 October 13, 0h TD: true longitude 199.90988 deg, R 0.99766 AU."""
    lon, lat, dist = ep.sun_ecliptic(2448908.5 - ep.J2000_JD)
    assert _deg(lon) == pytest.approx(199.90988, abs=2e-5)
    assert float(lat) == 0.0
    assert float(dist) / ep.AU == pytest.approx(0.99766, abs=1e-5)


def test_sidereal_time_and_obliquity_meeus_examples():
    """Example 12.a/b: GMST 197.693195 deg at 1987-04-10 0h UT, 128.7378734 deg at 19:21 UT;
    example 22.a: mean obliquity 23 deg 26' 27.407" on the same day."""
    assert _deg(ep.gmst(2446895.5 - ep.J2000_JD)) == pytest.approx(197.693195, abs=1e-6)
    assert _deg(ep.gmst(2446896.30625 - ep.J2000_JD)) == pytest.approx(128.7378734, abs=1e-6)
    eps = float(np.rad2deg(float(ep.mean_obliquity(2446895.5 - ep.J2000_JD))))
    assert eps == pytest.approx(23 + 26 / 60 + 27.407 / 3600, abs=0.002 / 3600)


def test_positions_are_differentiable_in_time():
    """d(position)/dt by autodiff against central differences; the Moon moves about 1 km/s."""
    t0 = 9500.3
    for fn in (ep.moon_position, ep.sun_position):
        vel = np.asarray(jax.jit(jax.jacfwd(fn))(jnp.asarray(t0))) / 86400.0  # m/s
        h = 1e-3
        pos = jax.jit(fn)
        fd = (np.asarray(pos(t0 + h)) - np.asarray(pos(t0 - h))) / (2 * h * 86400.0)
        np.testing.assert_allclose(vel, fd, rtol=1e-6, atol=1e-6 * np.linalg.norm(fd))
        if fn is ep.moon_position:
            assert 900.0 < np.linalg.norm(vel) < 1150.0


def test_utc_to_tt_and_bad_epochs():
    tt, dtt = ep.utc_to_tt("2000-01-01T11:58:55.816")
    assert abs(tt) * 86400 < 1e-6 and dtt == 64.184
    assert ep.utc_to_tt("2026-03-20T00:00")[1] == 69.184
    assert ep.utc_to_tt("2026-03-20T00:00Z") == ep.utc_to_tt("2026-03-20T00:00")
    with pytest.raises(ValueError, match="ISO 8601"):
        ep.utc_to_tt("20th of March")
    with pytest.raises(ValueError, match="before 1972"):
        ep.utc_to_tt("1960-01-01")


@pytest.fixture(scope="module")
def astropy_reference():
    pytest.importorskip("astropy")
    import astropy.units as u
    import erfa
    from astropy.coordinates import ITRS, get_body, get_body_barycentric, solar_system_ephemeris
    from astropy.time import Time
    from astropy.utils import iers

    out = {}
    # No downloads (the bundled IERS tables), and dates past them (2035) only warn: UT1 - UTC is
    # then taken as 0, an error of less than 0.9 s (14 arcsec), well inside the tolerances.
    with (
        iers.conf.set_temp("auto_download", False),
        iers.conf.set_temp("iers_degraded_accuracy", "warn"),
        warnings.catch_warnings(),
        solar_system_ephemeris.set("builtin"),
    ):
        warnings.simplefilter("ignore")
        for date in DATES:
            t = Time(date, scale="utc")
            c2t = erfa.c2t06a(
                t.tt.jd1, t.tt.jd2, t.ut1.jd1, t.ut1.jd2, 0.0, 0.0
            )  # GCRS -> ITRS, no polar motion
            for body in ("moon", "sun"):
                apparent = get_body(body, t).transform_to(ITRS(obstime=t)).cartesian.xyz.to(u.m).value
                geometric = (
                    (get_body_barycentric(body, t) - get_body_barycentric("earth", t)).xyz.to(u.m).value
                )
                out[date, body] = (np.asarray(apparent), c2t @ np.asarray(geometric), t.tt.jd - ep.J2000_JD)
    return out


def _ours_earth_fixed(date, body):
    tt, tt_utc = ep.utc_to_tt(date)
    fn = ep.moon_position if body == "moon" else ep.sun_position
    return np.asarray(ep.earth_fixed(fn(tt), ep.gmst(tt - tt_utc / 86400.0))), tt


def _angle_arcsec(a, b):
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0))) * 3600.0)


@pytest.mark.parametrize("date", DATES)
def test_against_astropy_builtin_ephemeris(astropy_reference, date):
    """Earth-fixed positions (ours: Meeus series + GMST; astropy: get_body -> ITRS) at the stated tolerances."""
    for body, tol_apparent, tol_geometric, tol_distance in (
        ("moon", 15.0, 15.0, 50e3),
        ("sun", 60.0, 30.0, 1e-4 * ep.AU),
    ):
        apparent, geometric, tt_astropy = astropy_reference[date, body]
        ours, tt = _ours_earth_fixed(date, body)
        assert abs(tt - tt_astropy) * 86400.0 < 1e-4  # our UTC -> TT agrees with astropy's
        assert _angle_arcsec(ours, apparent) < tol_apparent, body
        assert _angle_arcsec(ours, geometric) < tol_geometric, body
        assert abs(np.linalg.norm(ours) - np.linalg.norm(apparent)) < tol_distance, body
