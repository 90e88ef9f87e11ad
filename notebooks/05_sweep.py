# %% [markdown]
# # Sweeps: many cases as one compiled computation, labelled results
#
# `tj.sweep(what, cases)` runs every equilibrium, modal analysis or climb of a
# grid of cases as one vmapped, jit-compiled computation (the batch sharded
# over every device) and returns an `xarray.Dataset`: one variable per
# output, named dimensions, units, and the inputs in its attributes.
# Cases that cannot exist are marked (`feasible`, `status`, `reason`), not
# errors. `SMOKE_TEST=1` shrinks it for CI (n = 10, short fast climbs).

# %%
import os
import tempfile

import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 10 if SMOKE else 1000
params = tj.TetherParams(n_segments=n)

# %% [markdown]
# ## Equilibria and modes over latitude (and design stress)
#
# A grid of latitudes up to 60 deg and two design stresses: the cases beyond
# each stress's maximum latitude are marked with the reason.

# %%
grid = tj.Grid(latitude_deg=np.arange(0.0, 61.0, 10.0), design_stress=[60e9, 70e9])
eqs = tj.sweep("equilibrium", grid, params)
print(eqs.status.to_pandas())
print(str(eqs.reason.sel(latitude_deg=60.0, design_stress=60e9).values))

# %%
modes = tj.sweep("modal", grid, params, n_modes=4, shapes=False)
fig, ax = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
for stress in grid.axes["design_stress"]:
    one = eqs.sel(design_stress=stress)
    ax[0].plot(one.latitude_deg, one.mass_ratio, "o-", label=f"{stress / 1e9:g} GPa")
    for mode in modes.mode.values:
        per = modes.period_h.sel(design_stress=stress, mode=mode)
        ax[1].plot(per.latitude_deg, per, "o-", ms=3, label=f"{stress / 1e9:g} GPa, mode {mode}")
ax[0].set(xlabel="latitude (deg)", ylabel="m_c / m_tether")
ax[0].legend()
ax[1].set(xlabel="latitude (deg)", ylabel="period (h)", yscale="log")
plt.show()

# %% [markdown]
# The batch equals the one-by-one analysis (tested case by case in
# `tests/test_sweep.py`); here one case again (at full size only: under
# SMOKE it would add two compilations):

# %%
if not SMOKE:
    eq30 = tj.solve_equilibrium(params, 30.0)
    one = tj.modal_analysis(params, eq30, 4)
    np.testing.assert_allclose(
        modes.period_h.sel(latitude_deg=30.0, design_stress=60e9), one.periods_h, rtol=1e-9
    )
    print("periods at 30 deg (h):", np.round(one.periods_h, 4))

# %% [markdown]
# ## A climb sweep: latitude x speed (the paper's Figs. 22 and 26 in one call)
#
# Every case's climb in one batch; each case switches contact springs on its
# own. Under SMOKE the climbers are fast (1000 m/s with a 500 km ramp) and the
# run is short; the full size is the paper's 50, 80, 100 m/s at 0-30 deg
# with 140 h parked (hours of CPU: run it on a GPU or with patience).

# %%
if SMOKE:
    climb_grid = tj.Grid(latitude_deg=[0.0, 30.0], speed=[1000.0, 1300.0])
    options = dict(accel_distance=5e5, t1=12 * 3600.0, progress=False)
else:
    climb_grid = tj.Grid(latitude_deg=[0.0, 10.0, 20.0, 30.0], speed=[50.0, 80.0, 100.0])
    options = dict(progress=True)
climbs = tj.sweep("climb", climb_grid, params, **options)
print(climbs.climb_status.to_pandas())
print((climbs.residual_lateral_amplitude / 1e3).to_pandas().round(3))

# %%
fig, ax = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
for speed in climb_grid.axes["speed"]:
    one = climbs.sel(speed=speed)
    ax[0].plot(one.latitude_deg, one.residual_lateral_amplitude / 1e3, "o-", label=f"{speed:g} m/s")
for lat in climb_grid.axes["latitude_deg"]:
    one = climbs.sel(latitude_deg=lat)
    ax[1].plot(one.speed, one.residual_lateral_amplitude / 1e3, "o-", label=f"{lat:g} deg")
ax[0].set(xlabel="latitude (deg)", ylabel="residual lateral amplitude (km)", title="Fig. 22")
ax[1].set(xlabel="speed (m/s)", ylabel="residual lateral amplitude (km)", title="Fig. 26")
for a in ax:
    a.legend()
plt.show()

# %% [markdown]
# The counterweight's lateral motion of every case, straight from the dataset:

# %%
fig, ax = plt.subplots(figsize=(8, 3.5), constrained_layout=True)
for lat in climb_grid.axes["latitude_deg"]:
    for speed in climb_grid.axes["speed"]:
        x = climbs.counterweight_lateral.sel(latitude_deg=lat, speed=speed)
        ax.plot(climbs.time / 3600, x / 1e3, label=f"{lat:g} deg, {speed:g} m/s")
ax.set(xlabel="time (h)", ylabel="counterweight lateral (km)")
ax.legend()
plt.show()

# %% [markdown]
# ## Saved with its inputs, read back

# %%
with tempfile.TemporaryDirectory() as folder:
    path = os.path.join(folder, "climbs.nc")
    tj.save_sweep(climbs, path)
    back = tj.load_sweep(path)
    print(
        f"{os.path.getsize(path) / 1e6:.2f} MB;", {k: back.attrs[k] for k in ("what", "tether_jax_version")}
    )
    np.testing.assert_array_equal(back.counterweight_lateral.values, climbs.counterweight_lateral.values)
