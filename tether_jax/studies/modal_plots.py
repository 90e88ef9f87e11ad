"""Mode-shape figures in the manner of the paper's Figs. 8-14."""

from __future__ import annotations

import numpy as np

from ..modal.analysis import tangents_and_normals
from .plots import OURS_COLOR, PAPER_COLOR, new_figure, save

__all__ = [
    "arc_length_km",
    "mode_components",
    "plot_mode",
    "plot_mode_geometry",
    "plot_convergence",
    "plot_periods_vs_paper",
]


def arc_length_km(equilibrium) -> np.ndarray:
    """Distance of each node from the anchor along the stretched tether (10^3 km)."""
    pts = np.vstack([np.asarray(equilibrium.anchor), np.asarray(equilibrium.positions)])
    return np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) / 1e6


def mode_components(equilibrium, shape_complex: np.ndarray) -> dict[str, np.ndarray]:
    """Complex tangent, in-plane (x-z) normal and y displacement of each node."""
    tangent, normal = tangents_and_normals(equilibrium.anchor, equilibrium.positions)
    return {
        "along tether": np.einsum("ik,ik->i", shape_complex, tangent),
        "in-plane normal": np.einsum("ik,ik->i", shape_complex, normal),
        "out-of-plane (y)": shape_complex[:, 1],
    }


_COMPONENT_STYLE = {
    "along tether": dict(color="0.4", ls=":"),
    "in-plane normal": dict(color=OURS_COLOR, ls="-"),
    "out-of-plane (y)": dict(color=PAPER_COLOR, ls="--"),
}


def plot_mode(cases, mode: int, path, paper_periods: dict | None = None) -> str:
    """One mode at several latitudes: displacements along the tether and the counterweight's path.

    Args:
        cases: list of (latitude_deg, equilibrium, ModalResult).
        mode: 1-based mode number.
        path: PNG file to write.
        paper_periods: optional {latitude_deg: period_h} for the titles.
    """
    fig, axes = new_figure(2, len(cases), figsize=(3.4 * len(cases), 5.6), squeeze=False)
    phase = np.linspace(0, 2 * np.pi, 181)
    for col, (lat, eq, res) in enumerate(cases):
        k = mode - 1
        comps = mode_components(eq, res.shapes_complex[k])
        s = arc_length_km(eq)
        ax = axes[0, col]
        for name, u in comps.items():
            ax.plot(s, u.real, label=name, **_COMPONENT_STYLE[name])
            # A quarter period later (Coriolis makes the motion elliptic off the equator).
            ax.plot(s, -u.imag, lw=0.7, alpha=0.6, **_COMPONENT_STYLE[name])
        paper = (paper_periods or {}).get(lat)
        title = f"{lat:g} deg: {res.periods_h[k]:.3f} h"
        if paper is not None:
            title += f" (paper {paper:g} h)"
        ax.set_title(f"{title}\n{res.kinds[k]}")
        ax.set_xlabel("distance along tether (10$^3$ km)")
        if col == 0:
            ax.set_ylabel("displacement (max |node| = 1)\nthin: a quarter period later")
            ax.legend(loc="best")
        # Counterweight motion over one period in its local (normal, y) frame.
        ax = axes[1, col]
        cw = {name: u[-1] for name, u in comps.items()}
        orbit = {name: (c * np.exp(1j * phase)).real for name, c in cw.items()}
        ax.plot(orbit["out-of-plane (y)"], orbit["in-plane normal"], color=OURS_COLOR)
        ax.plot(orbit["out-of-plane (y)"][:1], orbit["in-plane normal"][:1], "o", color=OURS_COLOR)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("counterweight y (east)")
        ax.set_ylabel("counterweight in-plane normal")
        ax.set_title(f"counterweight path, |along tether| = {abs(cw['along tether']):.2f}")
    fig.suptitle(f"Mode {mode}")
    return save(fig, path)


def plot_mode_geometry(cases, mode: int, path, exaggeration: float = 0.08) -> str:
    """Equilibrium and displaced tether in the x-z (meridian) and x-y (equatorial) views."""
    fig, axes = new_figure(1, 2, figsize=(9.0, 3.8))
    for lat, eq, res in cases:
        pos = np.vstack([np.asarray(eq.anchor), np.asarray(eq.positions)]) / 1e6
        length = np.linalg.norm(pos[-1] - pos[0])
        disp = np.vstack([np.zeros(3), res.shapes[mode - 1]]) * exaggeration * length
        (line,) = axes[0].plot(pos[:, 0], pos[:, 2], lw=0.8, alpha=0.5)
        axes[0].plot(
            pos[:, 0] + disp[:, 0], pos[:, 2] + disp[:, 2], color=line.get_color(), label=f"{lat:g} deg"
        )
        axes[1].plot(pos[:, 0], pos[:, 1], lw=0.8, alpha=0.5, color=line.get_color())
        axes[1].plot(pos[:, 0] + disp[:, 0], pos[:, 1] + disp[:, 1], color=line.get_color())
    axes[0].set(xlabel="x (10$^3$ km)", ylabel="z (10$^3$ km)", title="meridian plane x-z (in-plane)")
    axes[1].set(xlabel="x (10$^3$ km)", ylabel="y (10$^3$ km)", title="x-y (out-of-plane y)")
    axes[0].legend()
    fig.suptitle(f"Mode {mode}: equilibrium (faint) and displaced shape (exaggerated)")
    return save(fig, path)


def plot_convergence(segments, periods, path) -> str:
    """|P(n) - P(finest)| / P(finest) against n for each mode (log-log)."""
    segments = np.asarray(segments)
    periods = np.asarray(periods)  # (len(segments), modes)
    fig, ax = new_figure(figsize=(5.0, 3.8))
    ref = periods[-1]
    for k in range(periods.shape[1]):
        ax.loglog(segments[:-1], np.abs(periods[:-1, k] - ref[k]) / ref[k], "o-", label=f"mode {k + 1}")
    n = segments[:-1].astype(float)
    ax.loglog(
        n, 0.5 * (n / n[0]) ** -2 * np.max(np.abs(periods[0] - ref) / ref), "k--", lw=0.8, label="n$^{-2}$"
    )
    ax.set(xlabel="segments n", ylabel="relative period change vs finest n", title="Convergence of periods")
    ax.legend(ncol=2)
    return save(fig, path)


def plot_periods_vs_paper(cases, paper_periods: dict, path) -> str:
    """Our periods of modes 1-7 against latitude, with the paper's printed values.

    Args:
        cases: list of (latitude_deg, equilibrium, ModalResult).
        paper_periods: {mode: {latitude_deg: period_h or None}}.
    """
    fig, axes = new_figure(1, 2, figsize=(9.0, 3.6))
    lats = np.array([c[0] for c in cases])
    for ax, modes in zip(axes, ((1, 2), (3, 4, 5, 6, 7)), strict=True):
        for k in modes:
            ours = np.array([c[2].periods_h[k - 1] for c in cases])
            (line,) = ax.plot(lats, ours, "o-", label=f"mode {k}")
            pts = [(lat, p) for lat, p in paper_periods[k].items() if p is not None]
            if pts:
                px, py = zip(*pts, strict=True)
                ax.plot(px, py, "x", ms=8, color=line.get_color())
        ax.set(xlabel="anchor latitude (deg)", ylabel="period (h)")
        ax.legend(ncol=2)
    axes[0].set_title("pendular modes: ours (o) and the paper (x)")
    axes[1].set_title("bending and longitudinal modes: ours (o), paper (x)")
    return save(fig, path)
