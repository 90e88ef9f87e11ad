"""Active anchor feedback in the parked window: how fast the residual swing decays (issue 21 item 3).

The paper's climb (:func:`tether_jax.simulation.climb_setup.paper_climber`) runs
with ``tj.climb`` on the Rosenbrock-W engine (``solver="ros2w"``), and from the
arrival on the platform follows the feedback law of
:mod:`tether_jax.physics.anchor_feedback` (``start_time`` = the arrival, a
smooth on-ramp of ``ramp_time``, no end). The swing's decay is read from the
track:

* the *envelope* of a series x(t) (the counterweight's lateral or vertical
  displacement) at a window start s is the half peak-to-peak of x over the
  forward window [s, s + P], P one period of that swing (:func:`swing_envelope`);
  a constant mean drops out, and a mean that drifts within one window is
  counted in, so the measure never understates the swing;
* the *detrended* envelope is the same of x less its least-squares line over
  each window: the swing about a mean that drifts (the platform's slow
  offset moves the counterweight's equilibrium ~16 e, docs/suppression.md);
  both are reported;
* each is normalised by its value at the arrival (the window of the first period
  after the arrival);
* the *decay time* to a level (10 %, 1 %) is the time after the arrival from
  which on the normalised envelope stays below the level to the end of the
  window (linearly interpolated between the saves; None: it does not within
  the window) (:func:`decay_time`). For exp(-t/tau) cos(w t) it is tau ln(1/level)
  to within a fraction of P (``tests/test_feedback_decay.py``).

The window P of each swing is the longer of the fixed anchor's period (the
tether's own, :func:`tether_jax.simulation.climb_result.dominant_period` over
the parked track) and the feedback run's own fitted period (the feedback
lowers the lateral swing's stiffness: its period grows; a fit longer than
half the parked window is not used), so the window never holds less than one
period of either. A slow drift of the mean can be fitted as a long "period"
(docs/suppression.md: a 1000 h run at n = 100): the detrended envelope is then
the swing's measure.

:func:`feedback_decay` runs the fixed anchor and the feedback and returns a
:class:`FeedbackDecay` for both; :func:`scan_gains` runs a list of gain sets
and picks the fastest decay that keeps the platform off its offset barrier.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence

import numpy as np

from ..equilibrium.uniform import solve_equilibrium
from ..integrate.diagnosis import SimulationError
from ..integrate.options import SolveOptions
from ..physics.anchor_feedback import BARRIER_WIDTH, AnchorFeedback
from ..physics.params import TetherParams
from ..physics.suppression import Suppression
from ..simulation.climb_result import Climb, dominant_period
from ..simulation.climb_setup import paper_climber
from ..simulation.climbing import climb

__all__ = [
    "DECAY_LEVELS",
    "GAIN_NAMES",
    "FeedbackDecay",
    "SwingDecay",
    "decay_time",
    "feedback_decay",
    "scan_gains",
    "swing_decay",
    "swing_envelope",
]

#: the levels of the normalised envelope whose decay times are reported
DECAY_LEVELS = (0.1, 0.01)
HOUR = 3600.0
#: the gains a feedback run takes
GAIN_NAMES = ("east_gain", "east_rate_gain", "north_gain", "north_rate_gain", "east_return", "north_return")


def _check_positive(name, value, unit):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} = {value} is invalid: valid range is (0, inf) {unit}")
    return value


def _check_levels(levels):
    levels = tuple(float(x) for x in levels)
    for x in levels:
        if not 0.0 < x < 1.0:
            raise ValueError(f"levels = {levels} is invalid: each level must lie in (0, 1)")
    return levels


def _half_range(t, x, detrend):
    if detrend:  # less the window's least-squares line: a mean that drifts within it drops out
        tc = t - t.mean()
        x = x - x.mean() - tc * (np.dot(tc, x) / max(np.dot(tc, tc), 1e-300))
    return 0.5 * (np.max(x) - np.min(x))


def swing_envelope(t, x, period, detrend=False):
    """The half peak-to-peak of x over the forward window [s, s + period] at every save s with
    s + period <= t[-1] (``detrend``: of x less its least-squares line over the window):
    (starts (S,), envelope (S,)), in t's and x's units."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    period = _check_positive("period", period, "s")
    if t.ndim != 1 or t.shape != x.shape or t.size < 2:
        raise ValueError(f"t and x must be 1-D of one length >= 2, got shapes {t.shape} and {x.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))) or np.any(np.diff(t) <= 0):
        raise ValueError("t must be finite and strictly increasing, and x finite")
    if t[-1] - t[0] < period:
        raise ValueError(
            f"period = {period / HOUR:.4g} h is invalid: the series spans only {(t[-1] - t[0]) / HOUR:.4g} h "
            "(the envelope needs at least one period)"
        )
    ends = np.searchsorted(t, t + period * (1 + 1e-12), side="right")
    count = int(np.sum(t + period <= t[-1] * (1 + 1e-15) + 1e-9))
    env = np.array([_half_range(t[i : ends[i]], x[i : ends[i]], detrend) for i in range(count)])
    return t[:count], env


def decay_time(starts, envelope, level):
    """The first start from which on ``envelope`` (normalised, envelope[0] = 1) stays below ``level``,
    interpolated linearly between saves; None if its last value is not below it."""
    starts = np.asarray(starts, float)
    env = np.asarray(envelope, float)
    (level,) = _check_levels((level,))
    above = np.nonzero(env >= level)[0]
    if env.size == 0 or env[-1] >= level:
        return None
    if above.size == 0:
        return float(starts[0])
    i = int(above[-1])
    frac = (env[i] - level) / (env[i] - env[i + 1])
    return float(starts[i] + frac * (starts[i + 1] - starts[i]))


@dataclasses.dataclass(frozen=True)
class SwingDecay:
    """One swing's decay: ``which`` ('lateral' or 'vertical'), the window ``period_s``, the envelope
    at the window ``starts_s`` (after the arrival) normalised by ``reference_m`` (its value at the
    arrival), and ``decay_times_s`` {level: seconds after the arrival, or None}; the same of the
    detrended envelope (each window less its least-squares line; normalised by its own first value)."""

    which: str
    period_s: float
    reference_m: float
    starts_s: np.ndarray
    envelope: np.ndarray
    decay_times_s: dict
    detrended_envelope: np.ndarray
    detrended_decay_times_s: dict

    def summary(self) -> dict:
        out = {
            f"{self.which}_period_h": self.period_s / HOUR,
            f"{self.which}_first_period_km": self.reference_m / 1e3,
            f"{self.which}_last_envelope": float(self.envelope[-1]),
        }
        for level, value in self.decay_times_s.items():
            out[f"{self.which}_time_to_{level * 100:g}pct_h"] = None if value is None else value / HOUR
        out[f"{self.which}_detrended_last_envelope"] = float(self.detrended_envelope[-1])
        for level, value in self.detrended_decay_times_s.items():
            out[f"{self.which}_detrended_time_to_{level * 100:g}pct_h"] = (
                None if value is None else value / HOUR
            )
        return out


def swing_decay(ts, x, arrival, period, which="lateral", levels=DECAY_LEVELS) -> SwingDecay:
    """The :class:`SwingDecay` of the series x(ts) over the saves at and after ``arrival`` (s)."""
    ts = np.asarray(ts, float)
    levels = _check_levels(levels)
    parked = ts >= float(arrival)
    t, x = ts[parked] - float(arrival), np.asarray(x, float)[parked]
    starts, env = swing_envelope(t, x, period)
    detrended = swing_envelope(t, x, period, detrend=True)[1]
    reference = float(env[0])
    if not (reference > 0 and detrended[0] > 0):
        raise ValueError(
            f"the {which} swing is zero over the first period after the arrival: no decay to measure"
        )
    env = env / reference
    detrended = detrended / detrended[0]
    times = {level: decay_time(starts, env, level) for level in levels}
    times_detrended = {level: decay_time(starts, detrended, level) for level in levels}
    return SwingDecay(which, float(period), reference, starts, env, times, detrended, times_detrended)


@dataclasses.dataclass(frozen=True)
class FeedbackDecay:
    """A parked-window decay study at one n: the fixed anchor's and the feedback's swings.

    ``fixed`` and ``feedback`` map 'lateral' / 'vertical' to a :class:`SwingDecay`; ``anchor`` is
    the feedback platform's largest offset (km), speed (m/s) and its work book (J, the work the
    anchor did on the tether: negative takes energy out); ``wall_s`` each run's wall time."""

    n_segments: int
    latitude_deg: float
    speed: float
    gains: dict
    arrival_h: float
    parked_h: float
    ramp_time_s: float
    fixed: dict
    feedback: dict
    anchor: dict
    wall_s: dict
    climbs: dict = dataclasses.field(repr=False, compare=False, default_factory=dict)

    def summary(self) -> dict:
        """The study's numbers as JSON-ready scalars."""
        out = {
            "n_segments": self.n_segments,
            "latitude_deg": self.latitude_deg,
            "speed_m_s": self.speed,
            "gains": dict(self.gains),
            "arrival_h": self.arrival_h,
            "parked_h": self.parked_h,
            "ramp_time_s": self.ramp_time_s,
            **{f"fixed_{k}": v for s in self.fixed.values() for k, v in s.summary().items()},
            **{f"feedback_{k}": v for s in self.feedback.values() for k, v in s.summary().items()},
            **{f"anchor_{k}": v for k, v in self.anchor.items()},
            **{f"wall_{k}_s": v for k, v in self.wall_s.items()},
        }
        return out


def _gains(gains):
    gains = dict(gains or {})
    unknown = sorted(set(gains) - set(GAIN_NAMES))
    if unknown:
        raise ValueError(f"gains: {unknown[0]!r} is invalid: valid names are {', '.join(GAIN_NAMES)}")
    return {k: float(v) for k, v in gains.items()}


def _run(params, eq, climber, parked, max_dt, feedback):
    sup = None if feedback is None else Suppression(anchor_motion=feedback)
    start = time.perf_counter()
    result = climb(
        params,
        eq,
        climber,
        residual_time=parked,
        solve=SolveOptions(solver="ros2w", max_dt=max_dt),
        suppression=sup,
    )
    if result.result_name != "successful" or not result.finished:
        raise SimulationError(f"feedback_decay: the climb failed ({result.result_name}): {result.message}")
    return result, time.perf_counter() - start


def _series(run: Climb, which):
    return run.counterweight_lateral if which == "lateral" else run.counterweight_vertical


def _own_period(run: Climb, which):
    """The run's own fitted period of ``which`` over its parked track (s; NaN if none fits)."""
    mask = run.parked
    return dominant_period(np.asarray(run.ts)[mask], _series(run, which)[mask])


def _swings(run: Climb, arrival, periods):
    return {w: swing_decay(run.ts, _series(run, w), arrival, periods[w], w) for w in ("lateral", "vertical")}


def _anchor_numbers(run: Climb) -> dict:
    track = {k: np.asarray(v) for k, v in run.track.items()}
    return {
        "max_offset_km": float(np.max(np.abs(track["anchor_offset"]))) / 1e3,
        "max_speed_m_s": float(np.max(track["anchor_speed"])),
        "work_J": float(track["anchor_work"][-1]),
        "final_offset_km": float(np.max(np.abs(track["anchor_offset"][-1]))) / 1e3,
    }


def feedback_decay(
    params: TetherParams,
    gains: Mapping[str, float] | None,
    *,
    latitude: float = 30.0,
    speed: float = 50.0,
    parked_time: float = 600 * HOUR,
    ramp_time: float = HOUR,
    max_dt: float = 100.0,
    max_offset: float = 10e3,
    max_speed: float = 2.0,
    fixed: FeedbackDecay | None = None,
    keep_climbs: bool = False,
) -> FeedbackDecay:
    """The paper's climb at ``params`` (its n), ``latitude``, ``speed``, parked ``parked_time`` (s),
    once with the fixed anchor and once with the feedback of ``gains`` (:data:`GAIN_NAMES`; missing
    ones zero) on from the arrival (ramp ``ramp_time``), D_max = ``max_offset``, V_max = ``max_speed``:
    the :class:`FeedbackDecay`. ``fixed``: a study at the same case whose fixed-anchor run is reused
    (no second fixed run). Every input is checked before anything is compiled."""
    gains = _gains(gains)
    parked_time = _check_positive("parked_time", parked_time, "s")
    _check_positive("max_dt", max_dt, "s")
    _check_positive("speed", speed, "m/s")
    AnchorFeedback(**gains, ramp_time=ramp_time, max_offset=max_offset, max_speed=max_speed)  # checked first
    eq = solve_equilibrium(params, latitude)
    climber = paper_climber(eq, params, speed=speed)
    arrival = float(climber.profile.end_time)
    feedback = AnchorFeedback(
        **gains, start_time=arrival, ramp_time=ramp_time, max_offset=max_offset, max_speed=max_speed
    )
    case = (params.n_segments, float(latitude), float(speed), parked_time / HOUR)
    if fixed is not None and (fixed.n_segments, fixed.latitude_deg, fixed.speed, fixed.parked_h) != case:
        raise ValueError(f"fixed: its case {fixed.n_segments, fixed.latitude_deg, fixed.speed, fixed.parked_h} "
                         f"is not this one {case} (n, latitude, speed, parked h)")  # fmt: skip
    climbs = {}
    if fixed is None:
        fixed_run, fixed_wall = _run(params, eq, climber, parked_time, max_dt, None)
        climbs["fixed"] = fixed_run
        fixed_periods = {w: _own_period(fixed_run, w) for w in ("lateral", "vertical")}
        fixed_swings = _swings(fixed_run, arrival, fixed_periods)
    else:
        fixed_periods = {w: s.period_s for w, s in fixed.fixed.items()}
        fixed_swings, fixed_wall = fixed.fixed, fixed.wall_s["fixed"]
    run, wall = _run(params, eq, climber, parked_time, max_dt, feedback)
    climbs["feedback"] = run
    periods = {}
    for w in ("lateral", "vertical"):
        own = _own_period(run, w)  # a fit longer than half the window is no period: the fixed one then
        usable = np.isfinite(own) and own <= 0.5 * parked_time
        periods[w] = max(fixed_periods[w], own) if usable else fixed_periods[w]
    return FeedbackDecay(
        n_segments=params.n_segments,
        latitude_deg=float(latitude),
        speed=float(speed),
        gains=gains,
        arrival_h=arrival / HOUR,
        parked_h=parked_time / HOUR,
        ramp_time_s=float(ramp_time),
        fixed=fixed_swings,
        feedback=_swings(run, arrival, periods),
        anchor=_anchor_numbers(run),
        wall_s={"fixed": fixed_wall, "feedback": wall},
        climbs=climbs if keep_climbs else {},
    )


def _rank(study: FeedbackDecay, which):
    """Sort key of a study for ``which``: the decay times to the levels (None last), then the last envelope."""
    swing = study.feedback[which]
    return tuple(np.inf if v is None else v for v in swing.decay_times_s.values()) + (
        float(swing.envelope[-1]),
    )


def scan_gains(
    params: TetherParams, candidates: Sequence[Mapping[str, float]], **kwargs
) -> tuple[list[FeedbackDecay], dict]:
    """:func:`feedback_decay` (keyword arguments passed on) for each gain set of ``candidates``, the
    fixed anchor run once: (the studies, {'lateral': index, 'vertical': index}), each index the
    candidate with the fastest decay of that swing (the decay times to 10 %, then 1 %, then the last
    envelope) among those whose platform stayed inside the offset barrier's onset, (1 - BARRIER_WIDTH)
    D_max (None if none did)."""
    candidates = [_gains(c) for c in candidates]  # checked before any run
    if not candidates:
        raise ValueError("candidates is empty: give at least one gain set")
    max_offset = float(kwargs.get("max_offset", 10e3))
    studies, fixed = [], None
    for gains in candidates:
        study = feedback_decay(params, gains, fixed=fixed, **kwargs)
        fixed = fixed or study
        studies.append(study)
    inside = [
        i for i, s in enumerate(studies) if s.anchor["max_offset_km"] * 1e3 < (1 - BARRIER_WIDTH) * max_offset
    ]
    best = {
        w: (min(inside, key=lambda i: _rank(studies[i], w)) if inside else None)
        for w in ("lateral", "vertical")
    }
    return studies, best
