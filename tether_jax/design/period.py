"""Period design: the length and design stress that place the fundamental period (issue 12, study 2).

Design variables: the tether length L (the counterweight that closes the
uniform-stress equilibrium follows from it) and the design stress sigma0,
with the anchor tension T_1 = sigma0 A_1 held fixed (the load the tether
carries), inside a box of lengths and stresses. The periods come from
:func:`tether_jax.mode_periods` (differentiable through the equilibrium) and
the mass from :func:`tether_jax.solve_equilibrium`; both derivatives in forward
mode (two parameters), in one JAX evaluation per point. SciPy's SLSQP then

1. finds the shortest fundamental period the box can reach (a design may ask
   for one that physics does not allow), and
2. if the target is reachable, minimises tether + counterweight mass subject
   to period_1 = target.

At the design it reports, for each of the first ``n_modes`` modes, the
sensitivities d period / dL and d period / d sigma0, the period's range over
the box's corners, and its distance to the solar and lunar forcing lines
(24, 24.84, 12, 12.42 h): a mode whose range over the whole box is narrow is
pinned by the physics, not by the design.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._base.validate import check_int, check_positive, check_range
from ..equilibrium.chain import NoEquilibriumError
from ..equilibrium.uniform import solve_equilibrium
from ..modal.analysis import modal_analysis
from ..modal.periods import mode_periods
from ..physics.params import TetherParams
from .optimize import minimize

__all__ = ["FORCING_PERIODS_H", "design_period"]

#: The solar and lunar diurnal and semidiurnal forcing periods (h).
FORCING_PERIODS_H = {"solar day": 24.0, "lunar day": 24.84, "solar half day": 12.0, "lunar half day": 12.42}
_L_REF, _S_REF = 1.0e8, 60.0e9
#: A mode whose period varies by less than this fraction over the design box is "pinned".
PINNED_SPAN = 0.02


def _at(base: TetherParams, x, tension) -> TetherParams:
    length, stress = x[0] * _L_REF, x[1] * _S_REF
    return eqx.tree_at(
        lambda p: (p.length, p.design_stress, p.anchor_area), base, (length, stress, tension / stress)
    )


def _terms(base, x, lat, tension, n_modes):
    """(tether + counterweight mass (kg), the first n_modes periods (h)) at scaled x = (L / 1e8 m, sigma0 / 60 GPa)."""
    p = _at(base, x, tension)
    eq = solve_equilibrium(p, lat, throw=False)
    return jnp.concatenate([(eq.tether_mass + eq.counterweight_mass)[None], mode_periods(p, lat, n_modes)])


@eqx.filter_jit
def _evaluate(base, x, lat, tension, n_modes):
    return _terms(base, x, lat, tension, n_modes), jax.jacfwd(_terms, argnums=1)(
        base, x, lat, tension, n_modes
    )


def _resolve(base, length, stress, tension, lat, n_modes):
    """Mass and periods recomputed from scratch (a new TetherParams, the non-differentiable modal path)."""
    p = eqx.tree_at(
        lambda q: (q.length, q.design_stress, q.anchor_area),
        base,
        (jnp.asarray(length), jnp.asarray(stress), jnp.asarray(tension / stress)),
    )
    eq = solve_equilibrium(p, lat)
    res = modal_analysis(p, eq, n_modes)
    return float(eq.tether_mass + eq.counterweight_mass), np.asarray(res.periods_h), eq


def _modes_table(base, x, jac, periods, box, lat, tension, n_modes):
    corners = [np.array([a, b]) for a in box[0] for b in box[1]]
    spans = np.array(
        [np.asarray(_evaluate(base, jnp.asarray(c), lat, tension, n_modes)[0][1:]) for c in corners]
    )
    rows = []
    for k in range(n_modes):
        lo, hi = float(min(spans[:, k].min(), periods[k])), float(max(spans[:, k].max(), periods[k]))
        name, forcing = min(FORCING_PERIODS_H.items(), key=lambda kv: abs(kv[1] - periods[k]))
        pinned = (hi - lo) / periods[k] < PINNED_SPAN
        rows.append(
            dict(
                mode=k + 1,
                period_h=float(periods[k]),
                dperiod_dlength_h_per_1000km=float(jac[k + 1, 0] / _L_REF * 1e6),
                dperiod_dstress_h_per_gpa=float(jac[k + 1, 1] / _S_REF * 1e9),
                box_min_h=lo,
                box_max_h=hi,
                nearest_forcing=name,
                nearest_forcing_h=forcing,
                separation=float(periods[k] / forcing - 1.0),
                pinned=bool(pinned),
                box_reaches_forcing=bool(lo <= forcing <= hi),
            )
        )
    return rows


def _within(value: float, bounds) -> bool:
    return bool(bounds[0] * (1 - 1e-9) <= value <= bounds[1] * (1 + 1e-9))


def _check(base, latitude_deg, target_period_h, anchor_tension, n_modes, length_bounds, stress_bounds, start):
    """The inputs' ranges, and an equilibrium at the box's hardest corner."""
    check_int("n_segments", base.n_segments, 2, 5000)
    check_range("latitude_deg", latitude_deg, -60.0, 60.0, "deg")
    check_positive("target_period_h", target_period_h, "h")
    check_positive("anchor_tension", anchor_tension, "N")
    check_int("n_modes", n_modes, 1, 20)
    for name, (lo, hi), unit in (
        ("length_bounds", length_bounds, "m"),
        ("stress_bounds", stress_bounds, "Pa"),
    ):
        check_positive(f"{name}[0]", lo, unit)
        if not hi > lo:
            raise ValueError(f"{name} = ({lo}, {hi}) is invalid: the upper bound must exceed the lower")
    check_range("start[0] (length)", start[0], *length_bounds, "m")
    check_range("start[1] (stress)", start[1], *stress_bounds, "Pa")
    # The box's hardest corner (longest segments, lowest stress) must hold an equilibrium.
    corner = jnp.array([length_bounds[1] / _L_REF, stress_bounds[0] / _S_REF])
    try:
        solve_equilibrium(_at(base, corner, jnp.asarray(float(anchor_tension))), float(latitude_deg))
    except NoEquilibriumError as exc:
        raise NoEquilibriumError(
            f"the design box's corner L = {length_bounds[1]:.6g} m, sigma0 = {stress_bounds[0]:.6g} Pa "
            f"(length_bounds, stress_bounds) has no equilibrium: {exc}"
        ) from None


def _stages(base, x0, box, lat, tension, n_modes, target, m0, p0, max_iterations, tol):
    """Stage 1: the shortest fundamental period in the box; stage 2 (if reachable): the least mass at the target."""

    def stage1(x):
        v, j = _evaluate(base, jnp.asarray(x), lat, tension, n_modes)
        return v[1] / p0, np.asarray(j[1]) / p0, np.zeros(1), np.zeros((1, 2))

    s1 = minimize(stage1, x0, kind=None, bounds=box, max_iterations=max_iterations, tol=tol)
    v1, _ = _evaluate(base, jnp.asarray(s1["x"]), lat, tension, n_modes)
    p_min = float(v1[1])
    reachable = target >= p_min
    if reachable:

        def stage2(x):
            v, j = _evaluate(base, jnp.asarray(x), lat, tension, n_modes)
            c = (v[1] - target) / target
            return (
                v[0] / m0,
                np.asarray(j[0]) / m0,
                np.atleast_1d(c),
                np.asarray(j[1])[None] / target,
            )

        run = minimize(stage2, x0, kind="eq", bounds=box, max_iterations=max_iterations, tol=tol)
    else:
        run = s1
    return s1, run, reachable, p_min


def design_period(
    n_segments: int = 50,
    latitude_deg: float = 0.0,
    target_period_h: float = 100.0,
    *,
    length_bounds: tuple[float, float] = (0.5e8, 1.5e8),
    stress_bounds: tuple[float, float] = (30e9, 70e9),
    start: tuple[float, float] = (1.0e8, 60e9),
    anchor_tension: float = 300e3,
    n_modes: int = 7,
    max_iterations: int = 50,
    tol: float = 1e-10,
    params: TetherParams | None = None,
) -> dict:
    """The least-mass (L, sigma0) whose fundamental period is ``target_period_h`` at ``latitude_deg``.

    Args:
        n_segments: n (ignored if ``params`` is given).
        latitude_deg: anchor latitude (deg).
        target_period_h: the wanted fundamental (east-west pendular) period (h).
        length_bounds, stress_bounds: the design box (m, Pa).
        start: the initial (L, sigma0); default the paper's (1e8 m, 60 GPa).
        anchor_tension: T_1 = sigma0 A_1, held fixed (N).
        n_modes: modes in the sensitivity table (the fundamental is the first).
        max_iterations, tol: SLSQP's limits for each stage.
        params: the tether (E, density, n, earth); its length and stress are the variables.

    Returns a JSON-able dict. If the target is reachable, the objective is the
    mass (kg) at period_1 = target; otherwise the target lies below the
    shortest reachable period, and the objective is that period (h), the
    closest design. Both stages are in the dict (``minimum_period`` is stage 1).
    """
    base = params if params is not None else TetherParams(n_segments=n_segments)
    _check(base, latitude_deg, target_period_h, anchor_tension, n_modes, length_bounds, stress_bounds, start)
    t0 = time.perf_counter()
    lat, tension = jnp.asarray(float(latitude_deg)), jnp.asarray(float(anchor_tension))
    box = (
        (length_bounds[0] / _L_REF, length_bounds[1] / _L_REF),
        (stress_bounds[0] / _S_REF, stress_bounds[1] / _S_REF),
    )
    x0 = np.array([start[0] / _L_REF, start[1] / _S_REF])
    v0, _ = _evaluate(base, jnp.asarray(x0), lat, tension, n_modes)
    m0, p0 = float(v0[0]), float(v0[1])

    s1, run, reachable, p_min = _stages(
        base, x0, box, lat, tension, n_modes, target_period_h, m0, p0, max_iterations, tol
    )
    if reachable:
        objective, initial, k = "tether + counterweight mass (kg) at period_1 = target", m0, 0
    else:
        objective, initial, k = "fundamental period (h): the target is below the shortest reachable", p0, 1
    x = run["x"]
    values, jac = (np.asarray(a) for a in _evaluate(base, jnp.asarray(x), lat, tension, n_modes))
    length, stress = float(x[0] * _L_REF), float(x[1] * _S_REF)
    mass_r, periods_r, eq = _resolve(base, length, stress, float(anchor_tension), lat, n_modes)
    return dict(
        study="period",
        objective=objective,
        reachable=bool(reachable),
        n_segments=base.n_segments,
        latitude_deg=float(latitude_deg),
        target_period_h=float(target_period_h),
        anchor_tension_n=float(anchor_tension),
        objective_initial=initial,
        objective_final=float(values[k]),
        objective_resolved=mass_r if k == 0 else float(periods_r[0]),
        constraints=dict(
            period_h=float(values[1]),
            period_resolved_h=float(periods_r[0]),
            period_minus_target_h=float(values[1] - target_period_h),
            length_within_bounds=_within(length, length_bounds),
            stress_within_bounds=_within(stress, stress_bounds),
        ),
        iterations=run["iterations"],
        evaluations=run["evaluations"],
        success=run["success"],
        message=run["message"],
        wall_s=time.perf_counter() - t0,
        design=dict(
            length_m=length,
            design_stress_pa=stress,
            tether_mass_kg=float(eq.tether_mass),
            counterweight_mass_kg=float(eq.counterweight_mass),
            periods_h=[float(p) for p in values[1:]],
        ),
        start=dict(
            length_m=float(start[0]),
            design_stress_pa=float(start[1]),
            mass_kg=m0,
            periods_h=[float(p) for p in np.asarray(v0[1:])],
        ),
        minimum_period=dict(
            period_h=p_min,
            length_m=float(s1["x"][0] * _L_REF),
            design_stress_pa=float(s1["x"][1] * _S_REF),
            iterations=s1["iterations"],
            success=s1["success"],
        ),
        bounds=dict(length_m=list(length_bounds), design_stress_pa=list(stress_bounds)),
        modes=_modes_table(base, x, jac, values[1:], box, lat, tension, n_modes),
    )
