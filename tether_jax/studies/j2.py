"""What Earth's oblateness (J2) does to the equilibrium and the modes: ``tether-jax study j2``.

Beside each number without J2 (the paper's point-mass model) stands the same
number with J2 = 1.08263e-3 (MODEL.md 9), their difference, and the linear
prediction J2 * dX/dJ2 at J2 = 0 from the library's derivatives (implicit
differentiation of the equilibrium root finds, eigenvalue perturbation for
the periods). Writes, in the output folder: ``report.md`` (the tables),
``j2_results.json`` (every number), ``fig_j2_droop_and_max_latitude.png`` (a
Fig. 6 with both models and their differences).

Units: SI inside; deg, h, kg, km in the tables.
"""

from __future__ import annotations

import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._base.outputs import strict_json
from ..equilibrium.feasibility import max_latitude
from ..equilibrium.uniform import solve_equilibrium
from ..modal.analysis import modal_analysis
from ..modal.periods import mode_periods
from ..physics.constants import J2_EARTH, Earth
from ..physics.params import TetherParams
from . import plots

__all__ = ["LATITUDES", "STRESSES", "j2_study"]

LATITUDES = (0.0, 15.0, 30.0)
#: The design stresses of Fig. 6 (Pa).
STRESSES = (20e9, 30e9, 40e9, 50e9, 60e9, 70e9)
N_MODES = 7


def _models(base: TetherParams, j2: float) -> tuple[TetherParams, TetherParams, TetherParams]:
    """(point mass, J2 = j2, J2 code path at 0 for derivatives), otherwise ``base``."""
    at = lambda earth: eqx.tree_at(lambda p: p.earth, base, earth)
    e = base.earth
    mk = lambda j: Earth(mu=e.mu, omega=e.omega, radius=e.radius, j2=j)
    return at(mk(None)), at(mk(j2)), at(mk(0.0))


def _with_j2(params: TetherParams, j2) -> TetherParams:
    return eqx.tree_at(lambda p: p.earth.j2, params, j2)


def _with_stress(params: TetherParams, stress) -> TetherParams:
    return eqx.tree_at(lambda p: p.design_stress, params, jnp.asarray(float(stress)))


def equilibrium_rows(base: TetherParams, j2: float = J2_EARTH, latitudes=LATITUDES) -> list[dict]:
    """Droop, counterweight, tether mass and top of the tether, without and with J2, and d/dJ2 at 0."""
    plain, oblate, zero = _models(base, j2)
    quantities = {
        "droop_angle_deg": lambda eq: eq.droop_angle_deg,
        "counterweight_mass_kg": lambda eq: eq.counterweight_mass,
        "tether_mass_kg": lambda eq: eq.tether_mass,
        "mass_ratio": lambda eq: eq.mass_ratio,
        "top_radius_km": lambda eq: jnp.linalg.norm(eq.positions[-1]) / 1e3,
    }
    rows = []
    for lat in latitudes:
        eq0, eq1 = solve_equilibrium(plain, lat), solve_equilibrium(oblate, lat)

        def all_of(j, lat=lat):
            eq = solve_equilibrium(_with_j2(zero, j), lat)
            return {k: f(eq) for k, f in quantities.items()}

        _, tangent = jax.jvp(all_of, (jnp.asarray(0.0),), (jnp.asarray(1.0),))
        for name, f in quantities.items():
            rows.append(
                dict(
                    latitude_deg=lat,
                    quantity=name,
                    without=float(f(eq0)),
                    with_j2=float(f(eq1)),
                    derivative=float(tangent[name]),
                )
            )
    return rows


def max_latitude_rows(base: TetherParams, j2: float = J2_EARTH, stresses=STRESSES) -> list[dict]:
    """Maximum latitude without and with J2 across design stress, and d/dJ2 at 0."""
    plain, oblate, zero = _models(base, j2)
    # throw=False: a coarse tether at a low stress may have no maximum latitude (NaN, not an error).
    grad = jax.grad(lambda j, p: max_latitude(_with_j2(p, j), throw=False))
    rows = []
    for s in stresses:
        row = dict(
            design_stress_pa=float(s),
            without=float(max_latitude(_with_stress(plain, s), throw=False)),
            with_j2=float(max_latitude(_with_stress(oblate, s), throw=False)),
            derivative=float(grad(jnp.asarray(0.0), _with_stress(zero, s))),
        )
        reasons = [
            f"{label}: {_max_latitude_failure(p)}"
            for label, p, v in (
                ("point mass", _with_stress(plain, s), row["without"]),
                ("J2", _with_stress(oblate, s), row["with_j2"]),
            )
            if not np.isfinite(v)
        ]
        if reasons or not np.isfinite(row["derivative"]):
            row["reason"] = "; ".join(reasons) or "d/dJ2 at 0 is not finite (no maximum latitude at J2 = 0)"
        rows.append(row)
    return rows


def _max_latitude_failure(params: TetherParams) -> str:
    """Why ``max_latitude(params)`` has no value (its exception's message)."""
    try:
        max_latitude(params)
    except Exception as e:  # noqa: BLE001 - the message is the reason
        return str(e).splitlines()[0]
    return "no maximum latitude (NaN)"


def mode_rows(base: TetherParams, j2: float = J2_EARTH, latitudes=LATITUDES, n_modes=N_MODES) -> list[dict]:
    """Mode periods and kinds without and with J2, and d(period)/dJ2 at 0 (eigenvalue perturbation)."""
    plain, oblate, zero = _models(base, j2)
    rows = []
    for lat in latitudes:
        m0 = modal_analysis(plain, solve_equilibrium(plain, lat), n_modes)
        m1 = modal_analysis(oblate, solve_equilibrium(oblate, lat), n_modes)
        _, dp = jax.jvp(
            lambda j, lat=lat: mode_periods(_with_j2(zero, j), lat, n_modes),
            (jnp.asarray(0.0),),
            (jnp.asarray(1.0),),
        )
        for k in range(n_modes):
            rows.append(
                dict(
                    latitude_deg=lat,
                    mode=k + 1,
                    kind=m0.kinds[k],
                    kind_with_j2=m1.kinds[k],
                    without=float(m0.periods_h[k]),
                    with_j2=float(m1.periods_h[k]),
                    derivative=float(dp[k]),
                )
            )
    return rows


def droop_curves(base: TetherParams, j2: float = J2_EARTH, stresses=STRESSES, n_lat: int = 40):
    """{stress: (latitudes, droop without, droop with J2, max lat without, max lat with)} (deg)."""
    plain, oblate, _ = _models(base, j2)
    out = {}
    for s in stresses:
        p0, p1 = _with_stress(plain, s), _with_stress(oblate, s)
        lim0, lim1 = float(max_latitude(p0, throw=False)), float(max_latitude(p1, throw=False))
        if not (np.isfinite(lim0) and np.isfinite(lim1)):
            continue
        lats = jnp.linspace(0.0, min(lim0, lim1) - 0.1, n_lat)
        d0 = jax.vmap(lambda lat, p=p0: solve_equilibrium(p, lat, throw=False).droop_angle_deg)(lats)
        d1 = jax.vmap(lambda lat, p=p1: solve_equilibrium(p, lat, throw=False).droop_angle_deg)(lats)
        out[float(s)] = (np.asarray(lats), np.asarray(d0), np.asarray(d1), lim0, lim1)
    return out


def plot_fig6(curves, limits, path) -> None:
    """Fig. 6 with both models (solid: point mass, dashed: J2) and the differences J2 - point mass."""
    fig, axes = plots.new_figure(2, 2, figsize=(10, 7))
    (a, b), (c, d) = axes
    colours = plt_colours(len(curves))
    for (s, (lats, d0, d1, _, _)), col in zip(curves.items(), colours, strict=True):
        a.plot(lats, d0, color=col, label=f"{s / 1e9:.0f} GPa")
        a.plot(lats, d1, "--", color=col)
        c.plot(lats, 3600 * (d1 - d0), color=col, label=f"{s / 1e9:.0f} GPa")
    th = np.linspace(0, 90, 91)
    a.plot(th, 90 - th, "k:", lw=1, label="tangency")
    a.set(xlabel="anchor latitude (deg)", ylabel="droop angle alpha_1 (deg)", xlim=(0, 60), ylim=(0, 90))
    a.set_title("droop angle: point mass (solid), J2 (dashed)")
    a.legend()
    c.set(xlabel="anchor latitude (deg)", ylabel="droop with J2 - without (arcsec)")
    c.set_title("what J2 changes in the droop angle")
    c.legend()
    st = np.array([r["design_stress_pa"] for r in limits]) / 1e9
    w0 = np.array([r["without"] for r in limits])
    w1 = np.array([r["with_j2"] for r in limits])
    b.plot(st, w0, "-o", color=plots.OURS_COLOR, label="point mass")
    b.plot(st, w1, "--s", color="tab:orange", label="J2")
    b.set(xlabel="design stress (GPa)", ylabel="maximum latitude (deg)")
    b.set_title("maximum reachable latitude")
    b.legend()
    lin = J2_EARTH * np.array([r["derivative"] for r in limits])
    d.plot(st, 60 * (w1 - w0), "-o", color="tab:orange", label="J2 - point mass")
    d.plot(st, 60 * lin, "k+", ms=9, label="J2 x d/dJ2 at 0 (derivative)")
    d.set(xlabel="design stress (GPa)", ylabel="change of maximum latitude (arcmin)")
    d.set_title("what J2 changes in the maximum latitude")
    d.legend()
    plots.save(fig, path)


def plt_colours(n):
    import matplotlib.pyplot as plt

    return [plt.cm.viridis(x) for x in np.linspace(0.0, 0.9, n)]


def _pct(a, b):
    return 100.0 * (b / a - 1.0) if a != 0 else float("nan")


def report_lines(eq_rows, lim_rows, mode_rows_, n_segments, j2) -> list[str]:
    lines = [
        "# J2: what Earth's oblateness does to the tether",
        "",
        f"Paper defaults (MODEL.md 8), n = {n_segments}, undamped; J2 = {j2:g} with R_E = 6378.137 km "
        "(MODEL.md 9). 'linear' is J2 times the derivative d/dJ2 at J2 = 0 (implicit differentiation "
        "through the equilibrium; eigenvalue perturbation for the periods): it matches the difference "
        "when the effect is linear in J2.",
        "",
        "## Equilibrium at 0, 15, 30 deg (60 GPa)",
        "",
        "| latitude | quantity | point mass | J2 | J2 - point mass | linear |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for r in eq_rows:
        diff = r["with_j2"] - r["without"]
        if max(abs(r["without"]), abs(r["with_j2"])) < 1e-12:  # the equatorial droop: zero by symmetry
            lines.append(f"| {r['latitude_deg']:g} | {r['quantity']} | 0 | 0 | 0 (symmetry) | 0 |")
            continue
        lines.append(
            f"| {r['latitude_deg']:g} | {r['quantity']} | {r['without']:.8g} | {r['with_j2']:.8g} | "
            f"{diff:+.4g} ({_pct(r['without'], r['with_j2']):+.4f} %) | {j2 * r['derivative']:+.4g} |"
        )
    lines += [
        "",
        "## Maximum reachable latitude across design stress",
        "",
        "| design stress (GPa) | point mass (deg) | J2 (deg) | J2 - point mass (arcmin) | linear (arcmin) |",
        "|---:|---:|---:|---:|---:|",
    ]
    for r in lim_rows:
        lines.append(
            f"| {r['design_stress_pa'] / 1e9:.0f} | {r['without']:.4f} | {r['with_j2']:.4f} | "
            f"{60 * (r['with_j2'] - r['without']):+.3f} | {60 * j2 * r['derivative']:+.3f} |"
        )
    reasons = [r for r in lim_rows if "reason" in r]
    if reasons:
        lines += ["", "Rows with nan (null in j2_results.json):", ""]
        lines += [f"- {r['design_stress_pa'] / 1e9:.0f} GPa: {r['reason']}" for r in reasons]
    lines += [
        "",
        "## Mode periods",
        "",
        "| mode | kind | latitude | point mass (h) | J2 (h) | J2 - point mass (s) | linear (s) |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in mode_rows_:
        kind = r["kind"] if r["kind"] == r["kind_with_j2"] else f"{r['kind']} / {r['kind_with_j2']}"
        diff = 3600 * (r["with_j2"] - r["without"])
        lines.append(
            f"| {r['mode']} | {kind} | {r['latitude_deg']:g} | {r['without']:.5f} | {r['with_j2']:.5f} | "
            f"{diff:+.2f} ({_pct(r['without'], r['with_j2']):+.4f} %) | {3600 * j2 * r['derivative']:+.2f} |"
        )
    return lines


def j2_study(
    out_dir,
    params: TetherParams | None = None,
    *,
    j2: float = J2_EARTH,
    latitudes=LATITUDES,
    stresses=STRESSES,
    n_modes: int = N_MODES,
    n_lat: int = 40,
    log=print,
) -> pathlib.Path:
    """Run the J2 study and write its report, numbers and figure in ``out_dir``; returns report.md."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = params or TetherParams()
    t0 = time.perf_counter()
    log("[study j2] equilibrium at 0/15/30 deg ...")
    eq_rows = equilibrium_rows(params, j2, latitudes)
    log("[study j2] maximum latitude across design stress ...")
    lim_rows = max_latitude_rows(params, j2, stresses)
    log("[study j2] droop curves (Fig. 6) ...")
    curves = droop_curves(params, j2, stresses, n_lat)
    plot_fig6(curves, lim_rows, out / "fig_j2_droop_and_max_latitude.png")
    log("[study j2] modes at 0/15/30 deg ...")
    m_rows = mode_rows(params, j2, latitudes, n_modes)
    wall = time.perf_counter() - t0
    lines = report_lines(eq_rows, lim_rows, m_rows, params.n_segments, j2)
    lines += [
        "",
        "![J2: Fig. 6 with both models](fig_j2_droop_and_max_latitude.png)",
        "",
        f"(wall time {wall:.0f} s)",
        "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    results = {
        "n_segments": params.n_segments,
        "j2": j2,
        "equilibrium": eq_rows,
        "max_latitude": lim_rows,
        "modes": m_rows,
        "wall_time_s": wall,
    }
    # Strict JSON: a NaN is null, and its row's "reason" says why.
    (out / "j2_results.json").write_text(strict_json(results, indent=1))
    log(f"[study j2] wrote {report} ({wall:.0f} s)")
    return report
