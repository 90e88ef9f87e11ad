"""The ``tether-jax`` command line. No physics here: it only calls the library.

Exit codes: 0 success, 2 bad input (one line on stderr), 1 solver failure.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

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
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _params(args):
    from .params import TetherParams

    kwargs = {f: getattr(args, f) for _, f, _, _ in PARAM_OPTIONS if getattr(args, f) is not None}
    return TetherParams(**kwargs)


def _emit(args, record: dict, lines: list[str]) -> None:
    if args.json:
        print(json.dumps(record))
    else:
        print("\n".join(lines))


def _fmt_table(record: dict) -> list[str]:
    width = max(len(k) for k in record)
    out = []
    for k, v in record.items():
        out.append(f"{k:<{width}}  {v:.10g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return out


# ---------------------------------------------------------------- equilibrium
def cmd_equilibrium(args) -> int:
    from .equilibrium import solve_equilibrium

    params = _params(args)
    eq = solve_equilibrium(params, args.latitude)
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
    }
    _emit(args, record, _fmt_table(record))
    return 0


def cmd_max_latitude(args) -> int:
    from .equilibrium import max_latitude

    params = _params(args)
    record = {"max_latitude_deg": float(max_latitude(params))}
    _emit(args, record, _fmt_table(record))
    return 0


def cmd_reproduce(args) -> int:
    from .params import TetherParams
    from .reproduce import PARTS, reproduce

    parts = args.parts.split(",") if args.parts else None
    for name in parts or []:
        if name not in PARTS:
            raise ValueError(f"--parts: unknown part {name!r}; valid parts are {', '.join(PARTS)}")
    params = TetherParams() if args.segments is None else TetherParams(n_segments=args.segments)
    reproduce(args.out, params, parts, log=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"{args.out}/report.md")
    return 0


# ---------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tether-jax", description="Nonequatorial space-elevator tether (Wang et al. 2018)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("equilibrium", help="uniform-stress equilibrium at a latitude")
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    _add_params(p)
    p.set_defaults(func=cmd_equilibrium)

    p = sub.add_parser("max-latitude", help="maximum reachable anchor latitude")
    _add_params(p)
    p.set_defaults(func=cmd_max_latitude)

    p = sub.add_parser("reproduce", help="write the paper's figures and tables with ours beside them")
    p.add_argument("--out", default="reproduce_out", help="output folder (default: reproduce_out)")
    p.add_argument("--segments", type=int, default=None, help="number of segments n, default 1000")
    p.add_argument(
        "--parts",
        default=None,
        help="comma-separated subset of parts (default: all); see tether_jax.reproduce",
    )
    p.set_defaults(func=cmd_reproduce)

    # Further subcommands register here (modal, simulate, reproduce).
    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


_EXTRA_COMMANDS: list = []


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .equilibrium import EquilibriumError

    try:
        return args.func(args)
    except ValueError as exc:  # bad input (LatitudeError included)
        print(f"tether-jax: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except EquilibriumError as exc:
        print(f"tether-jax: solver failed: {_one_line(exc)}", file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
