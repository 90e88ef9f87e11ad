"""``tether-jax sweep``: equilibria, modal analyses or climbs over a grid of cases. No physics here.

Registered into :mod:`tether_jax.cli` (one-line failures, strict JSON, the
atomic ``--out``). Every input is checked, and every case's tether built,
before anything is compiled; cases that cannot exist are marked in the
result (``status``, ``reason``), they are not errors.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from .common import add_output_options, add_params, emit, modes_arg, params_from_args, positive, tolerance_arg

SWEEP_FILES = """Output of `tether-jax sweep` (in --out DIR):
  sweep.nc     the labelled result (xarray.Dataset, NetCDF-4; tether_jax.load_sweep reads it): one
               variable per output over the case axes (latitude_deg, speed, --param names), SI units in
               each variable's attributes; the inputs and library versions in the file's attributes
  sweep.json   the inputs and one summary row per case (the JSON printed with --json)
  equilibrium: droop_mass_vs_<axis>.png; modal: periods_vs_<axis>.png;
  climb: residual_vs_<axis>.png (Figs. 22 and 26), deflection_vs_<axis>.png"""

#: (variable, JSON key, scale) of each kind's summary row
ROWS = {
    "equilibrium": (
        ("droop_angle", "droop_angle_deg", 1.0),
        ("counterweight_mass", "counterweight_mass_kg", 1.0),
        ("mass_ratio", "mass_ratio", 1.0),
    ),
    "modal": (("stable", "stable", None), ("modal_status", "modal_status", None)),
    "climb": (
        ("climb_status", "climb_status", None),
        ("climb_time", "climb_time_h", 3600.0),
        ("max_lateral_deflection", "max_lateral_deflection_km", 1e3),
        ("max_vertical_deflection", "max_vertical_deflection_km", 1e3),
        ("residual_lateral_amplitude", "residual_lateral_amplitude_km", 1e3),
        ("residual_vertical_amplitude", "residual_vertical_amplitude_km", 1e3),
        ("residual_lateral_period", "residual_lateral_period_h", 3600.0),
        ("residual_vertical_period", "residual_vertical_period_h", 3600.0),
    ),
}


def register(sub) -> None:
    """Add the ``sweep`` subcommand to the parser's subcommands."""
    # imported here for import cost: --help never loads the solvers
    from ..simulation.climb_limits import DEFAULT_MAX_CHUNKS
    from ..sweeps.cases import DEFAULT_MAX_CASES, DEFAULT_MAX_MEMORY_BYTES

    p = sub.add_parser(
        "sweep",
        help="equilibria, modal analyses or climbs over latitudes, speeds and any parameter",
        epilog=SWEEP_FILES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--what", choices=("equilibrium", "modal", "climb"), required=True, help="what to sweep")
    p.add_argument("--latitudes", default="0", help="anchor latitudes (deg), comma-separated, default 0")
    p.add_argument("--speeds", default=None, help="climb: cruise speeds (m/s), comma-separated, default 50")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=V1,V2",
        help="one more grid axis: any sweep parameter (tether_jax.sweeps.cases.PARAMETERS, SI units), "
        "e.g. design_stress=50e9,60e9 or mass=500,1000; repeatable",
    )
    p.add_argument("--modes", default="7", help="modal: number of oscillatory modes, 1..50 (default 7)")
    g = p.add_argument_group("climb")
    g.add_argument("--mass", type=float, default=1000.0, help="climber mass (kg), default 1000")
    g.add_argument("--accel-km", type=float, default=25.0, help="H_a (km), default 25")
    g.add_argument("--decel-s", type=float, default=1000.0, help="T_d (s), default 1000")
    g.add_argument(
        "--residual-hours", type=float, default=140.0, help="parked after arrival (h), default 140"
    )
    g.add_argument(
        "--hours", type=float, default=None, help="end time of every case (h), default: arrival + residual"
    )
    g.add_argument("--r-min", type=float, default=2000.0, help="proximity tolerance R_min (m), default 2000")
    g.add_argument("--solver", choices=("dopri8", "tsit5", "dopri5", "rk4_fixed"), default="dopri8")
    g.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance, default 1e-8")
    g.add_argument("--atol", type=float, default=1.0, help="absolute tolerance (m), default 1")
    g.add_argument("--chunk-hours", type=float, default=4.0, help="checkpoint/progress chunk (h), default 4")
    g.add_argument("--checkpoint", default=None, help="checkpoint folder (beside --out): resume there")
    g.add_argument(
        "--max-chunks",
        type=int,
        default=DEFAULT_MAX_CHUNKS,
        help=f"most chunks the climbs may have, default {DEFAULT_MAX_CHUNKS}",
    )
    g = p.add_argument_group("limits")
    g.add_argument(
        "--max-cases", type=int, default=DEFAULT_MAX_CASES, help=f"most cases, default {DEFAULT_MAX_CASES}"
    )
    g.add_argument(
        "--max-memory-gb",
        type=float,
        default=DEFAULT_MAX_MEMORY_BYTES / 1e9,
        help=f"most memory the output may take, default {DEFAULT_MAX_MEMORY_BYTES / 1e9:.2g}",
    )
    add_output_options(p, None, "the sweep")
    add_params(p)
    p.set_defaults(func=cmd_sweep)


def _numbers(flag: str, text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(
            f"{flag} = {text!r} is invalid: give comma-separated numbers, e.g. 0,10,20"
        ) from None
    if not values:
        raise ValueError(f"{flag} = {text!r} is invalid: give at least one number")
    return values


def _grid(args):
    """The cases (a Grid: latitude, speed, then each --param) and the sweep's options, all validated."""
    from ..sweeps.cases import Grid

    axes = {"latitude_deg": _numbers("--latitudes", args.latitudes)}
    if args.speeds is not None:
        if args.what != "climb":
            raise ValueError(f"--speeds is invalid with --what {args.what}: speeds are swept by --what climb")
        axes["speed"] = _numbers("--speeds", args.speeds)
    for item in args.param:
        name, sep, values = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(
                f"--param = {item!r} is invalid: write NAME=V1,V2 (e.g. design_stress=50e9,60e9)"
            )
        name = name.strip()
        if name in axes:
            raise ValueError(
                f"--param {name} is invalid: {name} is already an axis (of --latitudes, --speeds or --param)"
            )
        axes[name] = _numbers(f"--param {name}", values)
    return Grid(**axes)


def _options(args, params) -> dict:
    positive("--max-cases", args.max_cases, integer=True)
    positive("--max-memory-gb", args.max_memory_gb)
    options = dict(tolerance_arg(args), max_cases=args.max_cases, max_memory_bytes=args.max_memory_gb * 1e9)
    if args.what == "modal":
        n_modes = modes_arg(args.modes)
        if n_modes > 3 * (params.n_segments + 1) - 1:
            raise ValueError(
                f"--modes = {n_modes} is invalid: at most {3 * (params.n_segments + 1) - 1} modes "
                f"exist for --segments {params.n_segments}"
            )
        options["n_modes"] = n_modes
    if args.what != "climb":
        return options
    for flag in ("mass", "accel_km", "decel_s", "r_min", "rtol", "atol", "chunk_hours", "hours"):
        positive("--" + flag.replace("_", "-"), getattr(args, flag))
    positive("--max-chunks", args.max_chunks, integer=True)
    if not (np.isfinite(args.residual_hours) and args.residual_hours >= 0):
        raise ValueError(f"--residual-hours = {args.residual_hours} is invalid: valid range is [0, inf)")
    from ..physics.elevator import Coupling

    options.update(
        mass=args.mass,
        accel_distance=args.accel_km * 1e3,
        decel_time=args.decel_s,
        residual_time=args.residual_hours * 3600.0,
        t1=None if args.hours is None else args.hours * 3600.0,
        coupling=Coupling(r_min=args.r_min),
        solver=args.solver,
        rtol=args.rtol,
        atol=args.atol,
        chunk_duration=args.chunk_hours * 3600.0,
        checkpoint_dir=args.checkpoint,
        progress=None if not args.json else False,
        max_chunks=args.max_chunks,
    )
    return options


def _value(v, scale):
    if scale is None:
        return v.item() if hasattr(v, "item") else v
    return float(v) / scale


def summary_rows(ds) -> list[dict]:
    """One JSON row per case: its coordinates, feasibility, reason and the kind's main numbers."""
    what = ds.attrs["what"]
    dims = list(ds.feasible.dims)
    rows = []
    for index in np.ndindex(*ds.feasible.shape):
        one = ds.isel(dict(zip(dims, index, strict=True)))
        row = {name: _value(one[name].values, None) for name in ds.feasible.coords}
        row.update(feasible=bool(one.feasible), status=str(one.status.values), reason=str(one.reason.values))
        for var, key, scale in ROWS[what]:
            row[key] = _value(one[var].values, scale)
        if what == "modal":
            row["period_h"] = [float(v) for v in one.period_h.values]
            row["kind"] = [str(v) for v in one.kind.values]
        if what == "climb":
            row["message"] = str(one.message.values)
        rows.append(row)
    return rows


def _figures(ds, out) -> list[str]:
    from ..studies.sweep_plots import plot_against

    what, written = ds.attrs["what"], []
    panels = {
        "equilibrium": (
            "droop_mass",
            [("droop_angle", 1.0, "droop angle (deg)"), ("mass_ratio", 1.0, "m_c / m_tether")],
        ),
        "modal": ("periods", [("period_h", 1.0, "modal period (h)")]),
        "climb": (
            "residual",
            [
                ("residual_lateral_amplitude", 1e3, "residual lateral amplitude (km)"),
                ("residual_vertical_amplitude", 1e3, "residual vertical amplitude (km)"),
            ],
        ),
    }
    stem, chosen = panels[what]
    for axis in ds.feasible.dims:
        written.append(
            plot_against(ds, chosen, axis, out.file(f"{stem}_vs_{axis}.png"), title=f"{what} sweep")
        )
        if what == "climb":
            deflection = [
                ("max_lateral_deflection", 1e3, "max lateral deflection (km)"),
                ("max_vertical_deflection", 1e3, "max vertical deflection (km)"),
            ]
            written.append(plot_against(ds, deflection, axis, out.file(f"deflection_vs_{axis}.png")))
    return [os.path.basename(p) for p in written]


def cmd_sweep(args) -> int:
    from .._base.outputs import output_dir, saved_path, say_not_saved, strict_json
    from ..sweeps import check_writable, save_sweep, sweep
    from ..sweeps.cases import check_uses
    grid = _grid(args)
    check_uses(args.what, grid)
    params = params_from_args(args)
    options = _options(args, params)
    apart = {"--checkpoint": args.checkpoint} if args.what == "climb" else {}
    with output_dir(args, apart=apart) as out:
        if out is not None:
            check_writable(out.file("sweep.nc"))  # the NetCDF engine imports: before any work
        ds = sweep(args.what, grid, params, **options)
        if out is not None:
            save_sweep(ds, out.file("sweep.nc"))
        figures = _figures(ds, out) if out is not None else []
        rows = summary_rows(ds)
        record = {
            "format": "tether_jax sweep-summary/1",
            "what": args.what,
            "out": saved_path(args),
            "dims": {d: int(ds.sizes[d]) for d in ds.feasible.dims},
            "cases": len(rows),
            "feasible": int(np.sum(ds.feasible.values)),
            "files": ["sweep.nc", "sweep.json", *figures] if out is not None else [],
            "rows": rows,
        }
        if out is not None:
            inputs = {
                k: v for k, v in vars(args).items() if k not in ("func", "json", "debug", "overwrite", "out")
            }
            with open(out.file("sweep.json"), "w") as f:
                f.write(strict_json({**record, "inputs": inputs, "help": SWEEP_FILES}, indent=1))
    emit(args, record, _table(record))
    say_not_saved(args)
    return 0


def _table(record) -> list[str]:
    lines = [
        f"{record['what']} sweep: {record['cases']} cases, {record['feasible']} feasible"
        + (f" -> {record['out']}" if record["out"] else "")
    ]
    for row in record["rows"]:
        fields = [
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items() if k != "reason"
        ]
        lines.append("  " + ", ".join(fields) + (f"  ({row['reason']})" if row["reason"] else ""))
    return lines
