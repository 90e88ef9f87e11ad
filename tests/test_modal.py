"""Modal analysis: the Jacobian three ways, the eigen-solution two ways, physics checks.

Small n throughout; every check computes the answer another way (finite
differences, the paper's hand linearisation in NumPy, a dense eig, a mirror
symmetry, a continuum Sturm-Liouville solve).
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize

from tether_jax import TetherParams, solve_equilibrium
from tether_jax.cli import main
from tether_jax.modal import analysis as modal
from tether_jax.modal import jacobian as modal_jacobian
from tether_jax.modal import periods as modal_periods

# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def damped_case():
    params = TetherParams(n_segments=12, damping_time=30.0)
    eq = solve_equilibrium(params, 25.0)
    return params, eq, eq.system(params)


@pytest.fixture(scope="module")
def dense_jac(damped_case):
    _, eq, system = damped_case
    return np.asarray(modal_jacobian.jacobian_dense(system, eq.positions))


# ---------------------------------------------------------------- Jacobian


def test_compressed_jacobian_equals_jacfwd(damped_case, dense_jac):
    _, eq, system = damped_case
    blocks = modal_jacobian.jacobian_blocks(system, eq.positions)
    np.testing.assert_allclose(blocks.to_dense(), dense_jac, rtol=0, atol=1e-15 * np.max(np.abs(dense_jac)))
    # Structure: [[0, I], [K_p, K_v]] and nothing outside the block tridiagonal.
    n = eq.positions.shape[0]
    np.testing.assert_array_equal(dense_jac[: 3 * n, : 3 * n], 0.0)
    np.testing.assert_array_equal(dense_jac[: 3 * n, 3 * n :], np.eye(3 * n))
    node = np.arange(3 * n) // 3
    far = np.abs(node[:, None] - node[None, :]) > 1
    assert np.all(dense_jac[3 * n :, : 3 * n][far] == 0)
    assert np.all(dense_jac[3 * n :, 3 * n :][far] == 0)


def test_jacfwd_matches_central_differences(damped_case, dense_jac):
    _, eq, system = damped_case
    n = eq.positions.shape[0]
    x0 = np.asarray(modal_jacobian.equilibrium_state(eq.positions))
    f = jax.jit(lambda x: modal_jacobian.flat_vector_field(x, system))
    # Steps: 100 m in position (segments are ~8000 km), 1e-3 m/s in velocity.
    steps = np.concatenate([np.full(3 * n, 100.0), np.full(3 * n, 1e-3)])
    fd = np.empty_like(dense_jac)
    for k in range(6 * n):
        e = np.zeros(6 * n)
        e[k] = steps[k]
        fd[:, k] = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * steps[k])
    kp, kv = dense_jac[3 * n :, : 3 * n], dense_jac[3 * n :, 3 * n :]
    np.testing.assert_allclose(fd[3 * n :, : 3 * n], kp, rtol=0, atol=1e-6 * np.max(np.abs(kp)))
    np.testing.assert_allclose(fd[3 * n :, 3 * n :], kv, rtol=0, atol=1e-8 * np.max(np.abs(kv)))


def hand_linearisation(positions, anchor, masses, stiffness, rest, damping, mu, omega):
    """Paper eq. (23)-(34) in NumPy: the linear acceleration of rho_i about R_i.

    m rho'' = -2 m w x rho' - m w x (w x rho) + m mu (3 R R^T/|R|^5 - I/|R|^3) rho
              + dT_{i+1} - dT_i + dD_{i+1} - dD_i,
    dT_j = K_j [(1 - L_j/|d|) I + L_j d d^T/|d|^3] (rho_j - rho_{j-1}),
    dD_j = C_j d d^T/|d|^2 (rho'_j - rho'_{j-1})   (the 2C term of (32) is second order).
    """
    n = len(masses)
    eye = np.eye(3)
    pts = np.vstack([anchor, positions])
    s_mat, d_mat = [], []
    for j in range(n):
        d = pts[j + 1] - pts[j]
        ln = np.linalg.norm(d)
        dd = np.outer(d, d)
        s_mat.append(stiffness[j] * ((1 - rest[j] / ln) * eye + rest[j] * dd / ln**3))
        d_mat.append(damping[j] * dd / ln**2)
    s_mat.append(np.zeros((3, 3)))  # no spring above the counterweight
    d_mat.append(np.zeros((3, 3)))
    cent = omega**2 * np.diag([1.0, 1.0, 0.0])  # -w x (w x rho)
    cor = np.array([[0.0, 2 * omega, 0.0], [-2 * omega, 0.0, 0.0], [0.0, 0.0, 0.0]])  # -2 w x rho'
    kp = np.zeros((3 * n, 3 * n))
    kv = np.zeros((3 * n, 3 * n))
    for i in range(n):
        r = positions[i]
        rn = np.linalg.norm(r)
        grav = mu * (3 * np.outer(r, r) / rn**5 - eye / rn**3)
        sl = slice(3 * i, 3 * i + 3)
        kp[sl, sl] = grav + cent - (s_mat[i] + s_mat[i + 1]) / masses[i]
        kv[sl, sl] = cor - (d_mat[i] + d_mat[i + 1]) / masses[i]
        if i > 0:
            kp[sl, 3 * i - 3 : 3 * i] = s_mat[i] / masses[i]
            kv[sl, 3 * i - 3 : 3 * i] = d_mat[i] / masses[i]
        if i < n - 1:
            kp[sl, 3 * i + 3 : 3 * i + 6] = s_mat[i + 1] / masses[i]
            kv[sl, 3 * i + 3 : 3 * i + 6] = d_mat[i + 1] / masses[i]
    return np.block([[np.zeros((3 * n, 3 * n)), np.eye(3 * n)], [kp, kv]])


def test_jacfwd_matches_paper_hand_linearisation(damped_case, dense_jac):
    params, eq, system = damped_case
    hand = hand_linearisation(
        np.asarray(eq.positions),
        np.asarray(eq.anchor),
        np.asarray(eq.masses),
        np.asarray(eq.stiffness),
        np.asarray(eq.rest_lengths),
        np.asarray(system.damping),
        float(params.earth.mu),
        float(params.earth.omega),
    )
    n = eq.positions.shape[0]
    for blk in (np.s_[3 * n :, : 3 * n], np.s_[3 * n :, 3 * n :]):
        scale = np.max(np.abs(hand[blk]))
        np.testing.assert_allclose(dense_jac[blk], hand[blk], rtol=0, atol=1e-12 * scale)


# ---------------------------------------------------------------- eigen-solution


def test_shift_invert_matches_dense_eig():
    params = TetherParams(n_segments=30, damping_time=20.0)
    eq = solve_equilibrium(params, 20.0)
    fast = modal.modal_analysis(params, eq, 8)
    # Independent dense reference: every eigenvalue of the full Jacobian.
    jac = np.asarray(modal_jacobian.jacobian_dense(eq.system(params), eq.positions))
    lam, vec = scipy.linalg.eig(jac)
    osc = lam.imag > 1e-8 * np.abs(lam)
    order = np.argsort(lam[osc].imag)[:8]
    ref, ref_vec = lam[osc][order], vec[:, osc][:, order]
    np.testing.assert_allclose(fast.eigenvalues, ref, rtol=1e-9)
    np.testing.assert_allclose(modal.modal_analysis(params, eq, 8, dense=True).eigenvalues, ref, rtol=1e-10)
    n = eq.positions.shape[0]
    for k in range(8):
        a = fast.shapes_complex[k].ravel()
        b = ref_vec[: 3 * n, k]
        cos = abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
        assert cos == pytest.approx(1.0, abs=1e-9)


@pytest.fixture(scope="module")
def undamped_20():
    params = TetherParams(n_segments=40)
    eq = solve_equilibrium(params, 20.0)
    return params, eq, modal.modal_analysis(params, eq, 10)


def test_undamped_is_neutrally_stable(undamped_20):
    _, _, res = undamped_20
    # Gyroscopic conservative system: purely imaginary spectrum (round-off only).
    assert np.all(np.abs(res.real_parts) < 1e-9 * np.abs(res.eigenvalues.imag))
    assert res.stable
    assert np.all(np.diff(res.periods_h) < 0)  # longest first


def test_damping_gives_negative_real_parts(undamped_20):
    params, eq, undamped = undamped_20
    damped_params = eqx.tree_at(lambda p: p.damping_time, params, jnp.asarray(5.0))
    res = modal.modal_analysis(damped_params, eq, 10)
    assert res.stable
    assert np.all(res.real_parts < 0)
    # Light damping: first-order shift of the frequencies only.
    np.testing.assert_allclose(res.periods_h, undamped.periods_h, rtol=1e-3)
    # Light damping acts to first order: twice the retardation time, twice the decay rate.
    twice = eqx.tree_at(lambda p: p.damping_time, params, jnp.asarray(10.0))
    res2 = modal.modal_analysis(twice, eq, 10)
    np.testing.assert_allclose(res2.real_parts / res.real_parts, 2.0, rtol=1e-2)


def test_negative_damping_is_flagged_unstable(undamped_20):
    params, eq, _ = undamped_20
    # Anti-damping (not reachable through TetherParams) pumps energy in: every mode grows.
    system = eqx.tree_at(lambda s: s.damping, eq.system(params), -5.0 * eq.stiffness)
    res = modal.analyse_system(system, eq.positions, 6)
    assert np.all(res.real_parts > 0)
    assert not res.stable and res.max_real_part > 0


def test_southern_mirror_has_the_same_modes(undamped_20):
    params, _, north = undamped_20
    south = modal.modal_analysis(params, solve_equilibrium(params, -20.0), 10)
    np.testing.assert_allclose(south.eigenvalues, north.eigenvalues, rtol=1e-10, atol=1e-20)
    assert south.kinds == north.kinds
    # The shapes are mirror images in z (up to the sign of the whole shape).
    mirror = south.shapes * np.array([1.0, 1.0, -1.0])
    for a, b in zip(mirror, north.shapes, strict=True):
        s = np.sign(np.sum(a * b))
        np.testing.assert_allclose(s * a, b, atol=1e-6)


def test_equator_decouples_in_plane_and_out_of_plane():
    params = TetherParams(n_segments=30)
    eq = solve_equilibrium(params, 0.0)
    jac = np.asarray(modal_jacobian.jacobian_dense(eq.system(params), eq.positions))
    z = np.zeros(jac.shape[0], bool)
    z[2::3] = True  # z components of positions and velocities
    # The equatorial equilibrium is planar to round-off (z ~ 1e-21 m), so the
    # coupling blocks vanish to round-off relative to the Jacobian's scale.
    scale = np.max(np.abs(jac[3 * (jac.shape[0] // 6) :]))
    assert np.max(np.abs(jac[np.ix_(z, ~z)])) < 1e-13 * scale
    assert np.max(np.abs(jac[np.ix_(~z, z)])) < 1e-13 * scale
    res = modal.modal_analysis(params, eq, 10)
    for shape, kind in zip(res.shapes_complex, res.kinds, strict=True):
        total = np.sum(np.abs(shape) ** 2)
        zshare = np.sum(np.abs(shape[:, 2]) ** 2) / total
        xyshare = np.sum(np.abs(shape[:, :2]) ** 2) / total
        assert min(zshare, xyshare) < 1e-12  # pure up to the Krylov tolerance
        # At the equator the meridian-plane normal is z: in-plane modes are pure z.
        assert (kind.startswith("in-plane")) == (zshare > 0.5)
    # The paper's order at the equator (Figs. 8-14): y pendular, z pendular,
    # y bending, z bending, longitudinal, y bending, z bending.
    assert list(res.kinds[:7]) == [
        "out-of-plane pendular",
        "in-plane pendular",
        "out-of-plane bending",
        "in-plane bending",
        "longitudinal",
        "out-of-plane bending",
        "in-plane bending",
    ]


def test_periods_converge_in_n():
    periods = []
    for n in (40, 80, 160):
        params = TetherParams(n_segments=n)
        periods.append(modal.modal_analysis(params, solve_equilibrium(params, 10.0), 6).periods_h)
    p40, p80, p160 = periods
    err_coarse, err_fine = np.abs(p40 - p80), np.abs(p80 - p160)
    order = np.log2(err_coarse / err_fine)
    # Second order asymptotically (1.99 by n = 640); at n = 80-160 it is still climbing.
    assert np.all(order > 1.6) and np.all(order < 2.3), order
    assert np.all(err_fine / p160 < 2e-3)


# ---------------------------------------------------------------- inextensible string limit


def _string_periods(params, n_roots, family, omega_min, omega_max):
    """Continuum transverse modes of the equatorial uniform-stress string (h).

    (T Z')' + mu_l (W^2 + c(r)) Z = 0 on r in [R_E, r_top], Z(R_E) = 0 and
    T Z'(r_top) = m_c (W^2 + c(r_top)) Z(r_top): c = -mu/r^3 for the motion out
    of the equatorial plane (z), c = omega^2 - mu/r^3 in it (y; the
    Coriolis force only loads the inextensible direction). T = sigma0 A(r),
    mu_l = rho A / (1 + sigma0/E), A the uniform-stress taper of MODEL.md 4.
    Solved by shooting in W.
    """
    e = params.earth
    mu, om, re = float(e.mu), float(e.omega), float(e.radius)
    sigma, rho = float(params.design_stress), float(params.density)
    stretch = 1 + float(params.strain)
    r_top = re + float(params.length) * stretch
    pot = lambda r: -mu / r - 0.5 * om**2 * r**2
    area = lambda r: np.exp(rho * (pot(r) - pot(re)) / (sigma * stretch))  # A / A_1
    g_top = abs(-mu / r_top**2 + om**2 * r_top)
    m_c = sigma * area(r_top) / g_top
    c = (lambda r: -mu / r**3) if family == "z" else (lambda r: om**2 - mu / r**3)

    def mismatch(w):
        def rhs(r, y):
            z, p = y
            return [p / (sigma * area(r)), -rho * area(r) / stretch * (w**2 + c(r)) * z]

        sol = scipy.integrate.solve_ivp(rhs, (re, r_top), [0.0, 1.0], rtol=1e-11, atol=1e-14, method="DOP853")
        z, p = sol.y[:, -1]
        return p - m_c * (w**2 + c(r_top)) * z

    grid = np.geomspace(omega_min, omega_max, 200)
    vals = np.array([mismatch(w) for w in grid])
    roots = [
        scipy.optimize.brentq(mismatch, a, b, xtol=1e-16, rtol=1e-13)
        for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True)
        if np.sign(fa) != np.sign(fb)
    ]
    return 2 * np.pi / np.array(roots[:n_roots]) / 3600.0


def test_inextensible_limit_matches_continuum_string():
    params = TetherParams(n_segments=120, youngs_modulus=1e14)
    res = modal.modal_analysis(params, solve_equilibrium(params, 0.0), 6)
    assert "longitudinal" not in res.kinds  # stiff: longitudinal modes are far faster
    w_lo, w_hi = 2 * np.pi / (400 * 3600), 2 * np.pi / (1.5 * 3600)
    for family, plane in (("z", "in-plane"), ("y", "out-of-plane")):
        ours = res.periods_h[[k.startswith(plane) for k in res.kinds]]
        ref = _string_periods(params, len(ours), family, w_lo, w_hi)
        np.testing.assert_allclose(ours, ref, rtol=0.01)
    # At the equator the z motion never couples to stretching, so the string
    # limit holds for z at the default modulus too (the y family does not:
    # Coriolis drives the east-west motion along the tether).
    params = TetherParams(n_segments=120)
    res = modal.modal_analysis(params, solve_equilibrium(params, 0.0), 6)
    ours = res.periods_h[[k.startswith("in-plane") for k in res.kinds]]
    np.testing.assert_allclose(ours, _string_periods(params, len(ours), "z", w_lo, w_hi), rtol=1e-3)


# ---------------------------------------------------------------- differentiable periods


def test_period_gradients_match_finite_differences():
    base = TetherParams(n_segments=16)
    names = ("design_stress", "youngs_modulus", "density", "anchor_area", "length")
    theta0 = np.array([float(getattr(base, k)) for k in names] + [20.0])
    scale = theta0.copy()

    def periods(u):
        theta = u * scale
        p = eqx.tree_at(lambda q: [getattr(q, k) for k in names], base, [theta[i] for i in range(5)])
        return modal_periods.mode_periods(p, theta[5], 5)

    u0 = jnp.ones(6)
    jac_fwd = np.asarray(jax.jacfwd(periods)(u0))
    grad_rev = np.asarray(jax.grad(lambda u: periods(u)[0] + 2 * periods(u)[3])(u0))
    h = 1e-5
    fd = np.stack([(periods(u0.at[i].add(h)) - periods(u0.at[i].add(-h))) / (2 * h) for i in range(6)], 1)
    np.testing.assert_allclose(jac_fwd, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
    np.testing.assert_allclose(
        grad_rev, jac_fwd[0] + 2 * jac_fwd[3], rtol=1e-9, atol=1e-9 * np.max(np.abs(fd))
    )
    # Scaling the anchor area scales every mass and stiffness alike: periods do not change.
    assert np.all(np.abs(jac_fwd[:, 3]) < 1e-9 * np.max(np.abs(jac_fwd)))
    # A longer tether swings slower; a stronger (higher-stress) one faster.
    assert jac_fwd[3, 4] > 0 and jac_fwd[3, 0] < 0


def test_period_latitude_derivative_vanishes_at_the_equator_and_vmaps():
    params = TetherParams(n_segments=16)
    grad = jax.grad(lambda lat: modal_periods.mode_periods(params, lat, 4)[0])
    # North-south mirror symmetry: every period is even in the latitude.
    assert abs(float(grad(0.0))) < 1e-9 * abs(float(grad(10.0)))
    lats = jnp.array([0.0, 10.0])
    batched = jax.jit(jax.vmap(lambda lat: modal_periods.mode_periods(params, lat, 4)))(lats)
    single = np.stack([modal_periods.mode_periods(params, float(lat), 4) for lat in lats])
    np.testing.assert_allclose(batched, single, rtol=1e-9)


def test_mode_periods_agree_with_modal_analysis(undamped_20):
    params, eq, res = undamped_20
    np.testing.assert_allclose(modal_periods.mode_periods(params, 20.0, 5), res.periods_h[:5], rtol=1e-10)


def test_modal_table_rows():
    params = TetherParams(n_segments=20)
    rows = modal.modal_table(params, [0.0, 30.0], 3)
    assert [(r["latitude_deg"], r["mode"]) for r in rows] == [
        (0.0, 1),
        (0.0, 2),
        (0.0, 3),
        (30.0, 1),
        (30.0, 2),
        (30.0, 3),
    ]
    assert all(r["kind"] in modal.MODE_KINDS for r in rows)
    # The east-west pendular mode slows with latitude (paper: 124 h -> 139.5 h).
    assert rows[3]["period_h"] > rows[0]["period_h"]


def test_n_modes_validated():
    params = TetherParams(n_segments=10)
    eq = solve_equilibrium(params, 0.0)
    for bad in (0, 51, 2.5, "3"):
        with pytest.raises(ValueError, match="n_modes"):
            modal.modal_analysis(params, eq, bad)
    other = TetherParams(n_segments=12)
    with pytest.raises(ValueError, match="n_segments"):
        modal.modal_analysis(other, eq, 3)


# ---------------------------------------------------------------- CLI


def test_cli_modal_json(capsys):
    assert main(["modal", "--latitude", "15", "--modes", "4", "--segments", "20", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["latitude_deg"] == 15.0 and record["stable"] is True
    assert len(record["modes"]) == 4
    params = TetherParams(n_segments=20)
    ref = modal.modal_analysis(params, solve_equilibrium(params, 15.0), 4)
    for m, period, kind in zip(record["modes"], ref.periods_h, ref.kinds, strict=True):
        assert set(m) >= {"period_h", "real_part", "kind"}
        assert m["period_h"] == pytest.approx(period, rel=1e-12) and m["kind"] == kind


@pytest.mark.parametrize(
    "argv",
    [
        ["modal", "--latitude", "0", "--modes", "0"],
        ["modal", "--latitude", "0", "--modes", "many"],
        ["modal", "--latitude", "0", "--modes", "99"],
        ["modal", "--latitude", "95", "--modes", "3"],
        ["modal", "--latitude", "0", "--modes", "3", "--stress", "-1"],
    ],
)
def test_cli_modal_bad_input(argv, capsys):
    assert main(argv + ["--segments", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tether-jax: error:") and err.count("\n") == 1 and "Traceback" not in err


# ---------------------------------------------------------------- report


def test_observed_order_of_a_second_order_sequence():
    from tether_jax.studies.modal_report import observed_order

    n = np.array([125, 250, 500, 1000])[:, None]
    periods = 7.0 + np.array([3.0, -1.0]) / n**2
    np.testing.assert_allclose(observed_order(periods), 2.0, rtol=1e-9)


def test_modal_report_writes_table_and_figures(tmp_path):
    from tether_jax.studies.modal_report import main as report_main

    assert report_main([str(tmp_path), "--segments", "20"]) == 0
    table = (tmp_path / "modal_table.md").read_text()
    assert "| 1 |" in table and "124" in table and "139.5" in table
    assert sorted(p.name for p in tmp_path.glob("mode_*.png")) == [f"mode_{k}.png" for k in range(1, 8)]
    assert (tmp_path / "periods_vs_paper.png").stat().st_size > 0
