"""solve_equilibrium at n = 1000: first call (with compilation) and compiled,
against a NumPy/SciPy shooting solve of the same equations in the same run.

The baseline marches the same closed-form node recursion in a Python loop
(NumPy vectors) and finds the launch angle with ``scipy.optimize.brentq`` to
the same closure tolerance; both results are compared, so the ratio is at
equal accuracy.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
from scipy.optimize import brentq

MU, OMEGA, RE = 3.986004418e14, 7.2921150e-5, 6378.137e3


def numpy_march(theta, phi, n, sigma=60e9, E=1000e9, rho=1100.0, a1=5e-6, length=1e8):
    eps = sigma / E
    seg = length / n
    rest = np.r_[seg / 2, np.full(n - 1, seg), seg / 2]
    r = RE * np.array([np.cos(theta), 0.0, np.sin(theta)])
    e1 = np.array([np.cos(phi), 0.0, np.sin(phi)])
    area, tension = a1, sigma * a1 * e1
    r = r + rest[0] * (1 + eps) * e1
    pos = np.empty((n + 1, 3))
    for i in range(n):
        g = -MU * r / np.linalg.norm(r) ** 3 + OMEGA**2 * r * np.array([1.0, 1.0, 0.0])
        a = tension - 0.5 * rho * seg * area * g
        b = 0.5 * rho * seg * g
        qa, qb, qc = b @ b - sigma**2, -2 * a @ b, a @ a
        s = np.sqrt(qb * qb - 4 * qa * qc)
        area = (qb + s) / (-2 * qa) if qb >= 0 else 2 * qc / (s - qb)
        tension = a - b * area
        pos[i] = r
        r = r + rest[i + 1] * (1 + eps) * tension / (sigma * area)
    pos[n] = r
    g = -MU * r / np.linalg.norm(r) ** 3 + OMEGA**2 * r * np.array([1.0, 1.0, 0.0])
    t = tension / np.linalg.norm(tension)
    g = g / np.linalg.norm(g)
    return t[2] * g[0] - t[0] * g[2], pos


def scipy_solve(lat_deg, n):
    th = np.radians(lat_deg)
    tangent = np.pi / 2 - abs(th)
    f = lambda droop: -numpy_march(th, -droop, n)[0]
    droop = brentq(f, -0.2, tangent + 0.2, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    return numpy_march(th, -droop, n)[1]


FIRST_CALL = """
import time, sys
t = time.perf_counter()
import tether_jax as tj
t_import = time.perf_counter() - t
p = tj.TetherParams(n_segments={n})
t = time.perf_counter()
eq = tj.solve_equilibrium(p, {lat})
float(eq.counterweight_mass)
print(time.perf_counter() - t, t_import)
"""


def best_of(f, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times))


def main() -> str:
    import tether_jax as tj

    rows = []
    for n in (250, 1000):
        for lat in (0.0, 30.0):
            proc = subprocess.run(
                [sys.executable, "-c", FIRST_CALL.format(n=n, lat=lat)],
                capture_output=True,
                text=True,
                check=True,
            )
            first, _ = map(float, proc.stdout.split())
            p = tj.TetherParams(n_segments=n)
            solve = lambda p=p, lat=lat: tj.solve_equilibrium(p, lat).positions.block_until_ready()
            solve()
            ours, ours_med = best_of(solve, 20)
            base, base_med = best_of(lambda n=n, lat=lat: scipy_solve(lat, n), 3)
            diff = np.max(np.abs(np.asarray(tj.solve_equilibrium(p, lat).positions) - scipy_solve(lat, n)))
            rows.append((n, lat, first, ours, ours_med, base, base_med, diff))
            print(
                f"n={n} lat={lat}: first call {first:.2f} s, compiled {ours * 1e3:.2f} ms, "
                f"SciPy {base * 1e3:.1f} ms, ratio {base / ours:.1f}x, max position diff {diff:.2e} m",
                flush=True,
            )
    lines = [
        "## Equilibrium: `solve_equilibrium`",
        "",
        "Ours: bisection + Newton (optimistix) on the launch angle, `lax.scan` node march, jit-compiled. "
        "Baseline: the same march in a NumPy loop, `scipy.optimize.brentq` on the same closure. "
        "First call = fresh process, includes tracing and XLA compilation (import excluded). "
        "Times are best of 20 (ours) / 3 (SciPy), median in brackets.",
        "",
        "| n | latitude (deg) | first call (s) | compiled (ms) | SciPy shooting (ms) | SciPy / ours | max position diff (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, lat, first, ours, ours_med, base, base_med, diff in rows:
        lines.append(
            f"| {n} | {lat:.0f} | {first:.2f} | {ours * 1e3:.2f} ({ours_med * 1e3:.2f}) | "
            f"{base * 1e3:.1f} ({base_med * 1e3:.1f}) | {base / ours:.1f} | {diff:.1e} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
