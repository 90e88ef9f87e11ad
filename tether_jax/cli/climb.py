"""``tether-jax climb``: the paper's climber (or one like it) on the tether. No physics here.

Registered into :mod:`tether_jax.cli`, which gives it the one-line failures,
strict JSON and the atomic ``--out`` of every subcommand.
"""

from __future__ import annotations

import argparse

import numpy as np

from .common import (
    CLIMB_SOLVER_CHOICES,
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

CLIMB_FILES = """Output of `tether-jax climb` (in --out DIR):
  climb.npz    the Climb (tether_jax.Climb.load reads it), SI units: ts (T,) track times;
               track_positions (T, K, 3) and track_velocities of the climbers, track_distance (T, K) along
               the equilibrium tether, track_relative_speed / track_target_speed (T, K), track_drive (T, K) N,
               track_counterweight_displacement (T, 3), track_max_lateral / track_max_vertical (T,) the
               largest node deflections, track_energy (T,) J; snapshot_ts (S,), snapshot_nodes (M,),
               snapshot_reference (M, 3) equilibrium positions, snapshots (S, M, 3) displacements
  climb.json   inputs and the summary (the JSON printed with --json)
  response.png     the counterweight's lateral and vertical motion and the climber's progress
  residual.png     the counterweight's motion after arrival
  lateral.png, vertical.png   the tether's deflection from equilibrium every hour of the climb"""


def register(sub) -> None:
    """Add the ``climb`` subcommand to the parser's subcommands."""

    p = sub.add_parser(
        "climb",
        help="a climbing elevator from 0.1 km to the GEO radius, then parked",
        epilog=CLIMB_FILES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    p.add_argument("--speed", type=float, default=50.0, help="cruise speed v_c (m/s), default 50")
    p.add_argument("--mass", type=float, default=1000.0, help="climber mass (kg), default 1000")
    p.add_argument("--start-km", type=float, default=0.1, help="start, along the tether (km), default 0.1")
    p.add_argument(
        "--distance-km", type=float, default=None, help="distance to climb (km), default: to the GEO radius"
    )
    p.add_argument(
        "--accel-km", type=float, default=25.0, help="H_a, covered while accelerating (km), default 25"
    )
    p.add_argument("--decel-s", type=float, default=1000.0, help="T_d, the ramp down (s), default 1000")
    p.add_argument(
        "--residual-hours", type=float, default=140.0, help="parked after arrival (h), default 140"
    )
    p.add_argument(
        "--no-reaction", action="store_true", help="the drive's reaction does not act on the tether"
    )
    p.add_argument(
        "--parking",
        choices=("friction", "controller"),
        default="friction",
        help="how a parked climber is held (default: the paper's static friction)",
    )
    p.add_argument("--r-min", type=float, default=2000.0, help="proximity tolerance R_min (m), default 2000")
    add_solve_options(
        p, atol=1.0, atol_unit="m", chunk_hours=4.0, checks=_add_checks, solvers=CLIMB_SOLVER_CHOICES
    )
    add_output_options(p, None, "the climb")
    add_params(p)
    p.set_defaults(func=cmd_climb)


def _add_checks(g) -> None:
    """The climb's physical checks: --energy-tolerance, --no-energy-check (the library's default)."""
    g.add_argument(
        "--energy-tolerance",
        type=float,
        default=1e-3,
        help="stop when the energy balance exceeds this fraction of the drives' work (plus ten times "
        "the climbers' kink energy), default 1e-3",
    )
    g.add_argument("--no-energy-check", action="store_true", help="do not check the energy balance")


def _check_least_size(args, params) -> None:
    """The limits, for a run as long as the residual time (every climb is longer): refused before
    the equilibrium is solved; :func:`tether_jax.climb` checks the whole run before compiling it."""
    from ..integrate.options import resolve_options
    from ..simulation.climb_limits import check_climb_size
    from ..simulation.climb_setup import snapshot_nodes

    save = resolve_options("climb")[1]  # tj.climb's default save and snapshot intervals
    n_nodes = params.n_segments + 1
    check_climb_size(
        args.residual_hours * 3600.0,
        args.chunk_hours * 3600.0,
        save.save_interval,
        save.snapshot_interval,
        n_nodes,
        len(snapshot_nodes(n_nodes, None)),
        1,
        args.max_chunks,
        args.max_memory_gb * 1e9,
    )


def _check_start(args, eq, params) -> None:
    """--start-km (and --distance-km) on the tether, named in km (before anything is compiled)."""
    from ..physics.climber import arc_positions, distance_to_radius

    start = args.start_km * 1e3
    if args.distance_km is None:
        geo = distance_to_radius(eq, float(params.earth.geo_radius))
        if not start < geo:
            raise ValueError(
                f"--start-km = {args.start_km:g} is invalid: the climber climbs to the GEO radius, "
                f"{geo / 1e3:.6g} km along the tether; valid range is (0, {geo / 1e3:.6g}) km "
                "(or give --distance-km)"
            )
        return
    top = float(arc_positions(eq)[-1])
    if not start < top:
        raise ValueError(
            f"--start-km = {args.start_km:g} is invalid: valid range is (0, {top / 1e3:.6g}) km along the "
            "tether (the anchor to the counterweight)"
        )
    if not start + args.distance_km * 1e3 < top:
        raise ValueError(
            f"--start-km + --distance-km = {args.start_km + args.distance_km:g} km is invalid: the climber "
            f"would end off the tether, beyond the counterweight at {top / 1e3:.6g} km along it"
        )


def cmd_climb(args) -> int:
    from .._base.outputs import output_dir, saved_path, say_not_saved
    from ..equilibrium.uniform import solve_equilibrium
    from ..physics.control import SpeedProfile
    from ..physics.elevator import Coupling, check_r_min
    from ..simulation.climb_setup import paper_climber
    from ..simulation.climbing import climb
    for name, value in (
        ("--speed", args.speed),
        ("--mass", args.mass),
        ("--start-km", args.start_km),
        ("--accel-km", args.accel_km),
        ("--decel-s", args.decel_s),
        ("--r-min", args.r_min),
        ("--distance-km", args.distance_km),
    ):
        positive(name, value)
    check_solve_options(args)
    if not (np.isfinite(args.residual_hours) and args.residual_hours >= 0):
        raise ValueError(f"--residual-hours = {args.residual_hours} is invalid: valid range is [0, inf)")
    positive("--energy-tolerance", args.energy_tolerance)
    params = params_from_args(args)
    coupling = Coupling(r_min=args.r_min, reaction=not args.no_reaction, parking=args.parking)
    check_r_min(coupling, params)
    _check_least_size(args, params)
    with output_dir(args, apart={"--checkpoint": args.checkpoint}) as out:
        eq = solve_equilibrium(params, args.latitude, **tolerance_arg(args))
        _check_start(args, eq, params)
        climber = (
            paper_climber(
                eq,
                params,
                speed=args.speed,
                mass=args.mass,
                start_distance=args.start_km * 1e3,
                accel_distance=args.accel_km * 1e3,
                decel_time=args.decel_s,
            )
            if args.distance_km is None
            else None
        )
        if climber is None:
            from ..physics.climber import Climber

            profile = SpeedProfile(
                distance=args.distance_km * 1e3,
                cruise_speed=args.speed,
                accel_distance=args.accel_km * 1e3,
                decel_time=args.decel_s,
            )
            climber = Climber(profile, mass=args.mass, start_distance=args.start_km * 1e3)
        c = climb(
            params,
            eq,
            climber,
            coupling=coupling,
            residual_time=args.residual_hours * 3600.0,
            **run_options(
                args, save={}, checks={"energy_tolerance": None if args.no_energy_check else args.energy_tolerance}
            ),
        )
        record = c.summary()
        record.update(
            out=saved_path(args),
            compile_s=float(c.stats["compile_time_s"]),
            native=bool(c.stats["native"]),
            solver=c.stats["solver"],
            rejected_steps=int(c.stats["rejected_steps"]),
            max_dt_s=c.stats.get("max_dt"),
            perturbations=perturbations_from_args(params, static=False),
        )
        if out is not None:
            _write_climb(out, args, c, record)
    table = {k: ("n/a" if v is None else v) for k, v in record.items() if k != "notes"}
    emit(args, record, fmt_table(table) + [f"note  {n}" for n in record["notes"]])
    say_not_saved(args)
    return 0


def _write_climb(out, args, c, record) -> None:
    """The files of CLIMB_FILES, into the (temporary, atomic) output folder."""
    # imported here for import cost: the figures load matplotlib
    from .._base.outputs import strict_json
    from ..studies import climb_plots

    c.save(out.file("climb.npz"))
    inputs = {
        k: v for k, v in vars(args).items() if k not in ("func", "json", "debug", "overwrite", "out")
    }
    with open(out.file("climb.json"), "w") as f:
        f.write(
            strict_json(
                {
                    "format": "tether_jax climb/1",
                    "files": CLIMB_FILES,
                    "inputs": inputs,
                    "summary": record,
                },
                indent=1,
            )
        )
    label = f"{args.latitude:g} deg, {args.speed:g} m/s"
    climb_plots.plot_response({label: c}, out.file("response.png"))
    climb_plots.plot_residual({label: c}, out.file("residual.png"))
    climb_plots.plot_projections({label: c}, out.file("lateral.png"), which="lateral")
    climb_plots.plot_projections({label: c}, out.file("vertical.png"), which="vertical")
