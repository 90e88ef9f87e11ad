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
    eq = solve_equilibrium(params, args.latitude)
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
        "modes": modes,
    }
    lines = [f"latitude {record['latitude_deg']:g} deg, n = {params.n_segments}, stable: {res.stable}"]
    lines.append(f"{'mode':>4}  {'period_h':>12}  {'real_part_1/s':>14}  kind")
    for m in modes:
        lines.append(f"{m['mode']:>4}  {m['period_h']:>12.6f}  {m['real_part']:>14.3e}  {m['kind']}")
    _emit(args, record, lines)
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

    p = sub.add_parser("modal", help="modal analysis at the equilibrium (periods, kinds, stability)")
    p.add_argument("--latitude", type=float, required=True, help="anchor latitude (deg)")
    p.add_argument("--modes", default="7", help="number of oscillatory modes, 1..50 (default 7)")
    _add_params(p)
    p.set_defaults(func=cmd_modal)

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
