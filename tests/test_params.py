"""Bad input is refused before compilation, with the field, value and range."""

from __future__ import annotations

import math

import pytest

import tether_jax as tj


@pytest.mark.parametrize(
    "field, value",
    [
        ("design_stress", -1.0),
        ("design_stress", 0.0),
        ("youngs_modulus", 0.0),
        ("density", -1100.0),
        ("anchor_area", 0.0),
        ("length", -5.0),
        ("design_stress", math.nan),
        ("length", math.inf),
        ("damping_time", -1.0),
    ],
)
def test_bad_parameter_names_field_value_and_range(field, value):
    with pytest.raises(ValueError) as info:
        tj.TetherParams(**{field: value})
    msg = str(info.value)
    assert f"TetherParams.{field}" in msg
    assert ("range" in msg) or ("finite" in msg)
    assert str(value) in msg


@pytest.mark.parametrize("n", [1, 0, -3, 2.5, True])
def test_bad_segment_count(n):
    with pytest.raises(ValueError, match="n_segments"):
        tj.TetherParams(n_segments=n)


@pytest.mark.parametrize("lat", [91.0, -90.5, math.nan, math.inf])
def test_bad_latitude(lat):
    with pytest.raises(ValueError, match=r"latitude_deg .* \[-90.0, 90.0\]"):
        tj.solve_equilibrium(tj.TetherParams(n_segments=8), lat)


def test_bad_earth_constant():
    with pytest.raises(ValueError, match="Earth.mu"):
        tj.Earth(mu=-1.0)


def test_defaults_are_the_paper_case():
    p = tj.TetherParams.paper()
    assert float(p.design_stress) == 60e9 and float(p.youngs_modulus) == 1000e9
    assert float(p.density) == 1100 and float(p.anchor_area) == 5e-6
    assert float(p.length) == 1e8 and p.n_segments == 1000
    rest = p.spring_rest_lengths
    assert rest.shape == (1001,)
    assert float(rest[0]) == 50e3 and float(rest[1]) == 100e3 and float(rest[-1]) == 50e3
    assert math.isclose(float(p.earth.geo_radius), 42164.17e3, rel_tol=1e-5)
