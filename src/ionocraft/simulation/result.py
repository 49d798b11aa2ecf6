"""The result of a simulation run: its records, metrics and summaries, and its outputs (CSV, NPZ, JSON).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..io.display import RichDisplay, _shown
from ..io.reprs import short_repr as _short_repr
from ..model.states import (
    DAMPING_NAMES,
    DAMPING_UNITS,
    N_STATES,
    STATE_NAMES,
    STATE_UNITS,
    input_names,
)
from ..units import ordinal as _ordinal
from .figures import plot_time_series
from .metrics import VEHICLE_METRICS, _statistics, wrap_angle
from .outputs import npz_members as _npz_members
from .outputs import supply_command as _supply_command
from .outputs import to_csv as _to_csv
from .outputs import to_npz as _to_npz
from .outputs import to_summary_csv as _to_summary_csv
from .quaternion import tilt_angle
from .scenarios import DEFAULT_SETTLING

__all__ = ["SimulationResult", "VEHICLE_METRICS"]

_wrap = wrap_angle


#: summary key -> its step metric (:attr:`SimulationResult.step_metrics`)
_STEP_KEYS = {"final_position_error": "final_position_error_m", "max_abs_yaw_error": "max_abs_yaw_error_rad",
              "final_abs_yaw_error": "final_abs_yaw_error_rad", "max_abs_attitude": "max_abs_attitude_rad"}

#: Vehicles per chunk of :meth:`SimulationResult.vehicle_metrics` (arrays of chunk x records x 12).
_METRICS_CHUNK = 32


def _format_error(value, angle):
    if angle:
        deg = math.degrees(value)
        return f"{deg:.1f} deg" if deg >= 10 else f"{deg:.3g} deg"
    return f"{value * 1e3:.3g} mm"


@dataclass(eq=False)
class SimulationResult(RichDisplay):
    """Named time series of a batch of simulated vehicles.

    Attributes
    ----------
    time : numpy.ndarray, shape (R,)
        Record times (s).
    states : numpy.ndarray, shape (N, R, 12)
        States in the paper's order (NaN after a vehicle stopped).
    thrust_commanded, thrust_applied : numpy.ndarray, shape (N, R, M)
        Thrust the controller asked for and thrust the thrusters produced (N).
    reference : numpy.ndarray, shape (N, 12)
    thrust_limits : numpy.ndarray, shape (N, M, 2)
    saturated_time : numpy.ndarray, shape (N, M)
        Time (s) each thruster's command was limited.
    saturated_any_time : numpy.ndarray, shape (N,)
        Time (s) at least one thruster was limited.
    run_time : numpy.ndarray, shape (N,)
        Simulated time (s) until completion or stop.
    stop_reason : list of str
        "completed" or "diverged: ..." per vehicle.
    scenario, model, method : str
    dt : float
    vehicle_names : list of str
    yaw_target : float or None
    initial_state : numpy.ndarray, shape (N, 12)
    hold : str
        ``'step'`` or ``'none'`` (RK4), ``'continuous'`` (adaptive).
    record_every : int
        Steps between records.
    settling : tuple of SettlingBand
        The scenario's settling rule (see :meth:`settling_time`).
    plant : dict of numpy.ndarray
        Each vehicle's simulated plant: ``mass`` (N,) kg, ``inertia`` (N, 3)
        kg m^2 about x, y, z, ``thrust_gain`` (N, M), ``damping`` (N, 6) in
        the order of :data:`ionocraft.model.states.DAMPING_NAMES`,
        ``sensor_noise_std`` (N, 12) SI, in the state order.
    provenance : dict
        What produced the result (:func:`ionocraft.io.outputs.provenance`).
    fastest_pole : float
        Largest ``|eigenvalue|`` (1/s) of the controllers' closed-loop
        hover linearization ``A - B K`` (0 for open loop); the summary warns
        when ``dt`` is long against it (``dt |lambda| > 0.5``), where the
        digital controller no longer approximates the continuous design.
    attitude : numpy.ndarray, shape (N, R, 7), or None
        The ``quaternion`` model only: the attitude quaternion (w, x, y, z,
        body to world) and the body rates about x, y, z (rad/s) at each
        record (the Euler angles in `states` come from it).
    step_metrics : dict or None
        The metrics taken by the kernel at every step, whatever is recorded
        (:func:`~ionocraft.simulation.metrics.step_metrics`): the peaks,
        final values, settling time and target of :meth:`vehicle_metrics`
        and :meth:`summary` come from it.  None (a result made otherwise):
        they are taken on the records.
    actuation : str
        How the law drove the thrusters: ``'thrust'`` (thrust commands),
        ``'voltage'`` or ``'current'`` (each thruster's supply).
    electrics : numpy.ndarray, shape (N, 4, M) or (1, 4, M), or None
        The supply law's arrays (one row when every vehicle shares them) of the ``voltage`` and ``current``
        actuations (rows: ``beta d / mu`` in N/A, Townsend C in A/V^2, onset
        voltage V0 and supply limit in V); see :meth:`supply_command`.
    """

    time: np.ndarray
    states: np.ndarray
    thrust_commanded: np.ndarray
    thrust_applied: np.ndarray
    reference: np.ndarray
    thrust_limits: np.ndarray
    saturated_time: np.ndarray
    saturated_any_time: np.ndarray
    run_time: np.ndarray
    stop_reason: list
    scenario: str
    model: str
    method: str
    dt: float
    vehicle_names: list
    yaw_target: float | None = None
    state_names: list = field(default_factory=lambda: list(STATE_NAMES))
    initial_state: np.ndarray | None = None
    hold: str = "step"
    record_every: int = 1
    settling: tuple = DEFAULT_SETTLING
    plant: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    fastest_pole: float = 0.0
    attitude: np.ndarray | None = None
    step_metrics: dict | None = field(default=None, repr=False)
    actuation: str = "thrust"
    electrics: np.ndarray | None = field(default=None, repr=False)

    def __repr__(self):
        """One line: vehicle(s), scenario, vehicles x records, controller, model when not the paper's."""
        names = list(dict.fromkeys(self.vehicle_names))
        who = names[0] if len(names) == 1 else f"{len(names)} vehicle files"
        settings = self.provenance.get("settings", {}) if isinstance(self.provenance, dict) else {}
        ctrl = settings.get("controller") or ("open loop" if self.fastest_pole == 0 else "")
        n = self.n_vehicles
        size = f"{n} vehicle{'s' if n != 1 else ''} x {len(self.time)} records"
        return _short_repr(self, who, self.scenario or "thrust input", size, ctrl,
                           "" if self.model == "paper" else f"model {self.model}")

    def _display_title(self):
        what = f"{self.n_vehicles:,} vehicles" if self.n_vehicles > 1 else self.summary(0)["vehicle"]
        return f"simulation: {self.scenario or 'thrust input'} of {what} (model {self.model})"

    def _display_rows(self):
        labels = {"final_position_error": ("final position error", "m"),
                  "max_abs_yaw_error": ("largest |yaw error|", "rad"),
                  "final_abs_yaw_error": ("final |yaw error|", "rad"),
                  "max_abs_attitude": ("largest |pitch|, |roll|", "rad"),
                  "settling_time": ("settling time", "s"),
                  "saturated_fraction": ("steps at a thrust limit", "fraction")}
        if self.n_vehicles == 1:
            s = self.summary(0)
            return [("stop reason", s["stop_reason"], ""), ("simulated time", s["run_time"], "s"),
                    ("target reached", s["target_reached"], "")] + \
                [(labels[k][0], s[k], labels[k][1]) for k in ("settling_time", "final_position_error",
                                                             "max_abs_attitude", "max_abs_yaw_error",
                                                             "final_abs_yaw_error", "saturated_fraction")] + \
                [("warnings", list(s["warnings"]), "")]
        mc = self.monte_carlo_summary()
        rows = [("vehicles", mc["n_vehicles"], ""), ("completed", mc["completed"], ""),
                ("target reached", mc["target_reached"], ""), ("settled", mc["settled"], ""),
                ("stop reasons", [f"{k}: {v}" for k, v in mc["stop_reasons"].items()], "")]
        for key, value in mc.items():
            if isinstance(value, dict) and "median" in value:
                base = key.rsplit("_", 1)[0] if key.endswith(("_s", "_m", "_rad")) else key
                label, unit = labels.get(base, (base.replace("_", " "), ""))
                known = [float(value[q]) for q in ("median", "p5", "p95") if value[q] is not None]
                shown, shown_unit = _shown(known, unit) if known else (known, unit)
                it = iter(shown)
                fmt = [("-" if value[q] is None else (lambda v: v if isinstance(v, str) else f"{v:.4g}")(next(it)))
                       for q in ("median", "p5", "p95")]
                rows.append((f"{label}: median (5 - 95 %)", f"{fmt[0]} ({fmt[1]} - {fmt[2]})", shown_unit))
        return rows

    def _display_text(self):
        return None

    @property
    def n_vehicles(self):
        """Number of simulated vehicles N."""
        return self.states.shape[0]

    @property
    def input_names(self):
        """``thrust_1 ... thrust_M``."""
        return input_names(self.thrust_applied.shape[2])

    def state(self, name):
        """Time series of one state, shape (N, R)."""
        return self.states[:, :, STATE_NAMES.index(name)]

    @property
    def saturated_fraction(self):
        """Fraction of the run each thruster was limited, shape (N, M)."""
        return self.saturated_time / np.maximum(self.run_time, 1e-300)[:, None]

    def yaw_error(self, vehicle=None):
        """Yaw minus reference yaw, wrapped to (-pi, pi]: shape (N, R), or (R,) for one vehicle."""
        if vehicle is None:
            return self._yaw_errors(slice(None))
        return self._yaw_errors(slice(vehicle, vehicle + 1))[0]

    def _yaw_errors(self, vehicles):
        """:meth:`yaw_error` of the vehicles of a slice, shape (n, R)."""
        j = STATE_NAMES.index("yaw")
        return _wrap(self.states[vehicles, :, j] - self.reference[vehicles, None, j])

    def _last_row(self, vehicle):
        rows = self.states[vehicle]
        ok = np.where(np.all(np.isfinite(rows), axis=1))[0]
        return int(ok[-1]) if ok.size else None

    def final_state(self, vehicle=0):
        """Last finite recorded state of a vehicle as {state name: value}."""
        i = self._last_row(vehicle)
        last = self.states[vehicle, i] if i is not None else np.full(N_STATES, np.nan)
        return {n: float(v) for n, v in zip(STATE_NAMES, last)}

    # ------------------------------------------------------------------ settling

    def _errors(self, vehicle, columns=None):
        """State errors (R, c) and initial error (c,) of a vehicle, yaw wrapped, for the state `columns`.

        `vehicle` may also be a slice of vehicles: shapes (n, R, c) and (n, c);
        `columns` (state indices) defaults to all 12.
        """
        columns = list(range(N_STATES)) if columns is None else list(columns)
        ref = self.reference[vehicle][..., columns]
        err = self.states[vehicle][..., columns] - ref[..., None, :]
        x0 = self.initial_state[vehicle] if self.initial_state is not None else self.states[vehicle][..., 0, :]
        e0 = np.asarray(x0, dtype=float)[..., columns] - ref
        yaw = STATE_NAMES.index("yaw")
        if yaw in columns:
            c = columns.index(yaw)
            err[..., c] = _wrap(err[..., c])
            e0[..., c] = _wrap(e0[..., c])
        return err, e0

    def _bands(self, vehicle, tolerance=None):
        """Per band: its definition, the band (SI) per column (k,), and the error series (R, k).

        `vehicle` may also be a slice of vehicles: shapes (n, k) and (n, R, k).
        """
        used = sorted({STATE_NAMES.index(s) for band in self.settling for s in band.states})
        err, e0 = self._errors(vehicle, used)
        out = []
        for band in self.settling:
            idx = [used.index(STATE_NAMES.index(s)) for s in band.states]
            rel = band.relative if tolerance is None or band.relative == 0 else float(tolerance)
            if band.combine == "norm":
                series = np.linalg.norm(err[..., idx], axis=-1)[..., None]
                size = np.linalg.norm(e0[..., idx], axis=-1)[..., None]
            else:
                series = np.abs(err[..., idx])
                size = np.abs(e0[..., idx])
            limit = np.maximum(rel * size, band.floor)
            out.append((band, limit, series))
        return out

    def _inside(self, vehicle, tolerance=None):
        """Whether every band holds, per recorded sample: shape (R,), or (n, R) for a slice of vehicles."""
        inside = None
        for _, limit, series in self._bands(vehicle, tolerance):
            holds = np.all(series <= limit[..., None, :], axis=-1)
            inside = holds if inside is None else inside & holds
        return np.ones(self.states[vehicle].shape[:-1], dtype=bool) if inside is None else inside

    def settling_definition(self, vehicle=0):
        """The settling rule of the run in words, with the band values of this vehicle."""
        parts = []
        for band, limit, _ in self._bands(vehicle):
            angle = all(s in ("pitch", "roll", "yaw") for s in band.states)
            values = ", ".join(_format_error(v, angle) for v in limit)
            if band.combine == "each" and len(band.states) > 1:
                values = ", ".join(f"{s} {_format_error(v, angle)}" for s, v in zip(band.states, limit))
            parts.append(f"{band.text()}: {values}")
        return ("settled when every band holds until the end: " + "; ".join(parts)
                + "; target reached when the run completed and every band holds at its last sample")

    def settling_time(self, vehicle=0, tolerance=None):
        """Time (s) after which every settling band of the scenario holds until the end, or None.

        The bands are the scenario's (:attr:`settling`, see
        :class:`~ionocraft.simulation.scenarios.SettlingBand`): each is
        ``max(relative * |initial error|, floor)`` on the named states, for
        example ``yaw-step``: the yaw error within 2 % of the 90 deg step;
        ``position-step``: the position error (norm) within 2 % of the step
        size; ``hover-recovery``: each of x, y, z and pitch, roll, yaw
        within 2 % of its initial offset (floors 1 mm and 1 mrad).  Measured
        at every step (:attr:`step_metrics`, whatever is recorded); with
        another `tolerance`, or without step metrics, on the recorded samples.

        Parameters
        ----------
        vehicle : int, optional
        tolerance : float, optional
            Replace the bands' relative size (default: the scenario's, 0.02).

        Returns
        -------
        float or None
            Seconds; None if the run stopped or a band does not hold at the end.
        """
        if self.stop_reason[vehicle] != "completed":
            return None
        if self.step_metrics is not None and tolerance is None:
            settle = self.step_metrics["settling_time_s"][vehicle]
            return float(settle) if np.isfinite(settle) else None
        return self._settled_after(self._inside(vehicle, tolerance))

    def _settled_after(self, inside):
        """Settling time (s) from the samples where every band holds, or None if the last does not."""
        if not inside[-1]:
            return None
        idx = np.flatnonzero(~inside)
        return float(self.time[idx[-1] + 1]) if idx.size else 0.0

    def target_check(self, vehicle=0):
        """Whether the scenario's target was reached, and warnings when not.

        Reached: the run completed and every settling band holds at the last
        recorded sample.

        Returns
        -------
        tuple of (bool, list of str)
        """
        warnings = []
        if self.stop_reason[vehicle] != "completed":
            warnings.append(f"run stopped early: {self.stop_reason[vehicle]}")
        last = self._last_row(vehicle)
        for band, limit, series in self._bands(vehicle):
            if last is None:
                break
            final = series[last]
            ratio = final / limit
            if np.all(final <= limit):
                continue
            k = int(np.argmax(ratio))
            angle = all(s in ("pitch", "roll", "yaw") for s in band.states)
            what = band.label or ", ".join(band.states)
            which = f" {band.states[k]}" if band.combine == "each" and len(band.states) > 1 else ""
            warnings.append(f"{what} target not reached: final{which} error {_format_error(final[k], angle)} "
                            f"(band {_format_error(limit[k], angle)})")
        return (not warnings), warnings

    # ------------------------------------------------------------------ summaries

    def summary(self, vehicle=0):
        """JSON-ready summary of one vehicle's run.

        Keys (units SI): ``final_state``, ``reference`` (by state name);
        ``target_reached`` and ``warnings`` (see :meth:`target_check`);
        ``settling_time`` (s or None, see :meth:`settling_time`) and
        ``settling_definition`` (its rule in words, with the band values);
        ``settling_bands`` (per band: states, how combined, band and final
        error); the derived figures of :data:`VEHICLE_METRICS`
        (``final_position_error``, ``max_abs_yaw_error``,
        ``final_abs_yaw_error``, ``max_abs_attitude``,
        ``saturated_fraction``), per-thruster saturation, and the run's
        settings.
        """
        yaw_err = np.abs(self.yaw_error(vehicle))
        fin = np.isfinite(yaw_err)
        att = np.abs(self.states[vehicle][:, [STATE_NAMES.index("pitch"), STATE_NAMES.index("roll")]])
        reached, warnings = self.target_check(vehicle)
        if self.scenario == "open-loop-thrust":
            # no controller pursues the reference: say only that the run stopped, not that a target was missed
            warnings = [w for w in warnings if w.startswith("run stopped early")]
        warnings = warnings + self.run_warnings()
        last = self._last_row(vehicle)
        bands = []
        for band, limit, series in self._bands(vehicle):
            final = series[last] if last is not None else np.full(limit.shape, np.nan)
            bands.append({"label": band.label, "states": list(band.states), "combine": band.combine,
                          "relative": band.relative, "floor": band.floor, "band": limit.tolist(),
                          "final_error": final.tolist()})
        pos = [STATE_NAMES.index(s) for s in ("x", "y", "z")]
        pos_err = (float(np.linalg.norm(self.states[vehicle, last, pos] - self.reference[vehicle, pos]))
                   if last is not None else None)
        figures = {"final_position_error": pos_err,
                   "max_abs_yaw_error": float(yaw_err[fin].max()) if fin.any() else None,
                   "final_abs_yaw_error": float(yaw_err[fin][-1]) if fin.any() else None,
                   "max_abs_attitude": float(np.nanmax(att)) if np.isfinite(att).any() else None}
        if self.step_metrics is not None:          # taken at every step, whatever is recorded
            for key in figures:
                value = self.step_metrics[_STEP_KEYS[key]][vehicle]
                figures[key] = float(value) if np.isfinite(value) else None
            reached = bool(self.step_metrics["target_reached"][vehicle])
        return {
            "vehicle": self.vehicle_names[vehicle],
            "scenario": self.scenario,
            "model": self.model,
            "method": self.method,
            "hold": self.hold,
            "dt": self.dt,
            "record_every": self.record_every,
            "duration": float(self.time[-1]),
            "stop_reason": self.stop_reason[vehicle],
            "run_time": float(self.run_time[vehicle]),
            "target_reached": reached,
            "warnings": warnings,
            "final_state": self.final_state(vehicle),
            "reference": {n: float(v) for n, v in zip(STATE_NAMES, self.reference[vehicle])},
            **figures,
            "saturated_fraction": float(self.saturated_any_time[vehicle] / max(self.run_time[vehicle], 1e-300)),
            "saturated_fraction_per_thruster": self.saturated_fraction[vehicle].tolist(),
            "saturated_time_per_thruster": self.saturated_time[vehicle].tolist(),
            "settling_time": self.settling_time(vehicle),
            "settling_definition": self.settling_definition(vehicle),
            "settling_bands": bands,
            **({} if self.attitude is None else {"max_tilt": self.max_tilt(vehicle)}),
        }

    def run_warnings(self):
        """Warnings about the whole run, the same for every vehicle (a long dt, thinned records).

        Returns
        -------
        list of str
            Also at the end of each :meth:`summary`'s ``warnings``.
        """
        warnings = []
        if self.method == "rk4" and self.fastest_pole * self.dt > 0.5:
            tau = 1.0 / self.fastest_pole
            warnings.append(f"dt = {self.dt:g} s is long for this controller: its fastest closed-loop mode "
                            f"has a time constant of {tau:.3g} s (dt |lambda| = {self.fastest_pole * self.dt:.3g} "
                            f"> 0.5), so the run shows the sampling, not the design; use dt <= {0.2 * tau:.2g} s")
        if self.record_every > 1:
            every = self.record_every * self.dt
            if self.step_metrics is not None and self.step_metrics.get("every_steps", 1) == 1:
                warnings.append(f"records thinned to every {_ordinal(self.record_every)} step ({every:.3g} s): the "
                                "series, files and figures hold those samples; settling time, peaks and final "
                                "values are taken at every step")
            else:
                warnings.append(f"records thinned to every {_ordinal(self.record_every)} step ({every:.3g} s): "
                                "settling time, peaks and final values are taken on those samples")
        return warnings

    def max_tilt(self, vehicle=0):
        """Largest angle (rad) between the body z axis and up over the records (quaternion model; else None).

        Parameters
        ----------
        vehicle : int, optional
        """
        if self.attitude is None:
            return None
        if self.step_metrics is not None:
            tilt = self.step_metrics["max_tilt_rad"][vehicle]
            return float(tilt) if np.isfinite(tilt) else None
        q = self.attitude[vehicle, :, :4]
        ok = np.all(np.isfinite(q), axis=1)
        return float(tilt_angle(q[ok]).max()) if ok.any() else None

    def vehicle_metrics(self):
        """Per-vehicle derived figures (:data:`VEHICLE_METRICS`) as arrays of shape (N,).

        Returns
        -------
        dict
            The metrics of :data:`VEHICLE_METRICS` (float arrays, NaN where
            undefined), ``target_reached`` (bool) and ``stop_reason`` (str).
            Computed once per result (the summary, NPZ and summary CSV all
            use them); the arrays are read-only.
        """
        cached = self.__dict__.get("_vehicle_metrics")
        if cached is not None:
            return dict(cached)
        n = self.n_vehicles
        out = {k: np.full(n, np.nan) for k in VEHICLE_METRICS}
        reached = np.zeros(n, dtype=bool)
        pos = [STATE_NAMES.index(s) for s in ("x", "y", "z")]
        pa = [STATE_NAMES.index("pitch"), STATE_NAMES.index("roll")]
        completed = np.array([r == "completed" for r in self.stop_reason], dtype=bool)
        for lo in range(0, n if self.step_metrics is None else 0, _METRICS_CHUNK):
            # vehicles lo .. hi-1 at once: the bands of :meth:`_bands` over a slice, the same arithmetic
            # (and the yaw errors of the slice only: those of 100,000 vehicles were 240 MB of temporaries)
            hi = min(n, lo + _METRICS_CHUNK)
            yaw_err = np.abs(self._yaw_errors(slice(lo, hi)))
            finite = np.all(np.isfinite(self.states[lo:hi]), axis=2)
            any_finite = finite.any(axis=1)
            last = finite.shape[1] - 1 - np.argmax(finite[:, ::-1], axis=1)
            inside = self._inside(slice(lo, hi))
            ks = np.flatnonzero(any_finite)
            i, rows = lo + ks, last[ks]
            for v, row in zip(i, rows):
                out["final_position_error_m"][v] = np.linalg.norm(self.states[v, row, pos] - self.reference[v, pos])
            out["max_abs_yaw_error_rad"][i] = np.nanmax(yaw_err[ks], axis=1)
            out["final_abs_yaw_error_rad"][i] = yaw_err[ks, rows]
            out["max_abs_attitude_rad"][i] = np.nanmax(np.abs(self.states[i][:, :, pa]), axis=(1, 2))
            done = ks[completed[i]]
            held = inside[done]
            # settled after the sample that follows the last one outside a band (0 if none), if the last holds
            outside_last = held.shape[1] - 1 - np.argmax(~held[:, ::-1], axis=1)
            never_out = held.all(axis=1)
            settle = np.where(never_out, 0.0, self.time[np.minimum(outside_last + 1, held.shape[1] - 1)])
            out["settling_time_s"][lo + done] = np.where(held[:, -1], settle, np.nan)
            # target_check: completed, and every band holds at the last (finite) sample
            reached[lo + done] = inside[done, last[done]]
        if self.step_metrics is not None:          # the peaks, finals, settling and target of every step
            for key in ("final_position_error_m", "max_abs_yaw_error_rad", "final_abs_yaw_error_rad",
                        "max_abs_attitude_rad", "settling_time_s"):
                out[key] = np.array(self.step_metrics[key], dtype=float)
            reached = np.array(self.step_metrics["target_reached"], dtype=bool)
        out["saturated_fraction"] = self.saturated_any_time / np.maximum(self.run_time, 1e-300)
        out["target_reached"] = reached
        out["stop_reason"] = np.array(self.stop_reason)
        for arr in out.values():
            arr.flags.writeable = False
        self.__dict__["_vehicle_metrics"] = out
        return dict(out)

    def monte_carlo_summary(self, metrics=None):
        """Statistics over the vehicles: counts, and median, p5, p95, max of each metric.

        Statistics ignore undefined values (NaN: a vehicle that stopped, or
        one that did not settle for ``settling_time_s``); ``n`` is the number
        of vehicles each is taken over.

        Returns
        -------
        dict
            ``n_vehicles``, ``completed``, ``target_reached``, ``settled``,
            ``stop_reasons`` (count per reason), one ``{median, p5, p95, max,
            n}`` per metric of :data:`VEHICLE_METRICS`,
            ``max_abs_yaw_error_p95``, ``saturated_fraction_mean`` (kept
            from earlier versions) and ``warnings`` (vehicles that stopped or
            missed the target, one line each).
        """
        metrics = self.vehicle_metrics() if metrics is None else metrics
        reasons = {}
        for r in self.stop_reason:
            key = r.split(" at t")[0]
            reasons[key] = reasons.get(key, 0) + 1
        out = {
            "n_vehicles": self.n_vehicles,
            "completed": int(sum(r == "completed" for r in self.stop_reason)),
            "target_reached": int(np.sum(metrics["target_reached"])),
            "settled": int(np.sum(np.isfinite(metrics["settling_time_s"]))),
            "stop_reasons": reasons,
        }
        for name in VEHICLE_METRICS:
            out[name] = _statistics(metrics[name])
        out["max_abs_yaw_error_p95"] = out["max_abs_yaw_error_rad"]["p95"]
        sat = metrics["saturated_fraction"]
        out["saturated_fraction_mean"] = float(np.mean(sat)) if sat.size else None
        warnings = []
        if out["completed"] < out["n_vehicles"]:
            warnings.append(f"{out['n_vehicles'] - out['completed']} of {out['n_vehicles']} vehicles stopped early")
        if out["target_reached"] < out["n_vehicles"]:
            warnings.append(f"{out['n_vehicles'] - out['target_reached']} of {out['n_vehicles']} vehicles did not "
                            "reach the target (see metric target_reached per vehicle)")
        out["warnings"] = warnings
        return out

    # ------------------------------------------------------------------ files

    def _record(self):
        return self.provenance or None

    def summary_table(self, metrics=None):
        """One row per vehicle: its sampled plant parameters and its metrics, as named columns.

        Returns
        -------
        dict
            Column name (with units) -> array of shape (N,), in CSV order.
        """
        metrics = self.vehicle_metrics() if metrics is None else metrics
        n = self.n_vehicles
        cols = {"vehicle": np.arange(n), "vehicle_name": np.array(self.vehicle_names)}
        plant = self.plant
        if plant:
            cols["mass_kg"] = plant["mass"]
            for k, axis in enumerate("xyz"):
                cols[f"inertia_{axis}_kg_m2"] = plant["inertia"][:, k]
            for k, name in enumerate(self.input_names):
                cols[f"{name}_gain"] = plant["thrust_gain"][:, k]
            for k, (name, unit) in enumerate(zip(DAMPING_NAMES, DAMPING_UNITS)):
                cols[f"damping_{name}_{unit.replace(' ', '_').replace('/', '_per_')}"] = plant["damping"][:, k]
            for k, (name, unit) in enumerate(zip(STATE_NAMES, STATE_UNITS)):
                cols[f"sensor_noise_std_{name}_{unit.replace('/', '_per_')}"] = plant["sensor_noise_std"][:, k]
        for name in VEHICLE_METRICS:
            cols[name] = metrics[name]
        cols["target_reached"] = metrics["target_reached"]
        cols["stop_reason"] = metrics["stop_reason"]
        return cols

    def supply_command(self, vehicle=None):
        """The supply voltage (V) or current (A) the law commanded, or None for the thrust actuation.

        The kernel records the thrust commands, not the supply's: this
        sends the recorded commands through the law's own conversion
        (:func:`~ionocraft.model.thruster.voltage_drive` or
        :func:`~ionocraft.model.thruster.current_drive` with the vehicle's
        thruster electrics, :attr:`electrics`), so it is the supply's target
        at each record, limited to its range (with a voltage slew limit the
        supply then ramps toward it).

        Parameters
        ----------
        vehicle : int or sequence of int, optional
            One vehicle (shape (R, M)), or these vehicles (K, R, M); default
            every vehicle (N, R, M).

        Returns
        -------
        tuple of (str, str, numpy.ndarray) or None
            ``('voltage', 'V', values)`` or ``('current', 'A', values)``;
            None when the run commanded thrust (or holds no electrics).

        Examples
        --------
        >>> from ionocraft.model.vehicle import load_vehicle
        >>> from ionocraft.simulation import simulate
        >>> r = simulate(load_vehicle("berkeley-2018"), "hover-recovery", duration=0.01, actuation="voltage",
        ...              controllable_subsystem=True, progress=False)
        >>> name, unit, v = r.supply_command(0)
        >>> name, unit, v.shape, bool(1800 < v[0, 0] < 2100)
        ('voltage', 'V', (11, 4), True)
        """
        return _supply_command(self.actuation, self.electrics, self.thrust_commanded, vehicle)

    def plot(self, path=None, vehicle=0, time_window="auto", provenance=None):
        """The figure of ``ionocraft simulate --plot``: states, thrusts (and supply) against time.

        One vehicle's run, or for a batch (N > 1) the median and 5-95 %
        band of the vehicles at each time with vehicle `vehicle` drawn as
        one draw (:func:`ionocraft.simulation.figures.plot_time_series`).
        matplotlib is imported here, not with the package.

        Parameters
        ----------
        path : str or os.PathLike, optional
            Also write the figure there (any format matplotlib writes, from
            the extension, with the run's provenance embedded).
        vehicle : int, optional
            The vehicle drawn (default 0; of a batch, the one draw shown).
        time_window : 'auto', None or (float, float), optional
            Time range shown (see :func:`~ionocraft.simulation.figures.plot_time_series`).
        provenance : dict, optional
            Provenance record embedded in the file (default :attr:`provenance`).

        Returns
        -------
        matplotlib.figure.Figure

        Examples
        --------
        >>> from ionocraft.model.vehicle import load_vehicle
        >>> from ionocraft.simulation import simulate
        >>> r = simulate(load_vehicle("paper-ehdav"), "yaw-step", duration=0.2, progress=False)
        >>> fig = r.plot()                      # or r.plot("yaw.png")
        >>> [ax.get_ylabel() for ax in fig.axes][:2]
        ['position (mm)', 'attitude (deg)']
        """
        return plot_time_series(self, path, vehicle=vehicle, provenance=provenance, time_window=time_window)

    def to_csv(self, path, vehicle=None, progress=None):
        """See :func:`ionocraft.simulation.outputs.to_csv` (this result's file output)."""
        return _to_csv(self, path, vehicle, progress)

    def to_summary_csv(self, path):
        """See :func:`ionocraft.simulation.outputs.to_summary_csv` (this result's file output)."""
        return _to_summary_csv(self, path)

    def npz_members(self):
        """See :func:`ionocraft.simulation.outputs.npz_members` (this result's file output)."""
        return _npz_members(self)

    def to_npz(self, path, compresslevel=1):
        """See :func:`ionocraft.simulation.outputs.to_npz` (this result's file output)."""
        return _to_npz(self, path, compresslevel)

