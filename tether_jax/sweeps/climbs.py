"""Climb sweeps: every case's climb in one batch, as a labelled dataset (issue 11; paper IV).

:func:`sweep_climbs` solves every case's equilibrium in one sharded
computation, builds each feasible case's climber (the paper's, to the GEO
radius, with the case's speed, mass, profile and gains) and coupling, and
runs them all in :func:`tether_jax.simulation.batch.climb_batch`. The paper's
latitude study is ``sweep_climbs({"latitude_deg": [0, 10, 20, 30]})`` and its
speed study ``sweep_climbs({"speed": [50, 80, 100]}, latitude_deg=30)``.

Cases without an equilibrium (``status`` names why) and cases whose climber
cannot exist on their tether (``status == "invalid"``: a profile longer than
the way to GEO, ...) are left out of the batch; their numbers are NaN.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from .._base.validate import check_nonnegative, positive_float
from ..integrate.options import as_options
from ..physics.climber import stack_climbers
from ..physics.control import PIGains
from ..physics.elevator import Coupling, check_r_min
from ..simulation.batch import ClimbBatch, climb_batch
from ..simulation.climb_limits import DEFAULT_MAX_CHUNKS, climb_size
from ..simulation.climb_setup import (
    PAPER_RESIDUAL_TIME,
    PAPER_START,
    check_climbers,
    choose_residual_time,
    paper_climber,
    snapshot_nodes,
)
from .cases import DEFAULT_MAX_CASES, DEFAULT_MAX_MEMORY_BYTES, as_cases, split
from .dataset import Labelled
from .runs import (
    COMPONENTS,
    add_equilibrium,
    case_inputs,
    case_status,
    format_case,
    one_case,
    prepare_cases,
    solve_equilibria,
)

__all__ = ["sweep_climbs"]

HOUR = 3600.0


def _climber(eq, params, groups, defaults):
    kw = dict(defaults)
    kw.update(groups["climber"])
    climber = paper_climber(
        eq,
        params,
        speed=kw["speed"],
        mass=kw["mass"],
        start_distance=kw["start_distance"],
        accel_distance=kw["accel_distance"],
        decel_time=kw["decel_time"],
    )
    gains = {"kp": float(climber.gains.kp), "ki": float(climber.gains.ki)}
    if defaults.get("gains") is not None:
        gains = {"kp": float(defaults["gains"].kp), "ki": float(defaults["gains"].ki)}
    gains.update(groups["gains"])
    return dataclasses.replace(climber, gains=PIGains(**gains))


def sweep_climbs(
    cases,
    params=None,
    *,
    latitude_deg: float = 0.0,
    speed: float = 50.0,
    mass: float = 1000.0,
    start_distance: float = PAPER_START,
    accel_distance: float = 25e3,
    decel_time: float = 1000.0,
    gains: PIGains | None = None,
    coupling: Coupling | None = None,
    residual_time: float = PAPER_RESIDUAL_TIME,
    t1: float | None = None,
    residual_tol=None,
    devices=None,
    max_cases: int = DEFAULT_MAX_CASES,
    max_memory_bytes: float = DEFAULT_MAX_MEMORY_BYTES,
    **climb_options,
):
    """Every case's climb (the paper's climber from 0.1 km to the GEO radius, then parked), as a Dataset.

    Args:
        cases: a Grid, CaseList, mapping of parameter lists or list of cases
            (:mod:`tether_jax.sweeps.cases`): latitude, speed, mass, profile,
            gains, coupling leaves, residual_time and any tether parameter.
        params: the base tether (default: the paper's).
        latitude_deg, speed, mass, start_distance, accel_distance, decel_time,
            gains, coupling, residual_time: the base values of the cases'
            parameters (the paper's by default).
        t1: one end time for every case (s); default: each case's arrival
            plus its residual time (all run to the longest, each case's
            numbers over its own window).
        max_cases, max_memory_bytes: as :func:`tether_jax.sweeps.runs.sweep_equilibria`;
            the memory includes the climbs' output (at least their residual
            time or ``t1`` long), and ``max_chunks`` (a climb option) is
            checked too, all before anything is compiled; the climbs' exact
            size again before they are compiled.
        climb_options: as :func:`tether_jax.simulation.batch.climb_batch` (solver,
            tolerances, chunk_duration, save_interval, checkpoint_dir, max_chunks, ...).

    Returns:
        An ``xarray.Dataset``: per case ``status`` (``successful``, a climb
        failure code, ``invalid``, or the equilibrium's status), ``message``,
        the equilibrium's numbers, the paper's summary numbers
        (``climb_time``, ``max_lateral_deflection``, ``residual_lateral_amplitude``,
        ``residual_lateral_period``, ... in SI units), and the series over
        ``time`` (``counterweight_displacement``, ``climber_distance``, ...)
        and over (``snapshot_time``, ``snapshot_node``) (``tether_displacement``).
    """
    spec = as_cases(cases)
    coupling = Coupling() if coupling is None else coupling
    if not isinstance(coupling, Coupling):
        raise ValueError(f"coupling must be a tether_jax.physics.elevator.Coupling, got {type(coupling).__name__}")
    _check_options(speed, mass, start_distance, accel_distance, decel_time, gains, t1)
    residual_time = choose_residual_time(residual_time)
    least = _least_run(spec, residual_time, t1)
    limits = (max_cases, max_memory_bytes, functools.partial(_climb_bytes, least, climb_options))
    spec, base, rows, params_l, lats = prepare_cases("climb", spec, params, latitude_deg, limits)
    couplings = []
    for i, row in enumerate(rows):  # the couplings need no equilibrium: bad ones are bad input
        fields = split(row)["coupling"]
        try:
            cp = dataclasses.replace(coupling, **fields) if fields else coupling
            check_r_min(cp, params_l[i])
        except ValueError as err:
            raise ValueError(f"sweep case {i} ({format_case(row)}): {err}") from None
        couplings.append(cp)
    eqs = solve_equilibria(params_l, lats, residual_tol, devices)
    feasible, names, reasons = case_status(eqs, params_l, residual_tol)
    defaults = dict(
        speed=speed,
        mass=mass,
        start_distance=start_distance,
        accel_distance=accel_distance,
        decel_time=decel_time,
        gains=gains,
    )
    size = len(rows)
    status = np.where(feasible, "", names).astype(object)
    messages = reasons.copy()
    chosen, batch_inputs = [], []
    for i, row in enumerate(rows):
        if not feasible[i]:
            continue
        groups = split(row)
        eq = one_case(eqs, i)
        try:
            climber = stack_climbers(_climber(eq, params_l[i], groups, defaults))
            check_climbers(params_l[i], eq, climber)
            cp = couplings[i]
            residual = float(groups["climb"].get("residual_time", residual_time))
        except ValueError as err:
            status[i], messages[i] = "invalid", f"the climb cannot exist on this tether: {err}"
            continue
        chosen.append(i)
        batch_inputs.append((params_l[i], eq, climber, cp, residual))
    batch = None
    if chosen:
        p, e, c, cp, r = (list(x) for x in zip(*batch_inputs, strict=True))
        batch = climb_batch(
            p, e, c, cp, residual_time=r, t1=t1, devices=devices,
            **as_options({**climb_options, "max_memory_bytes": max_memory_bytes}),
        )  # fmt: skip
        for j, i in enumerate(chosen):
            status[i], messages[i] = batch.status[j], batch.messages[j]
    lab = Labelled(spec)
    add_equilibrium(lab, eqs, feasible, names, reasons, arrays=False)
    lab.add(
        "climb_status",
        status,
        long_name="successful, a climb failure code, invalid, or the equilibrium's status",
    )
    lab.add("message", messages, long_name="why the case failed or does not exist ('' when successful)")
    _add_climbs(lab, batch, chosen, size)
    defaults.update(latitude_deg=latitude_deg, coupling=coupling, residual_time=residual_time, t1=t1)
    options = _options_json(defaults, climb_options, batch)
    return lab.build(
        {"title": "tether_jax climb sweep", "what": "climb", "inputs": case_inputs("climb", spec, base, options)}
    )


def _check_options(speed, mass, start_distance, accel_distance, decel_time, gains, t1) -> None:
    """The base climber's options: numbers of their ranges, named (before anything is built)."""
    for name, value, unit in (
        ("speed", speed, "m/s"),
        ("mass", mass, "kg"),
        ("accel_distance", accel_distance, "m"),
        ("decel_time", decel_time, "s"),
    ):
        positive_float(name, value, unit)
    check_nonnegative("start_distance", start_distance, "m")
    if gains is not None and not isinstance(gains, PIGains):
        raise ValueError(f"gains must be a tether_jax.physics.control.PIGains or None, got {type(gains).__name__}")
    if t1 is not None:
        positive_float("t1", t1, "s")


def _least_run(spec, residual_time: float, t1) -> float:
    """A lower bound of the batch's run (s): t1, or the longest residual time (every case runs
    to the longest arrival plus residual time, and every arrival is later than 0)."""
    if t1 is not None:
        return float(t1)
    columns = getattr(spec, "axes", None) or getattr(spec, "columns", {})
    swept = columns.get("residual_time")
    return float(np.max(swept)) if swept is not None else residual_time


def _climb_bytes(least: float, climb_options: dict, base) -> float:
    """Bytes one case's climb output takes at least (its run is at least ``least`` s long);
    ValueError when even that needs more than ``max_chunks`` chunks."""
    get = climb_options.get
    n_nodes = base.n_segments + 1
    stride = get("node_stride")
    return climb_size(
        least,
        positive_float("chunk_duration", get("chunk_duration", 4 * HOUR), "s"),
        positive_float("save_interval", get("save_interval", 120.0), "s"),
        positive_float("snapshot_interval", get("snapshot_interval", HOUR), "s"),
        n_nodes,
        len(snapshot_nodes(n_nodes, stride)),
        1,
        get("max_chunks", DEFAULT_MAX_CHUNKS),
    )[1]


def _options_json(defaults: dict, climb_options: dict, batch) -> dict:
    """The sweep's options, as JSON values, for the dataset's attributes."""
    gains, coupling = defaults["gains"], defaults["coupling"]
    return {
        **{
            k: defaults[k]
            for k in ("latitude_deg", "speed", "mass", "start_distance", "accel_distance", "decel_time")
        },
        "gains": None if gains is None else {"kp": float(gains.kp), "ki": float(gains.ki)},
        "coupling": {
            "r_min": float(coupling.r_min),
            "reaction": float(coupling.reaction),
            "parking": coupling.parking,
            "feed_forward": float(coupling.feed_forward),
        },
        "residual_time": defaults["residual_time"],
        "t1": defaults["t1"],
        "climb_options": {
            k: (str(v) if k == "checkpoint_dir" else v) for k, v in climb_options.items() if k != "on_chunk"
        },
        "stats": None if batch is None else dict(batch.stats),
        "residual_window": "each case over its own [arrival, arrival + residual_time] (or [arrival, t1]); "
        "all cases run to the longest end time",
    }


SUMMARY = (
    # variable, Climb method or summary key, units, long name
    ("climb_time", "climb_time", "s", "arrival minus start time"),
    ("arrival_time", "arrival_time", "s", "arrival time of the climber"),
    ("end_time", "end_time", "s", "end of this case's own run (arrival + residual time, or t1)"),
    ("max_lateral_deflection", "max_lateral", "m", "largest lateral (east) node deflection"),
    ("max_vertical_deflection", "max_vertical", "m", "largest vertical node deflection"),
    (
        "residual_lateral_amplitude",
        "res_lat",
        "m",
        "half peak-to-peak of the counterweight's lateral motion after arrival",
    ),
    (
        "residual_vertical_amplitude",
        "res_vert",
        "m",
        "half peak-to-peak of the counterweight's vertical motion after arrival",
    ),
    (
        "residual_lateral_period",
        "per_lat",
        "s",
        "period of the best-fitting sinusoid, lateral, after arrival",
    ),
    (
        "residual_vertical_period",
        "per_vert",
        "s",
        "period of the best-fitting sinusoid, vertical, after arrival",
    ),
    ("max_speed_error", "speed_error", "m/s", "largest |V_e - V| while climbing"),
    ("max_energy_balance", "balance", "J", "largest |energy balance| (Jacobi change less the works)"),
)


def _summary(batch: ClimbBatch, j: int) -> dict:
    c = batch.case(j)
    return {
        "climb_time": float(np.max(c.climb_times)),
        "arrival_time": float(np.max(c.arrival_times)),
        "end_time": float(batch.end_times[j]),
        "max_lateral": c.max_lateral_deflection() if c.ts.size else np.nan,
        "max_vertical": c.max_vertical_deflection() if c.ts.size else np.nan,
        "res_lat": c.residual_amplitude("lateral"),
        "res_vert": c.residual_amplitude("vertical"),
        "per_lat": c.residual_period("lateral"),
        "per_vert": c.residual_period("vertical"),
        "speed_error": c.speed_error() if c.ts.size else np.nan,
        "balance": float(np.max(np.abs(c.energy_balance))) if c.ts.size else np.nan,
    }


def _series(batch: ClimbBatch) -> tuple:
    """(variable, values (B, ...), extra dims, units, long name) of each series of the climbs."""
    tr = batch.track
    cw = tr["counterweight_displacement"]
    return (
        (
            "counterweight_displacement",
            cw,
            ("time", "component"),
            "m",
            "counterweight displacement from equilibrium",
        ),
        ("counterweight_lateral", cw[..., 1], ("time",), "m", "counterweight lateral (east, y) displacement"),
        (
            "counterweight_vertical",
            np.einsum("btk,bk->bt", cw, batch.verticals),
            ("time",),
            "m",
            "counterweight vertical displacement",
        ),
        (
            "climber_distance",
            tr["distance"],
            ("time", "climber"),
            "m",
            "climber position along the equilibrium tether",
        ),
        (
            "climber_relative_speed",
            tr["relative_speed"],
            ("time", "climber"),
            "m/s",
            "climber speed relative to the tether V_e",
        ),
        ("climber_target_speed", tr["target_speed"], ("time", "climber"), "m/s", "profile speed V"),
        ("drive", tr["drive"], ("time", "climber"), "N", "drive force F_p"),
        (
            "contact_spring",
            tr["contact"],
            ("time", "climber"),
            "1",
            "the climber's contact spring (0 = at the anchor)",
        ),
        ("max_lateral", tr["max_lateral"], ("time",), "m", "largest lateral node deflection"),
        ("max_vertical", tr["max_vertical"], ("time",), "m", "largest vertical node deflection"),
        (
            "energy",
            tr["energy"],
            ("time",),
            "J",
            "Jacobi integral of tether and climbers less the equilibrium's",
        ),
    )


def _add_climbs(lab: Labelled, batch: ClimbBatch | None, chosen, size: int) -> None:
    """The climbs' numbers and series (NaN for the cases left out of the batch)."""
    summaries = {i: _summary(batch, j) for j, i in enumerate(chosen)} if batch is not None else {}
    for name, key, units, long in SUMMARY:
        values = np.array([summaries[i][key] if i in summaries else np.nan for i in range(size)])
        lab.add(name, values, units=units, long_name=long)
    steps = np.zeros(size, np.int64)
    rejected = np.zeros(size, np.int64)
    if batch is not None:
        steps[chosen] = batch.steps
        rejected[chosen] = batch.rejected_steps
    lab.add("steps", steps, units="1", long_name="solver steps (accepted + rejected)")
    lab.add("rejected_steps", rejected, units="1", long_name="rejected solver steps")
    if batch is None:
        return
    k = batch.start_times.shape[1]
    lab.coord("time", batch.ts, "s", "time since the start")
    lab.coord("climber", np.arange(k), "1", "climber index")
    lab.coord("component", np.array(COMPONENTS, dtype=object), None, "rotating-frame axis")
    lab.coord("snapshot_time", batch.snapshot_ts, "s", "snapshot time")
    lab.coord("snapshot_node", batch.snapshot_nodes, "1", "snapshot node index (counterweight last)")

    def spread(values):
        values = np.asarray(values, np.float64)
        out = np.full((size,) + values.shape[1:], np.nan)
        out[chosen] = values
        return out

    for name, values, dims, units, long in _series(batch):
        lab.add(name, spread(values), dims, units, long)
    tr = batch.track
    work = np.sum(tr["drive_work"], axis=-1) + tr["damping_work"] + tr["tidal_work"]
    balance = (tr["energy"] - tr["energy"][:, :1]) - (work - work[:, :1])
    lab.add(
        "energy_balance",
        spread(balance),
        ("time",),
        "J",
        "Jacobi integral change less the drives', damping's and tides' work",
    )
    lab.add(
        "tether_displacement",
        spread(batch.snapshots),
        ("snapshot_time", "snapshot_node", "component"),
        "m",
        "snapshot node displacements from equilibrium",
    )
    lab.add(
        "snapshot_reference",
        spread(batch.snapshot_reference),
        ("snapshot_node", "component"),
        "m",
        "snapshot nodes' equilibrium positions",
    )
    lab.add("vertical", spread(batch.verticals), ("component",), "1", "the studies' vertical unit vector")
    lab.add("start_time", spread(batch.start_times), ("climber",), "s", "climber start time")
