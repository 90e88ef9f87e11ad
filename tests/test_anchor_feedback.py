"""The anchor's feedback law (MODEL.md 10; issue 21 item 1) at small n.

Independent criteria: the bounds by construction (speed < V_max, |e|, |n| <=
D_max, on random commands and on a run with huge gains), the Jacobi balance
closing with the anchor's work book, the anchor work against a NumPy quadrature
of spring 0's force times r_0' (the law and its saturations re-written in
NumPy), zero gains being the fixed anchor bit for bit, the law taking energy
out of a lateral swing (the anchor's book negative), checkpoints resuming the
platform's state, and the native contract's refusal.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics.anchor_feedback import BARRIER_WIDTH, AnchorFeedback, saturate
from tether_jax.physics.climber import climb_energy, climb_field
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber

N_SEG = 10


@pytest.fixture(scope="module")
def tether():
    p = tj.TetherParams(n_segments=N_SEG)
    eq = tj.solve_equilibrium(p, 30.0)
    return p, eq


def _setup(p, eq, feedback, *, start_distance=100.0, mass=1.0, swing=None, seed=4):
    """A parked climber (its profile starts after any run here), the tether set moving: (args, y0)."""
    climbers = tj.physics.stack_climbers(
        paper_climber(eq, p, start_time=1e7, mass=mass, start_distance=start_distance)
    )
    coupling = tj.Coupling()
    sup = tj.physics.Suppression(anchor_motion=feedback)
    y0 = initial_climb_state(p, eq, climbers, coupling, suppression=sup)
    if swing is None:
        v = jnp.asarray(np.random.default_rng(seed).normal(size=y0.tether.velocities.shape)).at[:3].set(0.0)
    else:
        v = swing
    y0 = eqx.tree_at(lambda y: y.tether.velocities, y0, v)
    return climb_args(p, eq, climbers, coupling, sup), y0


def _derivative(t, y, args):
    return climb_field(t, y, args)[0]


#: one term for every solve: diffeqsolve is an ``eqx.filter_jit`` keyed on the vector field's identity
#: (a new lambda per solve compiled every solve afresh) and on Python floats (t1 goes in as an array)
TERM = diffrax.ODETerm(_derivative)
#: saves of the two solve kinds: Dopri8 at rtol 1e-11 (the balances, the quadrature) and Tsit5 at
#: rtol 1e-8 (the huge gains, the swing): each kind one compilation for every test that uses it
DOPRI8_SAVES, TSIT5_SAVES = 1201, 301


def _solve(args, y0, t1, solver=None, rtol=1e-11, atol=1e-6):
    """The climb field from 0 to t1, saved at equal intervals (the final state is the last save)."""
    solver = solver or diffrax.Dopri8()
    saves = TSIT5_SAVES if isinstance(solver, diffrax.Tsit5) else DOPRI8_SAVES
    ts = jnp.linspace(0.0, t1, saves)
    sol = diffrax.diffeqsolve(
        TERM, solver, 0.0, jnp.asarray(t1), 1.0, y0, args=args, saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol), max_steps=400_000,
    )  # fmt: skip
    assert sol.result == diffrax.RESULTS.successful
    return sol


def _last(sol):
    return jax.tree_util.tree_map(lambda x: x[-1], sol.ys)


def _balance(args, y0, y1, t1):
    parts = (args.system, args.reference, args.geometry, args.climbers, args.coupling)
    de = float(climb_energy(*parts, y1, t=t1) - climb_energy(*parts, y0, t=0.0))
    work = float(jnp.sum(y1.elevator.drive_work)) + float(y1.damping_work) + float(y1.anchor_work)
    return de - work


# ---------------------------------------------------------------- the bounds
def test_saturations_hold_on_any_command():
    rng = np.random.default_rng(0)
    d_max, v_max = 1e4, 2.0
    u = jnp.asarray(rng.normal(size=(2, 4000)) * 10.0 ** rng.uniform(-6, 4, size=(1, 4000)))
    x = jnp.asarray(rng.uniform(-1.2, 1.2, size=(2, 4000)) * d_max)
    de, dn = saturate(u[0], u[1], x[0], x[1], d_max, v_max)
    assert float(jnp.max(jnp.hypot(de, dn))) < v_max  # the speed bound, strictly
    # At or beyond D_max every rate points inward (so |e|, |n| cannot grow there) ...
    for rate, off in ((de, x[0]), (dn, x[1])):
        out = np.abs(np.asarray(off)) >= d_max
        assert out.sum() > 100 and np.all(np.asarray(rate * jnp.sign(off))[out] < 0)
    # ... and well inside the range a small command passes unchanged (to its tanh's cubic term).
    small = jnp.asarray([1e-3, -2e-3])
    de, dn = saturate(small[0], small[1], 0.0, 0.5 * d_max, d_max, v_max)
    np.testing.assert_allclose([float(de), float(dn)], np.asarray(small), rtol=1e-6)
    # The barrier acts only on the outer BARRIER_WIDTH of the range.
    inside = (1.0 - BARRIER_WIDTH) * d_max * 0.999
    at_rest = float(saturate(1.0, 0.0, 0.0, 0.0, d_max, v_max)[0])
    assert float(saturate(1.0, 0.0, inside, 0.0, d_max, v_max)[0]) == pytest.approx(at_rest, rel=1e-12)
    assert float(saturate(1.0, 0.0, 0.95 * d_max, 0.0, d_max, v_max)[0]) < 0.9 * at_rest
    # Differentiable: the gradient through both saturations is finite everywhere, zero command included.
    g = jax.grad(lambda a: saturate(a, 0.3 * a, 0.95 * d_max, 0.0, d_max, v_max)[0])
    assert all(np.isfinite(float(g(a))) for a in (0.0, 1e-9, 0.5, 50.0))


def test_bounds_hold_on_a_run_with_huge_gains(tether):
    p, eq = tether
    d_max = 300.0
    fb = AnchorFeedback(east_gain=10.0, north_gain=-10.0, east_rate_gain=1e3, ramp_time=10.0, max_offset=d_max)
    arc = np.asarray(tj.physics.arc_positions(eq))
    args, y0 = _setup(p, eq, fb, start_distance=float(0.5 * (arc[1] + arc[2])), mass=1000.0)
    sol = _solve(args, y0, 600.0, solver=diffrax.Tsit5(), rtol=1e-8, atol=1e-4)
    ts = np.asarray(sol.ts)
    offsets = np.asarray(sol.ys.anchor_offset)
    speed = np.asarray(jax.vmap(lambda t, y: jnp.linalg.norm(climb_field(t, y, args)[1]["anchor_rates"]))(
        jnp.asarray(ts), sol.ys
    ))
    print(f"max |e| {np.abs(offsets[:, 0]).max():.6g} m, max |n| {np.abs(offsets[:, 1]).max():.6g} m, "
          f"max speed {speed.max():.6g} m/s")  # fmt: skip
    assert np.abs(offsets).max() <= d_max  # held, though the law asks for far more
    assert np.abs(offsets).max(axis=0).min() > 0.9 * d_max  # both reach the barrier
    assert speed.max() <= fb.max_speed and speed.max() > 0.99 * fb.max_speed  # saturated, not beyond


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"east_gain": np.inf}, "AnchorFeedback.east_gain = inf"),
        ({"north_rate_gain": np.nan}, "AnchorFeedback.north_rate_gain = nan"),
        ({"east_return": -1.0}, "AnchorFeedback.east_return = -1.0"),
        ({"ramp_time": 0.0}, "AnchorFeedback.ramp_time = 0.0"),
        ({"max_offset": -5.0}, "AnchorFeedback.max_offset = -5.0"),
        ({"max_speed": 0.0}, "AnchorFeedback.max_speed = 0.0"),
        ({"start_time": -1.0}, "AnchorFeedback.start_time = -1.0"),
        ({"start_time": 5.0, "end_time": 5.0}, "AnchorFeedback.end_time = 5.0"),
    ],
)
def test_bad_feedback_is_refused_with_one_line(kwargs, word):
    with pytest.raises(ValueError, match="is invalid") as err:
        AnchorFeedback(**kwargs)
    assert word in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------- the physics
def test_zero_gains_are_the_fixed_anchor_exactly(tether):
    p, eq = tether
    fixed_args, y_fixed = _setup(p, eq, None)
    args, y0 = _setup(p, eq, AnchorFeedback.off(end_time=1e4))
    assert y0.anchor_offset is not None and np.all(np.asarray(y0.anchor_offset) == 0.0)
    for t in (0.0, 300.0):
        d_fixed, _ = climb_field(t, y_fixed, fixed_args)
        d_fb, _ = climb_field(t, y0, args)
        assert np.array_equal(np.asarray(d_fixed.tether.velocities), np.asarray(d_fb.tether.velocities))
        assert np.array_equal(np.asarray(d_fixed.elevator.velocities), np.asarray(d_fb.elevator.velocities))
        assert np.all(np.asarray(d_fb.anchor_offset) == 0.0) and float(d_fb.anchor_work) == 0.0
    # A fixed-step solve (an adaptive one's RMS error norm counts the extra, zero-error components):
    def solve(a, y):
        sol = diffrax.diffeqsolve(
            TERM, diffrax.Tsit5(), 0.0, 60.0, 0.5, y, args=a, stepsize_controller=diffrax.ConstantStepSize()
        )
        return _last(sol)

    a, b = solve(fixed_args, y_fixed), solve(args, y0)
    assert np.array_equal(np.asarray(a.tether.displacements), np.asarray(b.tether.displacements))
    assert np.all(np.asarray(b.anchor_offset) == 0.0)


def test_climb_jacobi_balance_closes_with_feedback(tether):
    """The climber parked on spring 0 (its node a is the moving anchor), as the open-loop test."""
    p, eq = tether
    t1 = 600.0
    fb = AnchorFeedback(east_gain=2e-3, north_gain=-2e-3, east_rate_gain=50.0, east_return=1e-3, ramp_time=60.0)
    args, y0 = _setup(p, eq, fb)
    assert int(climb_field(0.0, y0, args)[1]["contact"][0]) == 0
    y1 = _last(_solve(args, y0, t1))
    work, balance = float(y1.anchor_work), _balance(args, y0, y1, t1)
    print(f"offsets {np.asarray(y1.anchor_offset)} m, anchor work {work:.4g} J, balance {balance:.3g} J")
    assert np.abs(np.asarray(y1.anchor_offset)).min() > 10.0  # it moved, both ways
    assert abs(work) > 1e2
    assert abs(balance) < 1e-5 * abs(work)  # the open-loop test's tolerance
    assert abs(balance + work) == pytest.approx(abs(work), rel=1e-6)  # the book is needed


def _numpy_rates(fb, t, e, n, y, yv, z, zv):
    """The law of the module docstring, written again in NumPy."""

    def step(x):
        x = np.clip(x, 0.0, 1.0)
        return x**3 * (10 - 15 * x + 6 * x * x)

    w = step((t - float(fb.start_time)) / float(fb.ramp_time))
    d, v = fb.max_offset, fb.max_speed
    soft = 1e-3 * v
    ue = w * (float(fb.east_gain) * y + float(fb.east_rate_gain) * yv) - float(fb.east_return) * e
    un = w * (float(fb.north_gain) * z + float(fb.north_rate_gain) * zv) - float(fb.north_return) * n
    out = []
    for u, x in ((ue, e), (un, n)):
        b = step((abs(x) - 0.9 * d) / (0.1 * d))
        o = u * np.sign(x)
        out.append(u - b * 0.5 * (o + np.sqrt(o * o + soft * soft)) * np.sign(x))
    size = np.sqrt(out[0] ** 2 + out[1] ** 2 + soft * soft)
    f = v * np.tanh(size / v) / size
    return f * out[0], f * out[1]


def test_anchor_work_is_the_quadrature_of_spring_0_force_times_the_law(tether):
    """Climber on spring 2 (the force on the anchor is spring 0's); r_0' from the NumPy law and
    MODEL.md 10's chain rule at the saved states; the offsets are the law's integral."""
    p, eq = tether
    t1 = 600.0
    fb = AnchorFeedback(east_gain=3e-3, north_gain=3e-3, north_rate_gain=-40.0, east_return=2e-3, ramp_time=100.0)
    arc = np.asarray(tj.physics.arc_positions(eq))
    args, y0 = _setup(p, eq, fb, start_distance=float(arc[1]) + 1e3, seed=6)
    assert int(climb_field(0.0, y0, args)[1]["contact"][0]) == 2
    sol = _solve(args, y0, t1)
    ts = np.asarray(sol.ts)
    dx, vv = np.asarray(sol.ys.tether.displacements), np.asarray(sol.ys.tether.velocities)
    off = np.asarray(sol.ys.anchor_offset)
    system = args.system
    anchor = np.asarray(system.anchor, float)
    radius = np.linalg.norm(anchor)
    lat = np.arctan2(anchor[2], anchor[0])
    vert = np.asarray(args.geometry.vertical)
    k, rest, c = float(system.stiffness[0]), float(system.rest_lengths[0]), float(system.damping[0])
    power, rates = np.empty_like(ts), np.empty((len(ts), 2))
    for i, t in enumerate(ts):
        e, n = off[i]
        de, dn = _numpy_rates(fb, t, e, n, dx[i, -1, 1], vv[i, -1, 1], dx[i, -1] @ vert, vv[i, -1] @ vert)
        rates[i] = de, dn
        la, lo = lat + n / radius, e / (radius * np.cos(lat))
        dla, dlo = dn / radius, de / (radius * np.cos(lat))
        cla, sla, clo, slo = np.cos(la), np.sin(la), np.cos(lo), np.sin(lo)
        a = radius * np.array([cla * clo, cla * slo, sla])
        rv = radius * np.array([-sla * clo * dla - cla * slo * dlo, -sla * slo * dla + cla * clo * dlo, cla * dla])
        d = (np.asarray(eq.positions[0]) - anchor) + dx[i, 0] - (a - anchor)
        length = np.linalg.norm(d)
        tension = k * (length - rest) + c * np.dot(vv[i, 0] - rv, d) / length if length >= rest else 0.0
        power[i] = -tension * np.dot(d / length, rv)

    def simpson(f):
        return (ts[1] - ts[0]) / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())

    work = float(sol.ys.anchor_work[-1])
    print(f"anchor work {work:.6g} J, NumPy quadrature {simpson(power):.6g} J, offsets {off[-1]} m")
    assert abs(work) > 1e2 and np.abs(off).max(axis=0).min() > 1.0  # both offsets move
    assert work == pytest.approx(simpson(power), rel=1e-5)
    # The state's offsets are the integral of the NumPy law's rates.
    np.testing.assert_allclose(off[-1], [simpson(rates[:, 0]), simpson(rates[:, 1])], rtol=1e-6)


def test_feedback_takes_energy_out_of_a_lateral_swing(tether):
    """A lateral swing (v_y growing along the tether) over 28 h: the law with k_e > 0 and a return
    k_0e = 20 k_e (so that e' follows the counterweight's offset from the rotated equilibrium,
    about 16 e at this counterweight) does negative work, and the swing's Jacobi energy falls
    below the fixed anchor's (which keeps it: no damping here)."""
    p, eq = tether
    arc = np.asarray(tj.physics.arc_positions(eq))
    swing = jnp.zeros((arc.size, 3)).at[:, 1].set(2.0 * arc / arc[-1])
    start = float(0.5 * (arc[1] + arc[2]))
    t1 = 1e5
    energies = {}
    for name, fb in (("fixed", AnchorFeedback.off()), ("feedback", AnchorFeedback(east_gain=1e-6, east_return=2e-5))):
        args, y0 = _setup(p, eq, fb, start_distance=start, mass=1000.0, swing=swing)
        y1 = _last(_solve(args, y0, t1, solver=diffrax.Tsit5(), rtol=1e-8, atol=1e-4))
        parts = (args.system, args.reference, args.geometry, args.climbers, args.coupling)
        e0, e1 = float(climb_energy(*parts, y0, t=0.0)), float(climb_energy(*parts, y1, t=t1))
        swing_energy = 0.5 * float(jnp.sum(args.system.masses * jnp.sum(swing**2, axis=-1)))
        energies[name] = (e1 - e0, float(y1.anchor_work), _balance(args, y0, y1, t1), swing_energy)
        print(name, f"dE {e1 - e0:.4g} J, anchor work {float(y1.anchor_work):.4g} J, balance "
              f"{energies[name][2]:.3g} J, the swing's kinetic energy {swing_energy:.4g} J, offsets "
              f"{np.asarray(y1.anchor_offset)} m")  # fmt: skip
    d_fixed, w_fixed, _, swing_energy = energies["fixed"]
    d_fb, w_fb, bal_fb, _ = energies["feedback"]
    assert w_fixed == 0.0 and abs(d_fixed) < 1e-6 * swing_energy  # the fixed anchor keeps the swing
    assert w_fb < -0.01 * swing_energy  # the anchor takes energy out ...
    assert d_fb < d_fixed + 0.5 * w_fb  # ... and the tether loses it (the books close: next line)
    assert abs(bal_fb) < 1e-4 * abs(w_fb)


# ---------------------------------------------------------------- through tj.climb
def _feedback():
    return AnchorFeedback(east_gain=2e-3, north_gain=-1e-3, east_return=1e-3, ramp_time=60.0)


def test_tj_climb_with_feedback_reports_the_platform_and_resumes(tether, tmp_path):
    p, eq = tether
    sup = tj.physics.Suppression(anchor_motion=_feedback())
    climber = paper_climber(eq, p, start_time=0.0)
    kw = dict(
        t1=600.0, suppression=sup, solve=tj.SolveOptions(rtol=1e-9, atol=1e-3),
        save=tj.SaveOptions(chunk_duration=300.0, save_interval=60.0),
    )  # fmt: skip
    whole = tj.climb(p, eq, climber, **kw)
    assert whole.result_name == "successful" and whole.stats["native"] is False
    track = {k: np.asarray(v) for k, v in whole.track.items()}
    assert track["anchor_offset"].shape == (track["energy"].shape[0], 2)
    s = whole.summary()
    assert s["anchor_max_offset_km"] == pytest.approx(np.abs(track["anchor_offset"]).max() / 1e3)
    assert 0 < s["anchor_max_offset_km"] <= 10.0 and 0 < s["anchor_max_speed_m_s"] <= 2.0
    assert s["anchor_work_J"] == pytest.approx(track["anchor_work"][-1])

    class Stop(Exception):
        pass

    def stop_after_first(k, record):
        if k == 0:
            raise Stop

    with pytest.raises(Stop):
        tj.climb(p, eq, climber, run=tj.RunOptions(checkpoint_dir=tmp_path, on_chunk=stop_after_first), **kw)
    resumed = tj.climb(p, eq, climber, run=tj.RunOptions(checkpoint_dir=tmp_path), **kw)
    assert resumed.stats["chunks_done"] == whole.stats["chunks_done"]
    for key in ("anchor_offset", "anchor_work", "anchor_speed", "counterweight_displacement", "energy"):
        np.testing.assert_array_equal(np.asarray(resumed.track[key]), track[key])
    final = np.asarray(resumed.final_state.anchor_offset)
    np.testing.assert_array_equal(final, np.asarray(whole.final_state.anchor_offset))
    assert np.abs(final).min() > 0.0


def test_native_contract_refuses_feedback(tether):
    from tether_jax.native.contract import supports

    p, eq = tether
    system = tj.physics.Suppression(anchor_motion=_feedback()).apply(eq.system(p))
    ok, reason = supports(system)
    assert not ok and reason.startswith("system.anchor_motion = AnchorFeedback")
    climber = paper_climber(eq, p)
    sup = tj.physics.Suppression(anchor_motion=_feedback())
    with pytest.raises(ValueError, match="AnchorFeedback") as err:
        tj.climb(p, eq, climber, t1=600.0, suppression=sup, solve=tj.SolveOptions(native=True))
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_ros2w_energy_balance_with_feedback_is_of_dopri8s_order(tether):
    """n = 10, the paper's climber from t = 0 for 30 min (measured: max |balance| 7.0e6 J with
    Dopri8, 3.1e6 J with ros2w at max_dt 100 s: both the climber's kink-energy order). The
    Dopri8 run has the tether, climber, options and chunks of the test above: its compiled chunk
    serves this run too (at n = 20 this test cost a compilation of its own)."""
    p, eq = tether
    sup = tj.physics.Suppression(anchor_motion=_feedback())
    climber = paper_climber(eq, p, start_time=0.0)
    save = tj.SaveOptions(chunk_duration=300.0, save_interval=60.0)
    out = {}
    for solve in (tj.SolveOptions(rtol=1e-9, atol=1e-3), tj.SolveOptions(solver="ros2w", max_dt=100.0)):
        r = tj.climb(p, eq, climber, t1=1800.0, suppression=sup, solve=solve, save=save)
        assert r.result_name == "successful"
        assert np.all(np.isfinite(np.asarray(r.track["anchor_offset"])))
        out[r.stats["solver"]] = float(np.max(np.abs(r.energy_balance)))  # ("auto" is Dopri8 at n = 10)
    print(out)
    assert 0.1 * out["dopri8"] < out["ros2w"] < 10.0 * out["dopri8"]  # the same order as dopri8's balance
