"""Physics and engineering checks of the time simulation (small n)."""

from __future__ import annotations

import json
import os

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import tether_jax as tj
from tether_jax import CheckpointError, MaxStepsError, NonFiniteError, SimState, TetherDeviation, simulate
from tether_jax.integrate.methods import rhs_evaluations
from tether_jax.integrate.state import state_field
from tether_jax.physics import dynamics as dy
from tether_jax.physics.dynamics import FreeArgs

LAT = 20.0
HOUR = 3600.0
DAY = 86400.0


@pytest.fixture(scope="module")
def tether20():
    p = tj.TetherParams(n_segments=20)
    eq = tj.solve_equilibrium(p, LAT)
    return p, eq


@pytest.fixture(scope="module")
def tether10():
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, LAT)
    return p, eq


def _flat_jacobian(p, eq):
    """Dense Jacobian of the displacement-form vector field at equilibrium (6N x 6N)."""
    system = eq.system(p)
    ref = dy.make_reference(system, eq.positions)
    n = eq.positions.shape[0]

    def f(y):
        s = SimState(TetherDeviation(y[: 3 * n].reshape(n, 3), y[3 * n :].reshape(n, 3)))
        out = state_field(0.0, s, FreeArgs(system, ref))
        return jnp.concatenate([out.tether.displacements.ravel(), out.tether.velocities.ravel()])

    zero = jnp.zeros(6 * n)
    return np.asarray(jax.jacfwd(f)(zero)), np.asarray(f(zero))


def _modes(p, eq):
    """Eigenvalues with positive imaginary part sorted by period (longest first), and vectors."""
    jac, _ = _flat_jacobian(p, eq)
    lam, vec = np.linalg.eig(jac)
    keep = lam.imag > 1e-12
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(lam.imag)
    return lam[order], vec[:, order]


# ---------------------------------------------------------------- equilibrium
def test_started_at_equilibrium_it_stays(tether20):
    """From rest at the computed equilibrium the tether moves by round-off only.

    A 4e7 m coordinate resolves about 1e-8 m, so the vector field is noisy at
    that level; what is left is the linear response to the equilibrium's own
    round-off force residual: compare with exp(J t) of the Jacobian."""
    p, eq = tether20
    sim = simulate(p, eq, DAY, rtol=1e-10, atol=1e-12, chunk_duration=DAY, saves_per_chunk=24)
    jac, b = _flat_jacobian(p, eq)
    n6 = jac.shape[0]
    aug = np.zeros((n6 + 1, n6 + 1))
    aug[:n6, :n6] = jac
    aug[:n6, n6] = b
    ts = np.asarray(sim.ts)
    pred = np.stack([scipy.linalg.expm(aug * t)[:n6, n6] for t in ts])[:, : n6 // 2].reshape(len(ts), -1, 3)
    got = np.asarray(sim.displacements)
    assert np.max(np.abs(pred)) < 1e-6  # metres
    assert np.max(np.abs(got)) < 1e-6  # metres, over a day, on a 1e8 m structure
    np.testing.assert_allclose(got, pred, atol=1e-7)
    # The residual itself is round-off: relative to the anchor tension.
    assert float(eq.max_force_residual) < 1e-11


# ---------------------------------------------------------------- energy
def test_perturbation_energy_matches_direct_difference(tether20):
    p, eq = tether20
    system = eq.system(p)
    ref = dy.make_reference(system, eq.positions)
    rng = np.random.default_rng(0)
    dx = rng.normal(size=eq.positions.shape) * 2e3
    v = rng.normal(size=eq.positions.shape) * 0.1
    stable = float(dy.perturbation_energy(system, ref, jnp.asarray(dx), jnp.asarray(v)))
    direct = float(
        dy.jacobi_integral(system, tj.TetherState(eq.positions + dx, jnp.asarray(v)))
        - dy.jacobi_integral(system, tj.TetherState(eq.positions, jnp.zeros_like(eq.positions)))
    )
    # The direct difference of two ~1e13 J numbers carries ~1e-3 J of round-off.
    assert abs(stable - direct) < 1e-8 * abs(stable) + 1e-2


def test_jacobi_integral_conserved_and_converges(tether20):
    p, eq = tether20
    drifts = []
    for rtol in (1e-6, 1e-9):
        sim = simulate(
            p,
            eq,
            DAY,
            counterweight_offset=1000.0,
            rtol=rtol,
            atol=rtol * 1e2,
            chunk_duration=DAY,
            saves_per_chunk=96,
        )
        assert sim.result == "successful"
        assert float(sim.energy[0]) > 0
        drifts.append(sim.jacobi_drift)
    assert drifts[0] < 1e-4 and drifts[1] < 1e-4
    assert drifts[1] < drifts[0] / 10


def test_damped_jacobi_integral_never_increases():
    p = tj.TetherParams(n_segments=20, damping_time=100.0)
    eq = tj.solve_equilibrium(p, LAT)
    sim = simulate(
        p,
        eq,
        6 * HOUR,
        counterweight_offset=1000.0,
        rtol=1e-9,
        atol=1e-7,
        chunk_duration=6 * HOUR,
        saves_per_chunk=96,
    )
    e = np.asarray(sim.energy)
    assert np.all(np.diff(e) <= 1e-9 * e[0])
    assert e[-1] < 0.999 * e[0]  # it does dissipate (slow: these modes have periods of hours)


# ---------------------------------------------------------------- modes
def _zero_crossing_period(t, s):
    idx = np.nonzero(np.sign(s[:-1]) * np.sign(s[1:]) < 0)[0]
    tc = t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])
    assert len(tc) >= 3
    return 2.0 * (tc[-1] - tc[0]) / (len(tc) - 1)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_mode_oscillates_at_predicted_period(tether20, k):
    p, eq = tether20
    lam, vec = _modes(p, eq)
    period = 2 * np.pi / lam[-1 - k].imag  # longest first
    v = vec[:, -1 - k]
    n = eq.positions.shape[0]
    # y(t) = Re(c v e^{i w t}) is an exact linear solution: start at its t = 0 value, 10 m amplitude.
    v = v / np.max(np.abs(v[: 3 * n]))
    y0 = 10.0 * np.real(v)
    sim = simulate(
        p,
        eq,
        2.6 * period,
        displacement=y0[: 3 * n].reshape(n, 3),
        velocity=y0[3 * n :].reshape(n, 3),
        rtol=1e-10,
        atol=1e-8,
        chunk_duration=2.6 * period,
        saves_per_chunk=520,
    )
    ts = np.asarray(sim.ts)
    w = np.real(v)
    w = w / np.dot(w, w)
    traj = np.concatenate(
        [np.asarray(sim.displacements).reshape(len(ts), -1), np.asarray(sim.velocities).reshape(len(ts), -1)],
        axis=1,
    )
    signal = traj @ w
    measured = _zero_crossing_period(ts, signal)
    assert abs(measured / period - 1) < 5e-3, (k, measured / 3600, period / 3600)


# ---------------------------------------------------------------- slack springs
def _numpy_accelerations(system, positions, velocities):
    """An independent loop-over-springs implementation of MODEL.md 3 in NumPy."""
    anchor = np.asarray(system.anchor)
    k = np.asarray(system.stiffness)
    rest = np.asarray(system.rest_lengths)
    c = np.asarray(system.damping)
    m = np.asarray(system.masses)
    mu, w = float(system.earth.mu), float(system.earth.omega)
    n = len(m)
    f = np.zeros((n, 3))
    for j in range(n):
        lower = anchor if j == 0 else positions[j - 1]
        vlow = np.zeros(3) if j == 0 else velocities[j - 1]
        d = positions[j] - lower
        length = np.linalg.norm(d)
        if length < rest[j]:
            continue  # slack: no tension, no damping
        u = d / length
        mag = k[j] * (length - rest[j]) + c[j] * np.dot(velocities[j] - vlow, u)
        if j > 0:
            f[j - 1] += mag * u
        f[j] -= mag * u
    acc = f / m[:, None]
    for i in range(n):
        r, v = positions[i], velocities[i]
        acc[i] += -mu * r / np.linalg.norm(r) ** 3 + w**2 * np.array([r[0], r[1], 0.0])
        acc[i] += np.array([2 * w * v[1], -2 * w * v[0], 0.0])
    return acc


def test_slack_spring_pushes_nothing():
    p = tj.TetherParams(n_segments=10, damping_time=3.0)
    eq = tj.solve_equilibrium(p, LAT)
    system = eq.system(p)
    ref = dy.make_reference(system, eq.positions)
    r = np.array(eq.positions)
    d = np.asarray(ref.differences)
    # Pull nodes 4 and 5 down their chords: springs 4 and 5 go slack (0.3 of their length).
    r[4] = r[3] + 0.3 * d[4]
    r[5] = r[4] + 0.3 * d[5]
    rng = np.random.default_rng(1)
    v = rng.normal(size=r.shape) * 0.5
    dx = r - np.asarray(eq.positions)
    lengths = np.linalg.norm(np.diff(np.vstack([np.asarray(eq.anchor), r]), axis=0), axis=1)
    slack = lengths < np.asarray(system.rest_lengths)
    assert slack[4] and slack[5] and slack.sum() == 2
    got = np.asarray(dy.displacement_accelerations(system, ref, jnp.asarray(dx), jnp.asarray(v)))
    want = _numpy_accelerations(system, r, v)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)))
    # Node 4 hangs between two slack springs: gravity and frame terms only.
    mu, w = float(system.earth.mu), float(system.earth.omega)
    free = -mu * r[4] / np.linalg.norm(r[4]) ** 3 + w**2 * np.array([r[4, 0], r[4, 1], 0.0])
    free += np.array([2 * w * v[4, 1], -2 * w * v[4, 0], 0.0])
    np.testing.assert_allclose(got[4], free, rtol=1e-12)
    # The energy counts no elastic energy in the slack springs.
    stable = float(dy.perturbation_energy(system, ref, jnp.asarray(dx), jnp.asarray(v)))
    direct = float(
        dy.jacobi_integral(system, tj.TetherState(jnp.asarray(r), jnp.asarray(v)))
        - dy.jacobi_integral(system, tj.TetherState(eq.positions, jnp.zeros_like(eq.positions)))
    )
    assert abs(stable - direct) < 1e-9 * abs(direct)


# ---------------------------------------------------------------- solvers
def test_rk4_fixed_is_fourth_order(tether10):
    p, eq = tether10
    kw = dict(counterweight_offset=1000.0, chunk_duration=HOUR, saves_per_chunk=4)
    ref = simulate(p, eq, HOUR, solver="dopri8", rtol=1e-12, atol=1e-10, **kw)
    errs = []
    for dt in (40.0, 20.0):
        sim = simulate(p, eq, HOUR, solver="rk4_fixed", fixed_dt=dt, **kw)
        assert sim.stats["steps"] == round(HOUR / dt)
        errs.append(np.max(np.abs(np.asarray(sim.displacements) - np.asarray(ref.displacements))))
    assert 12 < errs[0] / errs[1] < 20  # 2^4 = 16


@pytest.mark.parametrize("name", ["tsit5", "dopri8"])
def test_rhs_evaluation_count(name):
    """rhs_evaluations (from the tableau) equals a direct count of vector-field calls."""
    calls = []

    def field(t, y, args):
        jax.debug.callback(lambda: calls.append(1))
        return -y

    solver = {"tsit5": diffrax.Tsit5(), "dopri8": diffrax.Dopri8()}[name]
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        solver,
        0.0,
        3.0,
        None,
        jnp.ones(2),
        stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
    )
    jax.effects_barrier()
    assert len(calls) == rhs_evaluations(name, int(sol.stats["num_steps"]), automatic_dt0=True)


# ---------------------------------------------------------------- honest failure
def test_max_steps_error_says_when(tether10):
    p, eq = tether10
    with pytest.raises(MaxStepsError, match=r"max_steps = 5 reached at t = [0-9.e+]+ s .*before t = 3600"):
        simulate(p, eq, HOUR, counterweight_offset=1000.0, max_steps=5, chunk_duration=HOUR)
    sim = simulate(p, eq, HOUR, counterweight_offset=1000.0, max_steps=5, chunk_duration=HOUR, throw=False)
    assert sim.result != "successful" and "max_steps" in sim.message
    assert sim.stats["chunks_done"] == 0 and len(sim.ts) == 1


@pytest.mark.parametrize("solver", ["tsit5", "rk4_fixed"])
def test_nonfinite_error_names_time_and_node(tether10, solver):
    p, eq = tether10
    dx = np.zeros(eq.positions.shape)
    dx[3] = -np.asarray(eq.positions[3])  # node 3 at the Earth's centre: gravity is 0/0
    kw = dict(displacement=dx, solver=solver, fixed_dt=10.0, max_steps=200, chunk_duration=600.0)
    # The physical bounds refuse such a start up front ...
    with pytest.raises(ValueError, match="initial displacement of node 3 is 4.3[0-9]e\\+07 m"):
        simulate(p, eq, 600.0, **kw)
    # ... and without them the non-finite state is still caught and explained.
    with pytest.raises(NonFiniteError, match=r"non-finite .*t = 0 s.* at node 3 of 11"):
        simulate(p, eq, 600.0, physics_checks=False, **kw)


def test_bad_input_is_refused_before_compiling(tether10):
    p, eq = tether10
    with pytest.raises(ValueError, match="t1 = -1.0 is invalid"):
        simulate(p, eq, -1.0)
    with pytest.raises(ValueError, match="solver = 'euler' is invalid"):
        simulate(p, eq, 10.0, solver="euler")
    bad = np.zeros(eq.positions.shape)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="displacement is not finite at node 2"):
        simulate(p, eq, 10.0, displacement=bad)
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        simulate(p, eq, 10.0, displacement=np.zeros((3, 3)))


# ---------------------------------------------------------------- checkpoints
def test_interrupted_run_resumes_to_the_same_result(tether10, tmp_path):
    p, eq = tether10
    kw = dict(counterweight_offset=500.0, chunk_duration=900.0, saves_per_chunk=5)
    whole = simulate(p, eq, HOUR, **kw)

    def interrupt(k, record):
        if k == 1:
            raise KeyboardInterrupt

    ckpt = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        simulate(p, eq, HOUR, checkpoint_dir=ckpt, on_chunk=interrupt, **kw)
    manifest = json.loads((ckpt / "manifest.json").read_text())
    assert manifest["completed"] == 2 and manifest["n_chunks"] == 4
    done = []
    resumed = simulate(p, eq, HOUR, checkpoint_dir=ckpt, on_chunk=lambda k, r: done.append(k), **kw)
    assert done == [2, 3]  # chunks 0 and 1 were read back, not recomputed
    for name in ("ts", "displacements", "velocities", "energy"):
        np.testing.assert_array_equal(np.asarray(getattr(resumed, name)), np.asarray(getattr(whole, name)))
    np.testing.assert_array_equal(
        np.asarray(resumed.final_state.tether.displacements),
        np.asarray(whole.final_state.tether.displacements),
    )
    assert resumed.stats["steps"] == whole.stats["steps"]
    assert not [f for f in os.listdir(ckpt) if f.startswith(".tmp-")]
    # A finished run called again loads everything and computes nothing.
    again = simulate(p, eq, HOUR, checkpoint_dir=ckpt, on_chunk=lambda k, r: done.append(k), **kw)
    assert done == [2, 3]
    np.testing.assert_array_equal(np.asarray(again.displacements), np.asarray(whole.displacements))
    # Other inputs in the same directory are refused.
    with pytest.raises(CheckpointError, match="different inputs"):
        simulate(p, eq, HOUR, checkpoint_dir=ckpt, **{**kw, "counterweight_offset": 501.0})


# ---------------------------------------------------------------- output size
def test_reduced_output_keeps_counterweight_and_every_kth_node(tether20):
    p, eq = tether20
    sim = simulate(
        p, eq, 600.0, counterweight_offset=100.0, node_stride=5, chunk_duration=600.0, saves_per_chunk=3
    )
    assert list(np.asarray(sim.node_indices)) == [0, 5, 10, 15, 20]
    assert sim.displacements.shape == (4, 5, 3)
    np.testing.assert_allclose(np.asarray(sim.counterweight_displacement[0]), [0.0, 100.0, 0.0])
    np.testing.assert_allclose(np.asarray(sim.positions[0, -1]), np.asarray(eq.positions[-1]) + [0, 100.0, 0])


# ---------------------------------------------------------------- CLI
def test_cli_simulate_counterweight_offset(tmp_path, capsys):
    from tether_jax.cli import main

    out = tmp_path / "sim"
    rc = main(
        [
            "simulate",
            "--latitude",
            "10",
            "--hours",
            "0.5",
            "--counterweight-offset",
            "200",
            "--segments",
            "10",
            "--chunk-hours",
            "0.25",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    assert record["steps"] > 0 and record["wall_time_s"] > 0
    assert 0 <= record["jacobi_drift"] < 1e-4
    with np.load(out / "simulation.npz") as z:
        ts, disp, energy = z["ts_s"], z["displacements_m"], z["energy_J"]
        assert ts[0] == 0 and ts[-1] == pytest.approx(1800.0)
        np.testing.assert_allclose(disp[0, -1], [0.0, 200.0, 0.0])
        assert energy[0] == pytest.approx(record["perturbation_energy_J"])
    sidecar = json.loads((out / "simulation.json").read_text())
    assert sidecar["inputs"]["counterweight_offset_m_east"] == 200.0
    assert sidecar["inputs"]["params"]["n_segments"] == 10
    assert (out / "counterweight.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "argv",
    [
        ["--latitude", "10", "--hours", "-1"],
        ["--latitude", "10", "--hours", "1", "--amplitude", "5"],
        ["--latitude", "95", "--hours", "1"],
        ["--latitude", "10", "--hours", "1", "--perturb-mode", "0"],
    ],
)
def test_cli_simulate_bad_input_exits_2(argv, capsys, tmp_path):
    from tether_jax.cli import main

    rc = main(["simulate", *argv, "--segments", "10", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("tether-jax: error:") and err.count("\n") == 1


def test_cli_perturb_mode_uses_the_modal_shape(capsys, tmp_path):
    from tether_jax.cli import main
    from tether_jax.modal.analysis import modal_analysis

    out = tmp_path / "m"
    argv = ["simulate", "--latitude", "10", "--hours", "0.1", "--perturb-mode", "2", "--amplitude", "50"]
    rc = main([*argv, "--segments", "10", "--out", str(out), "--json"])
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    p = tj.TetherParams(n_segments=10)
    analysis = modal_analysis(p, tj.solve_equilibrium(p, 10.0), 2)
    assert record["mode_period_h"] == pytest.approx(float(analysis.periods_h[1]), rel=1e-9)
    shape = np.real(np.asarray(analysis.shapes[1]))
    expected = 50.0 * shape / np.max(np.linalg.norm(shape, axis=-1))
    with np.load(out / "simulation.npz") as z:
        start = z["displacements_m"][0]
        assert np.max(np.linalg.norm(start, axis=-1)) == pytest.approx(50.0, rel=1e-12)
        np.testing.assert_allclose(start, expected, atol=1e-9)


def test_killed_process_resumes_to_the_same_result(tether10, tmp_path):
    """SIGKILL a run after its second checkpoint is recorded; the directory stays consistent and resumes."""
    import signal
    import subprocess
    import sys
    import time

    p, eq = tether10
    ckpt = tmp_path / "killed"
    script = f"""
import time, tether_jax as tj
from tether_jax import simulate
p = tj.TetherParams(n_segments=10)
eq = tj.solve_equilibrium(p, {LAT})
simulate(p, eq, 7200.0, counterweight_offset=300.0, chunk_duration=900.0, saves_per_chunk=3,
         checkpoint_dir={str(ckpt)!r}, on_chunk=lambda k, r: time.sleep(0.5))
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        deadline = time.time() + 120

        def completed():  # the manifest is replaced atomically: it is read whole, old or new
            manifest = ckpt / "manifest.json"
            return json.loads(manifest.read_text())["completed"] if manifest.exists() else 0

        # (the manifest, not the chunk's file: a chunk's file is in place a moment before the
        # manifest names it, and a kill in between leaves one chunk fewer done, by design)
        while completed() < 2:
            assert proc.poll() is None, "the run ended before it could be interrupted"
            assert time.time() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done_before = json.loads((ckpt / "manifest.json").read_text())["completed"]
    assert 2 <= done_before < 8
    kw = dict(counterweight_offset=300.0, chunk_duration=900.0, saves_per_chunk=3)
    resumed = simulate(p, eq, 7200.0, checkpoint_dir=ckpt, **kw)
    whole = simulate(p, eq, 7200.0, **kw)
    np.testing.assert_array_equal(np.asarray(resumed.displacements), np.asarray(whole.displacements))
    np.testing.assert_array_equal(np.asarray(resumed.energy), np.asarray(whole.energy))


def test_slow_mode_energy_needs_the_velocity_tolerance():
    """A 100 m pendular swing holds ~30 J; equal m and m/s tolerances let it drift far more."""
    from tether_jax.modal.analysis import modal_analysis

    p = tj.TetherParams(n_segments=20)
    eq = tj.solve_equilibrium(p, 30.0)
    shape = np.real(np.asarray(modal_analysis(p, eq, 2).shapes[1]))
    disp = 100.0 * shape / np.max(np.linalg.norm(shape, axis=-1))
    day = 24 * 3600.0
    scaled = simulate(p, eq, day, displacement=disp, chunk_duration=day, saves_per_chunk=48)
    equal = simulate(
        p, eq, day, displacement=disp, chunk_duration=day, saves_per_chunk=48, velocity_atol=1e-6
    )
    assert scaled.jacobi_drift < 1e-6
    assert equal.jacobi_drift > 10 * scaled.jacobi_drift
