# %% [markdown]
# # Suppressing the residual swing: climber profile, anchor motion, dampers (issue 21)
#
# After the paper's climber (1000 kg, 50 m/s, 30 deg N, to the GEO radius)
# parks, the counterweight keeps swinging: about 97 km east-west (lateral)
# and 13 km in the anchor's meridian plane (vertical) at n = 100. The paper
# (Wang et al. 2018) ends on this: "the main way to restrain the tether
# oscillation ... is to optimize elevator movement. However, the elevator
# motion does not have enough control authority to damp the out-of-plane
# motion", and it proposes piezoelectric patches that harvest the tether's
# strain energy. Williams & Ockels (2010) cancel the final libration of an
# equatorial tether by a brief reversal of the climber (MODEL.md 10). Issue
# 21 asks how far each of three means, designed by gradients, takes the
# swing down (docs/suppression.md has the parametrisation):
#
# - **profile**: the climber's speed V(t) (`ReversingSpeedProfile`): the same
#   distance, smooth zero-net harmonics that may pause and reverse the
#   climber, |a_k|, |b_k| <= 0.05 v_c T, the trip at most 10 % longer;
# - **anchor**: the ocean platform moves east and north during the climb
#   (`AnchorMotion`, |e|, |n| <= 10 km, speed <= 2 m/s, back at rest on
#   arrival, so what is left is the tether's free swing);
# - **dampers**: harvesting dampers on three springs (at the anchor, at GEO,
#   at the counterweight), their mass (1e-3 s per N s/m, an assumption) at
#   most 1000 kg;
# - **all** three at once.
#
# The objective is the counterweight's RMS swing over the 140 h parked
# window; SciPy's L-BFGS-B is fed by `jax.value_and_grad` through the
# Rosenbrock-W climb (`tether_jax.design.suppression.design_suppression`);
# every design is then re-simulated by `tj.climb` (the residuals in the
# table are those re-simulations' half peak-to-peak).
#
# `SMOKE_TEST=1` (CI): no optimisation. The stored designs
# (`docs/figures/suppress_*_n*.json`, the `tether-jax suppress ... --out`
# records at n = 100) are read, rebuilt at n = 10 and plotted, and one
# forward traced climb at n = 10 (10 h parked) compares them with x = 0.
# Without it, `design_suppression` runs for each means at n = 100 with 10
# L-BFGS-B iterations each, then two `tj.climb` re-simulations: a long run
# (about 10 to 20 minutes per means on 2 CPU cores; `all` took 1,186 s).
#
# Figures are shown (`plt.show()`); with `NOTEBOOK_OUT=DIR` they are saved
# into DIR instead, with the records of a full run. Nothing is written
# elsewhere.

# %%
import json
import os
import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj
from tether_jax.cli.suppress import suppression_details, suppression_record
from tether_jax.design.suppression import (
    MEANS,
    SuppressionBounds,
    design_at,
    design_suppression,
    resimulate_suppression,
    suppression_setup,
)
from tether_jax.simulation.objective import climb_outputs

SMOKE = os.environ.get("SMOKE_TEST") == "1"
HERE = pathlib.Path(__file__).resolve().parent if "__file__" in globals() else pathlib.Path.cwd()
FIGURES = HERE.parent / "docs" / "figures"
OUT = pathlib.Path(os.environ["NOTEBOOK_OUT"]) if os.environ.get("NOTEBOOK_OUT") else None
if OUT is not None:
    OUT.mkdir(parents=True, exist_ok=True)
N_DESIGN = 100  # the stored designs' n and the full run's
N_SMALL = 10  # the rebuilt designs and the smoke evaluation
LAT, SPEED = 30.0, 50.0


def show(fig, name: str) -> None:
    """Show the figure, or save it as NOTEBOOK_OUT/name.png when that folder is named."""
    if OUT is None:
        plt.show()
    else:
        fig.savefig(OUT / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


# %% [markdown]
# ## The designs (stored, or designed now at n = 100)

# %%
def record_of(design, before, after) -> dict:
    """The CLI's `--out` record (`tether-jax suppress`), from a design and its two re-simulations."""
    return {**suppression_record(design, before, after, design.wall_s), **suppression_details(design)}


records = {}
if SMOKE:
    for path in sorted(FIGURES.glob("suppress_*_n*.json")) + sorted(FIGURES.glob("reopt_*_n*.json")):
        records[path.stem.removeprefix("suppress_")] = json.loads(path.read_text())
    if not records:
        raise FileNotFoundError(f"no stored design docs/figures/suppress_*_n*.json under {FIGURES}")
else:
    params = tj.TetherParams(n_segments=N_DESIGN)
    for means in MEANS:
        design = design_suppression(means, params, LAT, SPEED, iterations=10)
        rec = record_of(design, resimulate_suppression(design, params, with_design=False),
                        resimulate_suppression(design, params))
        records[f"{means}_n{N_DESIGN}"] = rec
        if OUT is not None:
            (OUT / f"suppress_{means}_n{N_DESIGN}.json").write_text(json.dumps(rec, indent=1))
for name, r in records.items():
    print(f"{name}: {r['iterations']} iterations, {r['evaluations']} evaluations, {r['wall_s']:.0f} s; {r['optimizer']}")

# %% [markdown]
# ## The table (re-simulated by `tj.climb`: half peak-to-peak over the parked window)

# %%
def change(before: float, after: float) -> str:
    if before < 1e-6:  # (no swing before: the vertical on the equator)
        return f"{before:.2f} -> {after:.2f}"
    return f"{before:.2f} -> {after:.2f} ({100 * (after / before - 1):+.1f} %)"


header = ("design", "n", "lateral (km)", "vertical (km)", "trip (h)", "anchor (km, m/s)", "dampers (kg)",
          "harvested / drive work (J)")
rows = []
for name, r in records.items():
    trip = f"{r['trip_time_h']:.2f} ({100 * (r['trip_time_h'] / r['trip_time_initial_h'] - 1):+.2f} %)"
    rows.append((
        name,
        str(r["n_segments"]),
        change(r["residual_lateral_initial_km"], r["residual_lateral_final_km"]),
        change(r["residual_vertical_initial_km"], r["residual_vertical_final_km"]),
        trip,
        f"{r['anchor_max_offset_km']:.3g}, {r['anchor_max_speed_m_s']:.3g}",
        f"{r['damper_mass_kg']:.3g}",
        f"{r['harvested_energy_J']:.3g} / {r['drive_work_J']:.3g}",
    ))
widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
print("| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |")
print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
for row in rows:
    print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |")

# %% [markdown]
# ## The optimiser's history
# One point per evaluation (L-BFGS-B's line searches included): the traced
# objective (RMS in quadrature, the optimiser's own measure, at x = 0 about
# 96 km) and its lateral and vertical parts.

# %%
fig, axes = plt.subplots(1, len(records), figsize=(5.5 * len(records), 3.4), squeeze=False)
for ax, (name, r) in zip(axes[0], records.items(), strict=True):
    h = r["history"]
    k = np.arange(len(h))
    for key, style in (("objective_m", "-o"), ("lateral_m", "--s"), ("vertical_m", ":^")):
        ax.semilogy(k, [e[key] / 1e3 for e in h], style, ms=3, label=key.removesuffix("_m"))
    ax.set(title=name, xlabel="evaluation", ylabel="RMS (km)")
    ax.legend()
fig.tight_layout()
show(fig, "suppress_history")

# %% [markdown]
# ## The designs rebuilt at n = 10
# The variables x mean the same at any n (profile coefficients in units of
# the box, the anchor's raw coefficients, the dampers' mass shares), so one
# case with all three means at n = 10 (`suppression_setup("all", ...)`)
# rebuilds every stored design by `design_at(x, setup)`: a single means' x
# goes into its place, the other means at zero. Only the anchor's window
# (the trip time at n = 10) differs from n = 100's, slightly.

# %%
t0 = time.perf_counter()
setups = {}


def setup_for(r: dict):
    """The n = 10 case of all three means with the record's K and bounds (what its x means)."""
    k, bounds = len(r["profile"]["sine"]), SuppressionBounds(**r.get("bounds", {}))
    if (k, bounds) not in setups:
        setups[k, bounds] = suppression_setup("all", tj.TetherParams(n_segments=N_SMALL), LAT, SPEED, harmonics=k,
                                              residual_time=10 * 3600.0, max_dt=400.0, bounds=bounds)
    return setups[k, bounds]


def full_x(r: dict, setup) -> np.ndarray:
    """The record's x in the all-means layout of ``setup`` (profile, anchor, dampers)."""
    sizes = dict(zip(setup.means, setup.sizes, strict=True))
    own = ("profile", "anchor", "dampers") if r["means"] == "all" else (r["means"],)
    x = np.asarray(r["x"], float)
    if x.size != sum(sizes[m] for m in own):
        raise ValueError(f"{r['means']}: x has {x.size} entries, the setup expects {[sizes[m] for m in own]}")
    parts, i = {}, 0
    for m in own:
        parts[m], i = x[i : i + sizes[m]], i + sizes[m]
    return np.concatenate([parts.get(m, np.zeros(sizes[m])) for m in setup.means])


rebuilt = {}
for name, r in records.items():
    if (r["latitude_deg"], r["speed_m_s"]) != (LAT, SPEED):
        continue  # (the re-optimised designs at other latitudes and speeds: in the table only)
    setup = setup_for(r)
    x = full_x(r, setup)
    climber, supp = design_at(jnp.asarray(x), setup)
    # the rebuild is the stored design: same profile coefficients (and damper coefficients, where stored)
    p = climber.profile
    np.testing.assert_allclose(p.sine, r["profile"]["sine"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(p.cosine, r["profile"]["cosine"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(float(p.stretch), r["profile"]["stretch"], rtol=1e-9, atol=1e-15)
    if "anchor_m" in r:  # the window (the trip time) differs a little between n = 10 and n = 100
        a = supp.anchor_motion
        for key, stored in r["anchor_m"].items():
            np.testing.assert_allclose(getattr(a, key), stored, rtol=1e-2, atol=1e-2 * np.max(np.abs(stored)))
    if "damper_coefficients_N_s_m" in r:
        stored_c = np.asarray(r["damper_coefficients_N_s_m"])
        np.testing.assert_allclose(np.sort(np.asarray(supp.dampers.coefficients))[-3:],
                                   np.sort(stored_c)[-3:], rtol=1e-9)
    rebuilt[name] = (setup, x, climber, supp)
print(f"rebuilt {len(rebuilt)} designs at n = {N_SMALL} in {time.perf_counter() - t0:.0f} s")

# %% [markdown]
# ## The climber's speed and distance, the paper's profile and the designs

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 3.4))
paper = next(iter(setups.values())).climber.profile
for label, prof in [("paper", paper)] + [(n, c.profile) for n, (_, _, c, _) in rebuilt.items()]:
    t = np.linspace(0.0, float(prof.end_time) * 1.001, 3001)
    v = np.asarray(jax.vmap(prof.speed)(t))
    h = np.asarray(jax.vmap(prof.travelled)(t))
    h_paper = np.asarray(jax.vmap(paper.travelled)(t))
    axes[0].plot(t / 3600, v, label=label)
    axes[1].plot(t / 3600, h / 1e3, label=label)
    axes[2].plot(t / 3600, (h - h_paper) / 1e3, label=label)
    print(f"{label}: trip {float(prof.travel_time) / 3600:.2f} h, V from {v.min():.1f} to {v.max():.1f} m/s, "
          f"distance {float(prof.travelled(prof.end_time)) / 1e3:,.1f} km")
axes[0].set(xlabel="t (h)", ylabel="V (m/s)", title="speed")
axes[1].set(xlabel="t (h)", ylabel="H (km)", title="distance along the tether")
axes[2].set(xlabel="t (h)", ylabel="H - H_paper (km)", title="distance, less the paper's")
axes[0].legend()
fig.tight_layout()
show(fig, "suppress_profiles")

# %% [markdown]
# ## The anchor's motion (designs that move it)

# %%
def moves(a) -> bool:
    return any(np.any(np.asarray(c) != 0) for c in (a.east_sine, a.east_cosine, a.north_sine, a.north_cosine))


moving = {n: s.anchor_motion for n, (_, _, _, s) in rebuilt.items() if s is not None and s.anchor_motion is not None
          and moves(s.anchor_motion)}
if moving:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    for name, a in moving.items():
        t = np.linspace(float(a.start_time), float(a.end_time), 2001)
        (e, nn), (de, dn) = jax.vmap(a.offsets_and_rates)(jnp.asarray(t))
        axes[0].plot(t / 3600, np.asarray(e) / 1e3, label=f"{name}: east")
        axes[0].plot(t / 3600, np.asarray(nn) / 1e3, "--", label=f"{name}: north")
        axes[1].plot(t / 3600, np.sqrt(np.asarray(de) ** 2 + np.asarray(dn) ** 2), label=name)
        off, spd = a.max_offset_and_speed()
        print(f"{name}: largest offset {off / 1e3:.3g} km (bound {a.max_offset / 1e3:g}), "
              f"speed {spd:.3g} m/s (bound {a.max_speed:g}), window {float(a.end_time) / 3600:.1f} h")
    axes[0].set(xlabel="t (h)", ylabel="offset (km)", title="anchor offsets")
    axes[1].set(xlabel="t (h)", ylabel="speed (m/s)", title="anchor speed")
    axes[0].legend()
    fig.tight_layout()
    show(fig, "suppress_anchor")
else:
    print("no stored design moves the anchor")

# %% [markdown]
# ## Trade curves (stored `docs/figures/trade_*.json`: `tether-jax suppress ... --trade`)
# The re-simulated residual against one bound, the others at their defaults.

# %%
trades = {path.stem: json.loads(path.read_text()) for path in sorted(FIGURES.glob("trade_*.json"))}
if trades:
    fig, axes = plt.subplots(len(trades), 2, figsize=(11, 3.4 * len(trades)), squeeze=False)
    for row, (name, t) in zip(axes, trades.items(), strict=True):
        bound = t["trade"]
        pts = sorted(t["points"], key=lambda r: r[bound])
        v = [r[bound] for r in pts]
        for ax, key in zip(row, ("lateral", "vertical"), strict=True):
            ax.plot(v, [r[f"residual_{key}_final_km"] for r in pts], "o-", label="design")
            ax.axhline(pts[0][f"residual_{key}_initial_km"], ls="--", color="gray", label="no suppression")
            ax.set(xscale="log" if min(v) > 0 else "linear", xlabel=f"--{bound}", ylabel=f"residual {key} (km)", title=f"{name}: {key}")
            ax.legend()
        for r in pts:
            print(f"{name}: --{bound} {r[bound]:g}: lateral {r['residual_lateral_final_km']:.3g} km, vertical "
                  f"{r['residual_vertical_final_km']:.3g} km, anchor {r['anchor_max_offset_km']:.3g} km "
                  f"{r['anchor_max_speed_m_s']:.3g} m/s, dampers {r['damper_mass_kg']:.3g} kg, "
                  f"trip {r['trip_time_h']:.2f} h")
    fig.tight_layout()
    show(fig, "suppress_trades")
else:
    print("no stored trade curve")

# %% [markdown]
# ## One traced climb at n = 10 (the pipeline, not the size of the gain)
# A forward evaluation of the objective's climb (`climb_outputs`, ros2w at
# 400 s steps, 10 h parked) at x = 0 and at each stored design, one
# compilation for all. It is not `evaluate(x, setup)`: that takes the
# reverse-mode gradient as well, whose compilation took 214 s on this
# 2-core machine, against about 45 s for the forward climb alone. The
# designs were made at n = 100 over 140 h, so at n = 10 over 10 h only the
# direction of the change is meaningful.

# %%
@eqx.filter_jit
def rms(x, setup):
    climber, supp = design_at(x, setup)
    out = climb_outputs(setup.params, climber, setup.problem, suppression=supp)
    return out.residual_rms_lateral, out.residual_rms_vertical, out.successful


t0 = time.perf_counter()
# one compilation per K; the smoke run takes the designs of the first K only
for (k, _), setup in list(setups.items())[: 1 if SMOKE else None]:
    runs = [("x = 0", np.zeros(sum(setup.sizes)))] + [(n, x) for n, (s, x, _, _) in rebuilt.items() if s is setup]
    for label, x in runs:
        lat, ver, ok = rms(jnp.asarray(x), setup)
        if not bool(ok):
            raise RuntimeError(f"the traced climb at n = {N_SMALL} failed for {label}")
        print(f"K = {k}, {label}: RMS lateral {float(lat) / 1e3:.3f} km, vertical {float(ver) / 1e3:.3f} km")
print(f"({time.perf_counter() - t0:.0f} s)")

# %% [markdown]
# ## What the physics says (30 deg, 50 m/s; docs/suppression.md has every number)
#
# - **The harmonics decide what a means can reach.** The series live on the
#   204 h climb; with K = 3 (the designs named without `k18`) their content
#   stops at periods of 68 h, and the vertical swing is the 23.6 h in-plane
#   pendular mode: no K = 3 design moved it by more than a few per cent.
#   With K = 18 (the default now) the anchor alone takes both swings to
#   about a tenth (n = 100: 1.79 / 1.34 km; n = 250 re-simulated at n = 1000:
#   1.65 / 1.07 km), with about 4.3 km of travel at 0.2 m/s.
# - **All three at n = 250, re-simulated at n = 1000** (24 iterations):
#   lateral 93.78 -> 1.67 km, vertical 13.23 -> 1.08 km, both below 10 % of
#   today; the profile's stretch stays at 0 and the dampers weigh 16 kg: the
#   anchor does the work.
# - **The climber's motion alone** (K = 18, box 0.02 v_c T): lateral -24.5 %,
#   vertical -36.6 % before the engine stops the search (a design whose
#   climber backs over a node is beyond the traced plan). Off the equator
#   the climb reaches the out-of-plane (north-south) swing; on the equator it
#   leaves none to reach.
# - **Trade curves** (above): the anchor's travel binds up to about 4.3 km;
#   the vertical swing needs about 0.2 m/s of platform speed, the lateral
#   one 3 cm/s; dampers need mass (1000 kg on the counterweight's spring
#   halve the lateral swing, harvesting 3.6e4 J: mass and dissipation not
#   separated).
# - **Other cases** need their own design: the 30 deg design is worse than
#   nothing at 0 and 15 deg; re-optimised, about a kilometre is left there,
#   and at 100 m/s 8.6 / 4.9 km with the whole 10 km of travel.
