# %% [markdown]
# # Nonlinear simulation of the free tether
#
# Start the tether along one of its modes and watch the full nonlinear model
# (tension-only springs, gravity, the rotating frame) swing; check the
# period against the modal analysis and the Jacobi integral against its
# start. Long runs are chunked and can resume from a checkpoint folder.
# `SMOKE_TEST=1` shrinks it for CI.

# %%
import os
import tempfile

import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 30 if SMOKE else 1000
params = tj.TetherParams(n_segments=n)
eq = tj.solve_equilibrium(params, 30.0)
modes = tj.modal_analysis(params, eq, 2)

# %% [markdown]
# ## 100 m along mode 2 (north-south pendular), two days

# %%
shape = np.real(np.asarray(modes.shapes[1]))
start = 100.0 * shape / np.max(np.linalg.norm(shape, axis=1))
ckpt = tempfile.mkdtemp(prefix="tether_ckpt_")
sim = tj.simulate(params, eq, 48 * 3600.0, displacement=start, run=tj.RunOptions(checkpoint_dir=ckpt))
print(
    sim.stats["steps"],
    "steps,",
    f"{sim.stats['solve_time_s']:.1f} s;",
    f"Jacobi drift {sim.jacobi_drift:.1e}",
)

# %%
ts = np.asarray(sim.ts)
cw = np.asarray(sim.counterweight_displacement)
proj = np.asarray(sim.displacements).reshape(len(ts), -1) @ start[np.asarray(sim.node_indices)].ravel()
i = np.where(np.diff(np.sign(proj)) != 0)[0]
crossings = ts[i] - proj[i] * (ts[i + 1] - ts[i]) / (proj[i + 1] - proj[i])
period = 2 * np.mean(np.diff(crossings)) / 3600
print(f"period: simulated {period:.4f} h, modal {modes.periods_h[1]:.4f} h")
assert abs(period / modes.periods_h[1] - 1) < 5e-3

fig, ax = plt.subplots(figsize=(8, 3), constrained_layout=True)
ax.plot(ts / 3600, cw[:, 2], label="counterweight dz")
ax.set(xlabel="time (h)", ylabel="m")
ax.legend()

# %% [markdown]
# ## Resume: the same call with the same folder reads the finished chunks back

# %%
again = tj.simulate(params, eq, 48 * 3600.0, displacement=start, run=tj.RunOptions(checkpoint_dir=ckpt))
assert np.array_equal(np.asarray(again.displacements), np.asarray(sim.displacements))
print("resumed from", ckpt, "identical:", True)
