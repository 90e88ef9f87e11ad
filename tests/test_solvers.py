"""The unrolled RK solvers against diffrax's own, and the component-major vector field.

The unrolled solvers take diffrax's tableaus; only the order of the sums
differs, so on the same problem they must take the same steps and agree to
round-off, interpolated saves included. The component-major field is the same
forces code evaluated on (3, N) arrays; it must equal the node-major one.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate import methods as integrate
from tether_jax.integrate import state as sim
from tether_jax.integrate.solvers import UnrolledDopri5, UnrolledDopri8, UnrolledTsit5
from tether_jax.physics import dynamics as dy
from tether_jax.physics import forces
from tether_jax.physics.dynamics import FreeArgs


def _kepler(t, y, args):
    """A nonlinear, time-dependent test ODE: a forced Kepler orbit (6 states)."""
    del args
    r = y[:3]
    return jnp.concatenate(
        [y[3:], -r / jnp.sum(r * r) ** 1.5 + 0.01 * jnp.sin(t) * jnp.array([1.0, 0.0, 0.5])]
    )


Y0 = jnp.array([1.0, 0.1, 0.0, 0.0, 1.1, 0.2])
TS = jnp.linspace(0.0, 20.0, 37)


def _solve(solver, controller, dt0=None, saveat=None):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_kepler),
        solver,
        0.0,
        20.0,
        dt0,
        Y0,
        saveat=saveat or diffrax.SaveAt(ts=TS),
        stepsize_controller=controller,
        max_steps=100_000,
    )
    return np.asarray(sol.ys), int(sol.stats["num_steps"]), int(sol.stats["num_rejected_steps"])


@pytest.mark.parametrize(
    "ours, theirs",
    [(UnrolledDopri8, diffrax.Dopri8), (UnrolledTsit5, diffrax.Tsit5), (UnrolledDopri5, diffrax.Dopri5)],
)
def test_unrolled_adaptive_matches_diffrax(ours, theirs):
    """Same tableau, same PID controller: the same accepted and rejected steps, saves equal to 1e-10."""
    ctrl = diffrax.PIDController(rtol=1e-9, atol=1e-9)
    a, steps_a, rej_a = _solve(ours(), ctrl)
    b, steps_b, rej_b = _solve(theirs(), ctrl)
    assert (steps_a, rej_a) == (steps_b, rej_b)
    assert rej_a > 0  # the test exercises rejected steps too
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)


def test_unrolled_dense_output_between_steps():
    """Saves that fall inside steps use the method's own interpolation (8th order for Dopri8).

    Against a tight reference, the interpolated saves of a loose solve are as
    accurate as its step ends: interpolation adds no error of its own.
    """
    fine = diffrax.SaveAt(ts=jnp.linspace(0.0, 20.0, 201))
    ref, _, _ = _solve(diffrax.Dopri8(), diffrax.PIDController(rtol=1e-13, atol=1e-13), saveat=fine)
    ours, steps, _ = _solve(UnrolledDopri8(), diffrax.PIDController(rtol=1e-6, atol=1e-6), saveat=fine)
    assert steps < 100  # most of the 201 save times are interior to a step
    err_saves = np.max(np.abs(ours - ref))
    err_end = np.max(np.abs(ours[-1] - ref[-1]))  # t1 is a step end
    assert err_saves < 1e-4
    assert err_saves < 20 * err_end


def test_unrolled_rk4_constant_step_is_classical_rk4():
    """The unrolled paper's scheme equals a hand-written classical RK4 step by step."""
    rk4 = integrate.SOLVERS["rk4_fixed"]()
    h = 0.05
    n_steps = 40
    ys, steps, _ = _solve(
        rk4,
        diffrax.ConstantStepSize(),
        dt0=h,
        saveat=diffrax.SaveAt(ts=jnp.arange(n_steps + 1) * h),
    )
    y = np.asarray(Y0)
    f = lambda t, y: np.asarray(_kepler(t, jnp.asarray(y), None))  # noqa: E731
    for i in range(n_steps):
        t = i * h
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(ys[i + 1], y, rtol=0, atol=1e-13)


def test_unrolled_forward_mode_derivative():
    """jax.jvp through a solve with the unrolled solver equals a central finite difference."""

    def final(scale):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_kepler),
            UnrolledDopri8(),
            0.0,
            5.0,
            0.01,
            Y0 * scale,
            stepsize_controller=diffrax.ConstantStepSize(),
            adjoint=diffrax.ForwardMode(),
            max_steps=1000,
        )
        return sol.ys[-1]

    _, tangent = jax.jvp(final, (1.0,), (1.0,))
    eps = 1e-6
    fd = (final(1.0 + eps) - final(1.0 - eps)) / (2 * eps)
    np.testing.assert_allclose(np.asarray(tangent), np.asarray(fd), rtol=1e-6, atol=1e-8)


# ---------------------------------------------------------------- layout
@pytest.fixture(scope="module")
def tether12():
    p = tj.TetherParams(n_segments=12, damping_time=0.3)
    eq = tj.solve_equilibrium(p, 25.0)
    return p, eq


def test_component_major_field_equals_node_major(tether12):
    """The simulator's (3, N) evaluation of the forces equals the (N, 3) one, slack springs included."""
    p, eq = tether12
    system = eq.system(p)
    ref = dy.make_reference(system, eq.positions)
    n = eq.positions.shape[0]
    rng = np.random.default_rng(3)
    dx = rng.normal(size=(n, 3)) * 50.0
    # Pull node 5 down onto node 4 so that spring 5 goes slack.
    dx[5] = np.asarray(eq.positions[4] - eq.positions[5]) * 0.999 + dx[4]
    v = rng.normal(size=(n, 3)) * 0.1
    state = sim.SimState(sim.TetherDeviation(jnp.asarray(dx), jnp.asarray(v)))
    length = np.linalg.norm(np.asarray(ref.differences[5]) + dx[5] - dx[4])
    assert length < float(system.rest_lengths[5])  # slack, really

    aos = sim.state_field(0.0, state, FreeArgs(system, ref)).tether
    cm = sim.component_major_field(0.0, sim.component_major(state), FreeArgs(system, ref.component_major())).tether
    # (The field's output holds d/dt of the state: velocities, then accelerations.)
    np.testing.assert_array_equal(np.asarray(cm.displacements).T, v)
    scale = np.max(np.abs(np.asarray(aos.velocities)))
    np.testing.assert_allclose(
        np.asarray(cm.velocities).T, np.asarray(aos.velocities), rtol=0, atol=1e-12 * scale
    )

    # The flat vector the solver sees: the packed layout, built row by row.
    flat, unpack = sim.pack(state)
    out = sim.flat_field(unpack)(0.0, flat, FreeArgs(system, ref, ref.component_major()))
    expect = sim.pack(sim.state_field(0.0, state, FreeArgs(system, ref)))[0]
    np.testing.assert_allclose(np.asarray(out), np.asarray(expect), rtol=0, atol=1e-12 * scale)


def test_force_primitives_layout_invariant():
    """Each primitive of forces.py gives the same numbers on (N, 3) and on (3, N)."""
    rng = np.random.default_rng(0)
    earth = tj.Earth()
    r = jnp.asarray(rng.normal(size=(7, 3)) * 1e7)
    v = jnp.asarray(rng.normal(size=(7, 3)))
    k, rest, c = (jnp.asarray(rng.uniform(1.0, 2.0, 7)) for _ in range(3))
    d = jnp.asarray(rng.normal(size=(7, 3)))
    rest = rest * 0.5 * jnp.linalg.norm(d, axis=-1) * jnp.where(jnp.arange(7) == 2, 3.0, 1.0)  # one slack
    pairs = [
        (forces.safe_norm(r), forces.safe_norm(r.T, axis=0)),
        (forces.gravity(r, earth), forces.gravity(r.T, earth, axis=0).T),
        (forces.centrifugal(r, earth), forces.centrifugal(r.T, earth, axis=0).T),
        (forces.coriolis(v, earth), forces.coriolis(v.T, earth, axis=0).T),
        (
            forces.frame_acceleration(r, v, earth),
            forces.coriolis(v, earth) + forces.centrifugal(r, earth),
        ),
        (forces.effective_potential(r, earth), forces.effective_potential(r.T, earth, axis=0)),
        (forces.spring_forces(d, v, k, rest, c), forces.spring_forces(d.T, v.T, k, rest, c, axis=0).T),
        (forces.chain_differences(r[0], r), forces.chain_differences(r[0], r.T, axis=0).T),
        (forces.net_spring_force(d), forces.net_spring_force(d.T, axis=0).T),
    ]
    for a, b in pairs:
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14, atol=1e-300)
    # Newton's third law in the chain: the net spring forces sum to minus the anchor's spring force.
    f = forces.spring_forces(d, v, k, rest, c)
    np.testing.assert_allclose(
        np.asarray(jnp.sum(forces.net_spring_force(f), axis=0)), -np.asarray(f[0]), rtol=1e-12, atol=1e-14
    )
    assert float(jnp.max(jnp.abs(f[2]))) == 0.0  # the slack spring pushes nothing
