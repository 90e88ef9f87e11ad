"""The paper comparison of the modal analysis (Figs. 8-14), as files.

Usage::

    python -m tether_jax.studies.modal_report OUTDIR [--segments N] [--convergence] [--sensitivity] [--geometry]

writes ``OUTDIR/modal_table.md``, ``periods_vs_paper.png`` (periods beside the paper's, kinds, real
parts, stability; with ``--convergence`` periods against n with the observed
order; with ``--sensitivity`` the elasticities d ln P / d ln theta from the
differentiable periods) and ``OUTDIR/mode_<k>.png`` / ``mode_<k>_geometry.png``
(with ``--geometry``) for modes 1-7 at 0, 15 and 30 deg (defaults, undamped).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

LATITUDES = (0.0, 15.0, 30.0)
N_MODES = 7

#: The paper's periods (h), section III.C; None where the paper prints no number
#: for that latitude ("not sensitive to the deployed latitude").
PAPER_PERIODS = {
    1: {0.0: 124.0, 15.0: None, 30.0: 139.5},
    2: {0.0: 23.5, 15.0: None, 30.0: None},
    3: {0.0: 8.1, 15.0: None, 30.0: 8.15},
    4: {0.0: 7.67, 15.0: 7.7, 30.0: 7.8},
    5: {0.0: 6.44, 15.0: 6.5, 30.0: 6.7},
    6: {0.0: 4.16, 15.0: None, 30.0: None},
    7: {0.0: 4.1, 15.0: None, 30.0: None},
}

#: The paper's description of each mode, and the name it has here (in-plane =
#: the anchor meridian plane x-z, out-of-plane = y, east-west).
PAPER_KINDS = {
    1: "pendular, counterweight in the equatorial XY plane",
    2: "pendular, perpendicular to the equatorial plane",
    3: "2nd cantilever bending, equatorial plane",
    4: "2nd cantilever bending, perpendicular plane",
    5: "longitudinal (coupled with Z off the equator)",
    6: "3rd cantilever bending (one of two planes)",
    7: "3rd cantilever bending (the other plane)",
}

CONVERGENCE_SEGMENTS = (125, 250, 500, 1000, 2000)


def _fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def compute_cases(params, latitudes=LATITUDES, n_modes=N_MODES):
    """[(latitude_deg, Equilibrium, ModalResult)] for each latitude."""
    from ..equilibrium.uniform import solve_equilibrium
    from ..modal.analysis import modal_analysis

    cases = []
    for lat in latitudes:
        eq = solve_equilibrium(params, float(lat))
        cases.append((float(lat), eq, modal_analysis(params, eq, n_modes)))
    return cases


def comparison_markdown(cases, n_segments: int) -> str:
    lats = [c[0] for c in cases]
    head = "| mode | paper's description | our kind |"
    head += "".join(f" ours {lat:g} deg | paper {lat:g} deg |" for lat in lats)
    head += " ours / paper (0 deg) |"
    sep = "|---|---|---|" + "---:|---:|" * len(lats) + "---:|"
    lines = [
        f"Periods (h) of modes 1-{N_MODES}, paper defaults (MODEL.md 8), undamped, n = {n_segments}.",
        "In-plane = the anchor meridian plane x-z; out-of-plane = y (east-west).",
        "",
        head,
        sep,
    ]
    for k in range(1, N_MODES + 1):
        kinds = sorted({c[2].kinds[k - 1] for c in cases})
        row = f"| {k} | {PAPER_KINDS[k]} | {' / '.join(kinds)} |"
        for lat, _, res in cases:
            row += f" {res.periods_h[k - 1]:.3f} | {_fmt(PAPER_PERIODS[k].get(lat), 'g')} |"
        p0 = PAPER_PERIODS[k].get(0.0)
        row += f" {cases[0][2].periods_h[k - 1] / p0:.3f} |" if p0 and cases[0][0] == 0.0 else " - |"
        lines.append(row)
    lines += [
        "",
        "| latitude (deg) | mass ratio m_c/m_tether | max real part (1/s) | max real/imag | stable |",
    ]
    lines.append("|---:|---:|---:|---:|---|")
    for lat, eq, res in cases:
        ratio = np.max(res.real_parts / res.eigenvalues.imag)
        lines.append(
            f"| {lat:g} | {float(eq.mass_ratio):.4f} | {res.max_real_part:.2e} | {ratio:.1e} | {res.stable} |"
        )
    return "\n".join(lines)


def convergence_study(params_factory, latitudes=(0.0, 30.0), segments=CONVERGENCE_SEGMENTS, n_modes=N_MODES):
    """{latitude: (segments, periods (len(segments), n_modes))}."""
    from ..equilibrium.uniform import solve_equilibrium
    from ..modal.analysis import modal_analysis

    out = {}
    for lat in latitudes:
        rows = []
        for n in segments:
            p = params_factory(n)
            rows.append(modal_analysis(p, solve_equilibrium(p, lat), n_modes).periods_h)
        out[lat] = (np.asarray(segments), np.asarray(rows))
    return out


def observed_order(periods: np.ndarray) -> np.ndarray:
    """log2(|P_n - P_2n| / |P_2n - P_4n|) for each consecutive triple (rows) and mode."""
    d = np.abs(np.diff(periods, axis=0))
    return np.log2(d[:-1] / d[1:])


def convergence_markdown(study) -> str:
    lines = []
    for lat, (segs, per) in study.items():
        order = observed_order(per)
        lines += [
            f"Latitude {lat:g} deg: periods (h) against n; last columns: observed order from n, 2n, 4n.",
            "",
        ]
        hdr = "| mode |" + "".join(f" n = {n} |" for n in segs)
        hdr += "".join(f" order {segs[i]}-{segs[i + 2]} |" for i in range(len(segs) - 2))
        lines += [hdr, "|---|" + "---:|" * (len(segs) + len(segs) - 2)]
        for k in range(per.shape[1]):
            row = f"| {k + 1} |" + "".join(f" {per[i, k]:.5f} |" for i in range(len(segs)))
            row += "".join(f" {order[i, k]:.2f} |" for i in range(len(segs) - 2))
            lines.append(row)
        lines.append("")
    return "\n".join(lines)


SENSITIVITY_FIELDS = ("design_stress", "youngs_modulus", "density", "anchor_area", "length")


def sensitivity(params, latitude_deg=0.0, n_modes=N_MODES) -> np.ndarray:
    """Elasticities d ln P_k / d ln theta (n_modes, 5 fields) by the differentiable periods."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from ..modal.periods import mode_periods

    base = np.array([float(getattr(params, f)) for f in SENSITIVITY_FIELDS])

    def log_periods(log_scale):
        theta = jnp.asarray(base) * jnp.exp(log_scale)
        p = eqx.tree_at(lambda q: [getattr(q, f) for f in SENSITIVITY_FIELDS], params, list(theta))
        return jnp.log(mode_periods(p, latitude_deg, n_modes))

    return np.asarray(jax.jacfwd(log_periods)(jnp.zeros(len(SENSITIVITY_FIELDS))))


def sensitivity_markdown(elast: np.ndarray, n_segments: int, latitude_deg: float) -> str:
    lines = [
        f"Elasticities d ln P / d ln theta at {latitude_deg:g} deg, n = {n_segments} "
        "(forward-mode derivatives of `mode_periods` through the equilibrium):",
        "",
        "| mode |" + "".join(f" {f} |" for f in SENSITIVITY_FIELDS),
        "|---|" + "---:|" * len(SENSITIVITY_FIELDS),
    ]
    for k, row in enumerate(elast):
        lines.append(f"| {k + 1} |" + "".join(f" {v:+.3f} |" for v in row))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tether_jax.studies.modal_report", description=__doc__.split("\n")[0])
    ap.add_argument("outdir", type=pathlib.Path)
    ap.add_argument("--segments", type=int, default=1000, help="number of segments n (default 1000)")
    ap.add_argument("--convergence", action="store_true", help="also periods vs n = 125 ... 2000")
    ap.add_argument("--sensitivity", action="store_true", help="also d ln P / d ln theta (n = 250)")
    ap.add_argument("--geometry", action="store_true", help="also x-z / x-y views of each displaced mode")
    args = ap.parse_args(argv)

    from ..physics.params import TetherParams
    from .modal_plots import plot_convergence, plot_mode, plot_mode_geometry, plot_periods_vs_paper

    args.outdir.mkdir(parents=True, exist_ok=True)
    params = TetherParams(n_segments=args.segments)
    t0 = time.perf_counter()
    cases = compute_cases(params)
    elapsed = time.perf_counter() - t0
    parts = [
        "# Modal analysis: ours beside Wang et al. (2018), Figs. 8-14",
        "",
        comparison_markdown(cases, args.segments),
        "",
        f"Three equilibria and modal analyses took {elapsed:.1f} s (compilation included).",
    ]
    print(plot_periods_vs_paper(cases, PAPER_PERIODS, args.outdir / "periods_vs_paper.png"))
    for k in range(1, N_MODES + 1):
        paper = {lat: PAPER_PERIODS[k].get(lat) for lat in LATITUDES}
        print(plot_mode(cases, k, args.outdir / f"mode_{k}.png", paper))
        if args.geometry:
            print(plot_mode_geometry(cases, k, args.outdir / f"mode_{k}_geometry.png"))
    if args.convergence:
        study = convergence_study(lambda n: TetherParams(n_segments=n))
        parts += ["", "## Convergence in n", "", convergence_markdown(study)]
        for lat, (segs, per) in study.items():
            print(plot_convergence(segs, per, args.outdir / f"convergence_{lat:g}deg.png"))
    if args.sensitivity:
        n_sens = 250
        elast = sensitivity(TetherParams(n_segments=n_sens), 0.0)
        parts += ["", "## Sensitivities", "", sensitivity_markdown(elast, n_sens, 0.0)]
    (args.outdir / "modal_table.md").write_text("\n".join(parts) + "\n")
    print(args.outdir / "modal_table.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
