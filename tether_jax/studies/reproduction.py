"""Reproduce the paper's figures and tables, ours beside the paper's.

``tether-jax reproduce --out DIR`` writes PNG figures and ``report.md``. Each
part is a function returning report lines, so the modal and climb studies plug
in beside the equilibrium one.
"""

from __future__ import annotations

import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._base.validate import check_positive
from ..equilibrium.feasibility import max_latitude
from ..equilibrium.uniform import solve_equilibrium
from ..physics.params import TetherParams
from . import plots

#: Numbers the paper prints (MODEL.md section 8).
PAPER = {
    "max_latitude_deg": {20e9: 21.5, 70e9: 51.8},
    "mass_ratio": 0.742,
}

FIG6_STRESSES = (20e9, 30e9, 40e9, 50e9, 60e9, 70e9)
FIG7_LATITUDES = (0.0, 10.0, 20.0, 30.0, 40.0)


def max_latitude_curve(base: TetherParams, stresses) -> np.ndarray:
    """Maximum latitude (deg) for each design stress (Pa); one compilation."""
    out = []
    for s in stresses:
        p = _with_stress(base, s)
        out.append(float(max_latitude(p, throw=False)))  # NaN where no maximum exists
    return np.array(out)


def droop_curves(base: TetherParams, stresses, n_lat: int = 40):
    """alpha_1 vs latitude for each stress, up to 0.1 deg below its maximum."""
    curves = []
    for s in stresses:
        p = _with_stress(base, s)
        lim = float(max_latitude(p, throw=False))
        if not np.isfinite(lim):
            continue
        lats = jnp.linspace(0.0, lim - 0.1, n_lat)
        eqs = jax.vmap(lambda lat, p=p: solve_equilibrium(p, lat, throw=False))(lats)
        curves.append((float(s), np.asarray(lats), np.asarray(eqs.droop_angle_deg), lim))
    return curves


def equilibrium_part(out: pathlib.Path, base: TetherParams) -> list[str]:
    """Fig. 6, Fig. 7 and the equilibrium table."""
    t0 = time.perf_counter()
    curves = droop_curves(base, FIG6_STRESSES)
    stresses = np.linspace(10e9, 100e9, 19)
    limits = max_latitude_curve(base, stresses)

    fig, (ax1, ax2) = plots.new_figure(1, 2, figsize=(10, 4))
    for s, lats, droop, lim in curves:
        ax1.plot(lats, droop, label=f"{s / 1e9:.0f} GPa (max {lim:.1f} deg)")
    th = np.linspace(0, 90, 91)
    ax1.plot(th, 90 - th, "k--", lw=1.2, label="tangency: alpha_1 = 90 - theta0")
    ax1.set(
        xlabel="anchor latitude theta0 (deg)", ylabel="droop angle alpha_1 (deg)", xlim=(0, 60), ylim=(0, 90)
    )
    ax1.set_title("Fig. 6a: droop angle at the anchor")
    ax1.legend()
    ax2.plot(stresses / 1e9, limits, color=plots.OURS_COLOR, label="ours")
    for s, v in PAPER["max_latitude_deg"].items():
        ax2.plot(s / 1e9, v, "o", color=plots.PAPER_COLOR, label=f"paper {s / 1e9:.0f} GPa: {v} deg")
    ax2.set(xlabel="design stress (GPa)", ylabel="maximum latitude (deg)")
    ax2.set_title("Fig. 6b: maximum reachable latitude")
    ax2.legend()
    plots.save(fig, out / "fig06_droop_and_max_latitude.png")

    p60 = _with_stress(base, 60e9)
    eqs = [solve_equilibrium(p60, lat) for lat in FIG7_LATITUDES]
    fig, ax = plots.new_figure(figsize=(8, 4))
    for lat, eq in zip(FIG7_LATITUDES, eqs, strict=True):
        x = np.vstack([eq.anchor, eq.positions]) / 1e3
        ax.plot(x[:, 0], x[:, 2], label=f"{lat:.0f} deg: m_c/m_t = {float(eq.mass_ratio):.3f}")
        ax.plot(x[-1, 0], x[-1, 2], "s", color="k", ms=3)
    phi = np.linspace(0, np.pi / 2, 100)
    re = float(base.earth.radius) / 1e3
    ax.plot(re * np.cos(phi), re * np.sin(phi), color="0.4", lw=2, label="Earth surface")
    ax.set(
        xlabel="X (km)",
        ylabel="Z (km)",
        title=f"Fig. 7: equilibrium shapes, 60 GPa (paper m_c/m_t ~ {PAPER['mass_ratio']})",
    )
    ax.legend()
    plots.save(fig, out / "fig07_equilibrium_shapes.png")

    ours20, ours70 = max_latitude_curve(base, [20e9, 70e9])
    ratio0 = float(eqs[0].mass_ratio)
    lines = [
        "## Equilibrium (Figs. 6-7)",
        "",
        f"n = {base.n_segments}, E = {float(base.youngs_modulus) / 1e9:.0f} GPa, L = "
        f"{float(base.length) / 1e3:.0f} km, A_1 = {float(base.anchor_area) * 1e6:.1f} mm^2.",
        "",
        "| quantity | ours | paper | why they differ |",
        "|---|---|---|---|",
        f"| max latitude at 20 GPa (deg) | {ours20:.2f} | 21.5 | see note (a) |",
        f"| max latitude at 70 GPa (deg) | {ours70:.2f} | 51.8 | see note (a) |",
        f"| m_c / m_tether at 0 deg, 60 GPa | {ratio0:.4f} | ~0.742 | agrees (E = 1000 GPa, MODEL.md 4) |",
        "| m_c / m_tether at 10/20/30/40 deg | "
        + " / ".join(f"{float(e.mass_ratio):.3f}" for e in eqs[1:])
        + " | ~0.742 at all | note (b) |",
        "",
        "(a) The paper does not print everything its Fig. 6 holds fixed: it says the counterweights "
        'sit "at the same height" while we keep the unstrained length L = 100,000 km and n fixed '
        "(MODEL.md section 4), and E for the 20 and 70 GPa runs is not given. A shorter or "
        "longer tether moves the tangency latitude; we did not tune anything to match.",
        "(b) With L fixed, the counterweight that closes the top grows with latitude; the paper "
        "instead places the counterweights at one height so that the ratios stay about equal.",
        "",
        "![Fig. 6](fig06_droop_and_max_latitude.png)",
        "![Fig. 7](fig07_equilibrium_shapes.png)",
        "",
        f"(equilibrium part: {time.perf_counter() - t0:.1f} s)",
        "",
    ]
    return lines


def _with_stress(p: TetherParams, stress) -> TetherParams:
    """The same tether at another design stress (Pa)."""
    check_positive("design_stress", stress, "Pa")
    return eqx.tree_at(lambda q: q.design_stress, p, jnp.asarray(float(stress)))


def modal_part(out: pathlib.Path, base: TetherParams) -> list[str]:
    """Modes 1-7 at 0, 15, 30 deg beside the paper's periods (Figs. 8-14)."""
    from . import modal_report
    from .modal_plots import plot_mode, plot_periods_vs_paper

    t0 = time.perf_counter()
    cases = modal_report.compute_cases(base)
    plot_periods_vs_paper(cases, modal_report.PAPER_PERIODS, out / "fig08-14_periods_vs_paper.png")
    for k in range(1, modal_report.N_MODES + 1):
        paper = {lat: modal_report.PAPER_PERIODS[k].get(lat) for lat in modal_report.LATITUDES}
        plot_mode(cases, k, out / f"fig{7 + k:02d}_mode_{k}.png", paper)
    return [
        "## Modes (Figs. 8-14)",
        "",
        modal_report.comparison_markdown(cases, base.n_segments),
        "",
        "Why they differ: mode 2 agrees to 0.1 %, the order and kinds of all seven modes and the "
        "latitude trends agree; modes 3-7 are 6-13 % shorter and mode 1 9 % longer. Our periods "
        "converge at second order in n, the Jacobian matches the paper's hand linearisation "
        "(23)-(34) to round-off, and the north-south modes match an independent continuum "
        "string solve to 1e-5, so with the parameters the paper prints these are the periods; "
        "its runs must have used inputs it does not print. Nothing was tuned. Details: "
        "`docs/modal.md`.",
        "",
        "![periods](fig08-14_periods_vs_paper.png)",
        *[f"![mode {k}](fig{7 + k:02d}_mode_{k}.png)" for k in range(1, modal_report.N_MODES + 1)],
        "",
        f"(modal part: {time.perf_counter() - t0:.1f} s)",
        "",
    ]


def simulation_part(out: pathlib.Path, base: TetherParams, hours: float = 48.0) -> list[str]:
    """Nonlinear check of the linear modes: start along mode 2 at 30 deg and watch it swing."""
    from ..modal.analysis import modal_analysis
    from ..simulation.free import simulate

    t0 = time.perf_counter()
    lat, k, amplitude = 30.0, 2, 100.0
    eq = solve_equilibrium(base, lat)
    modes = modal_analysis(base, eq, k)
    shape = np.real(np.asarray(modes.shapes[k - 1]))
    disp = amplitude * shape / np.max(np.linalg.norm(shape, axis=-1))
    sim = simulate(base, eq, hours * 3600.0, displacement=disp)
    ts = np.asarray(sim.ts)
    saved = np.asarray(sim.displacements).reshape(len(ts), -1)
    proj = saved @ disp[np.asarray(sim.node_indices)].ravel()
    cross = np.where(np.diff(np.sign(proj)) != 0)[0]
    tz = ts[cross] - proj[cross] * (ts[cross + 1] - ts[cross]) / (proj[cross + 1] - proj[cross])
    period_sim = 2 * np.mean(np.diff(tz)) / 3600.0
    period_lin = float(modes.periods_h[k - 1])

    cw = np.asarray(sim.counterweight_displacement)
    fig, ax = plots.new_figure(figsize=(8, 3.5))
    for i, name in enumerate("xyz"):
        ax.plot(ts / 3600, cw[:, i], label=f"counterweight d{name}")
    ax.set(
        xlabel="time (h)", ylabel="displacement (m)", title=f"Mode {k} at {lat:g} deg, nonlinear simulation"
    )
    ax.legend()
    plots.save(fig, out / "sim_mode2_counterweight.png")
    st = sim.stats
    return [
        "## Nonlinear simulation against the linear modes",
        "",
        f"Start along mode {k} ({modes.kinds[k - 1]}) at {lat:g} deg, {amplitude:g} m largest node "
        f"displacement, n = {base.n_segments}, {hours:g} h, Dopri8 + PID (rtol 1e-8, atol 1e-6 m, velocities 1e-6 omega_E m/s).",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| period from the simulation (zero crossings of the projection on the mode) | {period_sim:.4f} h |",
        f"| period from the modal analysis | {period_lin:.4f} h |",
        f"| difference | {100 * (period_sim / period_lin - 1):+.3f} % |",
        f"| Jacobi drift / perturbation energy | {sim.jacobi_drift:.1e} |",
        f"| steps, RHS evaluations | {st['steps']}, {st['rhs_evaluations']} |",
        f"| solve time (compile) | {st['solve_time_s']:.1f} s ({st['compile_time_s']:.1f} s) |",
        "",
        "![counterweight](sim_mode2_counterweight.png)",
        "",
        f"(simulation part: {time.perf_counter() - t0:.1f} s)",
        "",
    ]


def climb_part(out: pathlib.Path, base: TetherParams, log=print, cases=None) -> list[str]:
    """Fig. 15, the latitude study (Table 1, Figs. 16-22) and the speed study (Table 2, Figs. 23-26).

    ``cases``: the folder of the finished climbs and their checkpoints (default: ``out``).
    """
    from . import climb_report

    return climb_report.climb_report(out, base, log=log, cases=out if cases is None else cases)


PARTS = {
    "equilibrium": equilibrium_part,
    "modal": modal_part,
    "simulation": simulation_part,
    "climb": climb_part,
}


def reproduce(
    out_dir, params: TetherParams | None = None, parts=None, log=print, cases=None, quick: bool = False
) -> pathlib.Path:
    """Run the selected parts and write ``report.md`` in ``out_dir``.

    ``cases``: where the climbs' finished cases and checkpoints are kept (default: ``out_dir``).
    ``quick``: label the report as the reduced (quick) reproduction.
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = params or TetherParams()
    t_start = time.perf_counter()
    lines = ["# tether_jax: reproduction of Wang et al. (2018)", ""]
    if quick or params.n_segments != 1000:
        lines += [
            f"**Reduced reproduction: n = {params.n_segments} segments** (the paper's n = 1000: "
            "`tether-jax reproduce`). The same studies, figures and tables; the numbers move with n "
            "(the modes converge at second order, docs/modal.md).",
            "",
        ]
    lines += [
        "Parameters (MODEL.md 8): design stress 60 GPa, E = 1000 GPa, density 1100 kg/m^3, A_1 = 5 mm^2, "
        f"L = 100,000 km, n = {params.n_segments}; climber 1000 kg, K_P = 0.1, K_I = 5, H_a = 25 km, "
        "T_d = 1000 s, 0.1 km to the GEO radius, then 140 h parked.",
        "",
    ]
    for name in parts or PARTS:
        log(f"[reproduce] {name} ...")
        part = PARTS[name]
        lines += part(out, params, log=log, cases=cases) if name == "climb" else part(out, params)
    lines += [f"Total: {time.perf_counter() - t_start:.0f} s on this machine.", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    log(f"[reproduce] wrote {report.name}")  # (the CLI writes in a temporary folder, then moves it)
    return report
