"""The longest climb (30 deg, 50 m/s, n = 1000) with and without the lunisolar tides.

Runs three simulations, checkpointed under OUT (default ./tides_climb_out), so an
interrupted run resumes: the climb without tides (native kernel, ~1-4 min),
the climb with the tides from the 2026 March equinox (pure JAX, ~9 min on a
loaded 2-core machine) and the free tether with the same tides over the same
span (~2 min). Writes tides_climb.json and fig_tides_climb.png beside this file.

    PYTHONPATH=. python3 docs/perturbations/tides_climb.py [OUT]

Linearity check: the climb with tides minus the climb without should equal the
tides' response of the free tether (both perturbations are small against the
tether's tension); the JSON reports the largest difference.
"""

import json
import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tether_jax as tj  # noqa: E402

HERE = pathlib.Path(__file__).parent
OUT = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "tides_climb_out")
EPOCH = "2026-03-20T00:00"

results, climbs = {}, {}
for label, tides in (("tides off", None), ("tides on", tj.Tides.at(EPOCH))):
    p = tj.TetherParams(n_segments=1000, tides=tides)
    eq = tj.solve_equilibrium(p, 30.0)
    t0 = time.time()
    c = tj.climb(
        p, eq, tj.paper_climber(eq, p, speed=50.0),
        run=tj.RunOptions(progress=True, checkpoint_dir=OUT / label.replace(" ", "_")),
    )
    s = c.summary()
    s.update(
        wall_total_s=time.time() - t0,
        native=c.stats["native"],
        tidal_work_J=float(c.track["tidal_work"][-1]) if tides is not None else 0.0,
        max_energy_imbalance_J=float(np.max(np.abs(c.energy_balance))),
    )
    results[label], climbs[label] = s, c
    print(label, json.dumps(s), flush=True)

on, off = climbs["tides on"], climbs["tides off"]
p = tj.TetherParams(n_segments=1000, tides=tj.Tides.at(EPOCH))
eq = tj.solve_equilibrium(p, 30.0)
t0 = time.time()
free = tj.simulate(
    p,
    eq,
    float(on.ts[-1]),
    save=tj.SaveOptions(chunk_duration=6 * 3600.0, saves_per_chunk=360),
    run=tj.RunOptions(checkpoint_dir=OUT / "free", progress=True),
)
cw_free = np.asarray(free.counterweight_displacement)
ts_free = np.asarray(free.ts)
vertical = np.asarray(on.vertical)
free_lat = np.interp(on.ts, ts_free, cw_free[:, 1])
free_vert = np.interp(on.ts, ts_free, cw_free @ vertical)
d_lat = on.counterweight_lateral - np.interp(on.ts, off.ts, off.counterweight_lateral)
d_vert = on.counterweight_vertical - np.interp(on.ts, off.ts, off.counterweight_vertical)
results["free tether with tides"] = {
    "wall_s": time.time() - t0,
    "native": free.stats["native"],
    "max_lateral_km": float(np.max(np.abs(free_lat)) / 1e3),
    "max_vertical_km": float(np.max(np.abs(free_vert)) / 1e3),
}
results["linearity"] = {
    "max_lateral_of_(on-off)_km": float(np.max(np.abs(d_lat)) / 1e3),
    "max_vertical_of_(on-off)_km": float(np.max(np.abs(d_vert)) / 1e3),
    "max_|(on-off)-free|_lateral_km": float(np.max(np.abs(d_lat - free_lat)) / 1e3),
    "max_|(on-off)-free|_vertical_km": float(np.max(np.abs(d_vert - free_vert)) / 1e3),
}
(HERE / "tides_climb.json").write_text(json.dumps(results, indent=1) + "\n")

fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
h = on.ts / 3600
for ax, name, series in ((axes[0], "lateral (east)", "counterweight_lateral"), (axes[1], "vertical", "counterweight_vertical")):
    ax.plot(off.ts / 3600, getattr(off, series) / 1e3, label="climb, no tides", lw=1)
    ax.plot(h, getattr(on, series) / 1e3, label="climb with tides", lw=1)
    ax.plot(h, (free_lat if "lat" in series else free_vert) / 1e3, label="free tether, tides only", lw=0.8, color="0.5")
    ax.axvline(float(np.max(on.arrival_times)) / 3600, color="k", ls=":", lw=0.8)
    ax.set_ylabel(f"counterweight {name} (km)")
axes[0].legend(fontsize=8, loc="lower left")
axes[1].set_xlabel("time (h); dotted: arrival at the GEO radius")
axes[0].set_title("30 deg N, 50 m/s, n = 1000; tides from " + EPOCH)
fig.tight_layout()
fig.savefig(HERE / "fig_tides_climb.png", dpi=110)
print(json.dumps(results["linearity"]))
