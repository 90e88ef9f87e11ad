"""The ``tether-jax`` command line. No physics here: it only calls the library.

Exit codes: 0 success; 2 bad input (including inputs for which no equilibrium
exists, and unwritable outputs); 1 a solve that failed, or an interrupt. Every
failure ends with one line on stderr (``--debug`` shows the traceback), and
``--json`` output is strict JSON. Output folders (``--out``) are written
atomically (:mod:`tether_jax._base.outputs`); subcommands registered later get the
same handling from :func:`main`.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

import numpy as np

from .._base.outputs import (
    OutputDir,
    one_line_warnings,
    output_dir,
    saved_path,
    say_not_saved,
    signals_as_interrupts,
    strict_json,
)
from .climb import register as _register_climb
from .common import (
    Parser,
    add_output_options,
    add_params,
    emit,
    exit_status,
    fmt_table,
    modes_arg,
    params_from_args,
    perturbations_from_args,
    tolerance_arg,
)
from .design import register as _register_design
from .simulate import register as _register_simulate
from .suppress import register as _register_suppress
from .sweep import register as _register_sweep


# ---------------------------------------------------------------- equilibrium
def cmd_equilibrium(args) -> int:
    from ..equilibrium.uniform import solve_equilibrium

    params = params_from_args(args)
    eq = solve_equilibrium(params, args.latitude, **tolerance_arg(args))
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
        "perturbations": perturbations_from_args(params),
    }
    emit(args, record, fmt_table(record))
    return 0


def cmd_max_latitude(args) -> int:
    from ..equilibrium.feasibility import max_latitude

    params = params_from_args(args)
    record = {
        "max_latitude_deg": float(max_latitude(params, **tolerance_arg(args))),
        "perturbations": perturbations_from_args(params),
    }
    emit(args, record, fmt_table(record))
    return 0


#: n of ``reproduce --quick``
QUICK_SEGMENTS = 100


def cmd_reproduce(args) -> int:
    from ..physics.params import TetherParams
    from ..studies.reproduction import PARTS, reproduce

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
# ---------------------------------------------------------------- modal
def cmd_modal(args) -> int:
    from ..equilibrium.uniform import solve_equilibrium
    from ..modal.analysis import modal_analysis

    n_modes = modes_arg(args.modes)
    params = params_from_args(args)
    if n_modes > 3 * (params.n_segments + 1) - 1:
        raise ValueError(
            f"--modes = {n_modes} is invalid: at most {3 * (params.n_segments + 1) - 1} modes "
            f"exist for --segments {params.n_segments}"
        )
    eq = solve_equilibrium(params, args.latitude, **tolerance_arg(args))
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
        "perturbations": perturbations_from_args(params),
    }
    lines = [f"latitude {record['latitude_deg']:g} deg, n = {params.n_segments}, stable: {res.stable}"]
    if res.n_found < n_modes:
        lines.append(f"only {res.n_found} of the {n_modes} requested modes are oscillatory")
    lines.append(f"{'mode':>4}  {'period_h':>12}  {'real_part_1/s':>14}  kind")
    for m in modes:
        lines.append(f"{m['mode']:>4}  {m['period_h']:>12.6f}  {m['real_part']:>14.3e}  {m['kind']}")
    emit(args, record, lines)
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

    params = params_from_args(args)
    log = lambda m: print(m, file=sys.stderr, flush=True)
    if args.study == "j2":
        from ..physics.constants import J2_EARTH
        from ..studies.j2 import j2_study

        j2 = J2_EARTH if args.j2 is None else args.j2
        if params.tides is not None:
            raise ValueError("study j2: the equilibrium and modes are tide-free; drop --tides")
        run = lambda folder, _ckpt: j2_study(folder, params, j2=j2, log=log)
        checkpoints = None
    else:
        from ..equilibrium.uniform import solve_equilibrium
        from ..studies.tides import DAMPING_TIME, tides_study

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
                    solve_equilibrium(params, lat, **tolerance_arg(args))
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
    parser = Parser(prog="tether-jax", description="Nonequatorial space-elevator tether (Wang et al. 2018)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for register in (
        _register_statics,
        _register_reproduce,
        _register_simulate,
        _register_modal,
        _register_study,
        _register_climb,  # the families below have modules of their own
        _register_design,
        _register_sweep,
        _register_suppress,
    ):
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
    add_params(p)
    p.set_defaults(func=cmd_equilibrium)

    p = sub.add_parser("max-latitude", help="maximum reachable anchor latitude")
    add_params(p)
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
        help="comma-separated subset of parts (default: all); see tether_jax.studies.reproduction",
    )
    p.set_defaults(func=cmd_reproduce)


def _register_modal(sub) -> None:
    """modal: the modal analysis."""
    p = sub.add_parser("modal", help="modal analysis at the equilibrium (periods, kinds, stability)")
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    p.add_argument("--modes", default="7", help="number of oscillatory modes, 1..50 (default 7)")
    add_params(p)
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
    add_params(p)
    p.set_defaults(func=cmd_study)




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
        from .._base.cache import enable_compilation_cache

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
