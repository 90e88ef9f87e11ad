"""One test per case of issue 9: inputs that gave a wrong answer with exit 0, a traceback, or no bound.

Each case must now give a correct result or one line on stderr with exit code
2 (bad input) or 1 (a failed solve or an interrupt), and leave no partial output.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax._base.outputs import strict_json
from tether_jax.cli import main
from tether_jax.integrate import checkpoints as ck
from tether_jax.modal.analysis import modal_analysis
from tether_jax.modal.eigen import ModalWarning


def run_main(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def no_leftovers(folder) -> None:
    """Nothing half-written: no hidden temporary output folders."""
    assert not [f for f in os.listdir(folder) if ".tmp-" in f or ".old-" in f], os.listdir(folder)


# ---------------------------------------------------------------- 1. impossible equilibria
@pytest.mark.parametrize(
    "argv, needles",
    [
        (
            ["equilibrium", "--latitude", "0", "--segments", "50", "--stress", "6e9", "--json"],
            ["at 6 GPa", "n = 50 segments", "at least 90"],
        ),
        (
            ["equilibrium", "--latitude", "0", "--stress", "1e9", "--json"],
            ["at 1 GPa", "area ratio of 1.29e+23"],
        ),
        (
            ["equilibrium", "--latitude", "0", "--segments", "50", "--length", "3e7", "--json"],
            ["top at 38,178 km", "below the GEO radius 42,164 km", "no counterweight can hold it"],
        ),
        (
            ["equilibrium", "--latitude", "10", "--segments", "50", "--modulus", "1e300", "--json"],
            ["design strain sigma0/E = 6e-290", "lower E"],
        ),
        (
            ["max-latitude", "--segments", "50", "--stress", "1e300", "--json"],
            ["1e+300 Pa", "overflows float64"],
        ),
        (
            ["max-latitude", "--segments", "50", "--length", "1e6"],
            ["top at 7,438 km", "below the GEO radius"],
        ),
    ],
)
def test_impossible_equilibrium_is_one_line_exit_2(capsys, argv, needles):
    rc, out, err = run_main(capsys, *argv)
    assert rc == 2 and out == ""
    line = one_line(err)
    assert line.startswith("tether-jax: error:")
    for needle in needles:
        assert needle in line, line


def test_impossible_equilibria_are_status_values_under_vmap():
    """throw=False sweeps: each impossible case is a named status, the feasible one passes."""
    base = tj.TetherParams(n_segments=50)
    stresses = jnp.array([60e9, 6e9, 60e9])
    lengths = jnp.array([1e8, 1e8, 3e7])

    @eqx.filter_jit
    @jax.vmap
    def sweep(s, length):
        p = eqx.tree_at(lambda q: (q.design_stress, q.length), base, (s, length))
        return tj.solve_equilibrium(p, 0.0, throw=False)

    eqs = sweep(stresses, lengths)
    S = tj.EquilibriumStatus
    assert np.asarray(eqs.feasible).tolist() == [True, False, False]
    assert np.asarray(eqs.status == S.too_few_segments).tolist() == [False, True, False]
    assert np.asarray(eqs.status == S.top_below_geo).tolist() == [False, False, True]
    assert np.all(np.isfinite(np.asarray(eqs.positions[0])))


def test_simulate_and_modal_refuse_an_impossible_equilibrium():
    p = tj.TetherParams(n_segments=50, length=3e7)
    eq = tj.solve_equilibrium(p, 0.0, throw=False)
    assert not bool(eq.feasible)
    with pytest.raises(tj.NoEquilibriumError, match="simulate: the tether's top at 38,178 km"):
        tj.simulate(p, eq, 1800.0)
    with pytest.raises(tj.NoEquilibriumError, match="modal_analysis: .*below the GEO radius"):
        modal_analysis(p, eq, 3)


def test_json_is_strict(capsys):
    assert strict_json({"a": float("inf"), "b": [np.nan, np.float64(1.5)], "c": np.int64(2)}) == (
        '{"a": null, "b": [null, 1.5], "c": 2}'
    )
    rc, out, _ = run_main(capsys, "equilibrium", "--latitude", "10", "--segments", "50", "--json")
    assert rc == 0

    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    record = json.loads(out, parse_constant=refuse)
    assert record["counterweight_mass_kg"] > 0 and record["tether_mass_kg"] > 0


# ---------------------------------------------------------------- 2. fixed-step blow-up
def test_fixed_step_blow_up_fails_and_leaves_nothing(capsys, tmp_path):
    out = tmp_path / "blow"
    rc, stdout, err = run_main(
        capsys,
        *("simulate", "--latitude", "10", "--segments", "100", "--hours", "2", "--chunk-hours", "0.5"),
        *("--solver", "rk4_fixed", "--fixed-dt", "60", "--counterweight-offset", "1000", "--json"),
        *("--out", out),
    )
    assert rc == 1 and stdout == ""
    line = one_line(err)
    assert line.startswith("tether-jax: simulation failed: the Jacobi integral drifted")
    assert "in chunk 0" in line and "--fixed-dt" in line
    assert not out.exists()
    no_leftovers(tmp_path)


def test_runaway_state_is_a_state_bound_error():
    """With the energy check off, a runaway node is still caught by the displacement bound."""
    p = tj.TetherParams(n_segments=12)
    eq = tj.solve_equilibrium(p, 10.0)
    # RK4 at omega_max dt ~ 6.5 (beyond its 2.8): the fastest mode grows ~50x per step.
    kw = dict(solver="rk4_fixed", fixed_dt=900.0, chunk_duration=900.0, saves_per_chunk=6, max_steps=20_000)
    with pytest.raises(tj.StateBoundError, match="moved .* beyond max_displacement = 1e\\+04 m"):
        tj.simulate(
            p, eq, 6 * 3600.0, counterweight_offset=1000.0, energy_check=None, max_displacement=1e4, **kw
        )


# ---------------------------------------------------------------- 4. one line, not a traceback
def test_perturb_mode_beyond_the_oscillatory_modes(capsys, tmp_path):
    rc, _, err = run_main(
        capsys,
        *("simulate", "--latitude", "10", "--segments", "50", "--hours", "0.1", "--perturb-mode", "5"),
        *("--damping-time", "1e4", "--out", tmp_path / "x"),
    )
    assert rc == 2
    assert "only 2 oscillatory modes exist" in one_line(err)
    assert not (tmp_path / "x").exists()


def test_modal_of_an_impossible_equilibrium(capsys):
    rc, _, err = run_main(
        capsys, "modal", "--latitude", "0", "--segments", "50", "--stress", "5e9", "--modes", "3"
    )
    assert rc == 2 and "n = 50 segments" in one_line(err)


@pytest.mark.parametrize("kind", ["file", "under-a-file"])
def test_bad_out_paths(capsys, tmp_path, kind):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    out = afile if kind == "file" else afile / "x"
    rc, _, err = run_main(
        capsys, "simulate", "--latitude", "10", "--hours", "0.1", "--segments", "10", "--out", out
    )
    assert rc == 2
    line = one_line(err)
    assert str(afile.name) in line
    assert afile.read_text() == "keep me"
    no_leftovers(tmp_path)


def _records(n=3):
    return [
        {
            "index": k,
            "t_start": float(k),
            "t_end": float(k + 1),
            "ts": np.array([k + 0.5, k + 1.0]),
            "x": np.arange(4.0) + k,
            "steps": 3,
        }
        for k in range(n)
    ]


def _store(path, n_chunks=3):
    return ck.Checkpoints(
        path,
        "f" * 64,
        n_chunks,
        fmt="test/1",
        array_keys=("ts", "x"),
        scalar_keys=("index", "t_start", "t_end", "steps"),
        units={},
    )


@pytest.mark.parametrize("damage", ["truncate", "delete", "garble", "nan-with-valid-digest"])
def test_bad_checkpoint_chunk_is_named_and_dropped(tmp_path, damage):
    store = _store(tmp_path / "c")
    assert store.load() == []
    recs = _records()
    if damage == "nan-with-valid-digest":
        recs[1]["x"] = recs[1]["x"].copy()
        recs[1]["x"][2] = np.nan
    for r in recs:
        store.write(r)
    chunk1 = tmp_path / "c" / "chunk_00001.npz"
    if damage == "truncate":
        chunk1.write_bytes(chunk1.read_bytes()[:1000])
    elif damage == "delete":
        chunk1.unlink()
    elif damage == "garble":
        data = bytearray(chunk1.read_bytes())
        data[200] ^= 0xFF
        chunk1.write_bytes(bytes(data))
    with pytest.warns(ck.CheckpointWarning, match="chunk_00001.npz' is .*resuming from chunk 1"):
        loaded = _store(tmp_path / "c").load()
    assert len(loaded) == 1 and np.array_equal(loaded[0]["x"], recs[0]["x"])
    man = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert man["completed"] == 1 and len(man["sha256"]) == 1
    assert not (tmp_path / "c" / "chunk_00002.npz").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_inside_a_checkpoint_write_waits_for_the_write(tmp_path, monkeypatch, signum):
    # The CI failure of 78e43e2: a Ctrl-C inside np.savez left a half-closed zip ("Can't close the
    # ZIP file while there is an open writing handle on it") and was reported as that error. The
    # signal is now raised by the process itself in the middle of the write, at the worst point.
    from tether_jax._base.outputs import Terminated, signals_as_interrupts

    real_savez = np.savez

    def savez_interrupted(file, **arrays):
        os.kill(os.getpid(), signum)  # delivered to Python's handler at the next bytecode
        time.sleep(0.01)
        real_savez(file, **arrays)

    store = _store(tmp_path / "c")
    store.load()
    recs = _records()
    store.write(recs[0])
    monkeypatch.setattr(ck.np, "savez", savez_interrupted)
    with signals_as_interrupts(), pytest.raises(KeyboardInterrupt) as info:
        store.write(recs[1])
    assert isinstance(info.value, Terminated) == (signum == signal.SIGTERM)
    man = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert man["completed"] == 2 == store.completed  # the chunk and its manifest entry both landed
    monkeypatch.setattr(ck.np, "savez", real_savez)
    loaded = _store(tmp_path / "c").load()  # every digest checks: no warning, nothing dropped
    assert [r["index"] for r in loaded] == [0, 1] and np.array_equal(loaded[1]["x"], recs[1]["x"])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == [
        "chunk_00000.npz",
        "chunk_00001.npz",
        "manifest.json",
    ]


@pytest.mark.parametrize("text", ["[]", "{", "", '{"format": "test/1"}'])
def test_unreadable_manifest_is_refused_with_the_command_that_clears_it(tmp_path, text):
    store = _store(tmp_path / "c")
    store.load()
    for r in _records():
        store.write(r)
    (tmp_path / "c" / "manifest.json").write_text(text)
    with pytest.raises(ck.CheckpointError, match="rm -r ") as info:
        _store(tmp_path / "c").load()
    assert "\n" not in str(info.value)


def test_corrupt_chunk_resume_gives_the_same_result(tmp_path):
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 20.0)
    kw = dict(counterweight_offset=300.0, chunk_duration=900.0, saves_per_chunk=3)
    run = tmp_path / "run"
    whole = tj.simulate(p, eq, 3600.0, checkpoint_dir=run, **kw)
    (run / "chunk_00002.npz").write_bytes(b"")
    with pytest.warns(ck.CheckpointWarning, match="chunk_00002"):
        again = tj.simulate(p, eq, 3600.0, checkpoint_dir=run, **kw)
    np.testing.assert_array_equal(np.asarray(again.displacements), np.asarray(whole.displacements))
    np.testing.assert_array_equal(np.asarray(again.energy), np.asarray(whole.energy))


def test_native_choice_is_in_the_fingerprint(tmp_path, monkeypatch):
    """Resuming with the other step implementation (equal only to round-off) is refused."""
    from tether_jax.integrate import chunks

    class Stop(Exception):
        pass

    def stop(*a, **k):
        raise Stop  # the manifest is written by then; no need to compile anything

    monkeypatch.setattr(chunks, "run_chunks", stop)
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 20.0)
    monkeypatch.setattr(tj.native.kernel, "available", lambda: True)
    with pytest.raises(Stop):
        tj.simulate(p, eq, 600.0, checkpoint_dir=tmp_path / "c", native=False)
    with pytest.raises(tj.CheckpointError, match="different inputs"):
        tj.simulate(p, eq, 600.0, checkpoint_dir=tmp_path / "c", native=True)


def _default_sigint():
    # A suite started in the background by a non-interactive shell inherits SIGINT ignored, and
    # so would the child (Python then installs no KeyboardInterrupt handler): give it the default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli_process(args, **kw):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.Popen(
        [sys.executable, "-m", "tether_jax.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=_default_sigint,
        **kw,
    )


def test_interrupt_is_one_line_and_resumable(tmp_path):
    ckpt, out = tmp_path / "ckpt", tmp_path / "out"
    args = ["simulate", "--latitude", "20", "--segments", "10", "--hours", "500", "--chunk-hours", "0.25"]
    proc = _cli_process([*args, "--counterweight-offset", "300", "--checkpoint", ckpt, "--out", out])
    try:
        deadline = time.time() + 240
        while not (ckpt / "chunk_00002.npz").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.time() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    line = one_line(err)
    assert line.startswith("tether-jax: interrupted in chunk") and "resume with the same command" in line
    done = json.loads((ckpt / "manifest.json").read_text())["completed"]
    assert f"({done} finished and checkpointed" in line
    assert not out.exists()
    no_leftovers(tmp_path)


def test_sigterm_is_an_interrupt_so_cleanup_runs(tmp_path):
    from tether_jax._base.outputs import OutputDir, Terminated, signals_as_interrupts

    with pytest.raises(Terminated):
        with signals_as_interrupts(), OutputDir(tmp_path / "out") as out:
            open(out.file("half.txt"), "w").close()
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises before this ends
    assert os.listdir(tmp_path) == []
    rc_line = __import__("tether_jax.cli.common", fromlist=["exit_status"]).exit_status(
        Terminated("terminated")
    )
    assert rc_line == (1, "tether-jax: interrupted: terminated")


def test_closed_pipe_is_one_line(capsys, monkeypatch):
    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    rc = None
    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    rc = main(["max-latitude", "--segments", "10", "--json"])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert rc == 1
    assert "output pipe was closed" in one_line(err)


# ---------------------------------------------------------------- 5. bounded by the input
@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--hours", "0.1", "--chunk-hours", "1e-9"], ["1e+08 chunks", "max_chunks = 10000", "--max-chunks"]),
        (["--hours", "10", "--chunk-hours", "0.001"], ["GB", "--max-memory-gb", "--node-stride"]),
        (["--hours", "0.1", "--solver", "rk4_fixed", "--fixed-dt", "1e-9"], ["3.6e+11 steps", "--fixed-dt"]),
        (
            ["--hours", "0.1", "--perturb-mode", "2", "--amplitude", "1e30"],
            ["--amplitude", "--max-displacement"],
        ),
        (
            ["--hours", "0.1", "--counterweight-offset", "1e20"],
            ["--counterweight-offset", "--max-displacement"],
        ),
    ],
)
def test_limits_are_checked_up_front(capsys, tmp_path, extra, needles):
    t0 = time.perf_counter()
    rc, _, err = run_main(
        capsys, "simulate", "--latitude", "10", "--segments", "50", *extra, "--out", tmp_path / "x"
    )
    assert rc == 2
    line = one_line(err)
    for needle in needles:
        assert needle in line, line
    assert time.perf_counter() - t0 < 60  # refused before any solve
    assert not (tmp_path / "x").exists()


def test_max_steps_is_an_option(capsys, tmp_path):
    rc, _, err = run_main(
        capsys,
        *(
            "simulate",
            "--latitude",
            "10",
            "--segments",
            "10",
            "--hours",
            "0.5",
            "--counterweight-offset",
            "100",
        ),
        *("--max-steps", "5", "--out", tmp_path / "x"),
    )
    assert rc == 1
    line = one_line(err)
    assert "max_steps = 5 reached" in line and "--max-steps" in line


# ---------------------------------------------------------------- 6. outputs
def test_out_is_atomic_and_never_overwritten_silently(capsys, tmp_path):
    out = tmp_path / "sim"
    base = ["simulate", "--latitude", "10", "--segments", "10", "--hours", "0.05", "--json", "--out", out]
    assert run_main(capsys, *base, "--counterweight-offset", "100")[0] == 0
    first = (out / "simulation.npz").read_bytes()
    assert sorted(os.listdir(out)) == ["counterweight.png", "simulation.json", "simulation.npz"]
    rc, _, err = run_main(capsys, *base, "--counterweight-offset", "200")
    assert rc == 2 and "exists and is not empty" in one_line(err) and "--overwrite" in err
    assert (out / "simulation.npz").read_bytes() == first
    assert run_main(capsys, *base, "--counterweight-offset", "200", "--overwrite")[0] == 0
    assert (out / "simulation.npz").read_bytes() != first
    no_leftovers(tmp_path)
    rc, _, err = run_main(capsys, *base[:-1], tmp_path / "new", "--checkpoint", tmp_path / "new" / "ck")
    assert rc == 2 and "overlap" in one_line(err)


# ---------------------------------------------------------------- 7. silent shortfalls
def test_fewer_modes_than_asked_are_said(capsys):
    rc, out, err = run_main(
        capsys,
        "modal",
        "--latitude",
        "10",
        "--segments",
        "50",
        "--damping-time",
        "1e4",
        "--modes",
        "7",
        "--json",
    )
    assert rc == 0
    assert one_line(err).startswith("tether-jax: warning: only 2 of the 7 requested modes are oscillatory")
    record = json.loads(out)
    assert record["modes_requested"] == 7 and record["modes_found"] == 2 == len(record["modes"])
    p = tj.TetherParams(n_segments=50, damping_time=1e4)
    with pytest.warns(ModalWarning, match="only 2 of the 7"):
        res = modal_analysis(p, tj.solve_equilibrium(p, 10.0), 7)
    assert res.n_found == 2 and res.n_requested == 7


def test_extreme_damping_modal_fails_in_one_line(capsys):
    """The stated criterion (modal.eigen.check_resolvable, docs/modal.md), not what LAPACK returns.

    The balanced state matrix's norm over the frame rate is computed here
    independently (SciPy, from the Jacobian); above RESOLUTION / eps the
    analysis fails in one line, below it an overdamped tether reports no
    oscillatory mode with a warning, exit 0.
    """
    import scipy.sparse

    from tether_jax.modal import eigen as modal_eigen
    from tether_jax.modal import jacobian as modal_jacobian

    def ratio(eta):
        p = tj.TetherParams(n_segments=50, damping_time=eta)
        eq = tj.solve_equilibrium(p, 10.0)
        system = eq.system(p).without_tides()
        jac = modal_jacobian.jacobian_blocks(system, eq.positions).to_scipy()
        omega = float(system.earth.omega)
        sm = np.repeat(np.sqrt(np.asarray(system.masses)), 3)  # D = diag(4 omega sqrt(m), sqrt(m))
        d = np.concatenate([4 * omega * sm, sm])
        jb = scipy.sparse.diags(d) @ jac @ scipy.sparse.diags(1 / d)
        return abs(jb).sum(axis=1).max() / omega

    limit = modal_eigen.RESOLUTION / np.finfo(float).eps
    assert ratio(1e300) > limit > ratio(1e8)
    rc, _, err = run_main(
        capsys, "modal", "--latitude", "10", "--segments", "50", "--damping-time", "1e300", "--modes", "7"
    )
    assert rc == 1
    assert one_line(err).startswith(
        "tether-jax: solver failed: the eigen-solve cannot resolve the slow modes in float64"
    )
    assert "reduce damping_time" in err
    rc, out, err = run_main(
        capsys, "modal", "--latitude", "10", "--segments", "50", "--damping-time", "1e8", "--modes", "7",
        "--json",
    )
    assert rc == 0, err
    assert one_line(err).startswith("tether-jax: warning: only 0 of the 7 requested modes are oscillatory")
    assert "overdamped" in err
    assert json.loads(out)["modes_found"] == 0
