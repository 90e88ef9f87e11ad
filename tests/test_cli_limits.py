"""Issue 18 items 4 and 5: climbs and sweeps are bounded before anything is compiled, and every
one-line message names what the user can change (an option the command has, in its units).

The rule (README, cli.py): bad input is exit 2 with one line on stderr naming the option, before
any compilation. "Before compiling" is tested directly: the functions that would solve (and so
compile) an equilibrium or a climb are replaced by ones that fail the test when called.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers import patch_everywhere

import tether_jax as tj
from tether_jax.cli import build_parser, main
from tether_jax.cli.commands import LIBRARY_FLAGS, _with_options, command_options
from tether_jax.equilibrium import uniform as equilibrium
from tether_jax.simulation import climbing
from tether_jax.sweeps import climbs as sweep_climbs
from tether_jax.sweeps import modes as sweep_modal
from tether_jax.sweeps import runs as sweep_runs

SEG = ("--segments", "10")


def run_main(capsys, *argv):
    rc = main([str(a) for a in argv] + ["--no-compile-cache"])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


class Compiled(Exception):
    """Raised by the stand-ins: a refusal came after a solve began."""


@pytest.fixture
def no_solve(monkeypatch):
    """Fail the test if an equilibrium or a climb chunk would be solved (compiled)."""

    def forbidden(*a, **k):
        raise Compiled("a solve was started: the input was not refused before compiling")

    patch_everywhere(monkeypatch, equilibrium, "solve_equilibrium", forbidden)
    for module in (sweep_runs, sweep_climbs, sweep_modal):
        monkeypatch.setattr(module, "solve_equilibria", forbidden)
    monkeypatch.setattr(climbing, "first_track", forbidden)
    monkeypatch.setattr(climbing, "compiled_climb_chunk", forbidden)


def refused(capsys, tmp_path, *argv) -> str:
    """Run the command; assert exit 2, one line, nothing written; return the line."""
    out = tmp_path / "out"
    rc, _, err = run_main(capsys, *argv, "--out", out)
    line = one_line(err)
    assert rc == 2, line
    assert "a solve was started" not in line, line
    assert not out.exists()
    return line


# ---------------------------------------------------------------- 4. climbs: chunks and memory
@pytest.mark.parametrize(
    "extra, needles",
    [
        (
            ["--residual-hours", "1e9"],
            ["2.5e+08 chunks", "max_chunks = 10000", "--max-chunks", "--chunk-hours"],
        ),
        (["--chunk-hours", "1e-6"], ["max_chunks = 10000", "--max-chunks", "--chunk-hours"]),
        # raising --max-chunks passes that limit, and the memory of the output is the next one
        (["--chunk-hours", "1e-6", "--max-chunks", "1000000000"], ["GB", "--max-memory-gb"]),
        (["--max-memory-gb", "1e-4"], ["GB", "max_memory_bytes = 0.0001 GB", "--max-memory-gb"]),
        (["--max-chunks", "0"], ["--max-chunks = 0", "[1, inf)"]),
        (["--max-memory-gb", "-1"], ["--max-memory-gb = -1.0", "(0, inf)"]),
    ],
)
def test_climb_is_bounded_before_compiling(capsys, tmp_path, no_solve, extra, needles):
    line = refused(capsys, tmp_path, "climb", "--latitude", "0", *SEG, *extra)
    for needle in needles:
        assert needle in line, line


@pytest.fixture(scope="module")
def small():
    params = tj.TetherParams(n_segments=10)
    return params, tj.solve_equilibrium(params, 0.0)


def test_api_climb_is_bounded_before_compiling(small, monkeypatch):
    params, eq = small

    def forbidden(*a, **k):
        raise Compiled("compiled")

    monkeypatch.setattr(climbing, "first_track", forbidden)
    monkeypatch.setattr(climbing, "compiled_climb_chunk", forbidden)
    with pytest.raises(ValueError, match=r"into 2\.5e\+08 chunks, more than max_chunks = 10000"):
        tj.climb(params, eq, residual_time=3.6e12)
    with pytest.raises(ValueError, match=r"more than max_memory_bytes = 1e-09 GB"):
        tj.climb(params, eq, max_memory_bytes=1.0)
    with pytest.raises(ValueError, match=r"max_chunks = 0 is invalid"):
        tj.climb(params, eq, max_chunks=0)
    with pytest.raises(
        ValueError, match=r"Coupling\.r_min = 2e\+07 m is invalid: valid range is \(0, 1e\+07\) m"
    ):
        tj.climb(params, eq, coupling=tj.Coupling(r_min=2e7))
    # the limit is a limit, not a cap: raised, the same climb passes the check and is compiled
    with pytest.raises(Compiled):
        tj.climb(params, eq, residual_time=100 * 4 * 3600.0, max_chunks=200)
    with pytest.raises(ValueError, match=r"more than max_chunks = 100"):
        tj.climb(params, eq, residual_time=100 * 4 * 3600.0, max_chunks=100)


def test_climb_memory_counts_every_save():
    """The estimate is the stated count: every chunk's saves and snapshots twice, its final state once."""
    from tether_jax.simulation.climb_limits import climb_memory

    n_chunks, saves, snaps, n_nodes, m, k = 7, 120, 4, 101, 21, 2
    per_save = 8 * (16 * k + 15)
    per_snap = 8 * (3 * m + 1)
    final = 8 * (6 * n_nodes + 8 * k + 2)
    expect = n_chunks * (2 * (saves * per_save + snaps * per_snap) + final)
    assert climb_memory(n_chunks, saves, snaps, n_nodes, m, k) == expect
    assert climb_memory(n_chunks, saves, snaps, n_nodes, m, k, cases=3) == 3 * expect


# ---------------------------------------------------------------- 4. sweeps: cases x output
def _values(lo, hi, k):
    return ",".join(f"{v:.12g}" for v in np.linspace(lo, hi, k))


def test_million_case_grid_is_refused(capsys, tmp_path, no_solve):
    grid = ("--latitudes", _values(0, 30, 1000), "--param", "design_stress=" + _values(50e9, 60e9, 1000))
    line = refused(capsys, tmp_path, "sweep", "--what", "equilibrium", *SEG, *grid)
    assert "1000000 cases (1000 x 1000), more than max_cases = 100000" in line
    assert "--max-cases" in line
    # --max-cases raised: its output is the next limit (1e6 cases x 1.3 kB at n = 10)
    line = refused(capsys, tmp_path, "sweep", "--what", "equilibrium", *SEG, *grid, "--max-cases", "10000000")
    assert "GB" in line and "--max-memory-gb" in line


def test_sweep_memory_limit_is_an_option(capsys, tmp_path, no_solve):
    line = refused(
        capsys, tmp_path, "sweep", "--what", "modal", *SEG, "--latitudes", "0,10", "--max-memory-gb", "1e-6"
    )
    assert "the modal sweep's output would take about" in line and "--max-memory-gb" in line
    line = refused(
        capsys, tmp_path, "sweep", "--what", "equilibrium", *SEG, "--latitudes", "0,1", "--max-cases", "1"
    )
    assert "2 cases (2), more than max_cases = 1" in line


def test_climb_sweep_chunks_are_bounded(capsys, tmp_path, no_solve):
    line = refused(capsys, tmp_path, "sweep", "--what", "climb", *SEG, "--chunk-hours", "1e-6")
    assert "max_chunks = 10000" in line and "--max-chunks" in line and "--chunk-hours" in line


def test_api_sweep_is_bounded_before_compiling(no_solve):
    params = tj.TetherParams(n_segments=10)
    grid = {"latitude_deg": np.linspace(0, 30, 1000), "design_stress": np.linspace(50e9, 60e9, 1000)}
    with pytest.raises(ValueError, match=r"1000000 cases \(1000 x 1000\), more than max_cases = 100000"):
        tj.sweep("equilibrium", grid, params)
    with pytest.raises(ValueError, match=r"more than max_memory_bytes"):
        tj.sweep("equilibrium", grid, params, max_cases=10**7)
    with pytest.raises(ValueError, match=r"max_cases = 0 is invalid"):
        tj.sweep("modal", {"latitude_deg": [0]}, params, max_cases=0)
    with pytest.raises(ValueError, match=r"max_chunks = 10000"):
        tj.sweep("climb", {"latitude_deg": [0]}, params, chunk_duration=1e-3)


# ---------------------------------------------------------------- 5. messages that name the right thing
def _named_options(line: str) -> set[str]:
    return set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", line))


def _advice_messages() -> list[str]:
    """The library's failure messages that give advice (each as the library words it)."""
    from tether_jax.integrate.diagnosis import energy_failure, max_steps_error, state_failure
    from tether_jax.simulation.climb_setup import ClimbBounds

    record = {
        "index": 0,
        "t_start": 0.0,
        "t_end": 10.0,
        "ts": np.array([5.0, 10.0]),
        "energy_balance": np.array([0.0, 1e12]),
        "drive_work": np.zeros((2, 1)),
        "damping_work": np.zeros(2),
        "tidal_work": np.zeros(2),
        "max_lateral": np.array([0.0, 1e9]),
        "max_vertical": np.zeros(2),
        "counterweight_displacement": np.zeros((2, 3)),
        "offset": np.zeros((2, 1)),
        "steps": 10,
        "rejected_steps": 0,
    }
    bounds = ClimbBounds(energy_tolerance=1e-3, energy_floor=1e6, max_displacement=1e7, max_offset=1e6)
    no_energy = ClimbBounds(energy_tolerance=None, energy_floor=1e6, max_displacement=1e7, max_offset=1e6)
    messages = [
        str(bounds.check(record)),
        str(no_energy.check(record)),
        str(energy_failure(record["ts"], [0.0, 1e9], 0.0, "conserved", 1e-3, 1.0)),
        str(state_failure([1.0], np.full((1, 1, 3), 1e9), np.zeros((1, 3)), 1e7, 6.4e6)),
        str(max_steps_error(record, 100, "dopri8", "in chunk 0", 20.0)),
    ]
    assert all(m != "None" for m in messages)
    return messages


def test_climb_energy_advice_names_options_climb_has():
    """The issue's case: the climb's energy-drift error told the user to pass --energy-tolerance
    and --no-energy-check, which climb lacked. Now climb has them, and the advice names only
    options the command has."""
    climb_options = command_options(build_parser(), "climb")
    assert {"--energy-tolerance", "--no-energy-check", "--max-chunks", "--max-memory-gb"} <= climb_options
    line = _with_options(_advice_messages()[0], climb_options)
    assert "energy_tolerance" in line and "--energy-tolerance (or --no-energy-check)" in line
    assert _named_options(line) <= climb_options, line


def test_every_advice_names_only_options_of_its_command():
    """For every command and every advice message: each option the printed line names exists
    for that command (the library's names map to the options of LIBRARY_FLAGS)."""
    parser = build_parser()
    commands = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"][0].choices
    synthetic = [f"the {name} is exceeded" for name in LIBRARY_FLAGS]
    for command in commands:
        options = command_options(parser, command)
        for message in _advice_messages() + synthetic:
            line = _with_options(message, options)
            assert _named_options(line) - _named_options(message) <= options, (command, line)


def test_simulate_keeps_its_advice():
    """simulate has every option its advice names: the list is unchanged there."""
    options = command_options(build_parser(), "simulate")
    line = _with_options(_advice_messages()[2], options)
    assert "(options: --fixed-dt, --energy-tolerance (or --no-energy-check), --rtol, --atol)" in line


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--start-km", "1e9"], "--start-km = 1e+09 is invalid: the climber climbs to the GEO radius"),
        (["--start-km", "1e9", "--distance-km", "10", "--accel-km", "1"], "--start-km = 1e+09 is invalid"),
        (["--start-km", "100", "--distance-km", "1e9", "--accel-km", "1"], "--start-km + --distance-km"),
    ],
)
def test_start_beyond_the_top_names_start_km(capsys, tmp_path, extra, needle):
    line = refused(capsys, tmp_path, "climb", "--latitude", "0", *SEG, *extra)
    assert needle in line, line
    assert "km" in line


def test_r_min_beyond_a_segment_is_bad_input(capsys, tmp_path, no_solve):
    # n = 10: a segment is L / n = 1e4 km
    line = refused(capsys, tmp_path, "climb", "--latitude", "0", *SEG, "--r-min", "1e9")
    assert "r_min = 1e+09 m is invalid" in line and "segment" in line and "--r-min" in line
    line = refused(capsys, tmp_path, "sweep", "--what", "climb", *SEG, "--r-min", "1e7")
    assert "r_min = 1e+07 m is invalid" in line and "--r-min" in line


@pytest.mark.parametrize("item", ["reaction=0.5", "feed_forward=2", "reaction=1,0.5"])
def test_switch_parameters_take_zero_or_one(capsys, tmp_path, no_solve, item):
    line = refused(capsys, tmp_path, "sweep", "--what", "climb", *SEG, "--param", item)
    name = item.split("=")[0]
    assert f"{name} = " in line and "valid values are 0 (off) and 1 (on)" in line


def test_switch_parameters_accept_zero_and_one():
    from tether_jax.sweeps.cases import Grid

    assert Grid(reaction=[0, 1], feed_forward=[1]).shape == (2, 1)


@pytest.mark.parametrize(
    "cases, options, needle",
    [
        ({"latitude_deg": ["a"]}, {}, "sweep parameter latitude_deg = ['a'] is invalid"),
        ({"latitude_deg": "abc"}, {}, "sweep parameter latitude_deg = 'abc' is invalid"),
        ({"design_stress": {"a": 1}}, {}, "sweep parameter design_stress"),
        ([{"latitude_deg": "x"}], {}, "sweep parameter latitude_deg = ['x'] is invalid"),
        ([1, 2], {}, "CaseList: case 0 is a int"),
        ({"latitude_deg": [0]}, {"latitude_deg": "x"}, "latitude_deg = 'x' is not a number"),
    ],
)
def test_sweep_names_the_field_of_a_wrong_type(no_solve, cases, options, needle):
    with pytest.raises(ValueError) as err:
        tj.sweep("equilibrium", cases, tj.TetherParams(n_segments=10), **options)
    assert needle in str(err.value)


@pytest.mark.parametrize(
    "options, needle",
    [
        ({"mass": "x"}, "mass = 'x' is not a number"),
        ({"speed": -1.0}, "speed = -1.0 is invalid"),
        ({"start_distance": "x"}, "start_distance = 'x' is not a number"),
        ({"gains": "x"}, "gains must be a tether_jax.physics.control.PIGains or None, got str"),
        ({"residual_time": "x"}, "residual_time = 'x' is not a number"),
        ({"t1": "x"}, "t1 = 'x' is not a number"),
    ],
)
def test_climb_sweep_names_the_option_of_a_wrong_type(no_solve, options, needle):
    with pytest.raises(ValueError) as err:
        tj.sweep("climb", {"latitude_deg": [0]}, tj.TetherParams(n_segments=10), **options)
    assert needle in str(err.value)


@pytest.mark.parametrize("parts", ["", "equilibrium,,modal", ","])
def test_reproduce_refuses_empty_parts(capsys, tmp_path, parts):
    line = refused(capsys, tmp_path, "reproduce", "--parts", parts)
    assert "--parts: unknown part ''" in line and "valid parts are" in line
