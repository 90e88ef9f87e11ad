"""``tether-jax simulate``: the free tether's nonlinear time simulation. No physics here."""

from __future__ import annotations

import argparse

import numpy as np

from .._base.outputs import OutputDir, output_dir, saved_path, say_not_saved, strict_json
from .common import (
    PARAM_OPTIONS,
    add_output_options,
    add_params,
    add_solve_options,
    check_solve_options,
    emit,
    fmt_table,
    params_from_args,
    perturbations_from_args,
    positive,
    run_options,
    tolerance_arg,
)


def register(sub) -> None:
    """Add ``simulate``: the free tether's nonlinear time simulation."""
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
    add_solve_options(p, atol=1e-6, atol_unit="m, m/s", chunk_hours=1.0, save=_add_save, checks=_add_checks)
    add_output_options(p, None, "the simulation")
    add_params(p)
    p.set_defaults(func=cmd_simulate)


def _add_save(p: argparse.ArgumentParser) -> None:
    """What ``simulate`` saves: --saves-per-chunk, --node-stride."""
    p.add_argument("--saves-per-chunk", type=int, default=60, help="save times per chunk, default 60")
    p.add_argument(
        "--node-stride", type=int, default=None, help="save every k-th node (and the counterweight)"
    )


def _add_checks(g) -> None:
    """``simulate``'s physical checks: --energy-tolerance, --no-energy-check, --max-displacement."""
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

    from ..modal import analysis as modal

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
    from ..equilibrium.uniform import solve_equilibrium
    from ..simulation.free import simulate

    positive("--hours", args.hours)
    check_solve_options(args)
    positive("--energy-tolerance", args.energy_tolerance)
    positive("--max-displacement", args.max_displacement)
    positive("--saves-per-chunk", args.saves_per_chunk, integer=True)
    if args.perturb_mode is not None and args.perturb_mode < 1:
        raise ValueError(f"--perturb-mode = {args.perturb_mode} is invalid: modes are numbered from 1")
    if args.amplitude is not None and args.perturb_mode is None:
        raise ValueError("--amplitude needs --perturb-mode")
    if args.counterweight_offset is not None and not np.isfinite(args.counterweight_offset):
        raise ValueError(
            f"--counterweight-offset = {args.counterweight_offset} is invalid: it must be finite"
        )
    params = params_from_args(args)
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
        eq = solve_equilibrium(params, args.latitude, **tolerance_arg(args))
        displacement, mode_period_h = None, None
        if args.perturb_mode is not None:
            displacement, mode_period_h = _perturbation_mode(params, eq, args.perturb_mode, amplitude)
        sim = simulate(
            params,
            eq,
            args.hours * 3600.0,
            displacement=displacement,
            counterweight_offset=args.counterweight_offset,
            **run_options(
                args,
                save={"saves_per_chunk": args.saves_per_chunk, "node_stride": args.node_stride},
                checks={
                    "energy_check": None if args.no_energy_check else "auto",
                    "energy_tolerance": args.energy_tolerance,
                    "max_displacement": max_disp,
                },
            ),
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
            "perturbations": perturbations_from_args(params, static=False),
            "out": saved_path(args),
        }
        if sim.tidal_work is not None:
            record["tidal_work_J"] = float(np.asarray(sim.tidal_work)[-1])
        if mode_period_h is not None:
            record["mode_period_h"] = mode_period_h
        if out is not None:
            _write_simulation(out, args, params, sim, record, max_disp)
    emit(args, record, fmt_table(record))
    say_not_saved(args)
    return 0


def _write_simulation(out: OutputDir, args, params, sim, record, max_disp) -> None:
    """The files of SIMULATION_FILES, into the (temporary, atomic) output folder."""
    from ..studies import plots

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
        "perturbations": perturbations_from_args(params, static=False),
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


