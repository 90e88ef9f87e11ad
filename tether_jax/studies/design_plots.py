"""Figures of the design studies (from their result dicts; matplotlib, Agg-safe)."""

from __future__ import annotations

import numpy as np

from ..physics.control import ShapedSpeedProfile, SpeedProfile
from . import plots

__all__ = ["plot_climb_design", "plot_period", "plot_taper"]


def plot_taper(result: dict, path) -> str:
    """Areas (start, optimum, uniform stress) and the optimum's stress along the tether."""
    d = result["design"]
    n = result["n_segments"]
    s = np.linspace(0.0, 1.0, n + 1)  # boundary j at (j - 1) / n of the length
    a1 = result["anchor_tension_n"] / result["sigma_max_pa"]
    fig, (ax, bx) = plots.new_figure(2, 1, figsize=(6.4, 5.0), sharex=True)
    ax.plot(
        s, np.asarray(d["start_areas_m2"]) / a1, color="0.6", label="start (uniform stress at a lower stress)"
    )
    ax.plot(
        s,
        np.asarray(d["uniform_areas_m2"]) / a1,
        color=plots.PAPER_COLOR,
        lw=3,
        alpha=0.5,
        label="every spring at sigma_max (uniform stress)",
    )
    ax.plot(s, np.asarray(d["areas_m2"]) / a1, color=plots.OURS_COLOR, ls="--", label="optimum (SLSQP)")
    if result["climber_mass_kg"] > 0:
        h = result["climber_height_m"] / result["length_m"]
        ax.axvline(h, color="k", lw=0.8, ls=":", label=f"parked climber, {result['climber_mass_kg']:g} kg")
    ax.set_ylabel("area / (T_1 / sigma_max)")
    ax.set_ylim(top=ax.get_ylim()[1] * 1.3)  # room for the legend above the curves
    ax.legend(loc="upper right", ncol=2, fontsize=7)
    ax.set_title(
        f"taper design, n = {n}, {result['latitude_deg']:g} deg: tether + counterweight "
        f"{result['objective_initial'] / 1e3:,.0f} t -> {result['objective_final'] / 1e3:,.0f} t"
    )
    bx.plot(s, np.asarray(d["stress_over_sigma_max"]) - 1.0, color=plots.OURS_COLOR)
    bx.set_ylabel("stress / sigma_max - 1 at the optimum")
    bx.set_xlabel("unstrained distance from the anchor / L")
    return plots.save(fig, path)


def plot_period(result: dict, path) -> str:
    """The first modes' periods at the start and at the design, their range over the box, and the forcing lines."""
    from ..design.period import FORCING_PERIODS_H

    modes = result["modes"]
    k = np.arange(1, len(modes) + 1)
    fig, ax = plots.new_figure(figsize=(6.4, 4.2))
    lo = np.array([m["box_min_h"] for m in modes])
    hi = np.array([m["box_max_h"] for m in modes])
    ax.vlines(k, lo, hi, color="0.7", lw=6, label="range over the design box")
    ax.plot(k, result["start"]["periods_h"], "o", color="0.3", label="start")
    ax.plot(k, result["design"]["periods_h"], "x", color=plots.OURS_COLOR, ms=9, mew=2, label="design")
    for name, p in FORCING_PERIODS_H.items():
        ax.axhline(p, color=plots.PAPER_COLOR, lw=0.8, ls="--")
        va = "bottom" if name.startswith("lunar") else "top"
        ax.text(len(modes) + 0.3, p, f"{name} {p:g} h", fontsize=7, va=va, color=plots.PAPER_COLOR)
    ax.axhline(result["target_period_h"], color=plots.OURS_COLOR, lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlim(0.5, len(modes) + 2.6)
    ax.set_xlabel("mode (by period)")
    ax.set_ylabel("period (h)")
    verdict = (
        "reached"
        if result["reachable"]
        else f"unreachable, shortest {result['minimum_period']['period_h']:.4g} h"
    )
    ax.set_title(
        f"period design, n = {result['n_segments']}, {result['latitude_deg']:g} deg: target "
        f"{result['target_period_h']:g} h ({verdict})"
    )
    ax.legend(loc="upper right")
    return plots.save(fig, path)


def plot_climb_design(report: dict, path) -> str:
    """Speed profiles (paper, optimum) and the counterweight's parked oscillation (at the largest n run)."""
    fig, (a, b) = plots.new_figure(1, 2, figsize=(9.5, 3.4))
    k = report["harmonics"]
    shaped = ShapedSpeedProfile(
        SpeedProfile(distance=1.0, cruise_speed=1.0, accel_distance=1e-3, decel_time=1e-3),
        np.asarray(report["sine"]),
        np.asarray(report["cosine"]),
    )
    u = np.linspace(0.0, 1.0, 801)
    a.plot(u, np.ones_like(u), color=plots.PAPER_COLOR, label="paper (half-sine, flat cruise)")
    a.plot(
        u, 1.0 + np.asarray(shaped.modulation(u)), color=plots.OURS_COLOR, label=f"optimum ({2 * k} coefficients)"
    )
    a.set(xlabel="fraction of the cruise", ylabel="V / v_c", title="cruise speed")
    a.legend()
    sim = report.get("resimulated")
    runs = (sim["paper"], sim["optimum"], sim["n_segments"]) if sim else None
    if runs:
        for run, color, name in ((runs[0], plots.PAPER_COLOR, "paper"), (runs[1], plots.OURS_COLOR, "optimum")):
            s = run["series"]
            b.plot(s["t_h"], np.asarray(s["lateral_m"]) / 1e3, color=color, label=f"{name}: lateral")
            b.plot(
                s["t_h"], np.asarray(s["vertical_m"]) / 1e3, color=color, ls="--", label=f"{name}: vertical"
            )
        b.set(
            xlabel="hours after arrival",
            ylabel="counterweight displacement (km)",
            title=f"re-simulated by tj.climb, n = {runs[2]}",
        )
        b.legend(ncol=2)
    fig.suptitle(
        f"climb design at {report['latitude_deg']:g} deg: residual {report['objective_initial'] / 1e3:.3g} -> "
        f"{report['objective_final'] / 1e3:.3g} km (n = {report['n_segments']})"
    )
    return plots.save(fig, path)
