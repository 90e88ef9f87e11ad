"""The elevator's coupling forces and contact search (MODEL.md 6), checked against independent computations."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics import elevator as el
from tether_jax.physics.climber import (
    ClimbArgs,
    climb_field,
    climb_geometry,
    point_at_distance,
    stack_climbers,
)
from tether_jax.physics.dynamics import make_reference
from tether_jax.simulation.climb_setup import initial_climb_state, paper_climber

RNG = np.random.default_rng(7)


def _bead(kink=1e-3, xi=0.3, length=1.0e5):
    """A chord along a random direction and a bead at fraction xi, kinked sideways by kink * length."""
    t = RNG.normal(size=3)
    t /= np.linalg.norm(t)
    side = np.cross(t, RNG.normal(size=3))
    side /= np.linalg.norm(side)
    r_a = RNG.normal(size=3) * 1e7
    r_b = r_a + length * t
    r_e = r_a + xi * length * t + kink * length * side
    return r_a, r_b, r_e, t


def _series_energy(stiffness, rest):
    def energy(r_e, r_a, r_b):
        s = jnp.linalg.norm(r_e - r_a) + jnp.linalg.norm(r_b - r_e) - rest
        return 0.5 * stiffness * jnp.maximum(s, 0.0) ** 2

    return energy


def test_normal_force_is_the_transverse_gradient_of_the_series_spring():
    """Away from the nodes (|q| > R_min) F_N = (I - t t^T)(-grad_e E), E = K (|q1| + |q2| - L)_+^2 / 2."""
    r_a, r_b, r_e, t = _bead(kink=2e-3, xi=0.37)
    stiffness, rest = 50.0, 0.97e5
    out = el.coupling_forces(r_e, r_a, r_b, stiffness, rest, 1000.0, drive=0.0)
    grad = np.asarray(jax.grad(_series_energy(stiffness, rest))(jnp.asarray(r_e), r_a, r_b))
    expect = -(grad - (grad @ t) * t)
    np.testing.assert_allclose(
        np.asarray(out["normal"]), expect, rtol=1e-10, atol=1e-12 * np.linalg.norm(expect)
    )
    assert abs(float(np.asarray(out["normal"]) @ t)) < 1e-9 * np.linalg.norm(expect)
    # The tension is the series spring's, (14).
    s = np.linalg.norm(r_e - r_a) + np.linalg.norm(r_b - r_e) - rest
    assert float(out["tension"]) == pytest.approx(stiffness * s, rel=1e-12)


@pytest.mark.parametrize("kink", [1e-2, 1e-3, 1e-4])
def test_node_forces_match_the_gradient_to_first_order_in_the_kink(kink):
    """The (1 - xi, xi) sharing of -F_N plus the chord force is -grad of E to first order (MODEL.md 6)."""
    r_a, r_b, r_e, _ = _bead(kink=kink, xi=0.61)
    stiffness, rest = 50.0, 0.97e5
    out = el.coupling_forces(r_e, r_a, r_b, stiffness, rest, 10.0, drive=0.0)
    energy = _series_energy(stiffness, rest)
    ga = np.asarray(jax.grad(energy, argnums=1)(r_e, jnp.asarray(r_a), r_b))
    gb = np.asarray(jax.grad(energy, argnums=2)(r_e, r_a, jnp.asarray(r_b)))
    tension = float(out["tension"])
    # The mismatch is second order in the kink angles delta/q1, delta/q2: at most T theta^2.
    theta = kink / min(0.61, 0.39)
    assert np.linalg.norm(np.asarray(out["node_a"]) + ga) < tension * theta**2
    assert np.linalg.norm(np.asarray(out["node_b"]) + gb) < tension * theta**2
    # ... a fraction ~theta of the first-order (kink) part of the force itself.
    first_order = np.linalg.norm(np.asarray(out["normal"]))
    assert np.linalg.norm(np.asarray(out["node_b"]) + gb) < theta * first_order


@pytest.mark.parametrize("reaction", [1.0, 0.0])
def test_newtons_third_law(reaction):
    """Coupling forces on elevator + both nodes sum to zero with the drive's reaction, to F_p t without."""
    r_a, r_b, r_e, t = _bead(kink=5e-3, xi=0.8)
    drive = 7321.0
    out = el.coupling_forces(r_e, r_a, r_b, 50.0, 0.97e5, 2000.0, drive=drive, reaction=reaction)
    total = np.asarray(out["elevator"]) + np.asarray(out["node_a"]) + np.asarray(out["node_b"])
    np.testing.assert_allclose(total, (1.0 - reaction) * drive * t, atol=1e-9 * drive)
    # The shares follow the bead: (1 - xi, xi) of the reaction along t.
    xi = float(out["xi"])
    assert xi == pytest.approx(0.8, rel=1e-6)


def test_proximity_tolerance_caps_the_transverse_stiffness():
    """Near a node |q| is replaced by R_min: the force is T delta / R_min, continuous and finite at q = 0."""
    r_a, r_b, _, t = _bead()
    side = np.cross(t, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    r_min, delta = 500.0, 3.0
    near = r_b - 1.0 * t + delta * side  # 1 m before node b, 3 m off the chord
    out = el.coupling_forces(near, r_a, r_b, 50.0, 0.97e5, r_min, 0.0)
    tension = float(out["tension"])
    # q2 is 3.2 m long: uncapped the force would be ~T (delta / |q2|); capped it is T delta / R_min.
    expect = tension * delta * (1.0 / r_min + 1.0 / np.linalg.norm(near - r_a))
    assert np.linalg.norm(np.asarray(out["normal"])) == pytest.approx(expect, rel=1e-3)
    on = el.coupling_forces(r_b, r_a, r_b, 50.0, 0.97e5, r_min, 0.0)  # exactly at the node
    assert np.all(np.isfinite(np.asarray(on["normal"])))


@pytest.fixture(scope="module")
def tether_at_30():
    p = tj.TetherParams(n_segments=12)
    eq = tj.solve_equilibrium(p, 30.0)
    return p, eq


def test_contact_search_counts_the_nodes_passed(tether_at_30):
    """Walking up the equilibrium tether, the contact spring steps by one at every node, and back down."""
    p, eq = tether_at_30
    geom = climb_geometry(eq)
    arc = np.asarray(geom.arc)
    nodes = np.asarray(eq.positions)[:-1]
    s = np.linspace(1.0, arc[-1] - 1.0, 400)
    ks = []
    for si in s:
        k_expect, r = point_at_distance(eq, si)
        k = int(el.contact_spring(jnp.asarray(r), jnp.asarray(nodes), geom.tangents))
        assert k == k_expect
        ks.append(k)
    assert np.all(np.diff(ks) >= 0) and set(ks) == set(range(p.n_segments + 1))
    # The same in the solver's component-major layout.
    _, r = point_at_distance(eq, 0.5 * arc[-1])
    assert int(el.contact_spring(jnp.asarray(r), jnp.asarray(nodes.T), geom.tangents.T, axis=0)) == ks[200]


def _field_terms(p, eq, r_e):
    """The climb field's node forces and the elevator's acceleration for an elevator at r_e (tether at rest)."""
    climbers = stack_climbers(paper_climber(eq, p))
    coupling = el.Coupling(r_min=1000.0)
    y = initial_climb_state(p, eq, climbers, coupling, settle=False)
    y = eqx.tree_at(lambda s: s.elevator.positions, y, jnp.asarray(r_e)[None])
    system = eq.system(p)
    args = ClimbArgs(system, make_reference(system, eq.positions), climb_geometry(eq), climbers, coupling)
    dy, terms = climb_field(100.0, y, args)
    masses = np.asarray(system.masses)[:, None]
    return np.asarray(dy.tether.velocities) * masses, np.asarray(dy.elevator.velocities)[0] * 1000.0, terms


def test_forces_are_nearly_continuous_across_a_node(tether_at_30):
    """Crossing node j changes the contact spring; the forces on every node and on the elevator barely jump.

    The jump comes from the contact spring's tension changing from T_j to
    T_{j+1} and its tangent turning at the node; it is reported relative to the
    elevator's weight (printed with -s).
    """
    p, eq = tether_at_30
    node = 1
    r_node = np.asarray(eq.positions)[node]
    tau = np.asarray(climb_geometry(eq).tangents)[node]
    eps = 1e-3  # m either side of the crossing plane
    f_lo, e_lo, t_lo = _field_terms(p, eq, r_node - eps * tau)
    f_hi, e_hi, t_hi = _field_terms(p, eq, r_node + eps * tau)
    assert int(t_lo["contact"][0]) == node and int(t_hi["contact"][0]) == node + 1
    weight = 1000.0 * 9.81
    node_jump = np.max(np.linalg.norm(f_hi - f_lo, axis=1)) / weight
    elev_jump = np.linalg.norm(e_hi - e_lo) / weight
    # The drive's feed-forward follows the chord's tangent, which turns by the
    # tether's bend at the node (~m_j g / T); the elevator's force jumps by
    # about that angle times its weight, the nodes' by less.
    bend = np.arccos(
        np.clip(
            np.dot(*[np.asarray(eq.positions)[i] - np.asarray(eq.positions)[i - 1] for i in (node, node + 1)])
            / np.prod(
                [
                    np.linalg.norm(np.asarray(eq.positions)[i] - np.asarray(eq.positions)[i - 1])
                    for i in (node, node + 1)
                ]
            ),
            -1,
            1,
        )
    )
    print(
        f"largest jump at a node crossing: nodes {node_jump:.3g}, elevator {elev_jump:.3g} of the weight (bend {bend:.3g} rad)"
    )
    assert elev_jump < 3 * bend + 1e-6
    assert node_jump < 3 * bend + 1e-6


@pytest.mark.parametrize("tides", [False, True])
def test_friction_holds_a_parked_climber_by_its_stated_rule(tides):
    """Friction parking (eq. 21, relaxed): the elevator's tangential acceleration relative to the
    contact point, from the field's own node and elevator accelerations, is -V_rel / FRICTION_TIME.

    Checked at a random perturbed state (tides too): the friction branch's node accelerations
    (dynamics.node_acceleration) must be the tether field's for this to close.
    """
    from tether_jax.physics.climber import FRICTION_TIME
    from tether_jax.physics.tides import Tides

    p = tj.TetherParams(n_segments=12, tides=Tides.at("2026-03-20T00:00") if tides else None)
    eq = tj.solve_equilibrium(p, 20.0)
    prof = tj.SpeedProfile(distance=1e6, start_time=1e6)  # parked at t = 100 s
    climbers = stack_climbers(tj.Climber(prof, start_distance=2.3e7))
    coupling = el.Coupling(parking="friction")
    y = initial_climb_state(p, eq, climbers, coupling, settle=False)
    rng = np.random.default_rng(7)
    n = eq.positions.shape[0]
    y = eqx.tree_at(
        lambda s: (s.tether.displacements, s.tether.velocities, s.elevator.velocities),
        y,
        (
            jnp.asarray(rng.normal(scale=20.0, size=(n, 3))),
            jnp.asarray(rng.normal(scale=0.2, size=(n, 3))),
            jnp.asarray(rng.normal(scale=0.5, size=(1, 3))),
        ),
    )
    system = eq.system(p)
    args = ClimbArgs(system, make_reference(system, eq.positions), climb_geometry(eq), climbers, coupling)
    dy, terms = climb_field(100.0, y, args)
    k, xi = int(terms["contact"][0]), float(terms["xi"][0])
    assert k > 0 and 0.0 < xi < 1.0  # between two tether nodes
    r = np.asarray(eq.positions) + np.asarray(y.tether.displacements)
    tan = (r[k] - r[k - 1]) / np.linalg.norm(r[k] - r[k - 1])
    acc = np.asarray(dy.tether.velocities)
    a_rel = np.asarray(dy.elevator.velocities)[0] - (1 - xi) * acc[k - 1] - xi * acc[k]
    expect = -float(terms["relative_speed"][0]) / FRICTION_TIME
    scale = np.linalg.norm(np.asarray(dy.elevator.velocities)[0])
    assert abs(np.dot(a_rel, tan) - expect) < 1e-9 * scale + 1e-12
