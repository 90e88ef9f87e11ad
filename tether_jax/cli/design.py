"""``tether-jax design taper|period|climb``: the gradient-based design studies. No physics here.

Registered into :mod:`tether_jax.cli`, which gives it the one-line failures,
strict JSON and the compilation cache of every subcommand. ``--out`` follows
the rules of every command (:func:`tether_jax._base.outputs.output_dir`): without it
nothing is written; with it design.json and one figure (``design climb``:
design_climb.json and .png), atomically, an existing non-empty folder refused
unless ``--overwrite`` (which replaces it as a whole: ``design taper`` then
``design climb --overwrite`` in one folder leaves the climb's files).
``climb`` is provided by :mod:`tether_jax.design.climb`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

import numpy as np

from .common import add_output_options, emit

DESIGN_FILES = """Output of `tether-jax design taper|period` (in --out DIR):
  design.json  the study's result: objective_initial, objective_final, objective_resolved (recomputed from
               scratch at the optimum), constraints, iterations, wall_s, the design and the comparisons
  taper.png    areas (start, optimum, uniform stress) and the optimum's stress along the tether
  period.png   the first modes' periods (start, design, range over the box) and the forcing lines"""


def register(sub) -> None:
    """Add the ``design`` subcommand to the parser's subcommands."""
    p = sub.add_parser(
        "design",
        help="gradient-based design studies: taper, period, climb",
        epilog=DESIGN_FILES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("study", choices=("taper", "period", "climb"), help="which design study")
    p.add_argument(
        "--segments", type=int, default=None, help="number of segments n (default 200; climb: 250)"
    )
    p.add_argument("--latitude", type=float, default=None, help="anchor latitude (deg): taper 30, period 0")
    p.add_argument("--max-iterations", type=int, default=None, help="optimiser iterations per stage")
    g = p.add_argument_group("taper")
    g.add_argument("--climber-mass", type=float, default=0.0, help="a parked climber (kg), default none")
    g.add_argument(
        "--climber-height-km",
        type=float,
        default=10_000.0,
        help="its distance along the tether from the anchor (km), default 10000",
    )
    g = p.add_argument_group("period")
    g.add_argument(
        "--target-hours", type=float, default=100.0, help="fundamental period wanted (h), default 100"
    )
    g.add_argument(
        "--length-km",
        type=float,
        nargs=2,
        default=(50_000.0, 150_000.0),
        metavar=("MIN", "MAX"),
        help="tether length bounds (km), default 50000 150000",
    )
    g.add_argument(
        "--stress-gpa",
        type=float,
        nargs=2,
        default=(30.0, 70.0),
        metavar=("MIN", "MAX"),
        help="design stress bounds (GPa), default 30 70",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_output_options(p, None, "the design")
    p.set_defaults(func=cmd_design)


def _validate(args) -> None:
    """Every input checked before anything is compiled."""
    from .._base.validate import check_range, count, positive_float

    if args.segments is not None:
        count("--segments", args.segments, 10, 5000)
    if args.max_iterations is not None:
        count("--max-iterations", args.max_iterations, 1, 10_000)
    if args.latitude is not None:
        check_range("--latitude", args.latitude, -60.0, 60.0, "deg")
    if not (np.isfinite(args.climber_mass) and args.climber_mass >= 0):
        raise ValueError(f"--climber-mass = {args.climber_mass} is invalid: valid range is [0, inf) (kg)")
    positive_float("--target-hours", args.target_hours, "h")
    for name, (lo, hi) in (("--length-km", args.length_km), ("--stress-gpa", args.stress_gpa)):
        positive_float(f"{name} MIN", lo)
        if not (np.isfinite(hi) and hi > lo):
            raise ValueError(f"{name} = {lo} {hi} is invalid: MAX must be a finite number above MIN")
    if args.study == "taper":
        check_range("--climber-height-km", args.climber_height_km, 0.0, 100_000.0, "km")


def _climb(args) -> int:
    from .._base.outputs import output_dir, say_not_saved

    if args.out is None:
        output_dir(args)  # the shared rules: --overwrite without --out is refused
    try:
        importlib.import_module("tether_jax.design.climb")
    except ModuleNotFoundError as exc:
        if exc.name != "tether_jax.design.climb":
            raise
        print(
            "tether-jax: error: design climb is not available in this installation "
            "(tether_jax/design/climb.py, issue 12 part A, is missing)",
            file=sys.stderr,
        )
        return 1
    report = design_climb_cli(args.segments, args.out, args.json, overwrite=args.overwrite)
    say_not_saved(args)
    if not report.get("converged", True):
        print(f"tether-jax: error: the design did not converge: {report['convergence']}", file=sys.stderr)
        return 1
    return 0


def cmd_design(args) -> int:
    _validate(args)
    if args.study == "climb":
        return _climb(args)
    from .. import design
    from .._base.outputs import output_dir, saved_path, say_not_saved, strict_json
    from ..studies import design_plots
    n = 200 if args.segments is None else args.segments
    iters = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
    with output_dir(args) as out:
        if args.study == "taper":
            result = design.design_taper(
                n,
                30.0 if args.latitude is None else args.latitude,
                climber_mass=args.climber_mass,
                climber_height=args.climber_height_km * 1e3,
                **iters,
            )
            if out is not None:
                design_plots.plot_taper(result, out.file("taper.png"))
        else:
            result = design.design_period(
                n,
                0.0 if args.latitude is None else args.latitude,
                args.target_hours,
                length_bounds=tuple(1e3 * v for v in args.length_km),
                stress_bounds=tuple(1e9 * v for v in args.stress_gpa),
                **iters,
            )
            if out is not None:
                design_plots.plot_period(result, out.file("period.png"))
        result.update(convergence(result))
        result["out"] = saved_path(args)
        if out is not None:
            with open(out.file("design.json"), "w") as f:
                f.write(strict_json(result, indent=1))
    emit(args, result, _summary(result))
    say_not_saved(args)
    if not result["converged"]:
        print(f"tether-jax: error: the design did not converge: {result['convergence']}", file=sys.stderr)
        return 1
    return 0


#: The largest constraint violation of a converged design, relative (a stress over sigma_max, a
#: period off its target).
CONSTRAINT_TOL = 1e-4


def convergence(r: dict) -> dict:
    """``converged`` and ``convergence`` (why not) of a taper or period design.

    The rule: converged iff the optimiser reports success and the design keeps its constraints to
    CONSTRAINT_TOL (taper: every stress at most (1 + tol) sigma_max; period, when the target is
    reachable: the period within tol of the target; both: inside the bounds).
    """
    c, problems = r["constraints"], []
    if not r["success"]:
        problems.append(f"the optimiser stopped after {r['iterations']} iterations: {r['message']}")
    if r["study"] == "taper":
        over = c["max_stress_over_sigma_max"] - 1.0
        if not over <= CONSTRAINT_TOL:
            problems.append(f"the largest stress is {100 * over:.3g} % over sigma_max")
    else:
        off = c["period_minus_target_h"] / r["target_period_h"]
        if r["reachable"] and not abs(off) <= CONSTRAINT_TOL:
            problems.append(f"the period is {100 * off:+.3g} % off its target")
        for key in ("length_within_bounds", "stress_within_bounds"):
            if not c[key]:
                problems.append(f"{key.replace('_', ' ')} is false")
    if problems and r["success"] is False:
        problems.append("raise --max-iterations or change the start")
    return {"converged": not problems, "convergence": "; ".join(problems) or "converged"}


def _summary(r: dict) -> list[str]:
    """The human-readable lines: the contract's keys and the constraints (the design is in design.json)."""
    lines = [
        f"study               {r['study']} (n = {r['n_segments']}, latitude {r['latitude_deg']:g} deg)",
        f"objective           {r['objective']}",
        f"converged           {'yes' if r['converged'] else 'NO: ' + r['convergence']}",
    ]
    for key in ("objective_initial", "objective_final", "objective_resolved", "iterations", "wall_s"):
        v = r[key]
        lines.append(f"{key:<20}{v:.10g}" if isinstance(v, float) else f"{key:<20}{v}")
    for key, v in r["constraints"].items():
        lines.append(f"  {key:<30}{v:.10g}" if isinstance(v, float) else f"  {key:<30}{v}")
    if r["study"] == "period":
        for m in r["modes"]:
            lines.append(
                f"  mode {m['mode']}: {m['period_h']:8.3f} h, dP/dL {m['dperiod_dlength_h_per_1000km']:+.4f} h/1000 km, "
                f"dP/dsigma {m['dperiod_dstress_h_per_gpa']:+.4f} h/GPa, box {m['box_min_h']:.3f}-{m['box_max_h']:.3f} h"
                f"{' (pinned)' if m['pinned'] else ''}"
            )
    lines.append(f"out                 {r['out']}")
    return lines


def design_climb_cli(segments: int | None, out: str | None, as_json: bool, overwrite: bool = False) -> dict:
    """The CLI's ``tether-jax design climb [--segments N] [--json] [--out DIR [--overwrite]]``.

    Runs :func:`tether_jax.design.design_climb` at n = ``segments`` (default
    ``DESIGN_SEGMENTS`` = 250, on the Rosenbrock-W engine with reverse gradients) with the
    re-simulation at n = 1000; with ``out`` writes ``design_climb.json`` and
    ``design_climb.png`` there (atomically: :class:`tether_jax._base.outputs.OutputDir`; an existing
    non-empty ``out`` is refused before the run unless ``overwrite``, which replaces it);
    prints the JSON (``as_json``) or a summary; returns the dict.
    """
    # imported here for import cost: the climb design loads the optimiser and the figures
    from .._base.outputs import OutputDir, strict_json
    from ..design.climb import DESIGN_SEGMENTS, design_climb
    from ..studies.design_plots import plot_climb_design

    folder = OutputDir(out, overwrite=overwrite) if out is not None else None  # refuse a bad folder before the long run
    try:
        report = design_climb(n_segments=DESIGN_SEGMENTS if segments is None else int(segments))
        if folder is not None:
            plot_climb_design(report, folder.file("design_climb.png"))
            with open(folder.file("design_climb.json"), "w") as fh:
                fh.write(strict_json(report, indent=1))
            folder.commit()
    except BaseException:
        if folder is not None:
            folder.abort()
        raise
    if as_json:
        print(strict_json({k: v for k, v in report.items() if k != "history"}, indent=1))
    else:
        print(_climb_summary(report))
    return report


def _climb_summary(report: dict) -> str:
    lines = [
        f"climb design, n = {report['n_segments']}, {report['latitude_deg']:g} deg, {report['speed_m_s']:g} m/s, "
        f"{2 * report['harmonics']} coefficients ({report['mode']} mode, {report['iterations']} iterations, "
        f"{report['wall_s']:.0f} s)",
        f"  residual (km): paper {report['objective_initial'] / 1e3:.4g}, optimum {report['objective_final'] / 1e3:.4g}, "
        f"re-simulated {report['objective_resolved'] / 1e3:.4g}",
        f"  converged: {'yes' if report['converged'] else 'NO: ' + report['convergence']}",
    ]
    sim = report.get("resimulated")
    if sim:
        lines.append(
            f"  at n = {sim['n_segments']} (tj.climb): paper {sim['paper']['residual_rms'] / 1e3:.4g} km, optimum "
            f"{sim['optimum']['residual_rms'] / 1e3:.4g} km ({100 * sim['improvement']:.1f} % less)"
        )
    return "\n".join(lines)
