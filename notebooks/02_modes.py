# %% [markdown]
# # Modes of a nonequatorial space elevator
#
# The slow modes of the tether about its equilibrium (paper section III):
# periods, kinds, shapes, stability, and the derivative of a period with
# respect to the design, which is what sizing a counterweight for a target
# period needs. `SMOKE_TEST=1` shrinks it for CI.

# %%
import os

import jax
import matplotlib.pyplot as plt
import numpy as np

import tether_jax as tj

SMOKE = os.environ.get("SMOKE_TEST") == "1"
n = 40 if SMOKE else 1000
params = tj.TetherParams(n_segments=n)
eq = tj.solve_equilibrium(params, 30.0)

# %% [markdown]
# ## Periods, kinds, stability

# %%
res = tj.modal_analysis(params, eq, 7)
for k, (period, kind, re) in enumerate(zip(res.periods_h, res.kinds, res.real_parts, strict=True), 1):
    print(f"mode {k}: {period:8.3f} h  {kind:24s} real part {re:+.1e} 1/s")
print("stable:", res.stable)

# %% [markdown]
# ## Shapes: the displacement of every node, counterweight last

# %%
arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray(eq.positions), axis=0), axis=1))])
fig, ax = plt.subplots(figsize=(8, 3.5), constrained_layout=True)
for k in range(4):
    shape = np.asarray(res.shapes[k])
    ax.plot(arc / 1e6, np.linalg.norm(shape, axis=1), label=f"mode {k + 1} ({res.kinds[k]})")
ax.set(xlabel="distance along the tether (1000 km)", ylabel="|displacement| (max = 1)")
ax.legend()

# %% [markdown]
# ## A design derivative: how the longest period moves with the design
# `mode_periods` is differentiable through the equilibrium (implicit function
# theorem) and the eigenvalue problem (first-order perturbation).

# %%
grads = jax.grad(lambda p: tj.mode_periods(p, 30.0, 2)[0])(params)
for name in ("design_stress", "density", "length"):
    value = float(getattr(params, name))
    print(f"d ln P1 / d ln {name:13s} = {float(getattr(grads, name)) * value / res.periods_h[0]:+.3f}")
