"""``tether-jax suppress profile|anchor|dampers|all``: the residual-suppression design (issue 21). No physics here.

Runs :func:`tether_jax.design.suppression.design_suppression` and re-simulates the paper's
profile (initial) and the design (final) with ``tj.climb`` (solver ros2w) at ``--segments N``;
the residuals printed are those re-simulations' (half peak-to-peak over the parked window).
Every input is checked before anything is compiled (exit 2, one line). ``--out`` writes
suppress.json and suppress.png (the counterweight's parked swing before and after), atomically;
without it nothing is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

from .common import add_output_options, emit

SUPPRESS_FILES = """Output of `tether-jax suppress` (in --out DIR):
  suppress.json  the printed record, the design (coefficients, springs), the objective's history, the checks
  suppress.png   the counterweight's lateral and vertical swing after arrival, before and after (tj.climb)
A failed re-simulation (exit 1) still writes suppress.json: the design, with resimulation_failed."""

#: the bounds a trade curve may vary (their options) and the record's measure of each
TRADES = {
    "max-anchor-km": "anchor_max_offset_km",
    "max-anchor-speed": "anchor_max_speed_m_s",
    "max-damper-kg": "damper_mass_kg",
    "max-trip-increase": "trip_time_h",
}

#: the record's keys, in the order printed
FIELDS = (
    "means",
    "residual_lateral_initial_km",
    "residual_lateral_final_km",
    "residual_vertical_initial_km",
    "residual_vertical_final_km",
    "trip_time_h",
    "anchor_max_offset_km",
    "anchor_max_speed_m_s",
    "damper_mass_kg",
    "harvested_energy_J",
    "drive_work_J",
    "iterations",
    "wall_s",
)


def register(sub) -> None:
    """Add the ``suppress`` subcommand to the parser's subcommands."""
    p = sub.add_parser(
        "suppress",
        help="design the residual oscillation's suppression by gradients: profile, anchor, dampers or all",
        epilog=SUPPRESS_FILES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("means", choices=("profile", "anchor", "dampers", "all"), help="which means to design")
    p.add_argument("--latitude", type=float, default=30.0, help="anchor latitude (deg), default 30")
    p.add_argument("--speed", type=float, default=50.0, help="the climber's cruise speed (m/s), default 50")
    p.add_argument("--segments", type=int, default=100, help="number of segments n of the design, default 100")
    p.add_argument(
        "--resimulate-segments",
        type=int,
        default=None,
        help="n of the re-simulations by tj.climb (before and after), default --segments (e.g. 1000)",
    )
    p.add_argument("--max-anchor-km", type=float, default=10.0, help="D_max, the anchor's largest offset (km), default 10")
    p.add_argument("--max-anchor-speed", type=float, default=2.0, help="V_max, the anchor's largest speed (m/s), default 2")
    p.add_argument(
        "--max-trip-increase", type=float, default=0.1, help="the trip time's largest relative increase, default 0.1"
    )
    p.add_argument("--max-damper-kg", type=float, default=1000.0, help="the dampers' largest mass (kg), default 1000")
    p.add_argument(
        "--max-profile-coefficient",
        type=float,
        default=0.05,
        help="A, the box |a_k|, |b_k| <= A of the profile's coefficients (units of v_c T), default 0.05",
    )
    p.add_argument(
        "--harmonics",
        type=int,
        default=18,
        help="K, terms of the profile's and the anchor's series on the climb, default 18 (reaches the 23.6 h "
        "in-plane mode over a 204 h climb; 3 does not)",
    )
    p.add_argument("--iterations", type=int, default=20, help="L-BFGS-B's iteration cap, default 20")
    p.add_argument("--residual-hours", type=float, default=140.0, help="the parked window (h), default 140")
    p.add_argument("--max-dt", type=float, default=100.0, help="the ros2w engine's largest step (s), default 100")
    p.add_argument(
        "--start",
        default=None,
        metavar="SUPPRESS_JSON",
        help="start the search at the design x of a stored suppress.json (the same means and harmonics), "
        "e.g. one found at another latitude or speed; default x = 0 (no suppression)",
    )
    p.add_argument(
        "--trade",
        default=None,
        metavar="BOUND=V1,V2,...",
        help="a trade curve: one design per value of one bound (" + ", ".join(TRADES) + "); needs --out, "
        "writes trade.json and trade.png",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="with --trade: a folder (beside --out) that keeps each finished design; a rerun resumes there",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_output_options(p, None, "suppress.json and suppress.png (with --trade: trade.json and trade.png)")
    p.set_defaults(func=cmd_suppress)


def _validate(args) -> None:
    """Every input, before anything is compiled: one line naming the option, its value, the range."""
    from .._base.validate import check_range, count

    count("--segments", args.segments, 10, 5000)
    if args.resimulate_segments is not None:
        count("--resimulate-segments", args.resimulate_segments, 10, 5000)
    count("--iterations", args.iterations, 1, 1000)
    count("--harmonics", args.harmonics, 1, 20)
    check_range("--latitude", args.latitude, -60.0, 60.0, "deg")
    for name, value, unit in (
        ("--speed", args.speed, "m/s"),
        ("--max-anchor-km", args.max_anchor_km, "km"),
        ("--max-anchor-speed", args.max_anchor_speed, "m/s"),
        ("--max-damper-kg", args.max_damper_kg, "kg"),
        ("--max-profile-coefficient", args.max_profile_coefficient, "v_c T"),
        ("--residual-hours", args.residual_hours, "h"),
        ("--max-dt", args.max_dt, "s"),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value} is invalid: valid range is (0, inf) {unit}")
    check_range("--max-trip-increase", args.max_trip_increase, 0.0, 1.0)
    if args.speed > 500.0:
        raise ValueError(f"--speed = {args.speed} is invalid: valid range is (0, 500] m/s")
    if getattr(args, "start", None) is not None:
        _start_x(args)
    if getattr(args, "trade", None) is not None:
        name, values = _trade(args)
        if args.out is None:
            raise ValueError(f"--trade {args.trade} needs --out DIR (it writes trade.json and trade.png)")
        for v in values:  # each value as its option would be checked
            _validate(argparse.Namespace(**{**vars(args), "trade": None, "start": None, "checkpoint": None, _dest(name): v}))
    elif getattr(args, "checkpoint", None) is not None:
        raise ValueError("--checkpoint is for --trade (it keeps the curve's finished designs)")


def _dest(option: str) -> str:
    return option.lstrip("-").replace("-", "_")


def _trade(args) -> tuple[str, list]:
    """(the bound's option, its values) of ``--trade BOUND=V1,V2,...``."""
    name, _, text = args.trade.partition("=")
    if name not in TRADES:
        raise ValueError(f"--trade {args.trade!r} is invalid: BOUND must be one of {', '.join(TRADES)}")
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or len(set(values)) != len(values):
        raise ValueError(f"--trade {args.trade!r} is invalid: give distinct numbers, e.g. {name}=1,3,10,30")
    return name, values


def _start_x(args):
    """The x of the stored design ``--start`` (checked: readable, its means and harmonics these)."""
    import json

    import numpy as np

    try:
        with open(args.start) as f:
            stored = json.load(f)
        x, means, harmonics = np.asarray(stored["x"], float), stored["means"], int(stored["harmonics"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"--start {args.start!r} is invalid: not a readable suppress.json with x ({err})") from None
    if means != args.means or harmonics != args.harmonics:
        raise ValueError(
            f"--start {args.start!r} is invalid: its design is {means} with --harmonics {harmonics}, "
            f"this run {args.means} with --harmonics {args.harmonics}"
        )
    return x


def suppression_record(design, before, after, wall: float, resimulated_segments: int | None = None) -> dict:
    """The printed record of a :class:`~tether_jax.design.suppression.SuppressionDesign` and its two
    re-simulations by tj.climb (``before``: the paper's profile; ``after``: the design): the
    residuals (km), the books and the bounds; ``wall`` (s) the time it all took. The notebook
    ``09_suppression`` builds its records with it too."""
    s0, s1 = before.summary(), after.summary()
    checks = design.checks
    return {
        "means": design.means,
        "n_segments": design.n_segments,
        "resimulated_segments": design.n_segments if resimulated_segments is None else int(resimulated_segments),
        "latitude_deg": design.latitude_deg,
        "speed_m_s": design.speed_m_s,
        "residual_hours": design.residual_time / 3600.0,
        "residual_lateral_initial_km": s0["residual_lateral_amplitude_km"],
        "residual_lateral_final_km": s1["residual_lateral_amplitude_km"],
        "residual_vertical_initial_km": s0["residual_vertical_amplitude_km"],
        "residual_vertical_final_km": s1["residual_vertical_amplitude_km"],
        "trip_time_h": checks["trip_time_h"],
        "trip_time_initial_h": checks["trip_time_nominal_h"],
        "anchor_max_offset_km": checks["anchor_max_offset_m"] / 1e3,
        "anchor_max_speed_m_s": checks["anchor_max_speed_m_s"],
        "damper_mass_kg": checks["damper_mass_kg"],
        "harvested_energy_J": s1.get("harvested_energy_J", 0.0),
        "drive_work_J": s1.get("drive_work_J", float(after.track["drive_work"][-1].sum())),
        "iterations": design.iterations,
        "evaluations": design.evaluations,
        "objective_initial_km": design.objective_initial / 1e3,
        "objective_final_km": design.objective_final / 1e3,
        "bounds_held": bool(
            checks["trip_within_bound"] and checks["anchor_within_bounds"] and checks["damper_mass_within_bound"]
        ),
        "optimizer": f"scipy L-BFGS-B: {design.message}",
        "wall_s": wall,
    }


def suppression_details(design) -> dict:
    """What suppress.json adds to the record: the design itself, the history, the checks."""
    p = design.climber.profile
    out = {
        "profile": {"sine": p.sine.tolist(), "cosine": p.cosine.tolist(), "stretch": float(p.stretch)},
        "history": list(design.history),
        "checks": design.checks,
        "x": design.x.tolist(),
        # what x means: the bounds and the series' length it was made with (rebuild: suppression_setup)
        "bounds": dataclasses.asdict(design.bounds),
        "harmonics": int(design.setup.basis.shape[1] // 2),
    }
    sup = design.suppression
    if sup is not None and sup.dampers is not None:
        out["damper_coefficients_N_s_m"] = sup.dampers.coefficients.tolist()
    if sup is not None and sup.anchor_motion is not None:
        a = sup.anchor_motion
        out["anchor_m"] = {k: getattr(a, k).tolist() for k in ("east_sine", "east_cosine", "north_sine", "north_cosine")}
        out["anchor_window_s"] = [float(a.start_time), float(a.end_time)]
    return out


def _design(args):
    """The design of these options (the tether at ``--segments``)."""
    from ..design.suppression import SuppressionBounds, design_suppression
    from ..physics.params import TetherParams

    bounds = SuppressionBounds(
        max_anchor_offset=args.max_anchor_km * 1e3,
        max_anchor_speed=args.max_anchor_speed,
        max_trip_increase=args.max_trip_increase,
        max_damper_mass=args.max_damper_kg,
        profile_coefficient=args.max_profile_coefficient,
    )
    return design_suppression(
        args.means,
        TetherParams(n_segments=args.segments),
        args.latitude,
        args.speed,
        bounds=bounds,
        iterations=args.iterations,
        harmonics=args.harmonics,
        residual_time=args.residual_hours * 3600.0,
        max_dt=args.max_dt,
        x0=None if args.start is None else _start_x(args),
    )


def _again(args):
    from ..physics.params import TetherParams

    return TetherParams(n_segments=args.segments if args.resimulate_segments is None else args.resimulate_segments)


def cmd_suppress(args) -> int:
    _validate(args)
    if args.trade is not None:
        return _cmd_trade(args)
    from .._base.outputs import output_dir, saved_path, say_not_saved, strict_json
    from ..design.suppression import resimulate_suppression

    start = time.perf_counter()
    with output_dir(args) as out:  # a refused folder costs nothing: before the run
        design = _design(args)
        # the independent check, at the design's n or a finer one (the design's x rebuilt there)
        again = _again(args)
        failure = None
        try:
            before = resimulate_suppression(design, again, with_design=False)
            after = resimulate_suppression(design, again)
        except Exception as exc:  # the design is the long part: keep it where the user asked, then fail
            failure = exc
            if out is not None:
                partial = {
                    "means": args.means,
                    "n_segments": args.segments,
                    "resimulated_segments": int(again.n_segments),
                    "resimulation_failed": " ".join(str(exc).split()),
                    "iterations": design.iterations,
                    "evaluations": design.evaluations,
                    "objective_initial_km": design.objective_initial / 1e3,
                    "objective_final_km": design.objective_final / 1e3,
                }
                with open(out.file("suppress.json"), "w") as f:
                    f.write(strict_json({**partial, **suppression_details(design)}, indent=1))
        if failure is None:
            record = suppression_record(design, before, after, time.perf_counter() - start, again.n_segments)
            record["out"] = saved_path(args)
            if out is not None:
                from ..studies.suppression_plots import plot_suppression

                plot_suppression(record, before, after, out.file("suppress.png"))
                with open(out.file("suppress.json"), "w") as f:
                    f.write(strict_json({**record, **suppression_details(design)}, indent=1))
    if failure is not None:
        raise failure  # (suppress.json in --out holds the design and this failure)
    emit(args, record, _summary(record))
    say_not_saved(args)
    return 0


def _settings(args) -> dict:
    """What a trade point's design depends on but its bound (a checkpoint is reused only when they agree)."""
    keys = ("means", "latitude", "speed", "segments", "resimulate_segments", "max_anchor_km", "max_anchor_speed")
    keys += ("max_trip_increase", "max_damper_kg", "max_profile_coefficient", "harmonics", "iterations")
    keys += ("residual_hours", "max_dt", "start")
    return {k: getattr(args, k) for k in keys}


def _cmd_trade(args) -> int:
    """One design per value of the traded bound; each finished point kept in --checkpoint (resumed)."""
    import json

    from .._base.outputs import output_dir, saved_path, strict_json
    from ..design.suppression import resimulate_suppression
    from ..integrate.diagnosis import SimulationError
    from ..studies.suppression_plots import plot_trade

    name, values = _trade(args)
    start, before, points, failed = time.perf_counter(), None, [], []
    with output_dir(args, apart={"--checkpoint": args.checkpoint}) as out:
        if args.checkpoint is not None:
            os.makedirs(args.checkpoint, exist_ok=True)
        for v in values:
            point = argparse.Namespace(**{**vars(args), _dest(name): v})
            settings = _settings(point)
            kept = None if args.checkpoint is None else os.path.join(args.checkpoint, f"{_dest(name)}={v:g}.json")
            if kept is not None and os.path.exists(kept):
                with open(kept) as f:
                    stored = json.load(f)
                if stored.get("settings") == json.loads(strict_json(settings)):
                    points.append(stored)
                    print(f"suppress --trade: {name} = {v:g} from {kept}", file=sys.stderr)
                    continue
            t0 = time.perf_counter()
            try:
                design = _design(point)
            except SimulationError as err:  # the other points still run; the trade fails at the end
                failed.append({name: v, "error": " ".join(str(err).split())})
                continue
            again = _again(point)
            if before is None:  # the paper's profile: the same for every point
                before = resimulate_suppression(design, again, with_design=False)
            after = resimulate_suppression(design, again)
            record = suppression_record(design, before, after, time.perf_counter() - t0, again.n_segments)
            stored = {name: v, **record, **suppression_details(design), "settings": settings}
            if kept is not None:
                with open(kept + ".tmp", "w") as f:
                    f.write(strict_json(stored, indent=1))
                os.replace(kept + ".tmp", kept)
            points.append(stored)
        rows = [{k: p[k] for k in (name, *FIELDS, "n_segments", "resimulated_segments", "bounds_held")} for p in points]
        report = {"trade": name, "values": values, "points": rows, "failed": failed}
        report["wall_s"] = time.perf_counter() - start
        report["out"] = saved_path(args)
        plot_trade(report, out.file("trade.png"))
        with open(out.file("trade.json"), "w") as f:
            f.write(strict_json({**report, "designs": points}, indent=1))
    lines = [f"{name:>18} {'lateral km':>11} {'vertical km':>12} {'trip h':>8} {'anchor km':>10} {'dampers kg':>11}"]
    for r in rows:
        lines.append(
            f"{r[name]:>18g} {r['residual_lateral_final_km']:>11.4g} {r['residual_vertical_final_km']:>12.4g} "
            f"{r['trip_time_h']:>8.2f} {r['anchor_max_offset_km']:>10.3g} {r['damper_mass_kg']:>11.3g}"
        )
    if rows:
        r = rows[0]
        lines.append(f"(initial: lateral {r['residual_lateral_initial_km']:.4g} km, vertical {r['residual_vertical_initial_km']:.4g} km)")
    lines.append(f"out {report['out']}")
    emit(args, report, lines)
    if failed:  # (written first: trade.json names them, and the finished points are kept)
        what = "; ".join(f"{name} = {f[name]:g}: {f['error']}" for f in failed)
        raise SimulationError(f"{len(failed)} of the trade's {len(values)} designs failed ({what})")
    return 0


def _summary(record: dict) -> list[str]:
    lines = []
    for key in FIELDS + ("bounds_held", "optimizer", "out"):
        v = record[key]
        lines.append(f"{key:<30}{v:.6g}" if isinstance(v, float) else f"{key:<30}{v}")
    return lines
