"""What every ``tether-jax`` command shares: the parameter options, the output options, the printing.

The command families (:mod:`.commands`, :mod:`.simulate`, :mod:`.climb`,
:mod:`.design`, :mod:`.sweep`) import these; this module imports none of them.
:func:`exit_status` maps any failure to its exit code and one line.
"""

from __future__ import annotations

import argparse
import math

from .._base.outputs import PROG, one_line, strict_json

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


class Parser(argparse.ArgumentParser):
    def error(self, message):  # bad usage: one line, exit 2
        self.exit(2, f"tether-jax: error: {message}\n")


def add_params(p: argparse.ArgumentParser) -> None:
    for flag, field, typ, help_ in PARAM_OPTIONS:
        p.add_argument(flag, dest=field, type=typ, default=None, help=help_)
    p.add_argument(
        "--residual-tol",
        type=float,
        default=None,
        help="largest nodal force residual of a feasible equilibrium, as a fraction of the anchor "
        "tension, default 1e-6",
    )
    add_perturbations(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def tolerance_arg(args) -> dict:
    """The equilibrium's residual_tol from --residual-tol (validated by the library)."""
    return {} if args.residual_tol is None else {"residual_tol": args.residual_tol}


def add_perturbations(p: argparse.ArgumentParser) -> None:
    """--j2 and --tides (MODEL.md 9), off by default; recorded in every output."""
    from ..physics.constants import J2_EARTH
    from ..physics.tides import DEFAULT_EPOCH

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


def params_from_args(args):
    from ..physics.constants import Earth
    from ..physics.params import TetherParams
    from ..physics.tides import Tides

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


def perturbations_from_args(params, static: bool = True) -> dict:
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


def emit(args, record: dict, lines: list[str]) -> None:
    if args.json:
        print(strict_json(record))
    else:
        print("\n".join(lines))


def add_output_options(
    p: argparse.ArgumentParser, default: str | None, what: str, required: bool = False
) -> None:
    """``--out`` (written atomically) and ``--overwrite``, for every subcommand that writes a folder.

    ``default`` None: without ``--out`` the command writes nothing (the rules: :func:`tether_jax._base.outputs.output_dir`);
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


def positive(name: str, value, integer: bool = False):
    if value is None:
        return None
    ok = math.isfinite(value) and value > 0 if not integer else value >= 1
    if not ok:
        raise ValueError(
            f"{name} = {value} is invalid: valid range is {'[1, inf)' if integer else '(0, inf)'}"
        )
    return value


def fmt_table(record: dict) -> list[str]:
    width = max(len(k) for k in record)
    out = []
    for k, v in record.items():
        if isinstance(v, dict):
            v = strict_json(v)
        out.append(f"{k:<{width}}  {v:.10g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return out



def modes_arg(value: str) -> int:
    from ..modal.analysis import MAX_MODES

    try:
        k = int(value)
    except ValueError:
        raise ValueError(
            f"--modes = {value!r} is invalid: it must be an integer in [1, {MAX_MODES}]"
        ) from None
    if not 1 <= k <= MAX_MODES:
        raise ValueError(f"--modes = {k} is invalid: valid range is [1, {MAX_MODES}]")
    return k


# ---------------------------------------------------------------- failures
def exit_status(exc: BaseException) -> tuple[int, str]:
    """(exit code, one-line message) for an exception that ends a command.

    2: bad input (ValueError, which includes NoEquilibriumError, LatitudeError
    and CheckpointError; an OSError on an output path). 1: a solve that failed
    (EquilibriumError, SimulationError, ModalError), a missing dependency
    (ImportError), an interrupt, or anything
    unexpected (then with a hint to rerun with --debug).
    """
    # imported here for import cost: --help and bad usage never load the solvers
    from ..equilibrium.chain import EquilibriumError
    from ..integrate.diagnosis import SimulationError
    from ..modal.eigen import ModalError

    if isinstance(exc, KeyboardInterrupt):
        text = one_line(exc)
        if not text.startswith("interrupted"):
            text = "interrupted" + (f": {text}" if text else "")
        return 1, f"{PROG}: {text}"
    if isinstance(exc, ValueError):
        return 2, f"{PROG}: error: {one_line(exc)}"
    if isinstance(exc, SimulationError):
        return 1, f"{PROG}: simulation failed: {one_line(exc)}"
    if isinstance(exc, (EquilibriumError, ModalError)):
        return 1, f"{PROG}: solver failed: {one_line(exc)}"
    if isinstance(exc, ImportError):  # a package the output needs (sweeps.dataset.check_writable)
        return 1, f"{PROG}: error: missing dependency: {one_line(exc)}"
    if isinstance(exc, OSError):
        where = f" {exc.filename}" if exc.filename else ""
        return 2, f"{PROG}: error: cannot write{where}: {one_line(exc.strerror or exc)}"
    return (
        1,
        f"{PROG}: internal error: {type(exc).__name__}: {one_line(exc)} (rerun with --debug for the traceback)",
    )




def run_options(args, save: dict, checks: dict) -> dict:
    """The option objects of ``tj.simulate`` / ``tj.climb`` from a command's parsed args, one
    builder for both commands: the solver options (--solver, --rtol, --atol, --fixed-dt,
    --max-steps), the chunking (--chunk-hours, plus ``save``: the command's own save fields) and
    the run (--checkpoint, --json: no progress bar, --max-chunks, --max-memory-gb); ``checks``:
    the command's :class:`tether_jax.Checks` fields. Returns the keywords ``solve``, ``save``,
    ``run`` and ``checks``."""
    # imported here for import cost: --help and bad usage never load the solvers
    from ..integrate.options import Checks, RunOptions, SaveOptions, SolveOptions

    return {
        "solve": SolveOptions(
            solver=args.solver,
            rtol=args.rtol,
            atol=args.atol,
            fixed_dt=args.fixed_dt,
            max_steps=args.max_steps,
            # --max-dt (the climb's) is ros2w's step, refused by SolveOptions with another solver
            max_dt=getattr(args, "max_dt", None) if args.solver == "ros2w" else None,
        ),
        "save": SaveOptions(chunk_duration=args.chunk_hours * 3600.0, **save),
        "run": RunOptions(
            checkpoint_dir=args.checkpoint,
            progress=None if not args.json else False,
            max_chunks=args.max_chunks,
            max_memory_bytes=args.max_memory_gb * 1e9,
        ),
        "checks": Checks(**checks),
    }


#: the solvers of --solver, the default first (tether_jax.integrate.methods.SOLVERS, not imported here:
#: building the parser never loads the solvers)
SOLVER_CHOICES = ("dopri8", "tsit5", "dopri5", "rk4_fixed")
#: the climb's --solver, the default first: "auto" (ros2w at n >= 500, else dopri8:
#: tether_jax.integrate.options.auto_solver), the explicit methods and the Rosenbrock-W engine
CLIMB_SOLVER_CHOICES = ("auto", *SOLVER_CHOICES, "ros2w")


def add_solve_options(
    p: argparse.ArgumentParser,
    *,
    atol: float,
    atol_unit: str,
    chunk_hours: float,
    save=None,
    checks=None,
    solvers=SOLVER_CHOICES,
) -> None:
    """The solver, chunking, checkpoint and limit options of ``simulate`` and ``climb`` (read back by
    :func:`run_options`, checked by :func:`check_solve_options`), with the command's own defaults.

    On ``p``: --solver, --rtol, --atol (default ``atol``, in ``atol_unit``), --fixed-dt,
    --chunk-hours (default ``chunk_hours``), then ``save(p)`` (the command's own save options),
    then --checkpoint. In the group "checks and limits": ``checks(group)`` (the command's own
    physical checks), then --max-steps, --max-chunks, --max-memory-gb (the library's defaults).
    """
    # imported here for import cost: the defaults' module, not the solvers
    from ..simulation.climb_limits import DEFAULT_MAX_CHUNKS, DEFAULT_MAX_MEMORY_BYTES

    p.add_argument(
        "--solver",
        choices=solvers,
        default=solvers[0],
        help=(
            "default auto: ros2w (the Rosenbrock-W engine) at --segments >= 500, else dopri8"
            if "auto" in solvers
            else "default dopri8"
        ),
    )
    if "ros2w" in solvers:
        p.add_argument(
            "--max-dt",
            type=float,
            default=None,
            help="ros2w's largest step (s), default 100 (steps also end at node crossings and the arrival)",
        )
    p.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance, default 1e-8")
    short = f"{atol:g}".replace("e-0", "e-")  # 1e-6, as the help has always said
    p.add_argument("--atol", type=float, default=atol, help=f"absolute tolerance ({atol_unit}), default {short}")
    p.add_argument(
        "--fixed-dt", type=float, default=0.05, help="step of rk4_fixed (s), default 0.05 (the paper's)"
    )
    p.add_argument(
        "--chunk-hours",
        type=float,
        default=chunk_hours,
        help=f"checkpoint/progress chunk (h), default {chunk_hours:g}",
    )
    if save is not None:
        save(p)
    p.add_argument(
        "--checkpoint", default=None, help="checkpoint folder (beside --out): resume there if interrupted"
    )
    g = p.add_argument_group("checks and limits (every limit the run can hit)")
    if checks is not None:
        checks(g)
    g.add_argument(
        "--max-steps", type=int, default=None, help="step limit per chunk (default: from the chunk)"
    )
    g.add_argument(
        "--max-chunks",
        type=int,
        default=DEFAULT_MAX_CHUNKS,
        help=f"most chunks a run may have, default {DEFAULT_MAX_CHUNKS}",
    )
    g.add_argument(
        "--max-memory-gb",
        type=float,
        default=DEFAULT_MAX_MEMORY_BYTES / 1e9,
        help=f"most memory the saved output may take, default {DEFAULT_MAX_MEMORY_BYTES / 1e9:.2g}",
    )


def check_solve_options(args) -> None:
    """The values of :func:`add_solve_options`' options in range (one line naming the first bad one)."""
    for name, value in (
        ("--rtol", args.rtol),
        ("--atol", args.atol),
        ("--fixed-dt", args.fixed_dt),
        ("--chunk-hours", args.chunk_hours),
        ("--max-memory-gb", args.max_memory_gb),
        ("--max-dt", getattr(args, "max_dt", None)),
    ):
        positive(name, value)
    if getattr(args, "max_dt", None) is not None and args.solver != "ros2w":
        raise ValueError(
            f"--max-dt = {args.max_dt:g} is invalid with --solver {args.solver}: it is ros2w's step (add --solver ros2w)"
        )
    positive("--max-steps", args.max_steps, integer=True)
    positive("--max-chunks", args.max_chunks, integer=True)
