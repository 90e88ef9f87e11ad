"""The figure of ``tether-jax suppress``: the counterweight's swing after arrival, before and after (matplotlib)."""

from __future__ import annotations

import numpy as np

from . import plots

__all__ = ["plot_suppression", "plot_trade"]

HOUR = 3600.0


def _parked(c):
    """(hours after arrival, lateral km, vertical km) of a :class:`tether_jax.Climb`'s parked window."""
    t_arr = float(np.max(np.asarray(c.arrival_times)))
    ts = np.asarray(c.ts)
    parked = ts >= t_arr
    return (
        (ts[parked] - t_arr) / HOUR,
        np.asarray(c.counterweight_lateral)[parked] / 1e3,
        np.asarray(c.counterweight_vertical)[parked] / 1e3,
    )


def plot_suppression(record: dict, before, after, path) -> str:
    """Lateral and vertical counterweight displacement over the parked window: no suppression and the design."""
    fig, axes = plots.new_figure(1, 2, figsize=(9.5, 3.4))
    for c, color, name in ((before, plots.PAPER_COLOR, "no suppression"), (after, plots.OURS_COLOR, "design")):
        t, lat, vert = _parked(c)
        axes[0].plot(t, lat, color=color, label=name)
        axes[1].plot(t, vert, color=color, label=name)
    for ax, what, key in ((axes[0], "lateral (out of plane)", "lateral"), (axes[1], "vertical (in plane)", "vertical")):
        ax.set(
            xlabel="hours after arrival",
            ylabel="counterweight displacement (km)",
            title=f"{what}: {record[f'residual_{key}_initial_km']:.3g} -> {record[f'residual_{key}_final_km']:.3g} km",
        )
        ax.legend()
    fig.suptitle(
        f"suppress {record['means']}: {record['latitude_deg']:g} deg, {record['speed_m_s']:g} m/s, "
        f"n = {record['n_segments']} (re-simulated by tj.climb, ros2w, at n = "
        f"{record.get('resimulated_segments', record['n_segments'])})"
    )
    return plots.save(fig, path)


def plot_trade(report: dict, path) -> str:
    """A trade curve of ``tether-jax suppress --trade``: the re-simulated residuals against the bound."""
    name, rows = report["trade"], report["points"]
    v = np.array([r[name] for r in rows], float)
    order = np.argsort(v)
    fig, axes = plots.new_figure(1, 2, figsize=(9.5, 3.4))
    for ax, key, what in ((axes[0], "lateral", "lateral (out of plane)"), (axes[1], "vertical", "vertical (in plane)")):
        final = np.array([r[f"residual_{key}_final_km"] for r in rows], float)
        ax.plot(v[order], final[order], "o-", color=plots.OURS_COLOR, label="design")
        if rows:
            ax.axhline(rows[0][f"residual_{key}_initial_km"], color=plots.PAPER_COLOR, ls="--", label="no suppression")
        ax.set(xlabel=f"--{name}", ylabel="residual amplitude (km)", title=what)
        if v.size and np.all(v > 0) and v.max() / v.min() >= 10:
            ax.set_xscale("log")
        ax.legend()
    r = rows[0] if rows else {"means": "?", "n_segments": "?", "resimulated_segments": "?"}
    fig.suptitle(
        f"suppress {r['means']}: the residual against --{name} (n = {r['n_segments']}, "
        f"re-simulated at n = {r['resimulated_segments']})"
    )
    return plots.save(fig, path)
