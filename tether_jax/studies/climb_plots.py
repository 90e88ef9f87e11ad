"""Figures of the climb studies (paper Figs. 15-26), in the style of :mod:`tether_jax.studies.plots`.

A 1-10 km deflection of a 100,000 km tether is invisible in a plot of the
tether itself, so the shapes are drawn as the paper draws them: the
displacement from the static equilibrium (km) against the distance along the
equilibrium anchor-to-counterweight line (1000 km), one curve per snapshot.
"""

from __future__ import annotations

import numpy as np

from ..simulation.climb_result import HOUR, Climb
from . import plots

__all__ = ["plot_projections", "plot_residual", "plot_response", "plot_tracking", "projections"]

MAX_LANES = 24


def projections(c: Climb, which: str = "lateral", relative: str = "fixed"):
    """(distance along the line (m), deflections (S, M) (m)) of the snapshot nodes.

    ``which``: "lateral" (y, east) or "vertical" (in the meridian plane, normal
    to the equilibrium line). ``relative``: "fixed" (from the static
    equilibrium, the paper's "direct projection") or "line" (from the
    instantaneous anchor-to-counterweight line: the tether's bending, with its
    rigid pendular tilt removed).
    """
    ref = c.snapshot_reference - c.anchor
    axis = ref[-1] / np.linalg.norm(ref[-1])
    along = ref @ axis
    direction = np.array([0.0, 1.0, 0.0]) if which == "lateral" else c.vertical
    if which not in ("lateral", "vertical"):
        raise ValueError(f"which = {which!r} is invalid: valid values are 'lateral', 'vertical'")
    defl = c.snapshots @ direction
    if relative == "line":
        defl = defl - defl[:, -1:] * (along / along[-1])[None, :]
    elif relative != "fixed":
        raise ValueError(f"relative = {relative!r} is invalid: valid values are 'fixed', 'line'")
    return along, defl


def _every(c: Climb, every_h: float, t_max=None):
    t = c.snapshot_ts
    picks = np.unique(np.searchsorted(t, np.arange(0.0, (t_max or t[-1]) + 1.0, every_h * HOUR)))
    return picks[picks < t.size]


def _elevator_along(c: Climb, times):
    """The elevators' distance along the equilibrium line at ``times`` (m), interpolated from the track."""
    ref = c.snapshot_reference - c.anchor
    axis = ref[-1] / np.linalg.norm(ref[-1])
    pos = c.track["positions"][:, 0, :] - c.anchor
    return np.interp(times, c.ts, pos @ axis)


def plot_projections(
    cases: dict,
    path,
    *,
    which="lateral",
    relative="fixed",
    every_h=1.0,
    staggered=False,
    climbing_only=True,
    title="",
):
    """One panel per case: deflection against distance along the line, one curve per snapshot.

    ``staggered``: shift each snapshot sideways by its time (the paper's Figs. 17,
    21, 25: "the spacing between the tethers on the x axis is arbitrary"),
    marking the elevator on each.
    """
    fig, axes = plots.new_figure(1, len(cases), figsize=(4.2 * len(cases), 4.2), squeeze=False)
    for ax, (label, c) in zip(axes[0], cases.items(), strict=True):
        along, defl = projections(c, which, relative)
        t_max = float(np.max(c.arrival_times)) if climbing_only else None
        step_h = every_h
        if staggered:  # at most MAX_LANES lanes, or the curves are too thin to read
            span_h = (t_max if t_max is not None else float(c.snapshot_ts[-1])) / HOUR
            step_h = max(every_h, float(np.ceil(span_h / MAX_LANES / every_h)) * every_h)
        picks = _every(c, step_h, t_max)
        colors = plots.plt.cm.viridis(np.linspace(0, 1, max(picks.size, 1)))
        span = max(float(np.max(np.abs(defl[picks]))), 1e-9)
        e_along = _elevator_along(c, c.snapshot_ts[picks])
        for j, (i, col) in enumerate(zip(picks, colors, strict=True)):
            shift = 2.2 * span * j if staggered else 0.0  # each snapshot in its own lane
            ax.plot(defl[i] / 1e3 + shift / 1e3, along / 1e6, color=col, lw=0.8)
            if staggered:
                ax.plot(
                    np.interp(e_along[j], along, defl[i]) / 1e3 + shift / 1e3,
                    e_along[j] / 1e6,
                    "o",
                    color="tab:red",
                    ms=2.5,
                )
        kind = "relative to the line" if relative == "line" else "from equilibrium"
        xlabel = f"{which} deflection {kind} (km)" + (f", one lane per {step_h:g} h" if staggered else "")
        ax.set(xlabel=xlabel, ylabel="distance along the anchor-counterweight line (1000 km)", title=label)
    fig.suptitle(title or f"{which} projections every {every_h:g} h")
    return plots.save(fig, path)


def plot_response(cases: dict, path, title=""):
    """The counterweight's lateral and vertical displacement and the elevator's progress against time."""
    fig, (a1, a2, a3) = plots.new_figure(3, 1, figsize=(8, 7.5), sharex=True)
    for label, c in cases.items():
        t = c.ts / HOUR
        a1.plot(t, c.counterweight_lateral / 1e3, label=label)
        a2.plot(t, c.counterweight_vertical / 1e3, label=label)
        a3.plot(t, c.track["distance"][:, 0] / 1e6, label=label)
        for ax in (a1, a2, a3):
            ax.axvline(float(np.max(c.arrival_times)) / HOUR, color="0.7", lw=0.6, ls="--")
    a1.set(ylabel="counterweight lateral (km)")
    a2.set(ylabel="counterweight vertical (km)")
    a3.set(ylabel="elevator distance along tether (1000 km)", xlabel="time (h)")
    a1.legend(ncols=4)
    a1.set_title(title or "Response to the climb (dashed: arrival)")
    return plots.save(fig, path)


def plot_residual(cases: dict, path, title="", paper_note=""):
    """Figs. 22 / 26: the counterweight's lateral (a) and vertical (b) motion after arrival."""
    fig, (a1, a2) = plots.new_figure(2, 1, figsize=(8, 6.5), sharex=True)
    for label, c in cases.items():
        mask = c.parked
        t = (c.ts[mask] - float(np.max(c.arrival_times))) / HOUR
        amp_l, amp_v = c.residual_amplitude("lateral") / 1e3, c.residual_amplitude("vertical") / 1e3
        a1.plot(t, c.counterweight_lateral[mask] / 1e3, label=f"{label}: {amp_l:.2f} km")
        a2.plot(t, c.counterweight_vertical[mask] / 1e3, label=f"{label}: {amp_v:.2f} km")
    a1.set(ylabel="(a) lateral (km)")
    a2.set(ylabel="(b) vertical (km)", xlabel="time after arrival (h)")
    a1.legend(title="residual amplitude", ncols=2)
    a2.legend(title="residual amplitude", ncols=2)
    a1.set_title(title or "Residual oscillation of the counterweight")
    if paper_note:
        a2.annotate(paper_note, (0.01, 0.02), xycoords="axes fraction", fontsize=7, color=plots.PAPER_COLOR)
    return plots.save(fig, path)


def plot_tracking(cases: dict, path, title="Fig. 15: PI tracking of the speed profile"):
    """Fig. 15: the target speed V(t) and the speed relative to the tether V_e(t), with the error."""
    fig, (a1, a2) = plots.new_figure(2, 1, figsize=(8, 6), sharex=True)
    for label, c in cases.items():
        t = c.ts
        v, ve = c.track["target_speed"][:, 0], c.track["relative_speed"][:, 0]
        (line,) = a1.plot(t, ve, label=f"{label}: V_e (largest error {c.speed_error():.3g} m/s)")
        a1.plot(t, v, "--", color=line.get_color(), lw=0.8, label=f"{label}: V")
        a2.plot(t, ve - v, color=line.get_color(), label=label)
    a1.set(ylabel="speed along the tether (m/s)", title=title)
    a2.set(ylabel="V_e - V (m/s)", xlabel="time (s)")
    a1.legend()
    return plots.save(fig, path)
