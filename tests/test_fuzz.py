"""A fuzzed boundary: over wide random inputs, every call raises a named error or returns physics.

Each property draws parameters far outside the paper's case (stress, modulus,
density, area, length, latitude, damping, perturbations, step sizes) and
accepts exactly two outcomes: one of the library's named exceptions with a
one-line message, or a result that passes an independent NumPy check (node
force balance from the returned positions, areas and masses; positive,
finite masses; an outward counterweight; a conserved or non-increasing
Jacobi integral recomputed from the saved states). n is fixed per test and
every parameter is an array leaf, so one compilation serves all examples.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

import tether_jax as tj
from tether_jax.integrate.diagnosis import SimulationError

MU, OMEGA, RE = 3.986004418e14, 7.2921150e-5, 6378.137e3
R_GEO = (MU / OMEGA**2) ** (1 / 3)
N_EQ = 24


def fast(max_examples):
    """Few examples, no deadline (the first example compiles), database off (no .hypothesis/ folder)."""
    return settings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
        print_blob=True,
    )


def log_uniform(lo, hi):
    return st.floats(np.log10(lo), np.log10(hi)).map(lambda e: float(10.0**e))


params_strategy = st.fixed_dictionaries(
    {
        "design_stress": log_uniform(5e8, 5e11),
        "youngs_modulus": log_uniform(1e10, 1e16),
        "density": log_uniform(100.0, 2e4),
        "anchor_area": log_uniform(1e-9, 1e-2),
        "length": log_uniform(1e7, 1e9),
    }
)
latitudes = st.floats(-89.5, 89.5)


def _specific_force(x):
    r = np.linalg.norm(x, axis=-1, keepdims=True)
    return -MU * x / r**3 + OMEGA**2 * x * np.array([1.0, 1.0, 0.0])


def independent_check(kw, lat, eq):
    """Raise AssertionError unless ``eq`` is a physical uniform-stress equilibrium (NumPy only).

    Built from the inputs and the returned positions and areas; the library's
    own residual, stiffness and mass arrays are not used.
    """
    sigma, modulus, rho, a1, length = (
        kw[k] for k in ("design_stress", "youngs_modulus", "density", "anchor_area", "length")
    )
    n = N_EQ
    x = np.asarray(eq.positions)
    areas = np.asarray(eq.areas)
    m_c = float(eq.counterweight_mass)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(areas)) and np.isfinite(m_c)
    assert np.all(areas > 0) and m_c > 0
    np.testing.assert_allclose(areas[0], a1, rtol=1e-12)
    seg = length / n
    node_m = rho * seg * (areas[:-1] + areas[1:]) / 2  # MODEL.md 2
    masses = np.append(node_m, m_c)
    rest = np.r_[seg / 2, np.full(n - 1, seg), seg / 2]
    k = modulus * areas / rest
    lat_r = np.deg2rad(lat)
    anchor = RE * np.array([np.cos(lat_r), 0.0, np.sin(lat_r)])
    d = np.diff(np.vstack([anchor, x]), axis=0)
    ln = np.linalg.norm(d, axis=1)
    tension = (k * np.maximum(ln - rest, 0.0) / ln)[:, None] * d
    force = -tension
    force[:-1] += tension[1:]
    force += masses[:, None] * _specific_force(x)
    anchor_tension = sigma * a1
    # Round-off of the absolute positions: eps |r| / (L_j strain) relative, times the taper.
    worst = np.max(np.linalg.norm(force, axis=1)) / anchor_tension
    assert worst < 1e-5, f"nodal force residual {worst:.3g} of the anchor tension"
    # every spring at the design stress
    np.testing.assert_allclose(np.linalg.norm(tension, axis=1), sigma * areas, rtol=1e-5)
    # the counterweight pulls outward along the last spring, beyond GEO
    assert np.dot(d[-1], _specific_force(x[-1])) > 0
    assert np.linalg.norm(x[-1]) > R_GEO
    # the tether clears the ground: the first spring rises above the local horizontal
    up = anchor / RE
    assert np.dot(d[0], up) >= -1e-9 * ln[0]
    droop = float(eq.droop_angle_deg)
    assert -1e-7 <= droop <= 90.0 - abs(lat) + 1e-7


NAMED = (tj.EquilibriumError, tj.LatitudeError, tj.NoEquilibriumError)


def _one_line(err):
    msg = str(err)
    assert msg and "\n" not in msg, msg
    event(f"refused: {type(err).__name__}")
    return msg


@fast(100)
@given(kw=params_strategy, lat=latitudes)
def test_equilibrium_is_physical_or_refused(kw, lat):
    p = tj.TetherParams(n_segments=N_EQ, **kw)
    try:
        eq = tj.solve_equilibrium(p, lat)
    except NAMED as err:
        note(_one_line(err))
        return
    independent_check(kw, lat, eq)
    event("physical")


KEYS = ("design_stress", "youngs_modulus", "density", "anchor_area", "length")


@eqx.filter_jit
@jax.vmap
def _sweep(leaves, lat):
    base = tj.TetherParams(n_segments=N_EQ)
    p = eqx.tree_at(lambda q: [getattr(q, k) for k in KEYS], base, [leaves[k] for k in KEYS])
    return tj.solve_equilibrium(p, lat, throw=False)


@fast(8)
@given(cases=st.lists(st.tuples(params_strategy, latitudes), min_size=6, max_size=6))
def test_vmapped_sweep_keeps_failures_as_values(cases):
    """throw=False under vmap: the batch never stops; feasible cases are physical, the rest flagged."""
    stacked = {k: jnp.asarray([c[0][k] for c in cases]) for k in KEYS}
    batch = _sweep(stacked, jnp.asarray([c[1] for c in cases]))
    for i, (kw, lat) in enumerate(cases):
        eq_i = jax.tree_util.tree_map(lambda x, i=i: x[i], batch)
        single = tj.solve_equilibrium(tj.TetherParams(n_segments=N_EQ, **kw), lat, throw=False)
        assert bool(eq_i.feasible) == bool(single.feasible)
        if bool(eq_i.feasible):
            independent_check(kw, lat, eq_i)
        event(f"sweep case {'feasible' if bool(eq_i.feasible) else 'flagged'}")


@fast(15)
@given(
    kw=st.fixed_dictionaries(
        {
            "design_stress": log_uniform(5e9, 3e11),
            "density": log_uniform(300.0, 5000.0),
            "length": log_uniform(5e7, 3e8),
        }
    )
)
def test_max_latitude_is_the_reachable_edge_or_refused(kw):
    p = tj.TetherParams(n_segments=N_EQ, **kw)
    try:
        lim = float(tj.max_latitude(p))
    except NAMED as err:
        note(_one_line(err))
        return
    assert 0.0 < lim < 90.0
    event("a maximum latitude")
    full = {"youngs_modulus": 1000e9, "anchor_area": 5e-6, **kw}
    below = lim - 0.5
    if below > 0:
        try:
            independent_check(full, below, tj.solve_equilibrium(p, below))
        except tj.NoEquilibriumError as err:  # another limit (residual, segments) may bind first
            assert "maximum reachable latitude" not in str(err)
    if lim + 0.5 < 90:
        with pytest.raises(tj.LatitudeError):
            tj.solve_equilibrium(p, lim + 0.5)


# ---------------------------------------------------------------- simulation
N_SIM = 12
SIM_P = tj.TetherParams(n_segments=N_SIM)


def numpy_jacobi(eq, disp, vel):
    """H(t) - H(eq) for saved states (T, N, 3), from the MODEL.md 3 formula in NumPy."""
    n = N_SIM
    areas = np.asarray(eq.areas)
    seg = float(SIM_P.length) / n
    masses = np.append(
        float(SIM_P.density) * seg * (areas[:-1] + areas[1:]) / 2, float(eq.counterweight_mass)
    )
    rest = np.r_[seg / 2, np.full(n - 1, seg), seg / 2]
    k = float(SIM_P.youngs_modulus) * areas / rest
    anchor = np.asarray(eq.anchor)
    ref = np.asarray(eq.positions)

    def h(x, v):
        d = np.diff(np.vstack([anchor, x]), axis=0)
        stretch = np.maximum(np.linalg.norm(d, axis=1) - rest, 0.0)
        r = np.linalg.norm(x, axis=1)
        return (
            0.5 * np.sum(masses * np.sum(v * v, axis=1))
            + 0.5 * np.sum(k * stretch**2)
            - np.sum(MU * masses / r)
            - 0.5 * OMEGA**2 * np.sum(masses * (x[:, 0] ** 2 + x[:, 1] ** 2))
        )

    h_eq = h(ref, np.zeros_like(ref))
    return np.array([h(ref + disp[t], vel[t]) - h_eq for t in range(disp.shape[0])])


@fast(30)
@given(
    lat=st.floats(-45.0, 45.0),
    damping=st.one_of(st.just(0.0), log_uniform(1e-2, 1e5)),
    offset=st.tuples(*[st.floats(-2e4, 2e4)] * 3),
    amplitude=st.one_of(st.just(0.0), log_uniform(1.0, 1e6)),
    speed=st.one_of(st.just(0.0), log_uniform(1e-3, 1e2)),
    seed=st.integers(0, 2**16),
    fixed=st.one_of(st.none(), st.floats(5.0, 600.0)),
)
def test_simulation_conserves_energy_or_stops(lat, damping, offset, amplitude, speed, seed, fixed):
    """Adaptive and fixed-step runs (stable and unstable steps): a named failure, or physics."""
    p = eqx.tree_at(lambda q: q.damping_time, SIM_P, jnp.asarray(damping))
    eq = tj.solve_equilibrium(p, lat)
    rng = np.random.default_rng(seed)
    n_nodes = N_SIM + 1
    disp = amplitude * rng.standard_normal((n_nodes, 3))
    disp[-1] += np.asarray(offset)
    vel = speed * rng.standard_normal((n_nodes, 3))
    kw = dict(chunk_duration=900.0, saves_per_chunk=6, max_steps=20_000)
    if fixed is not None:
        kw.update(solver="rk4_fixed", fixed_dt=1800.0 / round(1800.0 / fixed))  # equal steps per chunk
    try:
        sim = tj.simulate(p, eq, 1800.0, displacement=disp, velocity=vel, **kw)
    except (SimulationError, ValueError) as err:
        note(_one_line(err))
        return
    d = np.asarray(sim.displacements)
    v = np.asarray(sim.velocities)
    assert d.shape[1] == n_nodes  # every node saved (N <= 101)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(v))
    assert np.all(np.linalg.norm(np.asarray(eq.positions)[None] + d, axis=-1) >= RE)
    event(f"ran {'rk4_fixed' if fixed else 'dopri8'} {'damped' if damping else 'undamped'}")
    h = numpy_jacobi(eq, d, v)
    e0 = h[0]
    change = h - e0
    bound = 2e-3 * abs(e0) + 10.0  # the library's bound is 1e-3 and 1 J
    if damping == 0:
        assert np.max(np.abs(change)) <= bound, (np.max(np.abs(change)), e0)
    else:
        assert np.max(change) <= bound, (np.max(change), e0)
