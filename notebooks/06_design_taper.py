# %% [markdown]
# # Taper design by gradients
#
# The cross-section areas of the tether (one per spring boundary, n + 1 of
# them) are free; SciPy's SLSQP minimises tether plus counterweight mass at a
# fixed anchor tension with every stress at most sigma_max, fed with the
# reverse-mode gradient of the mass and the forward-mode Jacobian of the
# stresses, both through the implicit root find of `tether_jax.equilibrium.taper.solve_taper`.
# Then the same with a parked climber, a point load the classical
# uniform-stress formula has no place for. `SMOKE_TEST=1` shrinks it for CI.
# See docs/design.md for the method and the numbers.

# %%
import json
import os
import pathlib
import tempfile

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj
from tether_jax.design.taper import uniform_stress_vertex
from tether_jax.studies import design_plots

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 12 if SMOKE else 1000
LAT = 30.0
FIGURES = (
    pathlib.Path(tempfile.mkdtemp())
    if SMOKE
    else pathlib.Path(__file__).resolve().parents[1] / "docs" / "figures"
)

# %% [markdown]
# ## The tether alone
# The start is the uniform-stress taper at 0.8 sigma_max (feasible and
# heavier). The optimum lands on the vertex where every spring is at
# sigma_max, the uniform-stress taper, and its KKT multipliers are all
# positive: the classical optimum for a tether alone is also the optimum
# for tether plus counterweight at a fixed length.

# %%
r = tj.design.design_taper(n, LAT, max_iterations=300)
u = r["uniform_stress"]
print(
    f"n = {n}, {LAT} deg: mass {r['objective_initial']:.6g} -> {r['objective_final']:.6g} kg "
    f"(resolved {r['objective_resolved']:.6g}), {r['iterations']} SLSQP iterations, {r['wall_s']:.1f} s"
)
print(
    f"stress / sigma_max in [{r['constraints']['min_stress_over_sigma_max']:.9f}, "
    f"{r['constraints']['max_stress_over_sigma_max']:.9f}], {r['constraints']['active']} of "
    f"{r['constraints']['count']} active"
)
print(
    f"optimum / uniform-stress taper - 1 = {u['optimum_over_vertex_minus_1']:.2e}, "
    f"largest area deviation {u['max_area_deviation']:.2e}"
)
print(
    f"multipliers (kg per unit relative stress allowance): min {u['multipliers_min_kg']:.4g}, "
    f"max {u['multipliers_max_kg']:.4g}, sum {u['multipliers_sum_kg']:.6g}"
)
design_plots.plot_taper(r, FIGURES / "design_taper.png")

# %% [markdown]
# The multipliers add up to the mass saved per unit relative raise of
# sigma_max (the envelope theorem): the anchor springs carry most of it.

# %%
lam_share = u["multipliers_max_kg"] / u["multipliers_sum_kg"]
print(f"largest single multiplier: {lam_share:.1%} of the sum")

# %% [markdown]
# ## A parked climber
# A climber of 1000 kg parked 10,000 km up the tether. The classical taper
# overloads every spring above it; the optimum is again all-active (uniform
# stress with a step at the climber), and the mass it costs is several times
# the climber's own.

# %%
rc = tj.design.design_taper(n, LAT, climber_mass=1000.0, climber_height=1.0e7, max_iterations=300)
uc = rc["uniform_stress"]
extra = rc["objective_final"] - uc["classical_mass"]
print(
    f"classical taper with the climber: stress up to {uc['classical_max_stress_over_sigma_max']:.6f} sigma_max"
)
print(
    f"optimum: {rc['objective_final']:.6g} kg ({rc['iterations']} iterations), {extra:.5g} kg more than "
    f"without the climber: {extra / 1000.0:.3g} kg per kg of climber"
)
print(
    f"optimum vs all-active vertex: {uc['optimum_over_vertex_minus_1']:.2e}, multipliers min {uc['multipliers_min_kg']:.4g}"
)
design_plots.plot_taper(rc, FIGURES / "design_taper_climber.png")

# %% [markdown]
# ## What a parked kilogram costs, by height
# The optimum is the all-active vertex (above), so the cost at other heights
# comes from the fixed-point iteration A_j <- |T_j| / sigma_max alone. Below
# GEO the climber's weight adds tension that the whole taper above carries;
# above GEO it pulls outward and replaces counterweight.

# %%
params = tj.TetherParams(n_segments=n)
tension = float(params.design_stress * params.anchor_area)
base = tj.solve_equilibrium(params, LAT)
m0 = float(base.tether_mass + base.counterweight_mass)
heights = np.linspace(0.05, 0.95, 4 if SMOKE else 19) * float(params.length)
cost = []
for h in heights:
    a, _ = uniform_stress_vertex(
        params, LAT, tension, 60e9, (jnp.asarray(1000.0), jnp.asarray(h)), base.areas
    )
    eq = tj.solve_taper(params, a, LAT, tension, climber_mass=1000.0, climber_height=h)
    cost.append((float(eq.total_mass) - m0) / 1000.0)
fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
ax.plot(heights / 1e6, cost, "o-")
ax.axhline(0, color="k", lw=0.6)
ax.set(
    xlabel="climber's distance from the anchor (1000 km)", ylabel="tether + counterweight per kg parked (kg)"
)
for h, c in zip(heights, cost, strict=True):
    print(f"{h / 1e6:6.1f} Mm: {c:+8.3f} kg/kg")
fig.savefig(FIGURES / "design_taper_climber_cost.png")
if not SMOKE:  # the numbers docs/design.md quotes
    out = FIGURES.parent / "design"
    out.mkdir(exist_ok=True)
    for name, res in (("taper", r), ("taper_climber", rc)):
        (out / f"{name}_n{n}.json").write_text(json.dumps(res, indent=1))
    sweep = dict(n_segments=n, climber_mass_kg=1000.0, heights_m=heights.tolist(), cost_kg_per_kg=cost)
    (out / f"taper_climber_cost_n{n}.json").write_text(json.dumps(sweep, indent=1))
