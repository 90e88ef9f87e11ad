"""Differentiable climb outputs: one traced computation from the design to the numbers (issue 12).

:func:`climb_outputs` maps a tether (:class:`TetherParams`), a climber
(:class:`Climber`: its speed profile and mass) and a :class:`ClimbProblem`
(latitude, solver, saves, which adjoint) to the climb's outputs
(:class:`ClimbOutputs`): the trip time, the largest lateral deflection, and the
counterweight's residual oscillation after arrival. Everything between, the
equilibrium (implicit differentiation of its root find), the climber's start
point, the tether-to-GEO distance and both diffrax solves, is traced, so
``jax.jvp``/``jax.jacfwd`` (``adjoint="forward"``: ``diffrax.ForwardMode``) and
``jax.grad`` (``adjoint="reverse"``: ``diffrax.RecursiveCheckpointAdjoint``
with a fixed number of checkpoints, so memory does not grow with the steps)
give its derivatives with respect to every float leaf of the three inputs.

It is :func:`tether_jax.climb`'s physics (the same vector field
:func:`tether_jax.physics.climber.climb_field`, state, controller and error
norm; the same tableaus), without the chunk loop, in stretches on which the
force law is smooth: the climb from the start to the arrival time T_arr is cut
at every node crossing (the contact spring changes: rule (22)) and wherever
the climber enters or leaves the R_min sphere of a node (the kink law's cap
|q|_R = max(|q|, R_min) changes branch), each cut a ``diffrax.Event`` whose time
is differentiable; the parked phase from T_arr is one more solve (the force
law switches from the drive to friction there). The climb ends one float
below T_arr so that no stage of it sees the parked force law.

Smoothness (the segment switches): the vector field jumps or kinks at those
cuts. Integrating through them (as :func:`tether_jax.climb` does) is accurate
for the state, but the derivative of such a solve misses the jump's
contribution (measured: 1-3 % errors in the derivatives with respect to the
cruise speed across two crossings at n = 10); with the cuts as solve
boundaries the derivatives match central differences to 1e-4 even where a
parameter moves the switch times (tests/test_climb_grad.py). Two outputs are
maxima and are not smooth everywhere: ``max_lateral`` (over nodes and solver
steps) and the half peak-to-peak ``residual_amplitude_*``. Their derivative
is that of the maximising sample, valid while that sample stays the maximum;
``max_lateral_margin`` is the relative gap between the largest and the next
separate peak of the series: where it is small (below
:data:`SMOOTH_MARGIN`), ``smooth_max_lateral`` is False and the derivative is
a one-sided one, not to be trusted. (The maximum is over fixed save times
that move smoothly with the parameters, not over the solver's steps, whose
grid moves discontinuously.) For optimisation
use the smooth ``residual_rms_*`` (sqrt(2) times the RMS of the counterweight's
displacement about its mean over the parked window: the amplitude of a
sinusoid).

Units: SI (s, m, kg).
"""

from __future__ import annotations

import dataclasses
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float

from ..equilibrium.uniform import solve_equilibrium
from ..integrate.options import ROSW
from ..integrate.state import component_major, flat_rows, pack
from ..physics import forces
from ..physics.climber import ClimbArgs, Climber, ClimbGeometry, climb_field
from ..physics.constants import OMEGA_EARTH
from ..physics.dynamics import make_reference
from ..physics.elevator import Coupling
from ..physics.params import TetherParams
from .climb_chunk import step_controller
from .rosw_traced import NominalPlan, distance_leaf, nominal_plan, rosw_series
from .traced import distance_to_radius, peak_margin, rms_amplitude, start_state, traced_geometry

__all__ = [
    "SMOOTH_MARGIN",
    "ClimbOutputs",
    "ClimbProblem",
    "climb_jvp",
    "climb_outputs",
    "climb_value_and_grad",
    "traced_geometry",
]

#: Below this relative gap between the two largest separate peaks, a maximum is not smooth.
SMOOTH_MARGIN = 1e-3


class ClimbProblem(eqx.Module):
    """The fixed settings of a differentiable climb (every field static except the latitude).

    Attributes:
        latitude_deg: anchor latitude (deg), a dynamic leaf (differentiable).
        residual_time: the parked window after arrival (s); the paper's 140 h.
        to_geo: the climber's distance is to where the tether reaches the GEO
            radius (computed from the equilibrium, so it moves with the
            tether's parameters; the profile's own ``distance`` is ignored).
            False: the profile's ``distance``.
        solver: a name of :data:`tether_jax.integrate.methods.SOLVERS`.
        rtol, atol: tolerances as :func:`tether_jax.climb.climb` (atol in m;
            velocities get ``atol * omega_E``).
        saves: save count of the climb and of the parked phase (each).
        max_steps: step limit of each solve.
        adjoint: "forward" (``diffrax.ForwardMode``: jvp, jacfwd) or "reverse"
            (``diffrax.RecursiveCheckpointAdjoint``: grad, vjp).
        checkpoints: the reverse adjoint's checkpoints per solve (its memory is
            about this many states, whatever the number of steps).
        coupling: the contact model.
    """

    latitude_deg: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=30.0)
    residual_time: float = eqx.field(static=True, default=140 * 3600.0)
    to_geo: bool = eqx.field(static=True, default=True)
    solver: str = eqx.field(static=True, default="dopri8")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1.0)
    saves: int = eqx.field(static=True, default=300)
    max_steps: int = eqx.field(static=True, default=500_000)
    adjoint: str = eqx.field(static=True, default="forward")
    checkpoints: int = eqx.field(static=True, default=256)
    unrolled: bool = eqx.field(static=True, default=False)
    coupling: Coupling = eqx.field(default_factory=Coupling)  # fresh per instance (issue 22)
    max_dt: float = eqx.field(static=True, default=100.0)
    refresh_steps: int = eqx.field(static=True, default=144)
    plan: NominalPlan | None = eqx.field(static=True, default=None)

    def planned(self, params: TetherParams, climber: Climber) -> ClimbProblem:
        """This problem with the ros2w step plan of these (concrete) inputs: what ``climb_outputs``
        needs when it is traced (under ``jit``) with ``solver="ros2w"``; ``climb_jvp`` and
        ``climb_value_and_grad`` plan it themselves."""
        if self.solver != ROSW or self.plan is not None:
            return self  # a plan made once serves every design near it (its grid moves with its events)
        return dataclasses.replace(self, plan=nominal_plan(params, climber, self))

    def __check_init__(self):
        from .._base.validate import check_range, is_concrete
        from ..integrate.methods import SOLVERS

        if is_concrete(self.latitude_deg):
            check_range("ClimbProblem.latitude_deg", self.latitude_deg, -90.0, 90.0, "deg")
        if not (math.isfinite(self.residual_time) and self.residual_time > 0):
            raise ValueError(
                f"ClimbProblem.residual_time = {self.residual_time} is invalid: valid range is (0, inf) s"
            )
        if (self.solver not in SOLVERS or self.solver == "rk4_fixed") and self.solver != ROSW:
            raise ValueError(
                f"ClimbProblem.solver = {self.solver!r} is invalid: valid choices are "
                f"{', '.join(s for s in SOLVERS if s != 'rk4_fixed')} (adaptive) or 'ros2w'"
            )
        if not (math.isfinite(self.max_dt) and self.max_dt > 0):
            raise ValueError(f"ClimbProblem.max_dt = {self.max_dt} is invalid: valid range is (0, inf) s")
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ClimbProblem.{name} = {value} is invalid: valid range is (0, inf)")
        for name, low in (("saves", 8), ("max_steps", 1), ("checkpoints", 1), ("refresh_steps", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= low):
                raise ValueError(f"ClimbProblem.{name} = {value!r} is invalid: an integer >= {low}")
        if self.adjoint not in ("forward", "reverse"):
            raise ValueError(
                f"ClimbProblem.adjoint = {self.adjoint!r} is invalid: valid values are 'forward', 'reverse'"
            )
        if self.coupling.parking != "friction":
            raise ValueError(
                "ClimbProblem.coupling.parking must be 'friction' (the parked phase is its own solve)"
            )


class ClimbOutputs(eqx.Module):
    """The outputs of :func:`climb_outputs` (SI units), all differentiable except the flags.

    Attributes:
        trip_time: the climb's duration T_a + T_c + T_d (s).
        max_lateral: the largest lateral (east, y) displacement of any tether
            node or the counterweight at the saves (``saves`` over the climb,
            ``saves`` over the parked window) (m); a maximum: see ``smooth_max_lateral``.
        max_lateral_margin: (max_lateral - the largest separate peak of the
            saved series) / max_lateral.
        smooth_max_lateral: ``max_lateral_margin > SMOOTH_MARGIN``: the
            derivative of ``max_lateral`` is that of one isolated peak.
        residual_rms_lateral, residual_rms_vertical: sqrt(2) x the RMS of the
            counterweight's lateral (vertical) displacement about its mean over
            the parked window (m): smooth; the amplitude of a sinusoid.
        residual_amplitude_lateral, residual_amplitude_vertical: half the
            peak-to-peak over the parked window at the saves (m), as
            :meth:`tether_jax.Climb.residual_amplitude` (not smooth).
        counterweight_lateral, counterweight_vertical: the parked window's series (m).
        parked_ts: its times (s).
        steps: solver steps of all solves.
        switches: the node crossings of the climb (one solve boundary each).
        successful: both solves succeeded (a value; NaN outputs otherwise).
    """

    trip_time: Float[Array, ""]
    max_lateral: Float[Array, ""]
    max_lateral_margin: Float[Array, ""]
    smooth_max_lateral: Bool[Array, ""]
    residual_rms_lateral: Float[Array, ""]
    residual_rms_vertical: Float[Array, ""]
    residual_amplitude_lateral: Float[Array, ""]
    residual_amplitude_vertical: Float[Array, ""]
    counterweight_lateral: Float[Array, " S"]
    counterweight_vertical: Float[Array, " S"]
    parked_ts: Float[Array, " S"]
    steps: Array
    switches: Array
    successful: Bool[Array, ""]

    @property
    def residual_rms(self) -> Float[Array, ""]:
        """sqrt(rms_lateral^2 + rms_vertical^2) (m): the climb study's objective."""
        return jnp.sqrt(self.residual_rms_lateral**2 + self.residual_rms_vertical**2)


# ---------------------------------------------------------------- the outputs
def check_climber(climber: Climber) -> None:
    from .._base.validate import is_concrete

    if not isinstance(climber, Climber) or jnp.ndim(climber.mass) != 0:
        raise ValueError("climb_outputs takes one Climber (scalar leaves), not a stack of several")
    start = climber.profile.start_time
    if is_concrete(start) and float(start) != 0.0:
        raise ValueError(
            f"the climber's profile has start_time = {float(start)} s: climb_outputs starts the climb at "
            "t = 0 (start_time = 0)"
        )


def climb_outputs(
    params: TetherParams, climber: Climber, problem: ClimbProblem | None = None, suppression=None
) -> ClimbOutputs:
    """The climb's outputs as one traced (jit-able, differentiable) computation.

    Args:
        params: the tether; its equilibrium at ``problem.latitude_deg`` is
            solved inside (implicit differentiation).
        climber: one climber from rest at ``start_distance``, starting at t = 0;
            its profile may be any profile module with ``speed(t)``,
            ``travel_time`` and ``end_time`` (the half-sine
            :class:`tether_jax.physics.control.SpeedProfile` or
            :class:`tether_jax.physics.control.ShapedSpeedProfile`).
        problem: the settings (:class:`ClimbProblem`); default: the paper's
            30 deg climb to GEO, parked 140 h, Dopri8, forward mode.
        suppression: a :class:`tether_jax.physics.suppression.Suppression`
            (dampers, anchor motion or feedback), its float leaves
            differentiable too; ``solver="ros2w"`` only (None: none).

    Returns:
        :class:`ClimbOutputs`. Differentiate with ``jax.jvp``/``jax.jacfwd``
        when ``problem.adjoint == "forward"`` and ``jax.grad``/``jax.vjp``
        when it is ``"reverse"``.
    """
    problem = ClimbProblem() if problem is None else problem
    check_climber(climber)
    if problem.solver == ROSW:
        return rosw_outputs(params, climber, problem, suppression)
    if suppression is not None:
        raise ValueError("climb_outputs(suppression=...) needs ClimbProblem(solver='ros2w')")
    from ..integrate.methods import METHODS, SOLVERS

    solver = (SOLVERS if problem.unrolled else METHODS)[problem.solver]()
    return _outputs(params, climber, problem, solver)


_distance_leaf = distance_leaf


class _Run:
    """The pieces of one traced climb (closures on its equilibrium, start state and solver settings).

    Built inside the trace: its attributes are traced values, as the closures
    of one function were before; :func:`_outputs` composes them.
    """

    def __init__(self, params, climber, problem, solver):
        self.problem, self.solver, self.coupling = problem, solver, problem.coupling
        eq = solve_equilibrium(params, problem.latitude_deg, throw=False)
        self.eq = eq
        self.system = system = eq.system(params)
        self.geometry = traced_geometry(eq)
        if problem.to_geo:
            distance = distance_to_radius(eq, params.earth.geo_radius) - climber.start_distance
            climber = eqx.tree_at(_distance_leaf, climber, distance)
        self.climber = climber
        self.climbers = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], climber)
        y0, self.k0 = start_state(eq, system, climber, self.coupling, params.tides is not None)
        self.n_nodes = n_nodes = eq.positions.shape[0]
        self.reference_cm = make_reference(system, eq.positions).component_major()
        self.y0_flat, self.unpack = pack(y0)
        self.controller = step_controller(
            y0, n_nodes, problem.rtol, problem.atol, problem.atol * OMEGA_EARTH, 1.0, []
        )
        if problem.adjoint == "forward":
            self.adjoint = diffrax.ForwardMode()
        else:
            self.adjoint = diffrax.RecursiveCheckpointAdjoint(checkpoints=problem.checkpoints)

    def field(self, t, y_flat, a):
        return flat_rows(climb_field(t, self.unpack(y_flat), a, axis=0)[0])

    def lateral(self, t, y_flat, _):
        dx = component_major(self.unpack(y_flat)).tether.displacements
        return jnp.max(jnp.abs(dx[:, 1]))

    def parked_save(self, t, y_flat, _):
        dx = component_major(self.unpack(y_flat)).tether.displacements
        return jnp.max(jnp.abs(dx[:, 1])), dx[-1, 1], jnp.dot(dx[-1], self.geometry.vertical)

    def node_at(self, y, node):
        i = jnp.clip(node, 0, self.n_nodes - 2)
        return self.reference_cm.positions[:, i] + y.tether.displacements[:, i], i

    def passed(self, y_flat, node):
        """(r_e - r_node) . tau_node: positive once the climber has passed tether node ``node``."""
        y = self.unpack(y_flat)
        r_node, i = self.node_at(y, node)
        return jnp.dot(y.elevator.positions[:, 0] - r_node, self.geometry.tangents[i])

    def gap(self, y_flat, node):
        """|r_e - r_node| - R_min (node -1: the anchor): where the capped kink law (16) changes."""
        y = self.unpack(y_flat)
        r_node = jnp.where(node < 0, self.system.anchor, self.node_at(y, node)[0])
        return forces.safe_norm(y.elevator.positions[:, 0] - r_node) - self.coupling.r_min

    def solve(self, t0, t1, y, args, saveat, event=None):
        return diffrax.diffeqsolve(
            diffrax.ODETerm(self.field),
            self.solver,
            t0,
            t1,
            None,
            y,
            args=args,
            saveat=saveat,
            stepsize_controller=self.controller,
            max_steps=self.problem.max_steps,
            adjoint=self.adjoint,
            event=event,
            throw=False,
        )

    def args_for(self, k):
        g = self.geometry
        geo = ClimbGeometry(g.tangents, g.arc, g.vertical, jnp.reshape(k, (1,)))
        return ClimbArgs(self.system, self.reference_cm, geo.component_major(), self.climbers, self.coupling)

    def stretch_event(self, k, phase, root_finder):
        # Phase 0: away from both nodes; 1: within R_min of the upper node k;
        # 2: within R_min of the lower node k - 1. Inactive conditions are
        # constants (they never change sign), so a stretch cannot end at once
        # on the condition that started it.
        on = lambda p, x, off: jnp.where(phase == p, x, off)  # noqa: E731
        passed, gap = self.passed, self.gap
        return diffrax.Event(
            (
                lambda t, y, args, **kw: on(1, passed(y, k), -1.0),  # passes node k: next spring
                lambda t, y, args, **kw: passed(y, k - 1),  # back over node k - 1: a retreat
                lambda t, y, args, **kw: on(0, gap(y, k), 1.0),  # comes within R_min of node k
                lambda t, y, args, **kw: on(2, gap(y, k - 1), -1.0),  # leaves R_min of node k - 1
            ),
            root_finder=root_finder,
            direction=(True, False, False, True),
        )


def _climb_stretches(run: _Run, below, t_start, climb_ts, root_finder):
    """The climb to one float below the arrival, stretch by stretch (a ``lax.scan``).

    Returns (y at the arrival, the last contact spring, ok, per-stretch maxima
    of the lateral deflection at the climb's saves, per-stretch step counts).
    """

    @jax.checkpoint
    def segment(carry, _):
        # One stretch, on one contact spring and one branch of the kink law's
        # cap, until the climber passes a node or an R_min sphere around one
        # (an event: its time is differentiable) or arrives. The force law is
        # smooth inside a stretch. After the arrival the stretches are empty.
        t, y, k, phase, done, ok = carry
        t1 = jnp.where(done, t, below)
        # Saving at every climb time clipped into [t, t1] keeps the shapes fixed;
        # the times outside the stretch are masked out below.
        saveat = diffrax.SaveAt(
            subs=[diffrax.SubSaveAt(ts=jnp.clip(climb_ts, t, t1), fn=run.lateral), diffrax.SubSaveAt(t1=True)]
        )
        sol = run.solve(t, t1, y, run.args_for(k), saveat, run.stretch_event(k, phase, root_finder))
        up, back, enter, leave = sol.event_mask if sol.event_mask is not None else (False,) * 4
        fine = (sol.result == diffrax.RESULTS.successful) | (sol.result == diffrax.RESULTS.event_occurred)
        t_next, y_next = sol.ts[1][0], sol.ys[1][0]
        ok = ok & (done | (fine & ~back))
        fired = up | enter | leave
        k_next = jnp.where(done | ~up, k, k + 1)
        phase_next = jnp.where(up, 2, jnp.where(enter, 1, jnp.where(leave, 0, phase)))
        done_next = done | ~fired
        held = (climb_ts >= t) & (climb_ts <= t_next) & ~done
        return (t_next, y_next, k_next, phase_next, done_next, ok), (
            jnp.where(held, sol.ys[0], -jnp.inf),
            sol.stats["num_steps"],
        )

    y0_flat, k0 = run.y0_flat, run.k0
    phase0 = jnp.where(run.gap(y0_flat, k0 - 1) < 0, 2, jnp.where(run.gap(y0_flat, k0) < 0, 1, 0))
    carry0 = (t_start, y0_flat, k0, phase0, jnp.asarray(False), jnp.asarray(True))
    (t_last, y_arr, k_last, _, done, ok_climb), (climb_max, climb_steps) = jax.lax.scan(
        segment, carry0, None, length=3 * (run.n_nodes - 1) + 1
    )
    ok_climb = ok_climb & done  # the last stretch ended at the arrival, not at a node
    return y_arr, k_last, ok_climb, climb_max, climb_steps


def _outputs(params, climber, problem, solver):
    run = _Run(params, climber, problem, solver)
    profile = run.climber.profile
    t_arr = profile.end_time
    sg = jax.lax.stop_gradient
    # The climb ends one float below the arrival (its last stages still see the
    # drive), with the derivative of t_arr itself.
    below = t_arr - (sg(t_arr) - jnp.nextafter(sg(t_arr), 0.0))
    t_start = jnp.asarray(jnp.nextafter(0.0, 1.0))
    root_finder = optx.Newton(rtol=0.0, atol=1e-9 * (1.0 + sg(t_arr)))
    u = jnp.linspace(0.0, 1.0, problem.saves)
    climb_ts = u * below  # the climb's saves (each stretch saves those it holds)
    y_arr, k_last, ok_climb, climb_max, climb_steps = _climb_stretches(
        run, below, t_start, climb_ts, root_finder
    )

    t_end = t_arr + problem.residual_time
    ts_park = t_arr + u * (t_end - t_arr)
    sol = run.solve(t_arr, t_end, y_arr, run.args_for(k_last), diffrax.SaveAt(ts=ts_park, fn=run.parked_save))
    park_lat, cw_lat, cw_vert = sol.ys
    ok_park = sol.result == diffrax.RESULTS.successful
    # Each climb save from the stretch that holds it (a boundary save from
    # either: the same state).
    climb_lat = jnp.max(climb_max, axis=0)
    steps = jnp.sum(climb_steps) + sol.stats["num_steps"]
    ok = ok_climb & ok_park & run.eq.feasible
    return _assemble(profile, climb_lat, park_lat, cw_lat, cw_vert, u, ts_park, steps, k_last - run.k0, ok)


def _assemble(profile, climb_lat, park_lat, cw_lat, cw_vert, u, ts_park, steps, switches, ok) -> ClimbOutputs:
    """The :class:`ClimbOutputs` of the saved series (both engines): NaN outputs unless ``ok`` and finite."""
    series = jnp.concatenate([climb_lat, park_lat])
    top = jnp.max(series)
    margin = peak_margin(series, top)
    ok = ok & jnp.all(jnp.isfinite(series))
    nan = jnp.asarray(jnp.nan)

    def guard(x):
        return jnp.where(ok, x, nan)

    return ClimbOutputs(
        trip_time=profile.travel_time,
        max_lateral=guard(top),
        max_lateral_margin=guard(margin),
        smooth_max_lateral=ok & (margin > SMOOTH_MARGIN),
        residual_rms_lateral=guard(rms_amplitude(cw_lat, u)),
        residual_rms_vertical=guard(rms_amplitude(cw_vert, u)),
        residual_amplitude_lateral=guard(0.5 * (jnp.max(cw_lat) - jnp.min(cw_lat))),
        residual_amplitude_vertical=guard(0.5 * (jnp.max(cw_vert) - jnp.min(cw_vert))),
        counterweight_lateral=cw_lat,
        counterweight_vertical=cw_vert,
        parked_ts=ts_park,
        steps=steps,
        switches=switches,
        successful=ok,
    )


def rosw_outputs(params, climber, problem, suppression=None, batch_axis=None):
    """:func:`climb_outputs` on the Rosenbrock-W engine (:mod:`tether_jax.simulation.rosw_traced`);
    ``batch_axis``: the ``jax.vmap`` axis of :func:`climb_outputs_batch`."""
    from .._base.validate import is_concrete

    plan = problem.plan
    if plan is None:
        leaves = jax.tree_util.tree_leaves((params, climber, problem.latitude_deg))
        if not all(is_concrete(x) for x in leaves if isinstance(x, jax.Array)):
            raise ValueError(
                "ClimbProblem(solver='ros2w') traced needs its step plan: pass "
                "problem.planned(params, climber) (computed at concrete inputs, outside jit)"
            )
        plan = nominal_plan(params, climber, problem)
    eq, climber, bounds, q, ok = rosw_series(params, climber, problem, plan, suppression, batch_axis)
    profile = climber.profile
    t_arr = profile.end_time
    u = jnp.linspace(0.0, 1.0, problem.saves)

    def at(series, times, steps):
        j = jnp.asarray(steps)
        theta = (times - bounds[j]) / jnp.where(bounds[j + 1] > bounds[j], bounds[j + 1] - bounds[j], 1.0)
        return (1.0 - theta) * series[j] + theta * series[j + 1]

    ts_park = t_arr + u * problem.residual_time
    climb_lat = at(q["max_lateral"], u * t_arr, plan.climb_steps)
    park_lat = at(q["max_lateral"], ts_park, plan.park_steps)
    cw_lat = at(q["cw_lateral"], ts_park, plan.park_steps)
    cw_vert = at(q["cw_vertical"], ts_park, plan.park_steps)
    return _assemble(
        profile, climb_lat, park_lat, cw_lat, cw_vert, u, ts_park, jnp.asarray(plan.n_steps),
        jnp.asarray(len(plan.cross_nodes)), ok,
    )  # fmt: skip


# ---------------------------------------------------------------- compiled derivatives
_SMOOTH = ("trip_time", "max_lateral", "residual_rms_lateral", "residual_rms_vertical")


def climb_jvp(params: TetherParams, climber: Climber, problem: ClimbProblem, d_params, d_climber):
    """(outputs, tangents): :func:`climb_outputs` and its forward-mode derivative in one direction.

    See :func:`_climb_jvp` (a ros2w problem is planned here first, at the concrete inputs)."""
    return _climb_jvp(params, climber, problem.planned(params, climber), d_params, d_climber)


@eqx.filter_jit
def _climb_jvp(params: TetherParams, climber: Climber, problem: ClimbProblem, d_params, d_climber):
    """(outputs, tangents): :func:`climb_outputs` and its forward-mode derivative in one direction.

    ``d_params``, ``d_climber``: tangents shaped as ``params`` and ``climber``
    (``jax.tree_util.tree_map(jnp.zeros_like, ...)`` with the direction set).
    ``problem.adjoint`` must be "forward". The tangents are a dict of the
    float outputs (``trip_time``, ``max_lateral``, ``residual_rms_*``,
    ``residual_rms``, ``counterweight_lateral``, ``counterweight_vertical``).
    One compilation serves every direction (and every design of the same shapes).
    """

    def f(p, c):
        o = climb_outputs(p, c, problem)
        floats = {k: getattr(o, k) for k in _SMOOTH}
        floats.update(
            residual_rms=o.residual_rms,
            counterweight_lateral=o.counterweight_lateral,
            counterweight_vertical=o.counterweight_vertical,
        )
        return floats, o

    _, tangents, outputs = jax.jvp(f, (params, climber), (d_params, d_climber), has_aux=True)
    return outputs, tangents


def climb_value_and_grad(params: TetherParams, climber: Climber, problem: ClimbProblem):
    """(outputs, (d residual_rms / d params, d residual_rms / d climber)) by the reverse adjoint.

    See :func:`_climb_value_and_grad` (a ros2w problem is planned here first)."""
    return _climb_value_and_grad(params, climber, problem.planned(params, climber))


@eqx.filter_jit
def _climb_value_and_grad(params: TetherParams, climber: Climber, problem: ClimbProblem):
    """(outputs, (d residual_rms / d params, d residual_rms / d climber)) by the reverse adjoint.

    ``problem.adjoint`` must be "reverse" (``diffrax.RecursiveCheckpointAdjoint``
    with ``problem.checkpoints`` checkpoints per solve, and one stored state per
    stretch: memory bounded whatever the number of steps). The gradients are
    pytrees shaped as ``params`` and ``climber``.
    """

    def f(p, c):
        o = climb_outputs(p, c, problem)
        return o.residual_rms, o

    (_, outputs), grads = jax.value_and_grad(f, argnums=(0, 1), has_aux=True)(params, climber)
    return outputs, grads
