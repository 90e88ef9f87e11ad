"""The ``tether-jax`` command line. No physics here: it only calls the library.

Exit codes: 0 success; 2 bad input (including inputs for which no equilibrium
exists, and unwritable outputs); 1 a solve that failed, or an interrupt. Every
failure ends with one line on stderr (``--debug`` shows the traceback), and
``--json`` output is strict JSON. Output folders (``--out``) are written
atomically (:mod:`tether_jax._outputs`); subcommands registered later get the
same handling from :func:`main`.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys

import numpy as np

from ._outputs import (
    OutputDir,
    exit_status,
    one_line_warnings,
    output_dir,
    saved_path,
    say_not_saved,
    signals_as_interrupts,
    strict_json,
)

PARAM_OPTIONS = (
    # flag, TetherParams field, type, help
    ("--stress", "design_stress", float, "design stress sigma0 (Pa), default 60e9"),
    ("--modulus", "youngs_modulus", float, "Young's modulus E (Pa), default 1000e9"),
    ("--density", "density", float, "density (kg/m^3), default 1100"),
    ("--area", "anchor_area", float, "anchor cross-section A_1 (m^2), default 5e-6"),
    ("--length", "length", float, "unstrained length L (m), default 1e8"),
    ("--segments", "n_segments", int, "number of segments n, default 1000"),
    ("--damping-time", "damping_time", float, "Kelvin-Voigt retardation time eta (s), default 0"),
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # bad usage: one line, exit 2
        self.exit(2, f"tether-jax: error: {message}\n")


def _add_params(p: argparse.ArgumentParser) -> None:
    for flag, field, typ, help_ in PARAM_OPTIONS:
        p.add_argument(flag, dest=field, type=typ, default=None, help=help_)
    p.add_argument(
        "--residual-tol",
        type=float,
        default=None,
        help="largest nodal force residual of a feasible equilibrium, as a fraction of the anchor "
        "tension, default 1e-6",
    )
    _add_perturbations(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _tolerance(args) -> dict:
    """The equilibrium's residual_tol from --residual-tol (validated by the library)."""
    return {} if args.residual_tol is None else {"residual_tol": args.residual_tol}


def _add_perturbations(p: argparse.ArgumentParser) -> None:
    """--j2 and --tides (MODEL.md 9), off by default; recorded in every output."""
    from .constants import J2_EARTH
    from .tides import DEFAULT_EPOCH

    p.add_argument(
        "--j2",
        type=float,
        nargs="?",
        const=J2_EARTH,
        default=None,
        help=f"Earth's oblateness: J2 = VALUE, or {J2_EARTH} without one (default: off, point mass)",
    )
    p.add_argument(
        "--tides",
        nargs="?",
        const="moon+sun",
        choices=("moon+sun", "moon", "sun"),
        default=None,
        help="lunisolar tides in the time simulation (default: off); the equilibrium and modes are tide-free",
    )
    p.add_argument(
        "--epoch", default=DEFAULT_EPOCH, help=f"UTC epoch of t = 0 for --tides, default {DEFAULT_EPOCH}"
    )
    p.add_argument(
        "--anchor-longitude",
        type=float,
        default=0.0,
        help="east longitude of the anchor meridian for --tides (deg), default 0",
    )


def _params(args):
    from .constants import Earth
    from .params import TetherParams
    from .tides import Tides

    kwargs = {f: getattr(args, f) for _, f, _, _ in PARAM_OPTIONS if getattr(args, f) is not None}
    if getattr(args, "j2", None) is not None:
        kwargs["earth"] = Earth(j2=args.j2)
    if getattr(args, "tides", None) is not None:
        kwargs["tides"] = Tides.at(
            args.epoch,
            moon="moon" in args.tides,
            sun="sun" in args.tides,
            longitude_deg=args.anchor_longitude,
        )
    return TetherParams(**kwargs)


def _perturbations(params, static: bool = True) -> dict:
    """The perturbations of ``params`` for output metadata (MODEL.md 9); ``static``: a tide-free result."""
    j2 = params.earth.j2
    out = {
        "j2": None if j2 is None else float(j2),
        "tides": None if params.tides is None else params.tides.metadata(),
    }
    if static and params.tides is not None:
        out["tides"]["note"] = (
            "tides are a forcing of the simulation: this static or modal result is tide-free"
        )
    return out


def _emit(args, record: dict, lines: list[str]) -> None:
    if args.json:
        print(strict_json(record))
    else:
        print("\n".join(lines))


def add_output_options(
    p: argparse.ArgumentParser, default: str | None, what: str, required: bool = False
) -> None:
    """``--out`` (written atomically) and ``--overwrite``, for every subcommand that writes a folder.

    ``default`` None: without ``--out`` the command writes nothing (the rules: :func:`tether_jax._outputs.output_dir`);
    ``required``: the command's whole product is its folder (``reproduce``), so ``--out`` must be given.
    """
    if required:
        where = "required"
    else:
        where = f"default ./{default}" if default is not None else "default: none, nothing is written"
    p.add_argument("--out", default=default, required=required, help=f"output folder for {what} ({where})")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace --out as a whole if it exists and is not empty (else refused)",
    )


def _positive(name: str, value, integer: bool = False):
    if value is None:
        return None
    ok = math.isfinite(value) and value > 0 if not integer else value >= 1
    if not ok:
        raise ValueError(
            f"{name} = {value} is invalid: valid range is {'[1, inf)' if integer else '(0, inf)'}"
        )
    return value


def _fmt_table(record: dict) -> list[str]:
    width = max(len(k) for k in record)
    out = []
    for k, v in record.items():
        if isinstance(v, dict):
            v = strict_json(v)
        out.append(f"{k:<{width}}  {v:.10g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return out


# ---------------------------------------------------------------- equilibrium
def cmd_equilibrium(args) -> int:
    from .equilibrium import solve_equilibrium

    params = _params(args)
    eq = solve_equilibrium(params, args.latitude, **_tolerance(args))
    top = np.asarray(eq.positions[-1])
    record = {
        "latitude_deg": float(eq.latitude_deg),
        "droop_angle_deg": float(eq.droop_angle_deg),
        "counterweight_mass_kg": float(eq.counterweight_mass),
        "tether_mass_kg": float(eq.tether_mass),
        "mass_ratio": float(eq.mass_ratio),
        "top_radius_km": float(np.linalg.norm(top) / 1e3),
        "top_z_km": float(top[2] / 1e3),
        "max_area_ratio": float(np.max(eq.areas) / eq.areas[0]),
        "max_force_residual_N": float(eq.max_force_residual * params.design_stress * params.anchor_area),
        "newton_steps": int(eq.iterations),
        "perturbations": _perturbations(params),
    }
    _emit(args, record, _fmt_table(record))
    return 0


def cmd_max_latitude(args) -> int:
    from .equilibrium import max_latitude

    params = _params(args)
    record = {
        "max_latitude_deg": float(max_latitude(params, **_tolerance(args))),
        "perturbations": _perturbations(params),
    }
    _emit(args, record, _fmt_table(record))
    return 0


#: n of ``reproduce --quick``
QUICK_SEGMENTS = 100


def cmd_reproduce(args) -> int:
    from .params import TetherParams
    from .reproduce import PARTS, reproduce

    parts = args.parts.split(",") if args.parts is not None else None  # "" is no part: refused
    for name in parts or []:
        if name not in PARTS:
            raise ValueError(f"--parts: unknown part {name!r}; valid parts are {', '.join(PARTS)}")
    n = args.segments if args.segments is not None else (QUICK_SEGMENTS if args.quick else None)
    params = TetherParams() if n is None else TetherParams(n_segments=n)
    # The climbs' finished cases and checkpoints live beside --out (the atomic output folder
    # would take them away with an interrupted run): a rerun resumes there.
    cases = args.cases or f"{os.path.normpath(args.out)}.cases"
    with OutputDir(args.out, overwrite=args.overwrite, apart={"--cases": cases}) as out:
        reproduce(
            out.tmp,
            params,
            parts,
            log=lambda m: print(m, file=sys.stderr, flush=True),
            cases=cases,
            quick=args.quick,
        )
    print(f"{args.out}/report.md")
    return 0


# ---------------------------------------------------------------- simulate
SIMULATION_FILES = """Output of `tether-jax simulate` (in --out DIR):
  simulation.npz   arrays (SI units; T save times, K saved nodes, counterweight last):
                   ts_s (T,), node_indices (K,), reference_positions_m (K, 3) equilibrium positions,
                   displacements_m (T, K, 3) r - r_eq, velocities_m_s (T, K, 3),
                   energy_J (T,) Jacobi integral minus its equilibrium value,
                   tidal_work_J (T,) with --tides: the tides' work since t = 0 (energy_J - energy_J[0] equals it)
  simulation.json  inputs (parameters, latitude, perturbation, solver, tolerances) and stats
  counterweight.png  the counterweight's displacement from equilibrium against time"""


def _perturbation_mode(params, eq, mode: int, amplitude: float):
    import warnings

    from . import modal

    if mode > modal.MAX_MODES:
        raise ValueError(f"--perturb-mode = {mode} is invalid: valid range is [1, {modal.MAX_MODES}]")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", modal.ModalWarning)  # said below, as the error
        analysis = modal.modal_analysis(params, eq, mode)
    if analysis.n_found < mode:
        why = f" (with --damping-time {float(params.damping_time):g} s the others are overdamped)"
        raise ValueError(
            f"--perturb-mode {mode}: only {analysis.n_found} oscillatory modes exist for these parameters"
            f"{why if float(params.damping_time) > 0 else ''}: choose a mode in 1..{analysis.n_found}"
            if analysis.n_found
            else f"--perturb-mode {mode}: no oscillatory mode exists for these parameters{why}"
        )
    shape = np.real(np.asarray(analysis.shapes[mode - 1]))
    peak = float(np.max(np.linalg.norm(shape, axis=-1)))
    if not peak > 0:
        raise ValueError(f"--perturb-mode {mode}: the mode shape is zero")
    return amplitude * shape / peak, float(np.asarray(analysis.periods_h)[mode - 1])


def cmd_simulate(args) -> int:
    from .equilibrium import solve_equilibrium
    from .simulation import simulate

    for name, value in (
        ("--hours", args.hours),
        ("--rtol", args.rtol),
        ("--atol", args.atol),
        ("--fixed-dt", args.fixed_dt),
        ("--chunk-hours", args.chunk_hours),
        ("--energy-tolerance", args.energy_tolerance),
        ("--max-displacement", args.max_displacement),
        ("--max-memory-gb", args.max_memory_gb),
    ):
        _positive(name, value)
    for name, value in (
        ("--max-steps", args.max_steps),
        ("--max-chunks", args.max_chunks),
        ("--saves-per-chunk", args.saves_per_chunk),
    ):
        _positive(name, value, integer=True)
    if args.perturb_mode is not None and args.perturb_mode < 1:
        raise ValueError(f"--perturb-mode = {args.perturb_mode} is invalid: modes are numbered from 1")
    if args.amplitude is not None and args.perturb_mode is None:
        raise ValueError("--amplitude needs --perturb-mode")
    if args.counterweight_offset is not None and not np.isfinite(args.counterweight_offset):
        raise ValueError(
            f"--counterweight-offset = {args.counterweight_offset} is invalid: it must be finite"
        )
    params = _params(args)
    max_disp = args.max_displacement if args.max_displacement is not None else 0.1 * float(params.length)
    amplitude = 100.0 if args.amplitude is None else args.amplitude
    for name, value in (
        ("--amplitude", args.amplitude),
        ("--counterweight-offset", args.counterweight_offset),
    ):
        if value is not None and not abs(value) <= max_disp:
            raise ValueError(
                f"{name} = {value:g} m is invalid: beyond --max-displacement = {max_disp:.3g} m (default "
                "0.1 L), the largest motion the run accepts; raise --max-displacement if that is meant"
            )
    with output_dir(args, apart={"--checkpoint": args.checkpoint}) as out:
        eq = solve_equilibrium(params, args.latitude, **_tolerance(args))
        displacement, mode_period_h = None, None
        if args.perturb_mode is not None:
            displacement, mode_period_h = _perturbation_mode(params, eq, args.perturb_mode, amplitude)
        sim = simulate(
            params,
            eq,
            args.hours * 3600.0,
            displacement=displacement,
            counterweight_offset=args.counterweight_offset,
            solver=args.solver,
            rtol=args.rtol,
            atol=args.atol,
            fixed_dt=args.fixed_dt,
            chunk_duration=args.chunk_hours * 3600.0,
            saves_per_chunk=args.saves_per_chunk,
            node_stride=args.node_stride,
            max_steps=args.max_steps,
            checkpoint_dir=args.checkpoint,
            progress=None if not args.json else False,
            energy_check=None if args.no_energy_check else "auto",
            energy_tolerance=args.energy_tolerance,
            max_displacement=max_disp,
            max_chunks=args.max_chunks,
            max_memory_bytes=args.max_memory_gb * 1e9,
        )
        energy = np.asarray(sim.energy)
        # H(t) - H(0) - (tidal work): zero for an exact undamped solve, with or without tides.
        drift_j = float(np.max(np.abs(sim.energy_residual)))
        cw = np.asarray(sim.counterweight_displacement)
        record = {
            "latitude_deg": float(args.latitude),
            "hours": float(args.hours),
            "solver": args.solver,
            "steps": int(sim.stats["steps"]),
            "rejected_steps": int(sim.stats["rejected_steps"]),
            "rhs_evaluations": int(sim.stats["rhs_evaluations"]),
            "wall_time_s": float(sim.stats["wall_time_s"]),
            "compile_time_s": float(sim.stats["compile_time_s"]),
            "native": bool(sim.stats["native"]),
            "perturbation_energy_J": float(energy[0]),
            "jacobi_drift": sim.jacobi_drift if (energy[0] != 0 or sim.tidal_work is not None) else None,
            "jacobi_drift_J": drift_j,
            "max_counterweight_displacement_m": float(np.max(np.linalg.norm(cw, axis=-1))),
            "perturbations": _perturbations(params, static=False),
            "out": saved_path(args),
        }
        if sim.tidal_work is not None:
            record["tidal_work_J"] = float(np.asarray(sim.tidal_work)[-1])
        if mode_period_h is not None:
            record["mode_period_h"] = mode_period_h
        if out is not None:
            _write_simulation(out, args, params, sim, record, max_disp)
    _emit(args, record, _fmt_table(record))
    say_not_saved(args)
    return 0


def _write_simulation(out: OutputDir, args, params, sim, record, max_disp) -> None:
    """The files of SIMULATION_FILES, into the (temporary, atomic) output folder."""
    from . import plots

    arrays = {
        "ts_s": np.asarray(sim.ts),
        "node_indices": np.asarray(sim.node_indices),
        "reference_positions_m": np.asarray(sim.reference_positions),
        "displacements_m": np.asarray(sim.displacements),
        "velocities_m_s": np.asarray(sim.velocities),
        "energy_J": np.asarray(sim.energy),
    }
    if sim.tidal_work is not None:
        arrays["tidal_work_J"] = np.asarray(sim.tidal_work)
    with open(out.file("simulation.npz"), "wb") as f:
        np.savez_compressed(f, **arrays)
    inputs = {
        "params": {
            f: (getattr(params, f) if f == "n_segments" else float(getattr(params, f)))
            for _, f, _, _ in PARAM_OPTIONS
        },
        "latitude_deg": args.latitude,
        "hours": args.hours,
        "perturb_mode": args.perturb_mode,
        "amplitude_m": args.amplitude,
        "counterweight_offset_m_east": args.counterweight_offset,
        "solver": args.solver,
        "rtol": args.rtol,
        "atol": args.atol,
        "fixed_dt_s": args.fixed_dt,
        "chunk_hours": args.chunk_hours,
        "saves_per_chunk": args.saves_per_chunk,
        "node_stride": args.node_stride,
        "energy_check": None if args.no_energy_check else "auto",
        "energy_tolerance": args.energy_tolerance,
        "max_displacement_m": max_disp,
        "perturbations": _perturbations(params, static=False),
    }
    sidecar = {
        "format": "tether_jax simulation/1",
        "files": SIMULATION_FILES,
        "inputs": inputs,
        "stats": record,
    }
    with open(out.file("simulation.json"), "w") as f:
        f.write(strict_json(sidecar, indent=1))
    fig, ax = plots.new_figure(figsize=(6.4, 3.6))
    t_h = np.asarray(sim.ts) / 3600.0
    cw = np.asarray(sim.counterweight_displacement) / 1e3
    for i, label in enumerate(("x (equatorial, anchor meridian)", "y (east)", "z (north)")):
        ax.plot(t_h, cw[:, i], label=label)
    ax.set_xlabel("time (h)")
    ax.set_ylabel("counterweight displacement (km)")
    ax.set_title(f"Counterweight motion, latitude {args.latitude:g} deg")
    ax.legend()
    plots.save(fig, out.file("counterweight.png"))


# ---------------------------------------------------------------- modal
def _modes_arg(value: str) -> int:
    from .modal import MAX_MODES

    try:
        k = int(value)
    except ValueError:
        raise ValueError(
            f"--modes = {value!r} is invalid: it must be an integer in [1, {MAX_MODES}]"
        ) from None
    if not 1 <= k <= MAX_MODES:
        raise ValueError(f"--modes = {k} is invalid: valid range is [1, {MAX_MODES}]")
    return k


def cmd_modal(args) -> int:
    from .equilibrium import solve_equilibrium
    from .modal import modal_analysis

    n_modes = _modes_arg(args.modes)
    params = _params(args)
    if n_modes > 3 * (params.n_segments + 1) - 1:
        raise ValueError(
            f"--modes = {n_modes} is invalid: at most {3 * (params.n_segments + 1) - 1} modes "
            f"exist for --segments {params.n_segments}"
        )
    eq = solve_equilibrium(params, args.latitude, **_tolerance(args))
    res = modal_analysis(params, eq, n_modes)
    modes = [
        {
            "mode": k + 1,
            "period_h": float(res.periods_h[k]),
            "real_part": float(res.real_parts[k]),
            "kind": res.kinds[k],
            "zero_crossings": int(res.zero_crossings[k]),
        }
        for k in range(len(res.kinds))
    ]
    record = {
        "latitude_deg": float(eq.latitude_deg),
        "n_segments": params.n_segments,
        "stable": res.stable,
        "max_real_part": res.max_real_part,
        "modes_requested": n_modes,
        "modes_found": res.n_found,
        "modes": modes,
        "perturbations": _perturbations(params),
    }
    lines = [f"latitude {record['latitude_deg']:g} deg, n = {params.n_segments}, stable: {res.stable}"]
    if res.n_found < n_modes:
        lines.append(f"only {res.n_found} of the {n_modes} requested modes are oscillatory")
    lines.append(f"{'mode':>4}  {'period_h':>12}  {'real_part_1/s':>14}  kind")
    for m in modes:
        lines.append(f"{m['mode']:>4}  {m['period_h']:>12.6f}  {m['real_part']:>14.3e}  {m['kind']}")
    _emit(args, record, lines)
    return 0


# ---------------------------------------------------------------- studies
def cmd_study(args) -> int:
    """The J2 or tides study: every input checked first; --out atomic; without --out the report is printed.

    Without ``--out`` the study runs in a temporary folder (its checkpoints
    included) that is removed at the end: nothing is written, the report is
    printed. With ``--out`` the files go to a temporary folder beside it,
    renamed into place when complete; the tides study's checkpoints live beside
    ``--out`` (``OUT.checkpoints``, or ``--checkpoint``), so an interrupted
    study resumes there (rerun with ``--overwrite`` after a completed one).
    """
    import tempfile

    params = _params(args)
    log = lambda m: print(m, file=sys.stderr, flush=True)
    if args.study == "j2":
        from .constants import J2_EARTH
        from .study_j2 import j2_study

        j2 = J2_EARTH if args.j2 is None else args.j2
        if params.tides is not None:
            raise ValueError("study j2: the equilibrium and modes are tide-free; drop --tides")
        run = lambda folder, _ckpt: j2_study(folder, params, j2=j2, log=log)
        checkpoints = None
    else:
        from .equilibrium import solve_equilibrium
        from .study_tides import DAMPING_TIME, tides_study

        latitudes = _float_list("--latitudes", args.latitudes)
        if len(set(latitudes)) != len(latitudes):
            raise ValueError(f"--latitudes = {args.latitudes!r} is invalid: a latitude is repeated")
        if not (np.isfinite(args.days) and args.days > 0):
            raise ValueError(f"--days = {args.days} is invalid: valid range is (0, inf)")
        eta = DAMPING_TIME if args.damping_time is None else args.damping_time
        if eta <= 0:
            raise ValueError(f"--damping-time = {eta} is invalid: the damped case needs eta > 0 (s)")
        params = eqx_replace(params, damping_time=0.0)

        def check_latitudes():  # every latitude has an equilibrium, before any simulation
            for lat in latitudes:
                try:
                    solve_equilibrium(params, lat, **_tolerance(args))
                except ValueError as err:
                    raise ValueError(f"--latitudes {lat:g}: {err}") from None

        run = lambda folder, ckpt: check_latitudes() or tides_study(
            folder,
            params,
            latitudes=latitudes,
            days=args.days,
            damping_time=eta,
            epoch=args.epoch,
            log=log,
            checkpoints=ckpt,
        )
        checkpoints = args.checkpoint or (None if args.out is None else f"{os.path.normpath(args.out)}.checkpoints")
    if args.study == "j2" and args.checkpoint is not None:
        raise ValueError("--checkpoint is for study tides: the J2 study has no time simulation to resume")
    if args.out is None:
        output_dir(args)  # --overwrite without --out is refused
        with tempfile.TemporaryDirectory(prefix="tether_jax_study_") as tmp:
            report = run(tmp, checkpoints or os.path.join(tmp, "checkpoints"))
            with open(report) as f:
                text = f.read()
        record = {"report": None, "out": None, "summary": text}
        if args.json:
            print(strict_json(record))
        else:
            print(text)
            say_not_saved(args)
        return 0
    with output_dir(args, apart={"--checkpoint": checkpoints}) as out:
        report = run(out.tmp, checkpoints)
    final = os.path.join(args.out, os.path.relpath(report, out.tmp))
    if args.json:
        print(strict_json({"report": final, "out": saved_path(args)}))
    else:
        print(final)
    return 0


def _float_list(name: str, text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"{name} = {text!r} is invalid: give comma-separated numbers, e.g. 0,30") from None
    if not values or not all(np.isfinite(v) and -90 <= v <= 90 for v in values):
        raise ValueError(f"{name} = {text!r} is invalid: latitudes must lie in [-90, 90] deg")
    return values


def eqx_replace(params, **fields):
    import dataclasses

    return dataclasses.replace(params, **fields)


# ---------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tether-jax", description="Nonequatorial space-elevator tether (Wang et al. 2018)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for register in (
        _register_statics,
        _register_reproduce,
        _register_simulate,
        _register_modal,
        _register_study,
    ):
        register(sub)
    for register in _EXTRA_COMMANDS:  # the commands with modules of their own
        register(sub)
    for command in sub.choices.values():  # every subcommand, registered ones included
        command.add_argument("--debug", action="store_true", help="show the traceback of a failure")
        command.add_argument(
            "--no-compile-cache",
            action="store_true",
            help="do not use JAX's persistent compilation cache (default: on, in ~/.cache/tether_jax/xla; "
            "also off with TETHER_JAX_COMPILE_CACHE=0)",
        )
    return parser


def _register_statics(sub) -> None:
    """equilibrium and max-latitude."""
    p = sub.add_parser("equilibrium", help="uniform-stress equilibrium at a latitude")
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    _add_params(p)
    p.set_defaults(func=cmd_equilibrium)

    p = sub.add_parser("max-latitude", help="maximum reachable anchor latitude")
    _add_params(p)
    p.set_defaults(func=cmd_max_latitude)


def _register_reproduce(sub) -> None:
    """reproduce: the paper's figures and tables."""
    p = sub.add_parser("reproduce", help="write the paper's figures and tables with ours beside them")
    # its product is the folder: no default folder in the working directory (files only where asked)
    add_output_options(p, None, "the figures and report.md", required=True)
    p.add_argument("--segments", type=int, default=None, help="number of segments n, default 1000")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"the same studies at reduced size (n = {QUICK_SEGMENTS} unless --segments): a few minutes",
    )
    p.add_argument(
        "--cases",
        default=None,
        help="folder for the climbs' finished cases and checkpoints (resumed there), default OUT.cases",
    )
    p.add_argument(
        "--parts",
        default=None,
        help="comma-separated subset of parts (default: all); see tether_jax.reproduce",
    )
    p.set_defaults(func=cmd_reproduce)


def _register_simulate(sub) -> None:
    """simulate: the free tether's nonlinear time simulation."""
    p = sub.add_parser(
        "simulate",
        help="nonlinear time simulation from the equilibrium",
        epilog=SIMULATION_FILES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    p.add_argument("--hours", type=float, required=True, help="simulated time (h)")
    p.add_argument("--perturb-mode", type=int, default=None, help="start along mode K (1 = longest period)")
    p.add_argument(
        "--amplitude", type=float, default=None, help="largest node displacement of the mode (m), default 100"
    )
    p.add_argument(
        "--counterweight-offset", type=float, default=None, help="displace the counterweight east (m)"
    )
    p.add_argument("--solver", choices=("tsit5", "dopri5", "dopri8", "rk4_fixed"), default="dopri8")
    p.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance, default 1e-8")
    p.add_argument("--atol", type=float, default=1e-6, help="absolute tolerance (m, m/s), default 1e-6")
    p.add_argument(
        "--fixed-dt", type=float, default=0.05, help="step of rk4_fixed (s), default 0.05 (the paper's)"
    )
    p.add_argument("--chunk-hours", type=float, default=1.0, help="checkpoint/progress chunk (h), default 1")
    p.add_argument("--saves-per-chunk", type=int, default=60, help="save times per chunk, default 60")
    p.add_argument(
        "--node-stride", type=int, default=None, help="save every k-th node (and the counterweight)"
    )
    p.add_argument(
        "--checkpoint", default=None, help="checkpoint folder (beside --out): resume there if interrupted"
    )
    add_output_options(p, None, "the simulation")
    g = p.add_argument_group("checks and limits (every limit the run can hit)")
    g.add_argument(
        "--energy-tolerance",
        type=float,
        default=1e-3,
        help="stop when the Jacobi integral drifts (undamped) or rises (damped) by more than this fraction "
        "of the perturbation energy (+1 J), default 1e-3",
    )
    g.add_argument("--no-energy-check", action="store_true", help="do not check the Jacobi integral")
    g.add_argument(
        "--max-displacement",
        type=float,
        default=None,
        help="stop when any node moves farther than this from its equilibrium (m), default 0.1 L",
    )
    g.add_argument(
        "--max-steps", type=int, default=None, help="step limit per chunk (default: from the chunk)"
    )
    g.add_argument("--max-chunks", type=int, default=10_000, help="most chunks a run may have, default 10000")
    g.add_argument(
        "--max-memory-gb",
        type=float,
        default=2 * 2**30 / 1e9,
        help="most memory the saved output may take, default 2.1",
    )
    _add_params(p)
    p.set_defaults(func=cmd_simulate)


def _register_modal(sub) -> None:
    """modal: the modal analysis."""
    p = sub.add_parser("modal", help="modal analysis at the equilibrium (periods, kinds, stability)")
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    p.add_argument("--modes", default="7", help="number of oscillatory modes, 1..50 (default 7)")
    _add_params(p)
    p.set_defaults(func=cmd_modal)


def _register_study(sub) -> None:
    """study j2|tides: the perturbation studies."""
    p = sub.add_parser(
        "study",
        help="perturbation studies: j2 (equilibrium and modes with J2) or tides (a month of tidal forcing)",
    )
    p.add_argument("study", choices=("j2", "tides"), help="which study")
    add_output_options(p, None, "the study (without it the report is printed, nothing written)")
    p.add_argument(
        "--checkpoint",
        default=None,
        help="tides: checkpoint folder (beside --out), default OUT.checkpoints; resumed there",
    )
    p.add_argument("--days", type=float, default=30.0, help="tides: simulated days, default 30")
    p.add_argument("--latitudes", default="0,30", help="tides: anchor latitudes (deg), default 0,30")
    _add_params(p)
    p.set_defaults(func=cmd_study)


def _register_climb(sub) -> None:
    from .cli_climb import register

    register(sub)


def _register_design(sub) -> None:
    from .cli_design import register

    register(sub)


def _register_sweep(sub) -> None:
    from .cli_sweep import register

    register(sub)


_EXTRA_COMMANDS: list = [_register_climb, _register_design, _register_sweep]


#: Library argument names that messages mention, and the options that set them (the first; then
#: the alternatives, shown as "(or ...)"). A message lists only the options its command has.
LIBRARY_FLAGS = {
    "chunk_duration": ("--chunk-hours",),
    "max_chunks": ("--max-chunks",),
    "max_cases": ("--max-cases",),
    "fixed_dt": ("--fixed-dt",),
    "max_steps": ("--max-steps",),
    "max_memory_bytes": ("--max-memory-gb",),
    "saves_per_chunk": ("--saves-per-chunk",),
    "node_stride": ("--node-stride",),
    "max_displacement": ("--max-displacement",),
    "energy_tolerance": ("--energy-tolerance", "--no-energy-check"),
    "residual_tol": ("--residual-tol",),
    "rtol": ("--rtol",),
    "atol": ("--atol",),
    "r_min": ("--r-min",),
    "residual_time": ("--residual-hours",),
}


def _with_options(message: str, options=None) -> str:
    """``message`` plus the command-line options of the library arguments it names (of those in
    ``options``, the command's option strings, when given)."""
    flags = []
    for name, names in LIBRARY_FLAGS.items():
        if not re.search(rf"\b{name}\b", message):
            continue
        have = [f for f in names if options is None or f in options]
        if have:
            flags.append(have[0] + (f" (or {', '.join(have[1:])})" if len(have) > 1 else ""))
    return f"{message} (options: {', '.join(flags)})" if flags else message


def command_options(parser: argparse.ArgumentParser, command: str) -> frozenset[str]:
    """Every option string of subcommand ``command`` of ``parser`` (from :func:`build_parser`)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            sub = action.choices[command]
            return frozenset(s for a in sub._actions for s in a.option_strings)
    return frozenset()


def main(argv=None) -> int:
    """Run one command; every failure is one line on stderr and exit code 2 (bad input) or 1."""
    parser = build_parser()
    args = parser.parse_args(argv)
    options = command_options(parser, args.command)
    debug = getattr(args, "debug", False)
    if not getattr(args, "no_compile_cache", False):
        from ._cache import enable_compilation_cache

        try:
            enable_compilation_cache()
        except OSError:  # an unwritable cache folder costs speed, not the run
            pass
    with one_line_warnings(), signals_as_interrupts():
        try:
            code = args.func(args)
            sys.stdout.flush()  # a closed pipe shows here, inside the handler
            return code
        except BrokenPipeError:
            # The reader went away (| head): stop writing, say so once, no traceback.
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError, AttributeError):
                pass
            print(
                "tether-jax: error: the output pipe was closed before all output was written", file=sys.stderr
            )
            return 1
        except (Exception, KeyboardInterrupt) as exc:
            if debug:
                raise
            code, message = exit_status(exc)
            print(
                _with_options(message, options) if not isinstance(exc, KeyboardInterrupt) else message,
                file=sys.stderr,
            )
            return code


if __name__ == "__main__":
    sys.exit(main())
