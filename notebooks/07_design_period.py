# %% [markdown]
# # Period design by gradients
#
# Two design variables, the tether length L (the counterweight that closes
# the uniform-stress equilibrium follows) and the design stress sigma0, at a
# fixed anchor tension of 300 kN. The periods are `tj.mode_periods`,
# differentiable through the equilibrium; SciPy's SLSQP first finds the
# shortest fundamental period the design box can reach, then the least mass
# at the target. Which of the first seven modes can a design move away from
# the solar and lunar forcing lines (24, 24.84, 12, 12.42 h), and which does
# the physics pin? `SMOKE_TEST=1` shrinks it for CI; docs/design.md has the numbers.

# %%
import json
import os
import pathlib
import tempfile

import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj
from tether_jax.studies import design_plots

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 20 if SMOKE else 1000
n_grid = 20 if SMOKE else 100
LAT = 0.0
BOX = dict(length_bounds=(0.5e8, 1.2e8), stress_bounds=(45e9, 70e9)) if SMOKE else {}
FIGURES = (
    pathlib.Path(tempfile.mkdtemp())
    if SMOKE
    else pathlib.Path(__file__).resolve().parents[1] / "docs" / "figures"
)

# %% [markdown]
# ## The fundamental period over the design box
# A grid at n = 100 (coarser than the design, to show the shape): the period
# has a minimum in L, and falls with sigma0 only slowly, while the mass falls
# steeply with both.

# %%
lengths = np.linspace(0.5e8, 1.2e8 if SMOKE else 1.5e8, 2 if SMOKE else 8)
stresses = np.linspace(45e9 if SMOKE else 30e9, 70e9, 2 if SMOKE else 6)
P = np.zeros((stresses.size, lengths.size))
M = np.zeros_like(P)
for i, s in enumerate(stresses):
    for j, L in enumerate(lengths):
        p = tj.TetherParams(n_segments=n_grid, length=L, design_stress=s, anchor_area=300e3 / s)
        eq = tj.solve_equilibrium(p, LAT)
        P[i, j] = tj.modal_analysis(p, eq, 1).periods_h[0]
        M[i, j] = float(eq.tether_mass + eq.counterweight_mass)
print("fundamental period (h), rows sigma0 (GPa), columns L (1000 km)")
print("        " + " ".join(f"{L / 1e6:7.0f}" for L in lengths))
for s, row in zip(stresses, P, strict=True):
    print(f"{s / 1e9:6.1f}  " + " ".join(f"{v:7.2f}" for v in row))

# %% [markdown]
# ## Target 100 h (the example)

# %%
r100 = tj.design.design_period(n, LAT, 100.0, **BOX)
mp = r100["minimum_period"]
print(
    f"reachable: {r100['reachable']}; shortest fundamental in the box {mp['period_h']:.3f} h at "
    f"L = {mp['length_m'] / 1e3:,.0f} km, sigma0 = {mp['design_stress_pa'] / 1e9:.1f} GPa "
    f"({mp['iterations']} iterations; resolved {r100['objective_resolved']:.3f} h)"
)

# %% [markdown]
# ## A reachable target: 130 h for the least mass

# %%
r = tj.design.design_period(n, LAT, 130.0, **BOX)
d = r["design"]
print(
    f"mass {r['objective_initial']:.6g} -> {r['objective_final']:.6g} kg (resolved {r['objective_resolved']:.6g}); "
    f"L = {d['length_m'] / 1e3:,.0f} km, sigma0 = {d['design_stress_pa'] / 1e9:.2f} GPa, "
    f"period {r['constraints']['period_h']:.6f} h (resolved {r['constraints']['period_resolved_h']:.6f}), "
    f"{r['iterations']} iterations, {r['wall_s']:.1f} s"
)
for m in r["modes"]:
    print(
        f"mode {m['mode']}: {m['period_h']:8.3f} h  dP/dL {m['dperiod_dlength_h_per_1000km']:+.4f} h/1000 km  "
        f"dP/dsigma {m['dperiod_dstress_h_per_gpa']:+.4f} h/GPa  box {m['box_min_h']:.3f}-{m['box_max_h']:.3f} h  "
        f"nearest {m['nearest_forcing']} ({m['separation']:+.1%}){'  PINNED' if m['pinned'] else ''}"
    )
design_plots.plot_period(r, FIGURES / "design_period_modes.png")
if not SMOKE:  # the numbers docs/design.md quotes
    out = FIGURES.parent / "design"
    out.mkdir(exist_ok=True)
    for name, res in (("period_100h", r100), ("period_130h", r)):
        (out / f"{name}_n{n}.json").write_text(json.dumps(res, indent=1))

# %% [markdown]
# ## Figure: the period map, the shortest-period and the least-mass designs

# %%
fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
cs = ax.contour(lengths / 1e6, stresses / 1e9, P, levels=12, cmap="viridis")
ax.clabel(cs, fmt="%.0f h", fontsize=7)
cm = ax.contour(lengths / 1e6, stresses / 1e9, M / 1e6, levels=8, colors="0.6", linestyles=":")
ax.clabel(cm, fmt="%.1f kt", fontsize=6)
ax.plot(r["start"]["length_m"] / 1e6, r["start"]["design_stress_pa"] / 1e9, "ko", label="start (the paper's)")
ax.plot(
    mp["length_m"] / 1e6, mp["design_stress_pa"] / 1e9, "r^", ms=9, label=f"shortest: {mp['period_h']:.1f} h"
)
ax.plot(d["length_m"] / 1e6, d["design_stress_pa"] / 1e9, "b*", ms=12, label="least mass at 130 h")
ax.set(
    xlabel="tether length L (1000 km)",
    ylabel="design stress (GPa)",
    title=f"fundamental period (lines, n = {n_grid}), mass (dotted, 1e6 kg)\ndesigns at n = {n}, {LAT:g} deg",
)
ax.legend(loc="lower right", fontsize=7)
fig.savefig(FIGURES / "design_period.png")
