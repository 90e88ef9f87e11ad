"""The result of a climb and the quantities of the paper's climb studies (MODEL.md 8; issue 10).

Definitions (displacements are from the equilibrium):

* *lateral*: east-west, the y axis of the rotating frame (out of the anchor's
  meridian plane);
* *vertical*: in the meridian plane, normal to the equilibrium
  anchor-to-counterweight line (:attr:`ClimbGeometry.vertical`);
* *max lateral (vertical) deflection*: the largest lateral (vertical)
  displacement of any node (the counterweight included) at the track saves
  over the whole run;
* *residual amplitude*: half the peak-to-peak of the counterweight's lateral
  (vertical) displacement over the parked phase after the last arrival;
* *residual period*: the period of the sinusoid (plus mean) that fits that
  displacement best in the least-squares sense.

What needs a window (the rule of :meth:`Climb.residual_note`): the *residual
window* is the parked phase, from the last arrival to the end of the run. A
climb whose run ended before the last arrival has *not finished*: no climb
time (NaN; null in the summary) and no window. Without a window (not finished,
or a run that ends at the arrival) the residual amplitudes and periods are NaN
(null). The residual period is reported only if the window holds at least one
full period of the estimate (the fit scans periods up to four times the window,
so a shorter window cannot confirm one); else NaN. The amplitude over a window
shorter than one period of the motion is a lower bound: it is reported, with a
warning in the summary's ``notes``.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..integrate.checkpoints import atomic_write
from ..physics.climber import ClimbState
from .climb_chunk import first_track, record_keys, state_from_record
from .outcome import RunResult, Stats, result_item, result_name, result_of

__all__ = ["Climb", "dominant_period"]

HOUR = 3600.0


#: The array fields :meth:`Climb.save` writes beside the track (and :meth:`Climb.load` reads).
_ARRAY_FIELDS = (
    "ts",
    "snapshot_ts",
    "snapshot_nodes",
    "snapshot_reference",
    "snapshots",
    "anchor",
    "vertical",
    "start_times",
    "arrival_times",
)


def _arrays(x):
    return jnp.asarray(x)


def _track(track):
    return {k: jnp.asarray(v) for k, v in track.items()}


def _float64(x):
    return jnp.asarray(x, jnp.float64)


class Climb(eqx.Module):
    """A simulated climb (SI units; jax arrays, a pytree: NumPy only in :meth:`save` and :meth:`summary`).

    Attributes:
        ts: (T,) track save times, t = 0 first (s).
        track: the saved series, each (T, ...): ``positions`` (T, K, 3) and
            ``velocities`` of the elevators, ``distance`` (T, K) along the
            equilibrium tether from the anchor (m), ``relative_speed`` V_e and
            ``target_speed`` V (T, K), ``drive`` F_p (N), ``tension`` T_e (N),
            ``contact`` (T, K) the contact spring, ``xi``, ``integral`` (m),
            ``drive_work`` (T, K) (J), ``counterweight_displacement`` (T, 3),
            ``counterweight_velocity`` (T, 3), ``max_lateral``/``max_vertical``
            (T,) the largest node deflections and the nodes where they occur,
            ``energy`` (T,) the Jacobi integral of tether plus elevators less the
            tether's at equilibrium (J), ``damping_work`` (T,) (J).
        snapshot_ts: (S,) snapshot times (s).
        snapshot_nodes: (M,) indices of the snapshot nodes (counterweight last).
        snapshot_reference: (M, 3) their equilibrium positions (m).
        snapshots: (S, M, 3) their displacements from equilibrium (m).
        anchor: (3,) the anchor (m).
        vertical: (3,) the vertical unit vector.
        start_times, arrival_times: (K,) (s).
        latitude_deg: () the anchor's latitude.
        final_state: the state at the end (a ClimbState; None for a climb read by :meth:`load`
            or cut from a batch).
        stats: a :class:`~tether_jax.simulation.outcome.Stats` (a mapping): steps,
            rejected_steps, chunks, wall/compile/solve time (s), solver, tolerances, native.
        result: a :class:`~tether_jax.simulation.outcome.RunResult` item (``RunResult.successful``,
            or the failure's item with throw=False); it compares equal to its name.
        message: "" when successful, else the failure's message.
    """

    ts: Float[Array, " T"] = eqx.field(converter=_arrays)
    track: dict[str, Array] = eqx.field(converter=_track)
    snapshot_ts: Float[Array, " S"] = eqx.field(converter=_arrays)
    snapshot_nodes: Int[Array, " M"] = eqx.field(converter=_arrays)
    snapshot_reference: Float[Array, "M 3"] = eqx.field(converter=_arrays)
    snapshots: Float[Array, "S M 3"] = eqx.field(converter=_arrays)
    anchor: Float[Array, " 3"] = eqx.field(converter=_arrays)
    vertical: Float[Array, " 3"] = eqx.field(converter=_arrays)
    start_times: Float[Array, " K"] = eqx.field(converter=_arrays)
    arrival_times: Float[Array, " K"] = eqx.field(converter=_arrays)
    latitude_deg: Float[Array, ""] = eqx.field(converter=_float64)
    final_state: ClimbState | None
    stats: Stats = eqx.field(converter=Stats.of)
    result: RunResult = eqx.field(converter=result_item)
    message: str = eqx.field(default="", static=True)
    #: the dampers and anchor motion the climb ran with (None: neither; not kept by :meth:`save`)
    suppression: object = None

    @property
    def result_name(self) -> str:
        """The name of :attr:`result`: "successful", "max_steps_reached", ..."""
        return result_name(self.result)

    @classmethod
    def from_records(
        cls,
        records,
        y0,
        args,
        snap_nodes,
        equilibrium,
        climbers,
        coupling,
        stats,
        failure=None,
        suppression=None,
    ):
        """Assemble the chunk records of :func:`tether_jax.simulation.climbing.climb` (the initial state
        first); ``failure``: the exception that stopped the run, or None."""
        first = first_track(y0, args)
        track = {}
        for key in record_keys(y0)[0]:
            parts = [np.asarray(first[key])[None]] + [r[key] for r in records]
            track[key] = np.concatenate(parts)
        ts = np.concatenate([[0.0]] + [r["ts"] for r in records])
        dx0 = np.asarray(y0.tether.displacements)[snap_nodes][None]
        snapshot_ts = np.concatenate([[0.0]] + [r["snapshot_ts"] for r in records])
        snapshots = np.concatenate([dx0] + [r["snapshots"] for r in records])
        final = state_from_record(records[-1], y0.tidal_work is not None, y0) if records else y0
        return cls(
            ts=ts,
            track=track,
            snapshot_ts=snapshot_ts,
            snapshot_nodes=np.asarray(snap_nodes),
            snapshot_reference=np.asarray(equilibrium.positions)[snap_nodes],
            snapshots=snapshots,
            anchor=np.asarray(equilibrium.anchor),
            vertical=np.asarray(args.geometry.vertical),
            start_times=np.atleast_1d(np.asarray(climbers.profile.start_time, dtype=float)),
            arrival_times=np.atleast_1d(np.asarray(climbers.profile.end_time, dtype=float)),
            latitude_deg=float(equilibrium.latitude_deg),
            final_state=final,
            stats=stats,
            result=result_of(failure),
            message="" if failure is None else str(failure),
            suppression=suppression,
        )

    # ------------------------------------------------------------ files
    def save(self, path) -> None:
        """Write the climb to an ``.npz`` file (atomically; :meth:`load` reads it back).

        The meta's ``result`` is "successful" or the failure's message, as before
        :class:`RunResult`; ``result_name`` is the item's name.
        """
        import json

        arrays = {f"track_{k}": np.asarray(v) for k, v in self.track.items()}
        for name in _ARRAY_FIELDS:
            arrays[name] = np.asarray(getattr(self, name))
        name = self.result_name
        meta = {
            "latitude_deg": float(self.latitude_deg),
            "stats": dict(self.stats),
            "result": name if name == "successful" else self.message,
            "result_name": name,
            "format": "tether_jax climb/1",
            "units": "SI (s, m, m/s, N, J)",
        }
        arrays["meta"] = np.asarray(json.dumps(meta, default=float))

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)

        atomic_write(str(path), write)

    @classmethod
    def load(cls, path) -> Climb:
        """Read a climb written by :meth:`save` (its ``final_state`` is not stored: None).

        A file written before :class:`RunResult` has no ``result_name``: a failure
        there reads as ``solver_failed``, with its message.
        """
        import json

        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            track = {k[len("track_") :]: np.array(z[k]) for k in z.files if k.startswith("track_")}
            fields = {name: np.array(z[name]) for name in _ARRAY_FIELDS}
        legacy = meta["result"]
        name = meta.get("result_name", "successful" if legacy == "successful" else "solver_failed")
        return cls(
            track=track,
            latitude_deg=meta["latitude_deg"],
            final_state=None,
            stats=meta["stats"],
            result=name,
            message="" if name == "successful" else legacy,
            **fields,
        )

    # ------------------------------------------------------------ series
    @property
    def counterweight_lateral(self) -> np.ndarray:
        """(T,) the counterweight's lateral (east, y) displacement (m)."""
        return np.asarray(self.track["counterweight_displacement"])[:, 1]

    @property
    def counterweight_vertical(self) -> np.ndarray:
        """(T,) the counterweight's vertical displacement (m)."""
        return np.asarray(self.track["counterweight_displacement"]) @ np.asarray(self.vertical)

    @property
    def end_time(self) -> float:
        """The end of the run: the last track save (s); earlier than planned for a failed run."""
        return float(self.ts[-1]) if self.ts.size else 0.0

    @property
    def arrived(self) -> np.ndarray:
        """(K,) whether each climber reached the end of its profile before the run ended."""
        arrivals = np.asarray(self.arrival_times)
        slack = 1e-9 * max(1.0, float(np.max(np.abs(arrivals))))
        return arrivals <= self.end_time + slack

    @property
    def finished(self) -> bool:
        """Whether every climber arrived before the run ended."""
        return bool(np.all(self.arrived))

    @property
    def climb_times(self) -> np.ndarray:
        """(K,) arrival minus start time of each climber (s); NaN for one that has not arrived."""
        return np.where(self.arrived, np.asarray(self.arrival_times) - np.asarray(self.start_times), np.nan)

    @property
    def residual_window(self) -> float:
        """Length of the parked phase, the last arrival to the end of the run (s); 0 if not finished."""
        if not self.finished:
            return 0.0
        return max(0.0, self.end_time - float(np.max(self.arrival_times)))

    @property
    def parked(self) -> np.ndarray:
        """(T,) mask of the track saves after the last arrival (none if the climb has not finished)."""
        if not self.finished:
            return np.zeros(self.ts.shape, bool)
        return np.asarray(self.ts) >= float(np.max(self.arrival_times))

    @property
    def energy_balance(self) -> np.ndarray:
        """(T,) E(t) - E(0) - (drive + damping + tidal work): zero for an exactly conservative coupling (J)."""
        track = {k: np.asarray(v) for k, v in self.track.items()}
        e = track["energy"]
        work = np.sum(track["drive_work"], axis=-1) + track["damping_work"]
        work = (
            work
            + track.get("tidal_work", 0.0)
            + track.get("damper_work", 0.0)
            + track.get("anchor_work", 0.0)
        )
        return (e - e[0]) - (work - work[0])

    # ------------------------------------------------------------ the studies' numbers
    def max_lateral_deflection(self) -> float:
        return float(np.max(self.track["max_lateral"]))

    def max_vertical_deflection(self) -> float:
        return float(np.max(self.track["max_vertical"]))

    def residual_amplitude(self, which: str = "lateral") -> float:
        """Half peak-to-peak of the counterweight's displacement after the last arrival (m).

        NaN without a residual window (not finished, or no time after the
        arrival); over a window shorter than one period it is a lower bound
        (:meth:`residual_note`).
        """
        x = self._series(which)[self.parked]
        if self.residual_window <= 0 or x.size < 2:
            return float("nan")
        return float(0.5 * (np.max(x) - np.min(x)))

    def residual_period(self, which: str = "lateral") -> float:
        """The best-fitting sinusoid's period over the parked phase (s).

        NaN unless the window holds at least one full period of the estimate
        (and 8 saves over at least 2 h): a shorter window cannot confirm it.
        """
        period = self._period_estimate(which)
        return period if period <= self.residual_window else float("nan")

    def _period_estimate(self, which) -> float:
        mask = self.parked
        return dominant_period(np.asarray(self.ts)[mask], self._series(which)[mask])

    def residual_note(self, which: str = "lateral") -> str | None:
        """Why the residual amplitude or period of ``which`` is missing or a lower bound (None: neither)."""
        window = self.residual_window
        if not self.finished:
            return (
                f"the climb has not finished (the run ends at {self.end_time / HOUR:.4g} h, before the arrival at "
                f"{float(np.max(self.arrival_times)) / HOUR:.4g} h): no residual window"
            )
        if window <= 0 or int(np.sum(self.parked)) < 2:
            return "no residual window (the run ends at the arrival): no residual amplitude or period"
        estimate = self._period_estimate(which)
        if not np.isfinite(estimate):
            return (
                f"the {which} residual window of {window / HOUR:.4g} h is too short to fit a period (at least 8 "
                "saves over 2 h): no period; the amplitude is a lower bound"
            )
        if estimate > window:
            return (
                f"the {which} residual window of {window / HOUR:.4g} h is shorter than one period of the motion "
                f"(the fit suggests {estimate / HOUR:.4g} h): no period; the amplitude is a lower bound"
            )
        return None

    def _series(self, which):
        if which == "lateral":
            return self.counterweight_lateral
        if which == "vertical":
            return self.counterweight_vertical
        raise ValueError(f"which = {which!r} is invalid: valid values are 'lateral', 'vertical'")

    def speed_error(self) -> float:
        """Largest |V_e - V| while the climbers move (m/s)."""
        ts, starts, arrivals = (np.asarray(x) for x in (self.ts, self.start_times, self.arrival_times))
        moving = (ts[:, None] > starts[None]) & (ts[:, None] < arrivals[None])
        err = np.abs(np.asarray(self.track["relative_speed"]) - np.asarray(self.track["target_speed"]))
        return float(np.max(np.where(moving, err, 0.0)))

    def summary(self) -> dict:
        """The numbers of the paper's climb studies (issue 10's JSON fields), SI converted to km and h.

        ``status`` is "finished" or "not finished" (the run ended before the
        last arrival); a number that needs what the run does not have is None
        (null in JSON), and ``notes`` says why (the rule of the module docstring).
        """

        def number(x, scale):
            x = float(x)
            return x / scale if np.isfinite(x) else None

        notes = [n for n in dict.fromkeys(self.residual_note(w) for w in ("lateral", "vertical")) if n]
        return {
            "latitude_deg": float(self.latitude_deg),
            "status": "finished" if self.finished else "not finished",
            "climb_time_h": number(np.max(self.climb_times), HOUR),
            "residual_window_h": self.residual_window / HOUR,
            "max_lateral_deflection_km": self.max_lateral_deflection() / 1e3,
            "max_vertical_deflection_km": self.max_vertical_deflection() / 1e3,
            "residual_lateral_amplitude_km": number(self.residual_amplitude("lateral"), 1e3),
            "residual_vertical_amplitude_km": number(self.residual_amplitude("vertical"), 1e3),
            "residual_lateral_period_h": number(self.residual_period("lateral"), HOUR),
            "residual_vertical_period_h": number(self.residual_period("vertical"), HOUR),
            "max_speed_error_m_s": self.speed_error(),
            "steps": int(self.stats["steps"]),
            "wall_s": float(self.stats["wall_time_s"]),
            "notes": notes,
            **self._suppression_summary(),
        }

    def _suppression_summary(self) -> dict:
        """With dampers or anchor motion: their mass, harvested energy, the drives' work, the anchor's extremes
        (a feedback platform's: the largest |e|, |n| and sqrt(e'^2 + n'^2) at the track's saves)."""
        sup = self.suppression
        if sup is None or (sup.dampers is None and sup.anchor_motion is None):
            return {}
        track = {k: np.asarray(v) for k, v in self.track.items()}
        out = {"drive_work_J": float(np.sum(track["drive_work"][-1]))}
        if sup.dampers is not None:
            out["damper_mass_kg"] = float(sup.dampers.total_mass)
            out["harvested_energy_J"] = float(-sup.dampers.efficiency * track["damper_work"][-1])
        if sup.anchor_motion is not None:
            if "anchor_offset" in track:  # a feedback platform: its state and speed at the saves
                offset = float(np.max(np.abs(track["anchor_offset"])))
                speed = float(np.max(track["anchor_speed"]))
            else:
                offset, speed = sup.anchor_motion.max_offset_and_speed()
            out["anchor_max_offset_km"] = offset / 1e3
            out["anchor_max_speed_m_s"] = speed
            out["anchor_work_J"] = float(track["anchor_work"][-1])
        return out


def dominant_period(
    t: np.ndarray, x: np.ndarray, min_period: float = 2 * HOUR, max_period: float = 400 * HOUR
):
    """The period (s) of the sinusoid a + b cos(w t) + c sin(w t) that fits (t, x) best.

    A scan of periods between ``min_period`` and ``max_period`` (capped at four
    times the span), then a golden-section refinement. NaN for fewer than 8
    samples or a span shorter than ``min_period``.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if t.size < 8 or t[-1] - t[0] < min_period:
        return float("nan")
    span = t[-1] - t[0]
    tt = t - t[0]
    xc = x - np.mean(x)

    def misfits(periods):
        """Each period's least-squares misfit: the 3 x 3 normal equations of the basis (1, cos, sin),
        well conditioned here (a period is at most four spans), solved in blocks of 64 periods, and
        the residual summed directly (no cancellation where the fit is good)."""
        out = []
        for block in np.array_split(periods, max(1, len(periods) // 64)):
            w = (2 * np.pi / block)[:, None] * tt
            basis = np.stack([np.ones_like(w), np.cos(w), np.sin(w)], axis=1)  # (P, 3, N)
            gram = np.einsum("pin,pjn->pij", basis, basis)
            coef = np.linalg.solve(gram, np.einsum("pin,n->pi", basis, xc)[..., None])
            out.append(np.sum((np.einsum("pin,pi->pn", basis, coef[..., 0]) - xc) ** 2, axis=1))
        return np.concatenate(out)

    hi = min(max_period, 4 * span)
    grid = np.geomspace(min_period, hi, 400)
    costs = misfits(grid)
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    g = (np.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = misfits(np.array([c, d]))
    for _ in range(60):  # golden section: one new misfit a step
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = misfits(np.array([c]))[0]
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = misfits(np.array([d]))[0]
    return float(0.5 * (a + b))
