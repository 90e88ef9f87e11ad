"""What the lunisolar tides do to the free tether: ``tether-jax study tides``.

For each anchor latitude and each damping time the tether starts at rest in
its (tide-free) equilibrium, the tides of :mod:`tether_jax.physics.tides` are on from
t = 0 (the epoch), and :func:`tether_jax.simulate` follows it for ``days``.
The counterweight's displacement is split into

* lateral: y, east-west, out of the anchor's meridian plane;
* vertical: in the meridian plane, normal to the anchor-counterweight chord
  (t x e_y, t the chord's direction: +z at the equator);
* longitudinal: along the chord;

and analysed two ways: an amplitude spectrum (Hann window), with the modal
periods (tide-free modal analysis at the same latitude and damping) and the
main tidal lines marked; and a least-squares harmonic analysis at known
frequencies, the tidal lines (the forced response) and the modal frequencies
(the free oscillation the sudden switch-on starts), as tide-gauge analysis
does. Writes ``report.md``, ``tides_results.json``, two figures and, per case,
``counterweight_<case>.npz``; every solve checkpoints under
``checkpoints/<case>`` (the CLI: ``OUT.checkpoints/<case>``, beside its atomic
``--out``) so that the same command resumes an interrupted study.

Units: SI inside; h, days, m in the tables.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..equilibrium.uniform import solve_equilibrium
from ..integrate.options import RunOptions, SaveOptions
from ..modal.analysis import modal_analysis
from ..physics.params import TetherParams
from ..physics.tides import DEFAULT_EPOCH, Tides
from ..simulation.free import simulate
from . import plots

__all__ = [
    "DAMPING_TIME",
    "LATITUDES",
    "TIDAL_LINES_H",
    "components",
    "harmonic_fit",
    "spectrum",
    "tides_study",
]

LATITUDES = (0.0, 30.0)
#: The "damping on" retardation time (s): a strongly damped material (the longitudinal mode's
#: damping ratio is 2e-3, the shortest springs are overdamped). At n = 1000 it makes the explicit
#: solve stiffness-bound: the shortest springs' decay rate eta omega_max^2 (about 7 1/s) caps the
#: step near 0.6 s, ten times more steps than undamped (docs/perturbations.md).
DAMPING_TIME = 20.0
#: Tidal lines fitted (periods in h, in the Earth-fixed frame); P1 (24.07 h) is inseparable from
#: K1 and K2 (11.97 h) from S2 within a month (Rayleigh), so their fitted amplitudes include them.
TIDAL_LINES_H = {
    "Mf": 327.8599387,
    "O1": 25.81934171,
    "K1": 23.93446966,
    "N2": 12.65834751,
    "M2": 12.4206012,
    "S2": 12.0,
}
#: Marked on the spectra besides the fitted lines: the mean solar and lunar days.
MARKERS_H = {"solar day": 24.0, "lunar day": 24.8412}
N_MODES = 7
COMPONENTS = ("lateral", "vertical", "longitudinal")


def components(anchor, reference_top, displacement) -> dict[str, np.ndarray]:
    """The counterweight's (T, 3) displacement split into lateral, vertical, longitudinal (m)."""
    chord = np.asarray(reference_top) - np.asarray(anchor)
    t = chord / np.linalg.norm(chord)
    e_y = np.array([0.0, 1.0, 0.0])
    normal = np.cross(t, e_y)
    normal /= np.linalg.norm(normal)
    d = np.asarray(displacement)
    return {"lateral": d[:, 1], "vertical": d @ normal, "longitudinal": d @ t}


def spectrum(t_s, x, pad: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(periods (h), amplitudes (m)) of x(t): Hann window, mean removed, amplitude-calibrated.

    A sinusoid of amplitude A well inside the band reads A at its peak.
    """
    x = np.asarray(x) - np.mean(x)
    w = np.hanning(x.size)
    n = pad * x.size
    amp = 2.0 * np.abs(np.fft.rfft(x * w, n)) / np.sum(w)
    dt = float(np.mean(np.diff(t_s)))
    freq = np.fft.rfftfreq(n, dt)
    keep = freq > 0
    return 1.0 / freq[keep] / 3600.0, amp[keep]


def _design(t_s, periods_h):
    t = np.asarray(t_s, float)
    tc = t - t.mean()
    cols = [np.ones_like(t), tc / (t.max() - t.min())]
    for p in periods_h.values():
        w = 2 * np.pi / (p * 3600.0)
        cols += [np.cos(w * t), np.sin(w * t)]
    return np.stack(cols, axis=1)


def harmonic_coefficients(t_s, x, periods_h: dict[str, float]) -> dict[str, np.ndarray]:
    """Least-squares fit of x(t) = c0 + c1 t + sum_k Re(C_k exp(i w_k t)) for each column of x (T, m).

    Returns {"mean": c0, name: C_k} (arrays of m; C_k = a_k - i b_k for a_k cos + b_k sin).
    """
    coef, *_ = np.linalg.lstsq(_design(t_s, periods_h), np.asarray(x), rcond=None)
    out = {"mean": coef[0]}
    for k, name in enumerate(periods_h):
        out[name] = coef[2 + 2 * k] - 1j * coef[3 + 2 * k]
    return out


def harmonic_fit(t_s, x, periods_h: dict[str, float]) -> tuple[dict[str, float], dict]:
    """Least-squares amplitudes (m) of x(t) = c0 + c1 t + sum_k (a_k cos w_k t + b_k sin w_k t).

    Returns ({name: amplitude}, {"mean": c0, "rms_residual": ..., "condition": ...}).
    """
    a = _design(t_s, periods_h)
    coef = harmonic_coefficients(t_s, np.asarray(x)[:, None], periods_h)
    resid = np.asarray(x) - a @ np.linalg.lstsq(a, np.asarray(x), rcond=None)[0]
    amps = {name: float(np.abs(coef[name][0])) for name in periods_h}
    return amps, {
        "mean": float(coef["mean"][0]),
        "rms_residual": float(np.sqrt(np.mean(resid**2))),
        "condition": float(np.linalg.cond(a / np.linalg.norm(a, axis=0))),
    }


def linear_response(
    params: TetherParams, eq, t_s, periods_h: dict[str, float]
) -> dict[str, dict[str, float]]:
    """The linear theory's forced response of the counterweight at each tidal line (m), independent of the solve.

    The tidal acceleration at the equilibrium nodes over the same record is
    split into the same lines by :func:`harmonic_coefficients`, giving the
    complex forcing B_k (per unit mass, node by node); the steady response of
    x' = J x + B_k exp(i w_k t), with J the exact Jacobian of the modal
    analysis, is X_k = (i w_k I - J)^-1 B_k (a sparse solve; w = 0 for the
    mean). Returns {line: {component: |X_k|}}, "mean" included (signed there).
    """
    import jax
    import scipy.sparse
    import scipy.sparse.linalg

    from ..modal.jacobian import jacobian_blocks

    system = eq.system(params).without_tides()
    jac = jacobian_blocks(system, eq.positions).to_scipy().tocsc()
    n = eq.positions.shape[0]
    accel = jax.jit(jax.vmap(lambda t: params.tides.acceleration(eq.positions, t, params.earth)))
    t = np.asarray(t_s, float)
    a = np.concatenate([np.asarray(accel(jnp.asarray(c))) for c in np.array_split(t, max(1, t.size // 256))])
    coef = harmonic_coefficients(t, a.reshape(t.size, 3 * n), periods_h)
    eye = scipy.sparse.identity(6 * n, format="csc")
    out = {}
    for name, forcing in coef.items():
        w = 0.0 if name == "mean" else 2 * np.pi / (periods_h[name] * 3600.0)
        rhs = np.concatenate([np.zeros(3 * n), forcing])
        x = scipy.sparse.linalg.spsolve((1j * w * eye - jac).tocsc(), rhs.astype(complex))
        cw = components(eq.anchor, eq.positions[-1], x[3 * (n - 1) : 3 * n][None])
        out[name] = {k: float(v[0].real) if name == "mean" else float(np.abs(v[0])) for k, v in cw.items()}
    return out


def _case_name(latitude, eta) -> str:
    return f"lat{latitude:g}_eta{eta:g}"


def run_case(params: TetherParams, latitude: float, days: float, checkpoint_dir, log=print) -> dict:
    """One latitude and damping: the simulation, its decomposition and its analyses."""
    eq = solve_equilibrium(params, latitude)
    modes = modal_analysis(params, eq, N_MODES)
    n_nodes = params.n_segments + 1
    t0 = time.perf_counter()
    sim = simulate(
        params,
        eq,
        days * 86400.0,
        # saves every 10 min: Nyquist at 20 min, the semidiurnal lines well inside
        save=SaveOptions(chunk_duration=3600.0, saves_per_chunk=6, node_stride=max(1, (n_nodes - 1) // 10)),
        run=RunOptions(checkpoint_dir=checkpoint_dir, progress=None),
    )
    wall = time.perf_counter() - t0
    ts = np.asarray(sim.ts)
    parts = components(eq.anchor, eq.positions[-1], sim.counterweight_displacement)
    periods = {**TIDAL_LINES_H, **{f"mode {k + 1}": float(p) for k, p in enumerate(modes.periods_h)}}
    fits = {}
    for name, x in parts.items():
        amps, info = harmonic_fit(ts, x, periods)
        fits[name] = {"amplitudes_m": amps, **info, "max_abs_m": float(np.max(np.abs(x)))}
    # The linear theory's forced response at the same lines, from the same record's forcing.
    linear = linear_response(params, eq, ts, periods)
    log(
        f"[study tides] {_case_name(latitude, float(params.damping_time))}: {wall:.0f} s, "
        f"{sim.stats['steps']} steps, max lateral {fits['lateral']['max_abs_m']:.0f} m, "
        f"vertical {fits['vertical']['max_abs_m']:.0f} m"
    )
    return {
        "latitude_deg": latitude,
        "damping_time_s": float(params.damping_time),
        "t_s": ts,
        "components": parts,
        "modes": {
            "periods_h": [float(p) for p in modes.periods_h],
            "kinds": list(modes.kinds),
            "damping_ratios": [
                float(-s / abs(lam)) for s, lam in zip(modes.real_parts, modes.eigenvalues, strict=True)
            ],
        },
        "fits": fits,
        "linear": {k: v for k, v in linear.items() if k == "mean" or k in TIDAL_LINES_H},
        "stats": {k: sim.stats[k] for k in ("steps", "rejected_steps", "native", "chunks")},
        "wall_time_s": wall,
        "solve_time_s": float(sim.stats["solve_time_s"]),
        "jacobi_drift": sim.jacobi_drift if float(params.damping_time) == 0.0 else None,
        "tidal_work_end_J": float(np.asarray(sim.tidal_work)[-1]),
    }


def _fig_response(cases, path, days) -> None:
    lats = sorted({c["latitude_deg"] for c in cases})
    fig, axes = plots.new_figure(3, len(lats), figsize=(5.2 * len(lats), 8), squeeze=False)
    for j, lat in enumerate(lats):
        for i, comp in enumerate(COMPONENTS):
            ax = axes[i, j]
            for c in (c for c in cases if c["latitude_deg"] == lat):
                eta = c["damping_time_s"]
                ax.plot(
                    c["t_s"] / 86400.0,
                    c["components"][comp] / 1e3,
                    lw=0.6 if eta == 0 else 0.9,
                    alpha=0.9 if eta == 0 else 0.7,
                    label="undamped" if eta == 0 else f"eta = {eta:g} s",
                )
            ax.set(xlabel="days since the epoch", ylabel=f"{comp} (km)", xlim=(0, days))
            ax.set_title(f"counterweight, {comp}, anchor at {lat:g} deg")
            ax.legend(loc="upper right")
    plots.save(fig, path)


def _fig_spectrum(cases, path) -> None:
    lats = sorted({c["latitude_deg"] for c in cases})
    fig, axes = plots.new_figure(2, len(lats), figsize=(5.2 * len(lats), 6.5), squeeze=False)
    for j, lat in enumerate(lats):
        group = [c for c in cases if c["latitude_deg"] == lat]
        for i, comp in enumerate(("lateral", "vertical")):
            ax = axes[i, j]
            for c in group:
                period, amp = spectrum(c["t_s"], c["components"][comp])
                eta = c["damping_time_s"]
                ax.loglog(
                    period,
                    np.maximum(amp, 1e-3),
                    lw=0.8,
                    label="undamped" if eta == 0 else f"eta = {eta:g} s",
                )
            lo, hi = 3.0, max(12.0, min(400.0, 0.5 * (group[0]["t_s"][-1] / 3600.0)))
            inside = lambda p, lo=lo, hi=hi: lo < p < hi  # labels outside the axes break the layout
            for k, p in enumerate(group[0]["modes"]["periods_h"]):
                ax.axvline(p, color="k", ls="--", lw=0.7, alpha=0.6)
                if k < 2 and inside(p):
                    ax.text(p, 1.2e-3, f" mode {k + 1}", rotation=90, va="bottom", fontsize=7)
            for name, p in TIDAL_LINES_H.items():
                ax.axvline(p, color="tab:red", ls=":", lw=0.8)
                if name in ("Mf", "O1", "K1", "M2") and inside(p):
                    ax.text(p, 3e-3, f" {name}", rotation=90, va="bottom", fontsize=7, color="tab:red")
            ax.set(xlabel="period (h)", ylabel=f"{comp} amplitude (m)", xlim=(lo, hi), ylim=(1e-3, None))
            ax.set_title(f"{comp} spectrum, {lat:g} deg (black: modes, red: tidal lines)")
            ax.legend(loc="upper left")
    plots.save(fig, path)


def report_lines(cases, params, days, epoch, wall_total) -> list[str]:
    # max |H(t) - H(0) - W(t)| / max |H - H_eq|, undamped (damped, the difference is the dissipation)
    residual = lambda c: "-" if c["jacobi_drift"] is None else f"{c['jacobi_drift']:.1e}"
    zeta = lambda z: "0" if abs(z) < 1e-10 else f"{z:.1e}"  # below 1e-10: round-off of an undamped mode
    lines = [
        "# Tides: what the Moon and the Sun do to the free tether",
        "",
        f"n = {params.n_segments}, paper defaults otherwise (MODEL.md 8); tides of the Moon and the Sun "
        f"(MODEL.md 9, tether_jax.physics.ephemeris) from {epoch} UTC, anchor meridian at Greenwich; "
        f"{days:g} days from rest in the tide-free equilibrium; Dopri8, rtol 1e-8, atol 1e-6 m.",
        "",
        "## Counterweight motion",
        "",
        "| latitude | damping eta (s) | max lateral (m) | max vertical (m) | max longitudinal (m) | "
        "mean vertical (m) | tides' work at the end (MJ) | energy residual | steps | solve time (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in cases:
        f = c["fits"]
        lines.append(
            f"| {c['latitude_deg']:g} | {c['damping_time_s']:g} | {f['lateral']['max_abs_m']:.0f} | "
            f"{f['vertical']['max_abs_m']:.0f} | {f['longitudinal']['max_abs_m']:.1f} | {f['vertical']['mean']:.0f} | "
            f"{c['tidal_work_end_J'] / 1e6:.2f} | {residual(c)} | {c['stats']['steps']} | {c['solve_time_s']:.0f} |"
        )
    names = list(TIDAL_LINES_H) + [f"mode {k + 1}" for k in range(3)]
    lines += [
        "",
        "## Harmonic analysis (amplitudes, m): forced lines and free modal oscillations",
        "",
        "Least squares at known frequencies over the whole record (K1 includes P1, S2 includes K2). "
        "The tidal lines are the forced response; 'mode k' is the free oscillation at the modal "
        "frequency, started by switching the tides on at t = 0.",
        "",
        "| latitude | eta (s) | component | " + " | ".join(names) + " | rms residual |",
        "|---:|---:|---|" + "---:|" * (len(names) + 1),
    ]
    for c in cases:
        for comp in ("lateral", "vertical"):
            f = c["fits"][comp]
            vals = " | ".join(f"{f['amplitudes_m'][k]:.0f}" for k in names)
            lines.append(
                f"| {c['latitude_deg']:g} | {c['damping_time_s']:g} | {comp} | {vals} | {f['rms_residual']:.0f} |"
            )
    lines += [
        "",
        "## The forced lines against linear theory",
        "",
        "The same lines predicted without the time simulation: the tidal acceleration at the "
        "equilibrium nodes over the same record, split into the same lines, and the steady response "
        "(i w I - J)^-1 B of the linearised tether (J: the modal analysis's exact Jacobian). 'sim' is "
        "the harmonic analysis of the nonlinear run above; 'mean' is the static offset (signed).",
        "",
        "| latitude | eta (s) | component | "
        + " | ".join(f"{k} sim / linear" for k in ["mean", *TIDAL_LINES_H])
        + " |",
        "|---:|---:|---|" + "---:|" * (len(TIDAL_LINES_H) + 1),
    ]
    for c in cases:
        for comp in ("lateral", "vertical"):
            f, lin = c["fits"][comp], c["linear"]
            cells = [f"{f['mean']:.0f} / {lin['mean'][comp]:.0f}"]
            cells += [f"{f['amplitudes_m'][k]:.0f} / {lin[k][comp]:.0f}" for k in TIDAL_LINES_H]
            lines.append(
                f"| {c['latitude_deg']:g} | {c['damping_time_s']:g} | {comp} | " + " | ".join(cells) + " |"
            )
    lines += ["", "## Modes at these equilibria (tide-free; damping ratio with eta)", ""]
    lines += ["| latitude | eta (s) | " + " | ".join(f"mode {k + 1}" for k in range(N_MODES)) + " |"]
    lines += ["|---:|---:|" + "---|" * N_MODES]
    for c in cases:
        m = c["modes"]
        cells = " | ".join(
            f"{p:.2f} h, zeta {zeta(z)}" for p, z in zip(m["periods_h"], m["damping_ratios"], strict=True)
        )
        lines.append(f"| {c['latitude_deg']:g} | {c['damping_time_s']:g} | {cells} |")
    lines += [
        "",
        "![response](fig_tides_response.png)",
        "![spectrum](fig_tides_spectrum.png)",
        "",
        f"(solve times are summed over the chunks, so they hold for a run resumed from its checkpoints; "
        f"this call's wall time {wall_total:.0f} s)",
        "",
    ]
    return lines


def tides_study(
    out_dir,
    params: TetherParams | None = None,
    *,
    latitudes=LATITUDES,
    days: float = 30.0,
    damping_time: float = DAMPING_TIME,
    epoch: str = DEFAULT_EPOCH,
    log=print,
    checkpoints=None,
) -> pathlib.Path:
    """Run the tides study (every latitude, undamped and damped) and write its files; returns report.md.

    ``checkpoints``: the folder of the solves' checkpoints (one subfolder per
    case), default ``out_dir/checkpoints``; the CLI keeps them beside its
    atomic ``--out``.
    """
    out = pathlib.Path(out_dir)
    ckpt = out / "checkpoints" if checkpoints is None else pathlib.Path(checkpoints)
    out.mkdir(parents=True, exist_ok=True)
    base = params or TetherParams()
    base = dataclasses.replace(base, tides=base.tides or Tides.at(epoch))
    t0 = time.perf_counter()
    cases = []
    for lat in latitudes:
        for eta in (0.0, float(damping_time)):
            p = eqx.tree_at(lambda q: q.damping_time, base, jnp.asarray(eta))
            name = _case_name(lat, eta)
            log(f"[study tides] {name}: {days:g} days at n = {p.n_segments} ...")
            case = run_case(p, float(lat), days, ckpt / name, log)
            np.savez_compressed(
                out / f"counterweight_{name}.npz",
                t_s=case["t_s"],
                **{f"{k}_m": v for k, v in case["components"].items()},
            )
            cases.append(case)
    _fig_response(cases, out / "fig_tides_response.png", days)
    _fig_spectrum(cases, out / "fig_tides_spectrum.png")
    wall = time.perf_counter() - t0
    report = out / "report.md"
    report.write_text("\n".join(report_lines(cases, base, days, base.tides.epoch_utc, wall)))
    results = {
        "n_segments": base.n_segments,
        "days": days,
        "tides": base.tides.metadata(),
        "cases": [{k: v for k, v in c.items() if k not in ("t_s", "components")} for c in cases],
        "wall_time_s": wall,
    }
    (out / "tides_results.json").write_text(json.dumps(results, indent=1))
    log(f"[study tides] wrote {report} ({wall:.0f} s)")
    return report
