"""The climb part of ``tether-jax reproduce``: Figs. 15-26 and Tables 1-2 beside the paper's words.

Figures written to the output folder:

* ``fig15_pi_tracking.png``: PI tracking of 50 and 100 m/s (equator).
* ``fig16-19_response_latitudes.png``: the counterweight's lateral and
  vertical motion and the climber's progress, 0-30 deg (Figs. 16 and 19).
* ``fig17_lateral_along_line_0deg.png``: lateral shape relative to the
  anchor-counterweight line every 1.5 h, staggered in time (Fig. 17).
* ``fig18_lateral_direct_0deg.png``: lateral shape from equilibrium every 1.5 h (Fig. 18).
* ``fig20_vertical_latitudes.png``, ``fig21_along_line_latitudes.png``: vertical
  shape from equilibrium and lateral shape relative to the line, 10-30 deg, every 1 h.
* ``fig22_residual_latitudes.png``: residual oscillation after arrival, 0-30 deg.
* ``fig23_response_speeds.png``, ``fig24_vertical_speeds.png``,
  ``fig25_along_line_speeds.png``, ``fig26_residual_speeds.png``: the same for 50, 80, 100 m/s at 30 deg.
* ``climb_reaction.png``: the residual with and without the drive's reaction on the tether.
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

from ..physics.params import TetherParams
from ..simulation.climb_result import HOUR
from . import climb_plots as cplots
from . import climb_studies as studies

__all__ = ["climb_report"]


def _residual_changes(cases: dict) -> str:
    labels = list(cases)
    amps = [cases[k].residual_amplitude("lateral") / 1e3 for k in labels]
    return ", ".join(f"{a:.2f}" for a in amps)


def climb_report(
    out, base: TetherParams, log=print, with_reaction_study: bool = True, cases=None
) -> list[str]:
    """Run (or load) the climb studies at ``base.n_segments`` and write their figures; return report lines.

    The climbs are kept (finished cases, checkpoints) under ``cases`` (default ``out``).
    """
    out = pathlib.Path(out)
    cases = out if cases is None else pathlib.Path(cases)
    t0 = time.perf_counter()
    track = studies.tracking_study(base, out, log=log)
    cplots.plot_tracking(track, out / "fig15_pi_tracking.png")

    lat = studies.latitude_study(base, cases, log=log)
    speed = studies.speed_study(base, cases, log=log)
    _study_figures(out, lat, speed)
    everything = {**lat, **{k: v for k, v in speed.items() if k not in lat}}
    studies.write_json(everything, out / "climb_summary.json")
    free_lat = studies.latitude_study(base, cases, log=log, reaction=False) if with_reaction_study else None
    free_speed = studies.speed_study(base, cases, log=log, reaction=False) if with_reaction_study else None
    lines = [
        "## Climbing elevator (Figs. 15-26, Tables 1-2)",
        "",
        f"n = {base.n_segments}; the paper's climber (1000 kg, K_P = 0.1, K_I = 5, feed-forward of the tangential "
        "load, H_a = 25 km, T_d = 1000 s) from 0.1 km up the tether to where it reaches the GEO radius, then 140 h "
        "parked (static friction); R_min = 2 km; the drive's reaction acts on the tether unless said; Dopri8, "
        "rtol 1e-8, atol 1 m (velocities 1 m x omega_E). Lateral = east (y); vertical = in the meridian plane, "
        "normal to the equilibrium anchor-counterweight line; all deflections from the equilibrium.",
        "",
        "Fig. 15 (equator): largest speed error "
        + ", ".join(
            f"{k}: {c.speed_error():.3g} m/s ({100 * c.speed_error() / float(k.split()[0]):.2f} %)"
            for k, c in track.items()
        )
        + " (paper: little overshoot).",
        "",
        "### Tables 1-2 and the studies' numbers (ours, with the drive's reaction)",
        "",
        *studies.summary_table(everything),
        "",
    ]
    if with_reaction_study:
        free = {**free_lat, **{k: v for k, v in free_speed.items() if k not in free_lat}}
        lines += [
            "### The same without the drive's reaction (thrust-like)",
            "",
            *studies.summary_table(free),
            "",
        ]
    lines += _beside_the_paper(lat, speed, free_lat, free_speed)
    lines += [f"![{name}]({name}.png)" for name in FIGURES] + [""]
    if with_reaction_study:
        lines += _reaction_study(out, lat, speed, free_lat, free_speed)
    lines += [f"(climb part: {time.perf_counter() - t0:.0f} s)", ""]
    return lines


def _study_figures(out: pathlib.Path, lat: dict, speed: dict) -> None:
    """Figs. 16-26 from the latitude and the speed studies' climbs."""
    lat_labels = list(lat)
    c0 = lat[lat_labels[0]]
    cplots.plot_response(
        lat,
        out / "fig16-19_response_latitudes.png",
        title="Figs. 16, 19: response to a 50 m/s climb to GEO, 0-30 deg (dashed: arrival)",
    )
    cplots.plot_projections(
        {lat_labels[0]: c0},
        out / "fig17_lateral_along_line_0deg.png",
        which="lateral",
        relative="line",
        every_h=1.5,
        staggered=True,
        title="Fig. 17: lateral shape relative to the anchor-counterweight line, 0 deg",
    )
    cplots.plot_projections(
        {lat_labels[0]: c0},
        out / "fig18_lateral_direct_0deg.png",
        which="lateral",
        relative="fixed",
        every_h=1.5,
        title="Fig. 18: lateral shape from equilibrium (direct projection), 0 deg, every 1.5 h",
    )
    off = {k: lat[k] for k in lat_labels[1:]}
    cplots.plot_projections(
        off,
        out / "fig20_vertical_latitudes.png",
        which="vertical",
        relative="fixed",
        title="Fig. 20: vertical shape from equilibrium, every 1 h",
    )
    cplots.plot_projections(
        off,
        out / "fig21_along_line_latitudes.png",
        which="lateral",
        relative="line",
        staggered=True,
        title="Fig. 21: lateral shape relative to the anchor-counterweight line",
    )
    cplots.plot_residual(
        lat,
        out / "fig22_residual_latitudes.png",
        title="Fig. 22: residual oscillation of the counterweight, 50 m/s, 0-30 deg",
        paper_note="paper: the amplitude grows with latitude, most steeply far from the equator",
    )
    cplots.plot_response(
        speed,
        out / "fig23_response_speeds.png",
        title="Fig. 23: response at 30 deg, 50/80/100 m/s (dashed: arrival)",
    )
    cplots.plot_projections(
        speed,
        out / "fig24_vertical_speeds.png",
        which="vertical",
        relative="fixed",
        title="Fig. 24: vertical shape from equilibrium at 30 deg, every 1 h",
    )
    cplots.plot_projections(
        speed,
        out / "fig25_along_line_speeds.png",
        which="lateral",
        relative="line",
        staggered=True,
        title="Fig. 25: lateral shape relative to the anchor-counterweight line at 30 deg",
    )
    cplots.plot_residual(
        speed,
        out / "fig26_residual_speeds.png",
        title="Fig. 26: residual oscillation of the counterweight at 30 deg",
        paper_note="paper: grows with speed; lateral +~25 km from 80 to 100 m/s",
    )


FIGURES = (
    "fig15_pi_tracking",
    "fig16-19_response_latitudes",
    "fig17_lateral_along_line_0deg",
    "fig18_lateral_direct_0deg",
    "fig20_vertical_latitudes",
    "fig21_along_line_latitudes",
    "fig22_residual_latitudes",
    "fig23_response_speeds",
    "fig24_vertical_speeds",
    "fig25_along_line_speeds",
    "fig26_residual_speeds",
)


def _peak_after(c) -> float:
    """The largest lateral deflection of the counterweight after arrival (m)."""
    return float(np.max(np.abs(c.counterweight_lateral[c.parked])))


def _beside_the_paper(lat, speed, free_lat, free_speed) -> list[str]:
    """Our numbers (with / without the reaction) beside the paper's words (MODEL.md 8)."""
    paper = studies.PAPER_CLIMB
    both = free_lat is not None

    def pair(f, a, b=None):
        return f"{f(a)}" + (f" / {f(b)}" if both and b is not None else "")

    c0, f0 = lat[list(lat)[0]], (free_lat[list(free_lat)[0]] if both else None)
    length = np.linalg.norm(c0.snapshot_reference[-1] - c0.anchor)
    longest = max(c.ts[-1] for c in list(lat.values()) + list(speed.values())) / HOUR
    amps = lambda d: ", ".join(f"{c.residual_amplitude('lateral') / 1e3:.1f}" for c in d.values())  # noqa: E731
    vert = lambda d: ", ".join(f"{c.residual_amplitude('vertical') / 1e3:.1f}" for c in d.values())  # noqa: E731
    growth = lambda d: (
        (
            list(d.values())[2].residual_amplitude("lateral")  # noqa: E731
            - list(d.values())[1].residual_amplitude("lateral")
        )
        / 1e3
    )
    def periods(d) -> str:
        """The residual lateral periods (h); n/a where the window holds less than one period (Climb's rule)."""
        values = [c.residual_period("lateral") for c in d.values()]
        text = ", ".join("n/a" if not np.isfinite(p) else f"{p / HOUR:.1f}" for p in values)
        short = any(not np.isfinite(p) for p in values)
        return text + (" (n/a: the parked window is shorter than one period of the estimate)" if short else "")

    bend = lambda c: float(np.max(np.abs(cplots.projections(c, "lateral", "line")[1])))  # noqa: E731
    head = "ours, with / without the reaction" if both else "ours"
    return [
        "### Beside the paper's words",
        "",
        f"| quantity | {head} | paper |",
        "|---|---|---|",
        f"| longest run (30 deg, 50 m/s, climb + 140 h) | {longest:.1f} h | ~{paper['longest_run_h']:.0f} h |",
        f"| lateral peak during the climb, 0 deg: any node, from equilibrium | "
        f"{pair(lambda c: f'{c.max_lateral_deflection() / 1e3:.2f} km', c0, f0)} | ~{paper['lateral_peak_km_0deg']} km |",
        f"| the same relative to the anchor-counterweight line (the bending) | "
        f"{pair(lambda c: f'{bend(c) / 1e3:.2f} km', c0, f0)} | |",
        f"| peak lateral deflection of the counterweight after arrival, 0 deg | "
        f"{pair(lambda c: f'{_peak_after(c) / 1e3:.1f} km ({np.degrees(_peak_after(c) / length):.4f} deg)', c0, f0)}"
        f" | ~{paper['end_deflection_km_0deg']:.0f} km (0.0065 deg) |",
        f"| residual lateral amplitude at 0/10/20/30 deg (km) | {amps(lat)}"
        + (f" / {amps(free_lat)}" if both else "")
        + " | grows with latitude, most steeply far from the equator |",
        f"| residual lateral period at 0/10/20/30 deg (h) | {periods(lat)} | between 124 and 139 h |",
        f"| residual vertical amplitude at 0/10/20/30 deg (km) | {vert(lat)}"
        + (f" / {vert(free_lat)}" if both else "")
        + " | grows with latitude; period ~23 h |",
        f"| residual lateral amplitude at 50/80/100 m/s, 30 deg (km) | {amps(speed)}"
        + (f" / {amps(free_speed)}" if both else "")
        + " | grows with speed |",
        f"| its growth from 80 to 100 m/s | {growth(speed):+.1f} km"
        + (f" / {growth(free_speed):+.1f} km" if both else "")
        + f" | ~+{paper['lateral_growth_80_to_100_km']:.0f} km |",
        f"| residual vertical amplitude at 50/80/100 m/s (km) | {vert(speed)}"
        + (f" / {vert(free_speed)}" if both else "")
        + " | grows substantially with speed |",
        "",
    ]


def _reaction_study(out, lat, speed, lat_free, speed_free) -> list[str]:
    """What the drive's reaction changes (the studies without it are the paper's thrust-like reading)."""
    pairs = list(
        zip(
            list(lat.values()) + list(speed.values())[1:],
            list(lat_free.values()) + list(speed_free.values())[1:],
            strict=True,
        )
    )
    cplots.plot_residual(
        {**{f"{k} (reaction)": v for k, v in lat.items()}, **dict(lat_free.items())},
        out / "climb_reaction.png",
        title="Residual with and without the drive's reaction on the tether, 50 m/s",
    )
    rows = [
        "### With and without the drive's reaction on the tether",
        "",
        "| case | residual lateral (km), with / without | residual vertical (km), with / without | "
        "mean vertical of the counterweight during the climb (km), with / without |",
        "|---|---|---|---|",
    ]
    for with_r, without in pairs:
        climbing = with_r.ts <= np.max(with_r.arrival_times)
        climbing_f = without.ts <= np.max(without.arrival_times)
        rows.append(
            f"| {with_r.latitude_deg:g} deg, {np.max(with_r.track['target_speed']):.0f} m/s | "
            f"{with_r.residual_amplitude('lateral') / 1e3:.2f} / {without.residual_amplitude('lateral') / 1e3:.2f} | "
            f"{with_r.residual_amplitude('vertical') / 1e3:.2f} / {without.residual_amplitude('vertical') / 1e3:.2f} | "
            f"{np.mean(with_r.counterweight_vertical[climbing]) / 1e3:.2f} / "
            f"{np.mean(without.counterweight_vertical[climbing_f]) / 1e3:.2f} |"
        )
    return rows + ["", "![reaction](climb_reaction.png)", ""]
