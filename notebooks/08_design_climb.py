# %% [markdown]
# # Climb design: a speed profile that leaves the counterweight quieter (issue 12)
#
# The paper's climber (1000 kg, 50 m/s, 30 deg N, from 0.1 km to the GEO
# radius) leaves the counterweight swinging by about a hundred km after it
# parks. Here the cruise of its half-sine profile is shaped by smooth
# zero-mean harmonics (`tj.ShapedSpeedProfile`: the ramps, the distance and
# the trip time stay the paper's), and SciPy's SLSQP, fed with JAX
# gradients through the climb (the Rosenbrock-W engine's reverse mode, at
# n = 250), picks the coefficients that minimise the residual oscillation,
# with the cruise speed kept within 0.25-2 v_c. The
# optimum is then re-simulated from scratch by `tj.climb` at n = 1000.
#
# `SMOKE_TEST=1` (CI): instead of optimising (minutes), evaluate the stored
# optimum (docs/figures/design_climb.json) against the paper's profile at
# n = 10 with a fast climber, one compiled forward solve.

# %%
import json
import os
import pathlib

import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj
from tether_jax.design.climb import climb_case, design_climb

SMOKE = os.environ.get("SMOKE_TEST") == "1"
HERE = pathlib.Path(__file__).resolve().parent if "__file__" in globals() else pathlib.Path.cwd()
STORED = HERE.parent / "docs" / "figures" / "design_climb.json"

# %% [markdown]
# ## The design (n = 250; `--segments 1000` finds the same optimum)

# %%
if SMOKE and STORED.exists():
    report = json.loads(STORED.read_text())
elif SMOKE:  # no stored result: a placeholder design (small shape coefficients), to run the pipeline
    report = {
        "n_segments": 0, "objective_initial": float("nan"), "objective_final": float("nan"),
        "objective_resolved": float("nan"), "iterations": 0, "wall_s": 0.0,
        "sine": [0.02, 0.0], "cosine": [0.0, 0.0], "constraints": {},
    }
else:
    # the default: n = 250 on the Rosenbrock-W engine, reverse gradients, SLSQP (about 15 min here)
    report = design_climb(latitude=30.0, resimulate_segments=1000)
print(
    f"n = {report['n_segments']}: residual {report['objective_initial'] / 1e3:.4g} km (paper) -> "
    f"{report['objective_final'] / 1e3:.4g} km (optimum), re-simulated {report['objective_resolved'] / 1e3:.4g} km; "
    f"{report['iterations']} iterations, {report['wall_s']:.0f} s"
)
print("coefficients: sine", np.round(report["sine"], 4), "cosine", np.round(report["cosine"], 4))
print("constraints:", {k: round(v, 4) if isinstance(v, float) else v for k, v in report["constraints"].items()})
print("active at the optimum:", report.get("active"), "interior:", report.get("interior"))

# %% [markdown]
# ## The cruise speed, paper and optimum

# %%
base = tj.SpeedProfile(distance=1.0, cruise_speed=1.0, accel_distance=1e-3, decel_time=1e-3)
shaped = tj.ShapedSpeedProfile(base, np.asarray(report["sine"]), np.asarray(report["cosine"]))
u = np.linspace(0.0, 1.0, 401)
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(u, np.ones_like(u), label="paper")
ax.plot(u, 1.0 + np.asarray(shaped.modulation(u)), label="optimum")
ax.set(xlabel="fraction of the cruise", ylabel="V / v_c")
ax.legend()
plt.show()

# %% [markdown]
# ## The same coefficients on a small, fast case (what CI runs)
#
# A 1000 m/s climber to GEO at n = 10 (a 10 h trip, parked 10 h): the design
# was made for 50 m/s, so this only checks the pipeline (one forward solve
# per profile), not the size of the gain.

# %%
if SMOKE:
    params, climber, problem = climb_case(
        10, 30.0, speed=1000.0, harmonics=len(report["sine"]), residual_time=10 * 3600.0, saves=100
    )
    import equinox as eqx
    import jax

    run = jax.jit(lambda c: tj.climb_outputs(params, c, problem).residual_rms)
    for name, (s, c) in {
        "paper": (np.zeros(len(report["sine"])), np.zeros(len(report["sine"]))),
        "optimum": (report["sine"], report["cosine"]),
    }.items():
        cl = eqx.tree_at(lambda x: (x.profile.sine, x.profile.cosine), climber, (np.asarray(s), np.asarray(c)))
        print(f"{name}: residual_rms {float(run(cl)) / 1e3:.4g} km (n = 10, 1000 m/s)")

# %% [markdown]
# ## Re-simulated at n = 1000 by `tj.climb`

# %%
sim = report.get("resimulated")
if sim:
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for name in ("paper", "optimum"):
        s = sim[name]["series"] if "series" in sim[name] else None
        print(
            f"{name}: residual_rms {sim[name]['residual_rms'] / 1e3:.4g} km, half peak-to-peak lateral "
            f"{sim[name]['residual_amplitude_lateral'] / 1e3:.4g} km, vertical "
            f"{sim[name]['residual_amplitude_vertical'] / 1e3:.4g} km"
        )
        if s:
            ax.plot(s["t_h"], np.asarray(s["lateral_m"]) / 1e3, label=f"{name}: lateral")
            ax.plot(s["t_h"], np.asarray(s["vertical_m"]) / 1e3, "--", label=f"{name}: vertical")
    ax.set(xlabel="hours after arrival", ylabel="counterweight (km)")
    ax.legend(ncol=2)
    plt.show()
    print(f"improvement at n = {sim['n_segments']}: {100 * sim['improvement']:.1f} %")
