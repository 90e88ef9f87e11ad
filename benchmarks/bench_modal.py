"""Modal analysis: Jacobian and eigen time, ours against a dense SciPy baseline.

Ours: 18 compressed JVPs of the vector field (block-tridiagonal colouring),
a SciPy CSR assembly, ARPACK shift-invert for the 10 slowest modes.
Baseline: the paper's hand linearisation (eq. 23-34) assembled densely in
NumPy, then ``scipy.linalg.eig`` of the full 6N x 6N matrix (eigenvalues only).
Also the plain ``jax.jacfwd`` Jacobian, and the end-to-end wall time of
``modal_analysis`` for 10 modes at n = 1000 in a fresh process (compilation
included).
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

SEGMENTS = (250, 500, 1000, 2000)
DENSE_EIG_MAX = 1000  # 12006^2 dense eig would take ~10 min on 2 cores
JACFWD_MAX = 1000  # jacfwd at n = 2000 needs ~5 GB
N_MODES = 10


def _best(fn, repeats=3):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def numpy_jacobian(positions, anchor, masses, stiffness, rest, damping, mu, omega):
    """Dense [[0, I], [K_p, K_v]] from the paper's linearisation, vectorised NumPy."""
    n = len(masses)
    pts = np.vstack([anchor, positions])
    d = np.diff(pts, axis=0)
    ln = np.linalg.norm(d, axis=1)
    dd = d[:, :, None] * d[:, None, :]
    eye = np.eye(3)
    s = stiffness[:, None, None] * (
        (1 - rest / ln)[:, None, None] * eye + rest[:, None, None] * dd / ln[:, None, None] ** 3
    )
    c = damping[:, None, None] * dd / ln[:, None, None] ** 2
    s_up = np.concatenate([s[1:], np.zeros((1, 3, 3))])
    c_up = np.concatenate([c[1:], np.zeros((1, 3, 3))])
    rn = np.linalg.norm(positions, axis=1)
    rr = positions[:, :, None] * positions[:, None, :]
    grav = mu * (3 * rr / rn[:, None, None] ** 5 - eye / rn[:, None, None] ** 3)
    cent = omega**2 * np.diag([1.0, 1.0, 0.0])
    cor = np.array([[0.0, 2 * omega, 0.0], [-2 * omega, 0.0, 0.0], [0.0, 0.0, 0.0]])
    m = masses[:, None, None]
    jac = np.zeros((6 * n, 6 * n))
    jac[: 3 * n, 3 * n :] = np.eye(3 * n)
    kp = jac[3 * n :, : 3 * n].reshape(n, 3, n, 3)
    kv = jac[3 * n :, 3 * n :].reshape(n, 3, n, 3)
    i = np.arange(n)
    kp[i, :, i, :] = grav + cent - (s + s_up) / m
    kv[i, :, i, :] = cor - (c + c_up) / m
    kp[i[1:], :, i[:-1], :] = s[1:] / m[1:]
    kv[i[1:], :, i[:-1], :] = c[1:] / m[1:]
    kp[i[:-1], :, i[1:], :] = s_up[:-1] / m[:-1]
    kv[i[:-1], :, i[1:], :] = c_up[:-1] / m[:-1]
    return jac


def _fresh_process_wall(n: int) -> float:
    code = (
        "import time; t0 = time.perf_counter()\n"
        "import tether_jax as tj\n"
        f"p = tj.TetherParams(n_segments={n})\n"
        "r = tj.modal_analysis(p, tj.solve_equilibrium(p, 30.0), 10)\n"
        "print(time.perf_counter() - t0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _bench_one(n: int) -> dict:
    import jax
    import scipy.linalg

    import tether_jax as tj
    from tether_jax.modal import eigen as modal_eigen
    from tether_jax.modal import jacobian as modal_jacobian

    params = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(params, 30.0)
    system = eq.system(params)
    blocks_fn = lambda: jax.block_until_ready(modal_jacobian.jacobian_blocks(system, eq.positions))
    t0 = time.perf_counter()
    blocks_fn()
    t_compile = time.perf_counter() - t0
    t_jvp, blocks = _best(blocks_fn)
    t_csr, jac = _best(blocks.to_scipy)
    bal = modal_eigen.balancing(system.masses, modal_eigen.BALANCE_FREQUENCY * float(params.earth.omega))
    t_eigs, (lam, _) = _best(lambda: modal_eigen.eigs_nearest_zero(jac, 2 * N_MODES + 8, bal), repeats=2)
    ours = np.sort(lam[lam.imag > 0].imag)[:N_MODES]
    row = dict(n=n, compile=t_compile, jvp=t_jvp, csr=t_csr, eigs=t_eigs)
    if n <= JACFWD_MAX:
        dense_fn = lambda: modal_jacobian.jacobian_dense(system, eq.positions).block_until_ready()
        dense_fn()
        row["jacfwd"], _ = _best(dense_fn, 2)
    args = [np.asarray(a) for a in (eq.positions, eq.anchor, eq.masses, eq.stiffness, eq.rest_lengths)]
    args += [np.asarray(system.damping), float(params.earth.mu), float(params.earth.omega)]
    row["np_jac"], dense = _best(lambda: numpy_jacobian(*args), 2)
    row["agree_jac"] = float(np.max(np.abs(dense - jac.toarray())) / np.max(np.abs(dense)))
    if n <= DENSE_EIG_MAX:
        t0 = time.perf_counter()
        lam_d = scipy.linalg.eig(dense, right=False)
        row["dense_eig"] = time.perf_counter() - t0
        ref = np.sort(lam_d[lam_d.imag > 1e-8 * np.abs(lam_d)].imag)[:N_MODES]
        row["agree_eig"] = float(np.max(np.abs(ours - ref) / ref))
    print(row, flush=True)
    return row


def main() -> str:
    rows = [_bench_one(n) for n in SEGMENTS]

    wall = _fresh_process_wall(1000)
    print("fresh-process wall, n = 1000:", wall, flush=True)

    def ms(x):
        return "-" if x is None else f"{1e3 * x:.1f}"

    def _e(x):
        return "-" if x is None else f"{x:.1e}"

    def s_(x):
        return "skipped" if x is None else f"{x:.2f}"

    lines = [
        "## Modal analysis (`benchmarks/bench_modal.py`)",
        "",
        f"Latitude 30 deg, paper defaults, {N_MODES} slowest modes. Ours: Jacobian by 18 compressed JVPs "
        "(compiled; first call = compilation) + CSR assembly, eigen by ARPACK shift-invert (sigma = 0). "
        "Baseline in the same run: the hand linearisation (eq. 23-34) assembled densely in NumPy, "
        "then dense `scipy.linalg.eig` (eigenvalues only). Best of 2-3 runs; 2 shared cores.",
        "",
        "| n | state | ours: JVP Jacobian (ms) | first call incl. compile (s) | CSR (ms) "
        "| ours: eigs (s) | jax.jacfwd (ms) | NumPy dense Jacobian (ms) | dense eig (s) "
        "| Jacobian agreement | period agreement |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']} | {6 * (r['n'] + 1)} | {ms(r['jvp'])} | {r['compile']:.2f} | {ms(r['csr'])} | "
            f"{r['eigs']:.3f} | {ms(r.get('jacfwd'))} | {ms(r['np_jac'])} | {s_(r.get('dense_eig'))} | "
            f"{r['agree_jac']:.1e} | {_e(r.get('agree_eig'))} |"
        )
    lines += [
        "",
        f"Dense eig skipped above n = {DENSE_EIG_MAX} (12006^2: about 8x the n = 1000 time) and "
        f"`jax.jacfwd` above n = {JACFWD_MAX} (memory). Agreement columns: max |difference| / max |entry| "
        "of the two Jacobians, and max relative difference of the 10 periods, ours vs dense.",
        "",
        f"End to end, fresh Python process, n = 1000, 10 modes at 30 deg (import, equilibrium, "
        f"Jacobian, eigen, shapes, kinds; compilation included): **{wall:.1f} s**.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
