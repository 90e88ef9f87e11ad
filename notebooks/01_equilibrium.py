# %% [markdown]
# # Equilibrium of a nonequatorial space elevator
#
# This notebook (a jupytext percent script: open it in Jupyter with jupytext,
# or `jupytext --to ipynb notebooks/01_equilibrium.py`) shows the
# uniform-stress equilibrium of Wang et al. (2018), the droop angle, the
# maximum reachable latitude, a latitude sweep with `vmap`, and a design
# gradient. `SMOKE_TEST=1` shrinks it for CI.

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 50 if SMOKE else 1000
params = tj.TetherParams(n_segments=n)

# %% [markdown]
# ## One anchor latitude
# The solver returns positions, areas, masses, springs, the counterweight and
# diagnostics. The force residual is the largest nodal force imbalance over
# the anchor tension.

# %%
eq = tj.solve_equilibrium(params, 30.0)
print(f"droop angle     {float(eq.droop_angle_deg):.3f} deg")
print(f"counterweight   {float(eq.counterweight_mass):.4g} kg, ratio {float(eq.mass_ratio):.4f}")
print(f"force residual  {float(eq.max_force_residual):.2e} of the anchor tension")
print(f"Newton steps    {int(eq.iterations)}")

# %% [markdown]
# ## The maximum latitude, and what happens beyond it

# %%
limit = float(tj.max_latitude(params))
print(f"maximum latitude at 60 GPa: {limit:.3f} deg")
try:
    tj.solve_equilibrium(params, limit + 1.0)
except tj.LatitudeError as err:
    print("LatitudeError:", err)

# %% [markdown]
# ## A sweep over latitude: one compiled computation

# %%
lats = jnp.linspace(-(limit - 0.5), limit - 0.5, 9 if SMOKE else 41)
eqs = jax.vmap(lambda lat: tj.solve_equilibrium(params, lat, throw=False))(lats)
assert bool(jnp.all(eqs.feasible))
fig, ax = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
ax[0].plot(lats, eqs.droop_angle_deg)
ax[0].set(xlabel="latitude (deg)", ylabel="droop angle (deg)")
ax[1].plot(lats, eqs.mass_ratio)
ax[1].set(xlabel="latitude (deg)", ylabel="m_c / m_tether")

# %% [markdown]
# ## A design gradient
# How much heavier must the counterweight be per GPa less design stress, at
# 30 deg? Implicit differentiation through the root find, checked against a
# central difference.


# %%
def counterweight(stress):
    p = tj.TetherParams(n_segments=n, design_stress=stress)
    return tj.solve_equilibrium(p, 30.0).counterweight_mass


g = jax.grad(counterweight)(60e9)
fd = (counterweight(60e9 + 1e6) - counterweight(60e9 - 1e6)) / 2e6
print(f"d m_c / d sigma0 = {float(g) * 1e9:.1f} kg/GPa (finite difference {float(fd) * 1e9:.1f})")
assert np.isclose(g, fd, rtol=1e-5)
