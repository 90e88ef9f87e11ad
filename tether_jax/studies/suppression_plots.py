"""The figure of ``tether-jax suppress``: the counterweight's swing after arrival, before and after (matplotlib)."""

from __future__ import annotations

import numpy as np

from . import plots

__all__ = ["plot_suppression"]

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
