# %% [markdown]
# # A climber on the tether: the story of the paper's Figs. 15-22
#
# A 1000 kg climber leaves 0.1 km up a tether anchored at 30 deg N, tracks the
# paper's half-sine speed profile at 50 m/s with a PI controller, stops where
# the tether reaches the GEO radius, and stays parked for 140 h. We follow
# the climber, the tether's shape and the counterweight's residual swing, and
# check the energy bookkeeping. `SMOKE_TEST=1` shrinks it for CI (n = 10, a
# fast climber).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj
from tether_jax.studies import climb_plots

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 10 if SMOKE else 1000
speed = 1000.0 if SMOKE else 50.0
params = tj.TetherParams(n_segments=n)
eq = tj.solve_equilibrium(params, 30.0)
climber = tj.paper_climber(eq, params, speed=speed, accel_distance=500.0 * speed)
print(
    f"H_f = {float(climber.profile.distance) / 1e3:.0f} km to the GEO radius; "
    f"climb time {float(climber.profile.travel_time) / 3600:.2f} h"
)

# %% [markdown]
# ## The climb (about a minute at n = 1000 with the native kernel)

# %%
c = tj.climb(params, eq, climber, residual_time=(10 if SMOKE else 140) * 3600.0)
for key, value in c.summary().items():
    print(f"{key:32s} {value}")

# %% [markdown]
# ## The controller tracks the profile (Fig. 15's check)
#
# The speed relative to the tether, V_e, against the profile V. Off the
# equator the chord tangent turns at each node, so V_e swings briefly at
# every crossing (the paper's "speed oscillation").

# %%
fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
t_h = c.ts / 3600
ax[0].plot(t_h, c.track["relative_speed"][:, 0], label="V_e")
ax[0].plot(t_h, c.track["target_speed"][:, 0], "--", label="V")
ax[0].set_ylabel("speed along the tether (m/s)")
ax[0].legend()
ax[1].plot(t_h, c.track["drive"][:, 0] / 1e3)
ax[1].set(xlabel="time (h)", ylabel="drive force (kN)")
plt.show()

# %% [markdown]
# ## The counterweight swings: during the climb and after (Figs. 19, 22)
#
# Lateral is east-west (y); vertical is in the meridian plane, normal to the
# anchor-counterweight line. After arrival the swing is the free tether's
# pendular modes: the periods match the modal analysis.

# %%
climb_plots.plot_response({"30 deg": c}, "/tmp/response.png")
modes = tj.modal_analysis(params, eq, 2)
print(
    "residual periods (h):",
    round(c.residual_period("lateral") / 3600, 2),
    round(c.residual_period("vertical") / 3600, 2),
    "modal:",
    np.round(np.asarray(modes.periods_h), 2),
)
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(t_h, c.counterweight_lateral / 1e3, label="lateral")
ax.plot(t_h, c.counterweight_vertical / 1e3, label="vertical")
ax.axvline(c.arrival_times[0] / 3600, color="0.6", ls="--")
ax.set(xlabel="time (h)", ylabel="counterweight (km)")
ax.legend()
plt.show()

# %% [markdown]
# ## The tether's shape, from equilibrium (Figs. 20-21)
#
# A km of deflection on a 100,000 km tether: drawn as the deflection against
# the distance along the anchor-counterweight line, one curve per hour.

# %%
along, defl = climb_plots.projections(c, "lateral", relative="line")
fig, ax = plt.subplots(figsize=(5, 5))
for i in range(0, len(c.snapshot_ts), 2):
    ax.plot(defl[i] / 1e3, along / 1e6, color=plt.cm.viridis(i / len(c.snapshot_ts)), lw=0.7)
ax.set(
    xlabel="lateral deflection relative to the anchor-counterweight line (km)",
    ylabel="distance along the line (1000 km)",
)
plt.show()

# %% [markdown]
# ## Energy bookkeeping
#
# The Jacobi integral of tether plus climber changes by the drive's work. The
# coupling law (MODEL.md 6) keeps forces to first order in the kink, so the
# balance closes to within the climber's kink energy, not to round-off.

# %%
from tether_jax.physics.climber import kink_energy  # noqa: E402

balance = np.max(np.abs(c.energy_balance))
work = c.track["drive_work"][-1, 0]
print(
    f"drive work {work:.4g} J; energy balance {balance:.3g} J ({balance / work:.1e} of it); "
    f"kink energy {kink_energy(params, eq, climber):.3g} J"
)
assert balance < 10 * kink_energy(params, eq, climber)
