"""Sweeps (issue 11): batched results equal the single runs case by case, on one device, on four, and
on two jax.distributed processes; failures stay per case; the labelled files round-trip.

Every answer is computed another way: the single-run functions (solve_equilibrium, modal_analysis,
climb) case by case. Small n; the compilations are shared through module-scoped fixtures.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import sweep_setup as S

import tether_jax as tj
from tether_jax.simulation.climb_setup import paper_climber
from tether_jax.simulation.climbing import climb
from tether_jax.sweeps import CaseList, Grid, load_sweep, save_sweep, sweep_climbs, sweep_equilibria
from tether_jax.sweeps.runs import equilibrium_sweep

HERE = os.path.dirname(os.path.abspath(__file__))
WORKER = os.path.join(HERE, "sweep_worker.py")


# ---------------------------------------------------------------- the single-device sweeps
@pytest.fixture(scope="module")
def eq_ds():
    return S.equilibrium_sweep()


@pytest.fixture(scope="module")
def modal_ds():
    return S.modal_sweep()


@pytest.fixture(scope="module")
def climb_ds():
    return S.climb_sweep()


def _start_workers(folder, argvs):
    """Start the worker processes (in the background); the running processes."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([os.path.dirname(HERE), os.environ.get("PYTHONPATH", "")]),
    }
    os.makedirs(folder, exist_ok=True)
    return [
        subprocess.Popen(
            [sys.executable, WORKER, str(folder), *argv],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for argv in argvs
    ]


def _wait(procs, timeout=400):
    """[(return code, output)] of the worker processes, each waited for at most ``timeout`` s."""
    logs = []
    for p in procs:
        try:
            text, _ = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            text, _ = p.communicate()
            text += f"\n(killed after {timeout} s)"
        logs.append((p.returncode, text))
    return logs


@pytest.fixture(scope="module")
def workers(tmp_path_factory):
    """The multi-device and multi-process runs, started by this module's first test (and the last two).

    They compile and run in their own processes while this one computes the single-device sweeps
    they are compared with (the last two tests wait for them): the module's wall time is about the
    longest of the three, not their sum. {"devices" | "processes": (folder, processes)}.
    """
    four = tmp_path_factory.mktemp("four_devices")
    two = tmp_path_factory.mktemp("two_processes")
    port = str(_free_port())
    runs = {
        "devices": (four, _start_workers(four, [["4", "equilibrium,modal"]])),
        "processes": (
            two,
            _start_workers(two, [["2", "equilibrium,climb", str(i), "2", port] for i in range(2)]),
        ),
    }
    yield runs
    for _, procs in runs.values():
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- equilibria
def test_sweep_keeps_failures_as_values(workers):
    del workers  # started here, first: they run beside the rest of the module
    p = tj.TetherParams(n_segments=20)
    eqs = equilibrium_sweep(p, [0.0, 30.0, 85.0, 10.0, 20.0, 40.0])  # 6 cases: eq_ds's compilation
    assert np.asarray(eqs.feasible).tolist() == [True, True, False, True, True, True]
    one = tj.solve_equilibrium(p, 30.0)
    assert float(eqs.counterweight_mass[1]) == pytest.approx(float(one.counterweight_mass), rel=1e-12)


def test_public_names_are_the_functions():
    """tj.sweep is the function, not a submodule (submodule imports set package attributes)."""
    import tether_jax.sweeps
    import tether_jax.sweeps.runs

    assert (
        tj.sweep is tether_jax.sweeps.sweep and tj.equilibrium_sweep is tether_jax.sweeps.runs.equilibrium_sweep
    )
    with pytest.raises(ValueError, match="what = 'modes' is invalid"):
        tj.sweep("modes", {"latitude_deg": [0.0]})


def test_sweep_rejects_bad_input():
    with pytest.raises(ValueError, match="latitudes_deg"):
        equilibrium_sweep(tj.TetherParams(n_segments=20), [0.0, 120.0])
    with pytest.raises(ValueError, match="latitude_deg"):
        Grid(latitude_deg=[0.0, 95.0])
    with pytest.raises(ValueError, match="unknown"):
        Grid(stiffness=[1.0])
    with pytest.raises(ValueError, match="no effect on a equilibrium sweep"):
        sweep_equilibria(Grid(speed=[50.0]), tj.TetherParams(n_segments=20))
    with pytest.raises(ValueError, match=r"design_stress = \[60000000000.0, -1.0\] is invalid"):
        sweep_equilibria(Grid(design_stress=[60e9, -1.0]), tj.TetherParams(n_segments=20))


def test_equilibrium_sweep_equals_single_solves(eq_ds):
    ds = eq_ds
    assert ds.counterweight_mass.dims == ("latitude_deg", "design_stress")
    assert ds.positions.dims == ("latitude_deg", "design_stress", "node", "component")
    assert ds.counterweight_mass.attrs["units"] == "kg" and ds.latitude_deg.attrs["units"] == "deg"
    for lat in S.EQ_GRID.axes["latitude_deg"]:
        for stress in S.EQ_GRID.axes["design_stress"]:
            case = ds.sel(latitude_deg=lat, design_stress=stress)
            p = tj.TetherParams(n_segments=S.EQ_N, design_stress=stress)
            one = tj.solve_equilibrium(p, lat, throw=False)
            assert bool(case.feasible) == bool(one.feasible)
            if bool(one.feasible):
                assert float(case.counterweight_mass) == pytest.approx(
                    float(one.counterweight_mass), rel=1e-12
                )
                np.testing.assert_allclose(case.positions, one.positions, rtol=1e-12, atol=1e-6)
                assert str(case.reason.values) == ""
            else:  # marked with its reason, its numbers NaN (never a non-equilibrium's)
                assert str(case.status.values) == "beyond_max_latitude"
                assert "maximum reachable latitude" in str(case.reason.values)
                assert np.isnan(float(case.counterweight_mass)) and np.all(np.isnan(case.positions))


def test_sweep_files_round_trip(eq_ds, climb_ds, tmp_path):
    for ds in (eq_ds, climb_ds):
        path = tmp_path / f"{ds.attrs['what']}.nc"
        save_sweep(ds, path)
        back = load_sweep(path)
        for name, var in ds.data_vars.items():
            got = back[name].values
            if var.dtype.kind in "fc":
                np.testing.assert_array_equal(got, var.values)
            else:
                assert got.astype(str).tolist() == var.values.astype(str).tolist(), name
            assert back[name].attrs == var.attrs
        assert back.attrs["tether_jax_version"] == tj.__version__
        inputs = json.loads(back.attrs["inputs"])
        assert inputs["what"] == ds.attrs["what"] and "params" in inputs and "cases" in inputs


# ---------------------------------------------------------------- modal analyses
def test_modal_sweep_equals_single_analyses(modal_ds):
    ds = modal_ds
    assert ds.period_h.dims == ("latitude_deg", "design_stress", "mode") and ds.period_h.attrs["units"] == "h"
    p = tj.TetherParams(n_segments=S.MODAL_N)
    for lat in S.MODAL_GRID.axes["latitude_deg"]:
        case = ds.sel(latitude_deg=lat, design_stress=60e9)
        one = tj.solve_equilibrium(p, lat, throw=False)
        if not bool(one.feasible):
            assert str(case.modal_status.values) == "no_equilibrium" and np.all(np.isnan(case.period_h))
            continue
        res = tj.modal_analysis(p, one, S.N_MODES)
        np.testing.assert_allclose(case.period_h, res.periods_h, rtol=1e-9)
        np.testing.assert_allclose(case.real_part, res.real_parts, atol=1e-14)
        assert list(case.kind.values) == list(res.kinds)
        assert bool(case.stable) == res.stable


# ---------------------------------------------------------------- climbs
def _single(case: dict):
    p = tj.TetherParams(n_segments=S.CLIMB_N)
    eq = tj.solve_equilibrium(p, case["latitude_deg"])
    cl = paper_climber(
        eq, p, speed=case["speed"], mass=case["mass"], accel_distance=S.CLIMB_OPTIONS["accel_distance"]
    )
    return climb(p, eq, cl, t1=S.CLIMB_OPTIONS["t1"], progress=False)


@pytest.fixture(scope="module")
def singles():
    return {i: _single(case) for i, case in enumerate(S.CLIMB_CASES.cases()[:3])}


def test_climbs_switch_segments_on_their_own(climb_ds, singles):
    """Cases on different springs at the same time give the answers of their single runs."""
    ds = climb_ds
    contact = ds.contact_spring.isel(climber=0).values[:3]  # (case, time)
    # Each case moves on over several springs, and for a good part of the run the cases sit on
    # different springs at the same time.
    assert all(len(np.unique(row)) >= 2 for row in contact)
    apart = np.array([len(set(contact[:, t])) > 1 for t in range(contact.shape[1])])
    assert apart.mean() > 0.2, apart.mean()
    for i, single in singles.items():
        case = ds.isel(case=i)
        assert str(case.climb_status.values) == "successful"
        np.testing.assert_array_equal(ds.time.values, single.ts)
        np.testing.assert_array_equal(case.contact_spring.values[:, 0], single.track["contact"][:, 0])
        for name, key in (
            ("counterweight_displacement", "counterweight_displacement"),
            ("climber_distance", "distance"),
            ("climber_relative_speed", "relative_speed"),
            ("drive", "drive"),
            ("max_lateral", "max_lateral"),
            ("energy", "energy"),
        ):
            want = single.track[key]
            np.testing.assert_allclose(case[name].values, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
        np.testing.assert_allclose(case.tether_displacement.values, single.snapshots, rtol=1e-9, atol=1e-6)
        assert float(case.residual_lateral_amplitude) == pytest.approx(
            single.residual_amplitude("lateral"), rel=1e-9, nan_ok=True
        )
        assert float(case.max_vertical_deflection) == pytest.approx(
            single.max_vertical_deflection(), rel=1e-9
        )
        assert int(case.steps) == single.stats["steps"]


def test_climb_failures_stay_per_case(climb_ds):
    """The heavy climber fails on its own (with its reason); the case without an equilibrium is marked."""
    status = climb_ds.climb_status.values.astype(str)
    assert status[:3].tolist() == ["successful"] * 3
    # 3000 t on a 5 mm^2 tether: the energy balance or the displacement bound stops it in chunk 0.
    assert status[3] in ("energy_drift", "state_bound"), status[3]
    assert "in chunk 0" in str(climb_ds.message.values[3])
    failed_at = climb_ds.time.values > 0  # it fails in chunk 0: no row after t = 0 is kept
    assert np.all(np.isnan(climb_ds.counterweight_lateral.values[3][failed_at]))
    assert status[4] == "beyond_max_latitude" and "maximum reachable latitude" in str(
        climb_ds.message.values[4]
    )
    assert np.all(np.isnan(climb_ds.counterweight_lateral.values[4]))
    assert np.all(np.isfinite(climb_ds.counterweight_lateral.values[:3]))
    # The two that arrive within the run have a residual; the slow one (14.6 h) does not.
    assert np.isfinite(climb_ds.residual_lateral_amplitude.values[[0, 2]]).all()
    assert np.isnan(climb_ds.residual_lateral_amplitude.values[1])


def test_climbs_of_different_durations_use_their_own_windows():
    """No t1: each case runs to the longest end and its residual is taken over its own window.

    The cases of ``climb_ds`` with a residual time each (the same batch shapes: no new compilation).
    """
    residual = [1 * S.HOUR, 4 * S.HOUR, 2 * S.HOUR, 1 * S.HOUR, 1 * S.HOUR]
    cases = CaseList(
        [{**c, "residual_time": r} for c, r in zip(S.CLIMB_CASES.cases(), residual, strict=True)]
    )
    opts = {k: v for k, v in S.CLIMB_OPTIONS.items() if k != "t1"}
    ds = sweep_climbs(cases, tj.TetherParams(n_segments=S.CLIMB_N), **opts)
    arrival, end, t = ds.arrival_time.values[:3], ds.end_time.values[:3], ds.time.values
    np.testing.assert_allclose(end, arrival + residual[:3])
    assert t[-1] == pytest.approx(np.nanmax(ds.end_time.values))
    for i in range(3):
        window = (t >= arrival[i]) & (t <= end[i] * (1 + 1e-12))
        x = ds.counterweight_lateral.values[i][window]
        assert float(ds.residual_lateral_amplitude[i]) == pytest.approx(0.5 * (x.max() - x.min()), rel=1e-12)


def test_climb_sweep_resumes_from_its_checkpoints(climb_ds, tmp_path):
    class Stop(Exception):
        pass

    def stop(k, record):
        if k == 0:
            raise Stop

    with pytest.raises(Stop):
        S.climb_sweep(checkpoint_dir=tmp_path / "ck", on_chunk=stop)
    resumed = S.climb_sweep(checkpoint_dir=tmp_path / "ck")
    np.testing.assert_array_equal(
        resumed.counterweight_displacement.values, climb_ds.counterweight_displacement.values
    )
    assert resumed.climb_status.values.tolist() == climb_ds.climb_status.values.tolist()


# ---------------------------------------------------------------- devices and processes
def _compare(single, many, what):
    for name, var in single.data_vars.items():
        got, want = many[name].values, var.values
        if var.dtype.kind == "f":
            # relative to the variable's scale: the equator's droop angle is 1e-29 deg of rounding;
            # the undamped modes' real parts (1e-18 1/s of eigen-solver noise) to |lambda|
            scale = np.nanmax(np.abs(want)) if np.any(np.isfinite(want)) else 0.0
            if name in ("real_part", "max_real_part"):
                scale = float(np.nanmax(2 * np.pi / single["period"].values))
            np.testing.assert_allclose(
                got, want, rtol=1e-9, atol=1e-12 * scale, equal_nan=True, err_msg=f"{what}: {name}"
            )
        else:
            assert got.astype(str).tolist() == want.astype(str).tolist(), f"{what}: {name}"


def _check_runs(folder, logs, names, singles, processes):
    for code, text in logs:
        assert code == 0, text[-3000:]
    for name in names:
        many = load_sweep(os.path.join(folder, f"{name}.nc"))
        assert many.attrs["devices"] == 4 and many.attrs["processes"] == processes
        _compare(singles[name], many, f"{processes} process(es)/{name}")


def test_sweeps_on_four_devices_equal_the_single_device_ones(workers, eq_ds, modal_ds):
    """The equilibrium sweep (XLA's partitioner) and the modal sweep (shard_map, a host callback per
    case) with the batch sharded over 4 forced CPU devices of one process (6 cases padded to 8)."""
    folder, procs = workers["devices"]
    logs = _wait(procs)
    singles = {"equilibrium": eq_ds, "modal": modal_ds}
    _check_runs(folder, logs, singles, singles, processes=1)


def test_sweeps_on_two_processes_equal_the_single_device_ones(workers, eq_ds, climb_ds):
    """Two jax.distributed processes on 127.0.0.1 (gloo), 2 forced CPU devices each: 4 global devices.

    The equilibrium sweep and the climb sweep (shard_map with the native kernel on every process,
    the per-chunk gathering, the per-case failures, and the checkpoint folder that process 0 writes
    and both read).
    """
    folder, procs = workers["processes"]
    logs = _wait(procs)
    singles = {"equilibrium": eq_ds, "climb": climb_ds}
    _check_runs(folder, logs, singles, singles, processes=2)
    assert os.path.isfile(os.path.join(folder, "climb.ckpt", "manifest.json"))
