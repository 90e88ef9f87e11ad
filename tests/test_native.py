"""The native (C++, XLA FFI) RK step against the pure-JAX solvers and an independent NumPy field.

The kernel is a second implementation of the same step: on the same state it
must give the pure-JAX stages to round-off (slack springs and damping
included), take the same adaptive steps in a solve, stop on a non-finite
state, and carry the pure-JAX derivatives (forward and reverse) and vmap.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate import methods as integrate
from tether_jax.integrate import state as st
from tether_jax.native import dispatch
from tether_jax.native import kernel as native
from tether_jax.physics.constants import J2_EARTH
from tether_jax.physics.dynamics import FreeArgs, make_reference
from tether_jax.physics.tides import Tides
from tether_jax.simulation import free as sim

HAVE_COMPILER = native._compiler() is not None
needs_native = pytest.mark.skipif(
    not native.available(), reason=f"native kernel: {native.unavailable_reason()}"
)


def test_kernel_builds_where_a_compiler_exists():
    """CI has g++: a build failure must fail a test, not silently fall back."""
    if not HAVE_COMPILER or native.unavailable_reason() == "RuntimeError: switched off by TETHER_JAX_NATIVE":
        pytest.skip("no C++ compiler, or switched off")
    assert native.available(), native.unavailable_reason()


# A stage time that is not zero, so that the tides' time dependence is exercised.
T0 = 1234.5


def _problem(n=12, damping_time=0.0, slack=True, seed=0, j2=0.0, tides=False):
    tide = Tides.at("2026-03-20T00:00") if tides else None
    p = tj.TetherParams(n_segments=n, damping_time=damping_time, earth=tj.Earth(j2=j2), tides=tide)
    eq = tj.solve_equilibrium(p, 25.0)
    system = eq.system(p)
    reference = make_reference(system, eq.positions)
    rng = np.random.default_rng(seed)
    dx = rng.normal(scale=300.0, size=(n + 1, 3))
    v = rng.normal(scale=0.5, size=(n + 1, 3))
    if slack:
        # Springs 4 and 5 shortened below their rest length (slack: no force).
        d = np.asarray(reference.differences)
        dx[4] = dx[3] - 0.7 * d[4]
    state = st.SimState(
        st.TetherDeviation(jnp.asarray(dx), jnp.asarray(v)), jnp.asarray(7.0) if tides else None
    )
    y, unpack = st.pack(state)
    args = FreeArgs(system, reference, reference.component_major())
    return p, eq, system, reference, state, y, unpack, args


def _numpy_field(system, reference, dx, v, t=T0):
    """The displacement-form equations written out in NumPy (independent of both codes).

    Returns the accelerations and, with tides, the tides' power (the direct
    two-term formula at the ephemeris' body positions)."""
    d = np.asarray(reference.differences) + np.diff(np.vstack([np.zeros(3), dx]), axis=0)
    dv = np.diff(np.vstack([np.zeros(3), v]), axis=0)
    length = np.linalg.norm(d, axis=1)
    rest, k, c = (np.asarray(a) for a in (system.rest_lengths, system.stiffness, system.damping))
    mag = np.where(length >= rest, k * (length - rest) + c * np.sum(dv * d, axis=1) / length, 0.0)
    f = mag[:, None] * d / length[:, None]
    net = np.vstack([f[1:], np.zeros(3)]) - f
    r = np.asarray(reference.positions) + dx
    m = np.asarray(system.masses)[:, None]
    mu, w = float(system.earth.mu), float(system.earth.omega)
    j2, radius = float(system.earth.j2), float(system.earth.radius)
    rn = np.linalg.norm(r, axis=1)[:, None]
    k, z2 = 1.5 * j2 * (radius / rn) ** 2, (r[:, 2:3] / rn) ** 2
    oblate = np.hstack([1 + k * (1 - 5 * z2), 1 + k * (1 - 5 * z2), 1 + k * (3 - 5 * z2)])
    acc = net / m - mu * r / rn**3 * oblate
    acc[:, 0] += w * w * r[:, 0] + 2 * w * v[:, 1]
    acc[:, 1] += w * w * r[:, 1] - 2 * w * v[:, 0]
    if system.tides is None:
        return acc, None
    tide = np.zeros_like(r)
    for mu_b, rb in system.tides.body_positions(t, system.earth):
        rb, mu_b = np.asarray(rb), float(mu_b)
        d = rb - r
        tide += mu_b * (d / np.linalg.norm(d, axis=1)[:, None] ** 3 - rb / np.linalg.norm(rb) ** 3)
    return acc + tide, float(np.sum(m * tide * v))


# J2 and tides: the kernel's oblateness and tidal branches (MODEL.md 9), held to the same standard
# as the default.
J2_CASES = [(0.0, 0.0, False), (3.0, 0.0, False), (0.0, J2_EARTH, False), (3.0, J2_EARTH, False)]
J2_CASES += [(0.0, 0.0, True), (3.0, J2_EARTH, True)]


@needs_native
@pytest.mark.parametrize(("damping_time", "j2", "tides"), J2_CASES)
def test_kernel_field_matches_numpy(damping_time, j2, tides):
    """RK4's first stage from y0 (have_f0 = 0) is h f(y0): the field itself."""
    *_, system, reference, state, y, _, args = _problem(damping_time=damping_time, j2=j2, tides=tides)
    h = 0.25
    _, _, ks, _, finite = native._stages_native(
        integrate.RK4.tableau, T0, y, jnp.zeros_like(y), h, False, args
    )
    f = np.asarray(ks[0]) / h
    n = system.masses.shape[0]
    acc = f[3 * n : 6 * n].reshape(3, n).T
    expected, power = _numpy_field(
        system, reference, np.asarray(state.tether.displacements), np.asarray(state.tether.velocities)
    )
    np.testing.assert_allclose(acc, expected, rtol=1e-11, atol=1e-12 * np.max(np.abs(expected)))
    assert f.shape == (6 * n + (1 if tides else 0),)
    if tides:
        assert float(f[-1]) == pytest.approx(power, rel=1e-9)
    np.testing.assert_array_equal(f[: 3 * n].reshape(3, n).T, np.asarray(state.tether.velocities))
    assert float(finite) == 1.0


@needs_native
@pytest.mark.parametrize(
    ("name", "damping_time", "j2", "tides"),
    [(name, eta, 0.0, False) for name in ("dopri8", "tsit5", "dopri5", "rk4_fixed") for eta in (0.0, 3.0)]
    + [
        # the J2 and tidal terms are the field's; RK4's stages at c = 1/2, 1/2, 1 exercise the stage times
        ("rk4_fixed", 0.0, J2_EARTH, False),
        ("rk4_fixed", 3.0, J2_EARTH, True),
    ],
)
def test_kernel_step_matches_pure_jax(name, damping_time, j2, tides):
    """y1, the error estimate, every stage and the FSAL derivative: the pure-JAX step's, to round-off."""
    *_, y, unpack, args = _problem(damping_time=damping_time, j2=j2, tides=tides)
    tab = integrate.SOLVERS[name].tableau
    vf = st.flat_field(unpack)
    f0 = vf(T0, y, args)
    h = 0.7
    for have in (True, False):
        got = native._stages_native(tab, T0, y, f0, h, have, args)
        want = jax.jit(lambda y, f0, a, have=have: native._stages_jax(tab, vf, T0, y, f0, h, have, a))(
            y, f0, args
        )
        k_scale = float(np.max(np.abs(np.asarray(want[2]))))
        for g, w, what in zip(got, want, ("y1", "y_err", "ks", "f_last", "finite"), strict=True):
            g, w = np.asarray(g), np.asarray(w)
            # y_err is a cancelling combination of the stages: round-off is relative to theirs.
            scale = k_scale if what == "y_err" else (np.max(np.abs(w)) if w.size > 1 else 1.0)
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-13 * max(scale, 1e-300), err_msg=what)


@needs_native
def test_kernel_flags_a_non_finite_state():
    *_, system, reference, state, y, unpack, args = _problem(slack=False)
    n = system.masses.shape[0]
    bad = y.at[5].set(jnp.inf)
    *_, finite = native._stages_native(integrate.RK4.tableau, 0.0, bad, jnp.zeros_like(y), 0.1, False, args)
    assert float(finite) == 0.0
    assert n > 5


@needs_native
@pytest.mark.parametrize(
    ("solver", "j2", "tides"),
    [("dopri8", 0.0, False), ("tsit5", 0.0, False), ("rk4_fixed", 0.0, False), ("rk4_fixed", J2_EARTH, True)],
)
def test_native_simulation_matches_pure_jax(solver, j2, tides):
    """The whole solve: the same steps (within one), saves equal well inside the tolerance."""
    tide = Tides.at("2026-03-20T00:00") if tides else None
    p = tj.TetherParams(n_segments=20, earth=tj.Earth(j2=j2), tides=tide)
    eq = tj.solve_equilibrium(p, 20.0)
    kw = dict(
        counterweight_offset=500.0, chunk_duration=900.0, saves_per_chunk=5, solver=solver, fixed_dt=2.0
    )
    a = sim.simulate(p, eq, 1800.0, native=True, **kw)
    b = sim.simulate(p, eq, 1800.0, native=False, **kw)
    assert a.stats["native"] and not b.stats["native"]
    # Round-off can tip one borderline accept/reject decision (seen: 39 against 38 steps).
    assert abs(a.stats["steps"] - b.stats["steps"]) <= 1 + b.stats["steps"] // 50
    scale = float(np.max(np.abs(np.asarray(b.displacements))))
    np.testing.assert_allclose(np.asarray(a.displacements), np.asarray(b.displacements), atol=1e-9 * scale)
    np.testing.assert_allclose(np.asarray(a.energy), np.asarray(b.energy), rtol=1e-7)
    if tides:
        np.testing.assert_allclose(np.asarray(a.tidal_work), np.asarray(b.tidal_work), rtol=1e-7)


def _solve(solver, y, unpack, args, controller, dt0=None):
    return diffrax.diffeqsolve(
        diffrax.ODETerm(st.flat_field(unpack)),
        solver,
        0.0,
        120.0,
        dt0,
        y,
        args=args,
        saveat=diffrax.SaveAt(t1=True),
        stepsize_controller=controller,
        max_steps=10_000,
        adjoint=diffrax.ForwardMode()
        if isinstance(controller, diffrax.PIDController)
        else diffrax.RecursiveCheckpointAdjoint(),
    ).ys[0]


@needs_native
def test_native_derivatives_are_the_pure_jax_ones():
    """Forward mode through an adaptive solve and reverse mode through a fixed-step one,
    against the pure-JAX solvers and a central finite difference."""
    # n = 10: fewer segments cannot carry the paper's taper (no physical equilibrium for n < 9).
    *_, y, unpack, args = _problem(n=10, slack=False, damping_time=1.0)
    direction = jnp.zeros_like(y).at[10].set(1.0)  # the counterweight's x displacement
    pid = diffrax.PIDController(rtol=1e-10, atol=1e-8)

    def run(solver_cls, controller, dt0=None):
        return lambda y: _solve(solver_cls(), y, unpack, args, controller, dt0)

    nat, pure = run(dispatch.NATIVE_SOLVERS["dopri8"], pid), run(integrate.SOLVERS["dopri8"], pid)
    _, t_nat = jax.jvp(nat, (y,), (direction,))
    _, t_pure = jax.jvp(pure, (y,), (direction,))
    eps = 1e-2
    fd = (nat(y + eps * direction) - nat(y - eps * direction)) / (2 * eps)
    scale = float(jnp.max(jnp.abs(t_pure)))
    np.testing.assert_allclose(np.asarray(t_nat), np.asarray(t_pure), atol=1e-9 * scale)
    np.testing.assert_allclose(np.asarray(t_nat), np.asarray(fd), atol=1e-5 * scale)

    const = diffrax.ConstantStepSize()
    w = jnp.linspace(-1.0, 1.0, y.shape[0])
    loss = lambda cls: lambda y: jnp.dot(w, run(cls, const, 2.0)(y))
    g_nat = jax.grad(loss(dispatch.NATIVE_SOLVERS["rk4_fixed"]))(y)
    g_pure = jax.grad(loss(integrate.SOLVERS["rk4_fixed"]))(y)
    np.testing.assert_allclose(
        np.asarray(g_nat), np.asarray(g_pure), atol=1e-10 * float(jnp.max(jnp.abs(g_pure)))
    )


@needs_native
def test_native_step_under_vmap():
    *_, y, unpack, args = _problem(slack=False)
    tab = integrate.SOLVERS["dopri8"].tableau
    ys = jnp.stack([y, 1.5 * y])
    f0 = jnp.zeros_like(ys)
    out = jax.vmap(lambda y, f: native._stages_native(tab, 0.0, y, f, 0.5, False, args))(ys, f0)
    for i in range(2):
        one = native._stages_native(tab, 0.0, ys[i], f0[i], 0.5, False, args)
        np.testing.assert_array_equal(np.asarray(out[0][i]), np.asarray(one[0]))


def test_native_option_is_validated(monkeypatch):
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 0.0)
    with pytest.raises(ValueError, match="native = 'yes' is invalid"):
        sim.simulate(p, eq, 10.0, native="yes")
    monkeypatch.setitem(native._state, "checked", True)
    monkeypatch.setitem(native._state, "ok", False)
    monkeypatch.setitem(native._state, "reason", "RuntimeError: no C++ compiler found")
    with pytest.raises(ValueError, match="native kernel is unavailable: RuntimeError: no C"):
        sim.simulate(p, eq, 10.0, native=True)
    # None falls back to the pure-JAX solvers.
    out = sim.simulate(p, eq, 10.0, chunk_duration=10.0, saves_per_chunk=1)
    assert out.stats["native"] is False and out.result == "successful"


@pytest.mark.skipif(not HAVE_COMPILER, reason="no C++ compiler")
def test_corrupt_cached_library_is_rebuilt_not_loaded(tmp_path, monkeypatch):
    """A truncated, emptied or garbled cached .so fails its SHA-256 and is rebuilt (it used to SIGBUS)."""
    monkeypatch.setenv("TETHER_JAX_CACHE", str(tmp_path))  # never the shared cache
    path = native._build()
    good = path.read_bytes()
    assert native.verified(path)
    assert native._build() == path and path.read_bytes() == good  # cached: not rebuilt
    for bad in (b"", b"\x7fELF garbage" * 10, good[:1000]):
        path.write_bytes(bad)
        assert not native.verified(path)
    # Truncated to 1000 bytes (mapping it killed the process with SIGBUS): rebuilt, then loadable.
    assert native._build() == path
    assert native.verified(path) and len(path.read_bytes()) > 1000
    import ctypes

    assert hasattr(ctypes.CDLL(str(path)), "TetherRkStep")
