"""Closed-loop simulation of one or many vehicles: the public API.

:func:`simulate` runs a scenario (:mod:`ionocraft.simulation.scenarios`) for
N vehicles at once (Monte Carlo over thrust mismatch, mass and inertia error
and sensor noise, or a list of different designs); N = 1 is the ordinary
case.  Two integrators share one API and one closed-loop law:

``method='rk4'``
    fixed-step RK4 in a compiled kernel (:mod:`ionocraft.simulation.kernel`).
    ``hold='step'``: the control is computed once per step and held over it
    (a digital controller at 1/dt; the default for feedback scenarios).
    ``hold='none'``: the control is re-evaluated at every RK4 stage, and an
    open-loop schedule is evaluated at the stage times ``t, t + dt/2,
    t + dt`` (a continuous control law; the default for open-loop
    scenarios such as ``bracket-yaw``, whose schedule is a continuous
    function of time).  Both keep sensor noise constant over each step.
``method='adaptive'``
    SciPy ``solve_ivp`` (DOP853) over the whole horizon, control evaluated
    continuously at the solver's states and times (the same compiled law
    called from the right-hand side; an open-loop schedule is called at the
    solver's time); sensor noise is piecewise constant over each ``dt``.
    The reference against which the fast path is tested: RK4 with
    ``hold='none'`` converges to it at fourth order.

Before anything large is allocated the work is estimated (memory of the
setup, the records and the schedule tables; run time from a conservative
rate of vehicle-steps per second) and refused by
:func:`ionocraft.io.progress.check_work` when it would not fit in memory, or
would take longer than :data:`ionocraft.io.progress.LONG_SECONDS` without
``allow_long=True``.

The result (:class:`SimulationResult`) carries named time series of the
states and of the commanded and applied thrusts, saturation time per
thruster, a stop reason per vehicle ("completed", or "diverged: ..."), each
vehicle's plant parameters (mass, inertia, thrust gains, damping, sensor
noise), per-vehicle metrics and their Monte Carlo statistics, whether the
scenario's target was reached (with warnings when not), and the provenance
record of the run.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..control.allocation import allocation_metric
from ..control.feedback import FeedbackContext
from ..control.geometric import geometric_controller
from ..control.law import FEATURE_ALLOCATE, PER_VEHICLE_FIELDS
from ..control.law import controller as make_controller
from ..control.lqr import INTEGRATED_STATES, batch_hover_lqr, hover_lqr, integral_hover_lqr, needs_full_state
from ..control.mpc import DEFAULT_HORIZON  # OSQP itself is imported by HoverMPC, for MPC runs
from ..control.registry import get as controller_spec
from ..control.registry import names as controller_names
from ..control.registry import specs as controller_specs
from ..errors import IonocraftError, ParameterError, UncontrollableError
from ..io.display import RichDisplay
from ..io.outputs import (
    atomic_write,
    csv_provenance_lines,
    jsonable,
    provenance,
    provenance_json,
)
from ..io.progress import (
    AUTO_SECONDS,
    MEMORY_FRACTION,
    available_memory,
    check_work,
    format_bytes,
    progress_bar,
)
from ..model.actuators import ActuatorModel, actuator_model
from ..model.dynamics import PARAMETER_ROWS, SIMULATION_MODELS, euler_state, parameter_matrix, quaternion_state
from ..model.environment import Gust, air_velocity, wind_gust, wind_velocity
from ..model.linearization import jacobians
from ..model.states import (
    DAMPING_NAMES,
    DAMPING_UNITS,
    N_STATES,
    QUATERNION_STATE_NAMES,
    QUATERNION_STATE_UNITS,
    STATE_NAMES,
    STATE_UNITS,
    input_names,
)
from ..model.thruster import electrics_arrays
from ..model.trim import hover_trim
from ..model.vehicle import Vehicle
from .quaternion import tilt_angle
from .reference import Waypoints
from .scenarios import DEFAULT_SETTLING, get_scenario, thrust_scenario
from .thrust_input import ThrustInput

__all__ = ["simulate", "SimulationResult", "Uncertainty", "METHODS", "ACTUATIONS", "CONTROLLERS", "estimate_work",
           "VEHICLE_METRICS"]

METHODS = ("rk4", "adaptive")
#: Feedback controllers of the scenarios (``simulate(controller=...)``, ``--controller``): the registry's
#: (:mod:`ionocraft.control.registry`, one module each in :mod:`ionocraft.control.controllers`).
CONTROLLERS = controller_names()
ACTUATIONS = ("thrust", "voltage", "current")
_HOLDS = {"step": 0, "none": 1}
_MAX_RECORD_VALUES = 60_000_000      # float64 values kept in memory for the records (~480 MB)
_SCHEDULE_BYTES = 64e6               # largest open-loop schedule table of one kernel chunk (bytes)

# Conservative run-time model (measured on 2 cores: one vehicle 1.3-1.7 M steps/s; batched, 1000
# vehicles 5-13 M and 100,000 vehicles 15 M vehicle-steps/s; adaptive without noise ~0.075 s per
# simulated second and vehicle, with sensor noise ~8 ms per vehicle and noise step).  Estimates take
# about half those rates: one vehicle's rate times the vehicles, up to the batched rate.
_RK4_RATE = 8e5                      # vehicle-steps/s of one vehicle, control held
_RK4_BATCH_RATE = 6e6                # vehicle-steps/s of a large batch, control held
_RK4_STAGE_FACTOR = 0.6              # control at every stage, or sensor noise: this times the rates above
_RK4_OVERHEAD = 0.05                 # s per call
_SCHEDULE_ROW_SECONDS = 5e-6         # s per open-loop schedule row and distinct vehicle
_STEP_CALL_SECONDS = 1e-4            # s per kernel call of a run stepped once per step (feedback in Python)
_FUNCTION_FEEDBACK_SECONDS = 1e-4    # s per vehicle-step of a user's thrust function of the state (a guess)
_ADAPTIVE_PER_SIM_SECOND = 0.2       # s per vehicle and simulated second, no noise
_ADAPTIVE_PER_NOISE_STEP = 0.02      # s per vehicle and noise step (the solver restarts at each)
_ADAPTIVE_SCHEDULE_CALL = 3e-4       # s per open-loop schedule call (one per right-hand side)
_ADAPTIVE_CALLS_PER_SIM_SECOND = 4e4  # right-hand sides per simulated second of an open-loop maneuver

#: Per-vehicle metrics (:meth:`SimulationResult.vehicle_metrics`), name -> definition (units in the name).
VEHICLE_METRICS = {
    "final_position_error_m": "distance (m) from the reference position at the last recorded sample",
    "max_abs_yaw_error_rad": "largest |yaw - reference yaw| (rad, wrapped to [0, pi]) over the recorded samples",
    "final_abs_yaw_error_rad": "|yaw - reference yaw| (rad, wrapped) at the last recorded sample",
    "max_abs_attitude_rad": "largest |pitch| or |roll| (rad) over the recorded samples",
    "settling_time_s": "first time (s) after which every settling band of the scenario holds to the end "
                       "(NaN: not settled or stopped)",
    "saturated_fraction": "fraction of the simulated steps with at least one thruster command limited",
}
_STAT_COLUMNS = ("median", "p5", "p95", "max")


@dataclass(frozen=True)
class Uncertainty:
    """Random per-vehicle errors for Monte Carlo runs (drawn with the run's seed).

    Attributes
    ----------
    thrust_gain_std : float
        Relative std of each thruster's thrust mismatch gain (applied = gain x commanded).
    mass_std : float
        Relative std of the plant's mass (the controller keeps the nominal one).
    inertia_std : float
        Relative std of each principal inertia of the plant.
    sensor_noise_std : float or sequence of 12 floats
        Std of the additive measurement noise per state (SI units); a float
        is used for every state.
    """

    thrust_gain_std: float = 0.0
    mass_std: float = 0.0
    inertia_std: float = 0.0
    sensor_noise_std: object = 0.0


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


#: Vehicles per chunk of :meth:`SimulationResult.vehicle_metrics` (arrays of chunk x records x 12).
_METRICS_CHUNK = 32


def _ordinal(k):
    """``2nd``, ``3rd``, ``11th``, ``21st``.

    >>> [_ordinal(k) for k in (1, 2, 3, 4, 11, 12, 13, 21, 40)]
    ['1st', '2nd', '3rd', '4th', '11th', '12th', '13th', '21st', '40th']
    """
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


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
                fmt = [("-" if value[q] is None else f"{value[q]:.4g}") for q in ("median", "p5", "p95")]
                rows.append((f"{label}: median (5 - 95 %)", f"{fmt[0]} ({fmt[1]} - {fmt[2]})", unit))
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
        on the recorded samples.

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
            "final_position_error": pos_err,
            "max_abs_yaw_error": float(yaw_err[fin].max()) if fin.any() else None,
            "final_abs_yaw_error": float(yaw_err[fin][-1]) if fin.any() else None,
            "max_abs_attitude": float(np.nanmax(att)) if np.isfinite(att).any() else None,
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
            warnings.append(f"records thinned to every {_ordinal(self.record_every)} step ({every:.3g} s): settling "
                            f"time, peaks and final values are taken on those samples")
        return warnings

    def max_tilt(self, vehicle=0):
        """Largest angle (rad) between the body z axis and up over the records (quaternion model; else None).

        Parameters
        ----------
        vehicle : int, optional
        """
        if self.attitude is None:
            return None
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
        for lo in range(0, n, _METRICS_CHUNK):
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

    def to_csv(self, path, vehicle=None, progress=None):
        """Write the time series (time, states, commanded and applied thrusts) as CSV.

        The first line is the provenance comment (``# ionocraft provenance:
        {...}``; ``numpy.loadtxt`` skips it, pandas reads the file with
        ``read_csv(path, comment="#")``), the second the column names.

        Parameters
        ----------
        path : str or os.PathLike
        vehicle : int, optional
            Write only this vehicle (0-based).  Default: every vehicle; with
            more than one, in long format with a first column ``vehicle``
            (0-based index), one block of rows per vehicle.
        progress : bool, optional
            Show progress (default: for files that take more than a few seconds).
        """
        names = self.input_names
        header = ["time_s"] + [f"{n}_{u.replace('/', '_per_')}" for n, u in zip(STATE_NAMES, STATE_UNITS)] \
            + [f"{n}_commanded_N" for n in names] + [f"{n}_applied_N" for n in names]
        if self.attitude is not None:       # the quaternion model's own attitude states
            header += [n if not u else f"{n}_{u.replace('/', '_per_')}"
                       for n, u in zip(QUATERNION_STATE_NAMES[6:], QUATERNION_STATE_UNITS[6:])]
        if vehicle is not None:
            if not 0 <= int(vehicle) < self.n_vehicles:
                raise ParameterError(f"vehicle index {vehicle} out of range (0..{self.n_vehicles - 1})")
            which = [int(vehicle)]
        else:
            which = list(range(self.n_vehicles))
        long = len(which) > 1
        if long:
            header = ["vehicle"] + header
        rows = len(which) * self.time.size
        expected = rows * len(header) * 6e-7

        def write(tmp):
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(csv_provenance_lines(self._record() or {}))
                fh.write(",".join(header) + "\n")
                with progress_bar(len(which), "writing CSV", unit="vehicle", show=progress,
                                  expected_seconds=expected) as bar:
                    for i in which:
                        cols = [self.time, self.states[i], self.thrust_commanded[i], self.thrust_applied[i]]
                        if self.attitude is not None:
                            cols.append(self.attitude[i])
                        data = np.column_stack(cols)
                        if long:
                            fmt = ["%d"] + ["%.10g"] * data.shape[1]
                            data = np.column_stack([np.full(self.time.size, i), data])
                        else:
                            fmt = "%.10g"
                        np.savetxt(fh, data, delimiter=",", fmt=fmt)
                        bar.update(1)

        atomic_write(path, write)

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

    def to_summary_csv(self, path):
        """Write one row per vehicle (sampled plant parameters and metrics) as CSV, provenance first.

        Columns: ``vehicle`` (0-based), ``vehicle_name``, ``mass_kg``,
        ``inertia_x_kg_m2`` ... , ``thrust_1_gain`` ..., ``damping_*``,
        ``sensor_noise_std_*``, the metrics of :data:`VEHICLE_METRICS`,
        ``target_reached`` (0/1) and ``stop_reason``.  Load it with
        ``pandas.read_csv(path, comment="#")``.
        """
        cols = self.summary_table()
        names = list(cols)

        def cell(v):
            if isinstance(v, (bool, np.bool_)):
                return "1" if v else "0"
            if isinstance(v, (float, np.floating)):
                return "" if not np.isfinite(v) else f"{float(v):.10g}"
            return str(v)

        def write(tmp):
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(csv_provenance_lines(self._record() or {}))
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(names)
                for i in range(self.n_vehicles):
                    w.writerow([cell(cols[c][i]) for c in names])

        atomic_write(path, write)

    def npz_members(self):
        """The arrays :meth:`to_npz` writes, name -> array (see there)."""
        metrics = self.vehicle_metrics()
        mc = self.monte_carlo_summary(metrics)
        members = {
            "time": self.time, "states": self.states, "thrust_commanded": self.thrust_commanded,
            "thrust_applied": self.thrust_applied, "reference": self.reference,
            "initial_state": self.initial_state if self.initial_state is not None else self.states[:, 0],
            "thrust_limits": self.thrust_limits, "saturated_time": self.saturated_time,
            "saturated_any_time": self.saturated_any_time, "run_time": self.run_time,
            "stop_reason": np.array(self.stop_reason), "vehicle_names": np.array(self.vehicle_names),
            "state_names": np.array(STATE_NAMES), "input_names": np.array(self.input_names),
            "damping_names": np.array(DAMPING_NAMES), "scenario": np.array(self.scenario),
            "model": np.array(self.model), "method": np.array(self.method), "hold": np.array(self.hold),
            "dt": np.array(self.dt), "record_every": np.array(self.record_every),
        }
        if self.attitude is not None:
            members["attitude"] = self.attitude
            members["attitude_names"] = np.array(QUATERNION_STATE_NAMES[6:])
        for name, arr in self.plant.items():
            members[f"plant_{name}"] = arr
        for name in VEHICLE_METRICS:
            members[f"metric_{name}"] = metrics[name]
        members["metric_target_reached"] = metrics["target_reached"]
        members["statistics"] = np.array([[mc[name][c] if mc[name][c] is not None else np.nan
                                           for c in _STAT_COLUMNS] for name in VEHICLE_METRICS], dtype=float)
        members["statistics_metrics"] = np.array(list(VEHICLE_METRICS))
        members["statistics_columns"] = np.array(_STAT_COLUMNS)
        members["monte_carlo"] = np.array(json.dumps(jsonable(mc), sort_keys=True))
        members["settling_definition"] = np.array(self.settling_definition(0))

        members["provenance"] = np.array(provenance_json(self._record() or {}))
        return members

    def to_npz(self, path, compresslevel=1):
        """Write every array of every vehicle, the plant parameters, metrics, statistics and provenance.

        Members: ``time``, ``states`` (N, R, 12), ``thrust_commanded``,
        ``thrust_applied`` (N, R, M), ``reference``, ``initial_state``,
        ``thrust_limits``, ``saturated_time``, ``saturated_any_time``,
        ``run_time``, ``stop_reason``, names (``state_names``,
        ``input_names``, ``damping_names``, ``vehicle_names``), settings
        (``scenario``, ``model``, ``method``, ``hold``, ``dt``,
        ``record_every``); the plant of each vehicle (``plant_mass``,
        ``plant_inertia``, ``plant_thrust_gain``, ``plant_damping``,
        ``plant_sensor_noise_std``); the per-vehicle metrics
        (``metric_<name>`` for :data:`VEHICLE_METRICS`,
        ``metric_target_reached``); ``statistics`` (metrics x [median, p5,
        p95, max], rows ``statistics_metrics``, columns
        ``statistics_columns``), ``monte_carlo`` (the JSON of
        :meth:`monte_carlo_summary`), ``settling_definition`` and
        ``provenance`` (JSON strings); the quaternion model adds
        ``attitude`` (N, R, 7: quaternion w, x, y, z and body rates) and
        ``attitude_names``.  Loadable with ``numpy.load`` (no pickles).

        Parameters
        ----------
        path : str or os.PathLike
        compresslevel : int, optional
            zlib level 0-9 (default 1: nearly the size of level 6 at a
            fraction of the time; noisy float data hardly compresses).
        """
        members = self.npz_members()
        atomic_write(path, lambda tmp: _write_npz(tmp, members, compresslevel))


def _statistics(values):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": None, "p5": None, "p95": None, "max": None, "n": 0}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "max": float(v.max()), "n": int(v.size)}


#: Members larger than this (bytes) are compressed only when a sample of them shrinks by 10 % or more.
_NPZ_SAMPLE_BYTES = 1 << 20


def _compressible(arr, compresslevel):
    """Whether deflating a large array is worth its time: noisy float64 data hardly shrinks."""
    if arr.nbytes <= _NPZ_SAMPLE_BYTES or compresslevel == 0:
        return compresslevel > 0
    flat = arr.reshape(-1)
    step = max(1, flat.size // 8)
    chunk = _NPZ_SAMPLE_BYTES // (8 * arr.itemsize)
    sample = b"".join(np.ascontiguousarray(flat[i:i + chunk]).tobytes() for i in range(0, flat.size, step))
    return len(zlib.compress(sample, max(1, int(compresslevel)))) < 0.9 * len(sample)


def _write_npz(path, members, compresslevel=1):
    """An NPZ (a zip of .npy members, read by ``numpy.load``) with a chosen zlib level, member by member.

    Large members whose samples do not shrink by 10 % at that level are
    stored uncompressed (deflating noisy float64 data costs seconds per 100 MB
    and saves a few per cent).
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=max(1, int(compresslevel)),
                         allowZip64=True) as zf:
        for name, value in members.items():
            arr = np.asanyarray(value)
            if _compressible(arr, compresslevel):
                target = name + ".npy"          # the archive's compression and level
            else:
                target = zipfile.ZipInfo(name + ".npy", date_time=time.localtime(time.time())[:6])
                target.compress_type = zipfile.ZIP_STORED
            with zf.open(target, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)


# --------------------------------------------------------------------------- setup

def _vehicle_count(vehicle, n_vehicles):
    """(first vehicle, number of simulated vehicles, vehicles or None), without building a list of copies."""
    if isinstance(vehicle, Vehicle):
        if isinstance(n_vehicles, bool) or int(n_vehicles) != n_vehicles or int(n_vehicles) < 1:
            raise ParameterError(f"n_vehicles must be >= 1, got {n_vehicles}")
        return vehicle, int(n_vehicles), None
    vehicles = list(vehicle)
    if not vehicles or not all(isinstance(v, Vehicle) for v in vehicles):
        raise ParameterError("vehicle must be a Vehicle or a non-empty list of Vehicles")
    if n_vehicles not in (1, len(vehicles)):
        raise ParameterError("with a list of vehicles, n_vehicles must be 1 or the list's length")
    return vehicles[0], len(vehicles), vehicles


def _per_vehicle(value, n, shape, name):
    """Broadcast an option to (n, *shape)."""
    arr = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(arr, (n,) + shape).copy()
    except ValueError:
        raise ParameterError(f"{name} must broadcast to {(n,) + shape}, got shape {arr.shape}") from None


def _electrics(vehicles, actuation, m):
    """Electrics array (N, 4, M) of the control law's supply (zeros for the thrust actuation).

    Rows: k = beta d / mu (N/A), Townsend C (A/V^2), onset V0 (V), max voltage (V).
    """
    n = len(vehicles)
    act = np.zeros((n, 4, m))
    if actuation == "thrust":
        return act

    cache = {}
    for i, v in enumerate(vehicles):
        if id(v) not in cache:
            e = electrics_arrays(v)
            if not np.all(e.defined):
                raise ParameterError(
                    f"{v.name}: actuation {actuation!r} needs electrical data (gap, onset_voltage, townsend_C, "
                    "max_voltage) for every thruster; add an [electrical] table to the vehicle file")
            cache[id(v)] = e
        e = cache[id(v)]
        cols = slice(0, v.n_thrusters)
        act[i, 0, cols] = e.thrust_per_current
        act[i, 1, cols] = e.townsend_C
        act[i, 2, cols] = e.onset_voltage
        act[i, 3, cols] = e.max_voltage
    return act


class _Schedule:
    """An open-loop scenario's thrust schedule for the simulated vehicles: ``table(times) -> (T, M, V)``.

    V = 1 when every vehicle is the same design, else N (one column per vehicle).
    """

    def __init__(self, scenario, vehicles, m):
        self.scenario = scenario
        self.m = m
        self.vehicles = vehicles
        index = {}
        self.column_design = []
        self.designs = []
        for v in vehicles:
            if id(v) not in index:
                index[id(v)] = len(self.designs)
                self.designs.append(v)
            self.column_design.append(index[id(v)])
        self.width = 1 if len(self.designs) == 1 else len(vehicles)
        self.breaks = sorted({t for v in self.designs for t in scenario.breaks(v)})
        inp = scenario.thrust_input
        #: the user's thrust function of the state, evaluated per step and vehicle (:meth:`state_table`)
        self.state_input = inp if inp is not None and inp.state_dependent else None
        if self.state_input is not None:
            inp.n_thrusters = m

    def state_table(self, t, states):
        """Rows (2, M, N) for one kernel step at time t (s) from the kernel's states: f(t, state) per vehicle.

        `states` are (12, N) paper states or (13, N) quaternion-model states
        (the function sees their paper states).  The second row (the step's
        end, used only for the final record) repeats the first; the next
        step's table replaces it.
        """
        states = _paper_states(states)
        n = states.shape[1]
        out = np.empty((2, self.m, n))
        for i in range(n):
            out[0, :, i] = self.state_input.thrust_at([t], state=states[:, i], vehicle=i)[0]
        out[1] = out[0]
        return out

    def table(self, times):
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.zeros((times.size, self.m, self.width))
        per = [np.asarray(self.scenario.schedule(v, times), dtype=float) for v in self.designs]
        if self.width == 1:
            out[:, : self.designs[0].n_thrusters, 0] = per[0]
        else:
            for i, d in enumerate(self.column_design):
                out[:, : self.vehicles[i].n_thrusters, i] = per[d]
        return out


def _paper_states(states):
    """Paper states (12, N) of the kernel's states: (12, N) as they are, (13, N) quaternion-model states converted."""
    return states if states.shape[0] == N_STATES else np.ascontiguousarray(euler_state(states.T).T)


def _setup(vehicles, scenario, model, controllers, Q, R, controllable_subsystem, initial_state, reference,
           thrust_gain, mass_scale, inertia_scale, damping, sensor_noise_std, uncertainty, seed, actuation,
           integral=False, design_lqr=True):
    """Per-vehicle arrays for the kernel (`design_lqr` False: a feedback scenario without the LQR, K = 0)."""
    n = len(vehicles)
    m = max(v.n_thrusters for v in vehicles)
    rng = np.random.default_rng(seed)
    unc = uncertainty or Uncertainty()
    mass = np.array([v.mass for v in vehicles])
    inertia = np.array([v.inertia for v in vehicles])
    mass = mass * (1.0 + unc.mass_std * rng.standard_normal(n)) if unc.mass_std else mass
    inertia = inertia * (1.0 + unc.inertia_std * rng.standard_normal((n, 3))) if unc.inertia_std else inertia
    if mass_scale is not None:
        mass = mass * _per_vehicle(mass_scale, n, (), "mass_scale")
    if inertia_scale is not None:
        inertia = inertia * _per_vehicle(inertia_scale, n, (3,), "inertia_scale")
    if np.any(mass <= 0) or np.any(inertia <= 0):
        raise ParameterError("mass and inertia errors made a plant mass or inertia <= 0; use smaller errors")
    plant_damping = np.array([v.damping for v in vehicles], dtype=float)
    if damping is not None:
        plant_damping = _per_vehicle(damping, n, (6,), "damping")
        if np.any(plant_damping < 0) or not np.all(np.isfinite(plant_damping)):
            raise ParameterError("damping coefficients must be finite and >= 0")
    params = parameter_matrix(mass, inertia, plant_damping, [v.gravity for v in vehicles])
    alloc = np.zeros((n, 6, m))
    lo = np.zeros((n, m))
    hi = np.zeros((n, m))
    for i, v in enumerate(vehicles):
        alloc[i, :, : v.n_thrusters] = v.allocation_matrix()
        lo[i, : v.n_thrusters], hi[i, : v.n_thrusters] = v.thrust_limits.T
    gain = np.ones((n, m))
    if unc.thrust_gain_std:
        gain = gain * (1.0 + unc.thrust_gain_std * rng.standard_normal((n, m)))
    if thrust_gain is not None:
        gain = gain * _per_vehicle(thrust_gain, n, (m,), "thrust_gain")
    noise = _per_vehicle(unc.sensor_noise_std, n, (N_STATES,), "sensor_noise_std")
    if sensor_noise_std is not None:
        noise = _per_vehicle(sensor_noise_std, n, (N_STATES,), "sensor_noise_std")
    if np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise ParameterError("sensor noise std must be finite and >= 0")
    x0 = _per_vehicle(scenario.x0() if initial_state is None else initial_state, n, (N_STATES,), "initial_state")
    x_ref = _per_vehicle(scenario.x_ref() if reference is None else reference, n, (N_STATES,), "reference")
    K = np.zeros((n, m, N_STATES))
    u_ff = np.zeros((n, m))
    schedule = None
    fastest = 0.0                      # largest |closed-loop eigenvalue| (1/s) of the controllers
    k_integral = np.zeros((n, m, len(INTEGRATED_STATES))) if integral else None
    if scenario.controller == "lqr" and not design_lqr:
        pass                            # the geometric controller: no LQR, the law allocates its command
    elif scenario.controller == "lqr":
        cache = {}
        if controllers is None and Q is None and R is None and not integral:
            cache = _batched_lqrs(vehicles, model)
        for i, v in enumerate(vehicles):
            if controllers is not None:
                ctrl = controllers[i] if isinstance(controllers, (list, tuple)) else controllers
                if integral and getattr(ctrl, "K_integral", None) is None:
                    raise ParameterError("controller 'lqr-integral' needs controllers with integral action "
                                         "(ionocraft.control.lqr.integral_hover_lqr)")
            else:
                if id(v) not in cache:
                    if integral:
                        cache[id(v)] = integral_hover_lqr(v, Q=Q, R=R, model=model)
                    else:
                        cache[id(v)] = hover_lqr(v, Q=Q, R=R, model=model,
                                                 controllable_subsystem=controllable_subsystem)
                ctrl = cache[id(v)]
            K[i, : v.n_thrusters] = ctrl.K
            if integral:
                k_integral[i, : v.n_thrusters] = ctrl.K_integral
            u_ff[i, : v.n_thrusters] = ctrl.hover_thrust
            poles = getattr(ctrl, "closed_loop_eigenvalues", None)
            if poles is not None and np.size(poles):
                fastest = max(fastest, float(np.max(np.abs(poles))))
    else:
        schedule = _Schedule(scenario, vehicles, m)
        if schedule.state_input is None:
            schedule.table([0.0])      # plan (and refuse a vehicle that cannot fly it) before the run
        else:
            schedule.state_table(0.0, np.ascontiguousarray(x0.T))   # a function that fails, fails before the run
    act = _electrics(vehicles, actuation, m)
    rows = PARAMETER_ROWS
    plant = {"mass": params[:, rows["mass"]][:, 0].copy(), "inertia": params[:, rows["inertia"]].copy(),
             "thrust_gain": gain.copy(), "damping": params[:, rows["damping"]].copy(),
             "sensor_noise_std": noise.copy()}
    return dict(params=params, alloc=alloc, lo=lo, hi=hi, gain=gain, K=K, u_ff=u_ff, schedule=schedule,
                noise=noise, x0=x0, x_ref=x_ref, act=act, m=m, plant=plant, fastest_pole=fastest,
                K_integral=k_integral)


def _winds(vehicles, given, n):
    """Wind velocity (n, 3) m/s: the given one(s), else each vehicle file's ``[wind]`` (0 without)."""
    if given is not None:
        try:
            out = _per_vehicle(given, n, (3,), "wind")
        except ValueError:
            raise ParameterError("wind must be numbers (m/s, world frame x, y, z)") from None
        if not np.all(np.isfinite(out)):
            raise ParameterError("wind must be finite numbers (m/s, world frame x, y, z)")
        return out
    cache = {}
    out = np.zeros((n, 3))
    for i, v in enumerate(vehicles):
        if id(v) not in cache:
            cache[id(v)] = wind_velocity(v)
        out[i] = cache[id(v)]
    return out


def _gusts(vehicles, given, n):
    """Gust rows (n, 5): peak velocity x, y, z (m/s), start, duration (s); the given Gust, else the files'."""
    if given is not None:
        if isinstance(given, Mapping):
            given = Gust(**given)
        if not isinstance(given, Gust):
            raise ParameterError("gust must be an ionocraft.model.environment.Gust or a dict of velocity, start, "
                                 "duration")
        return np.tile(given.row(), (n, 1))
    cache = {}
    out = np.zeros((n, 5))
    for i, v in enumerate(vehicles):
        if id(v) not in cache:
            g = wind_gust(v)
            cache[id(v)] = np.zeros(5) if g is None else g.row()
        out[i] = cache[id(v)]
    return out


def _actuators(vehicles, given):
    """Per vehicle its ActuatorModel (the given one for all, else its file's ``[actuator]``, or None)."""
    if given is not None:
        if not isinstance(given, ActuatorModel):
            raise ParameterError("actuator must be an ionocraft.model.actuators.ActuatorModel")
        return [given]
    models = {}
    for v in vehicles:
        if id(v) not in models:
            models[id(v)] = actuator_model(v)
    return [models[id(v)] for v in vehicles]


def _batched_lqrs(vehicles, model):
    """Default hover LQRs of distinct vehicles in one batched Riccati solve, by ``id(vehicle)``.

    Empty for fewer than two distinct vehicles, or when one cannot hover, is
    not controllable or has no Riccati solution: :func:`~ionocraft.control.lqr.hover_lqr`,
    one per vehicle, then designs them (and raises its usual errors).
    """
    distinct = list({id(v): v for v in vehicles}.values())
    if len(distinct) < 2 or len({v.n_thrusters for v in distinct}) > 1:
        return {}
    try:
        trims = [hover_trim(v) for v in distinct]
        lin = [jacobians(v, t.state, t.thrust, model) for v, t in zip(distinct, trims)]
        ctrls = batch_hover_lqr(distinct, np.array([t.thrust for t in trims]), np.array([x[0] for x in lin]),
                                np.array([x[1] for x in lin]), model=model)
    except IonocraftError:          # cannot hover, not controllable, no Riccati solution: one by one
        return {}
    return {id(v): c for v, c in zip(distinct, ctrls)}


def _stop_text(code, t, limits, model="paper"):
    """The stop reason in words; `limits` (pitch, roll) in rad."""
    from .kernel import STOP_ATTITUDE, STOP_NONFINITE

    pitch, roll = limits
    if code == STOP_NONFINITE:
        return f"diverged: non-finite state at t = {t:.4g} s"
    if code == STOP_ATTITUDE:
        if pitch == roll:
            return f"diverged: pitch or roll beyond {math.degrees(pitch):.0f} deg at t = {t:.4g} s"
        if math.isinf(roll) and model == "rigid_body" and pitch == math.pi / 2:
            return f"stopped: pitch reached +-90 deg, where the Euler angles are singular, at t = {t:.4g} s"
        return (f"stopped: pitch beyond {math.degrees(pitch):.0f} deg or roll beyond {math.degrees(roll):.0f} deg "
                f"at t = {t:.4g} s")
    return "completed"


# --------------------------------------------------------------------------- work estimate

def _record_step(total, needed):
    """The smallest divisor of `total` that is at least `needed`: records every so many steps, the last included.

    >>> _record_step(5000, 167), _record_step(5000, 1), _record_step(4999, 2)
    (200, 1, 4999)
    """
    needed = max(1, int(needed))
    if needed >= total or total > 10**14:
        return max(total, 1) if needed >= total else needed
    best = total
    k = 1
    while k * k <= total:
        if total % k == 0:
            for d in (k, total // k):
                if needed <= d < best:
                    best = d
        k += 1
    return best


def estimate_work(n, m, total, n_rec, method="rk4", hold="step", open_loop=False, schedule_width=1,
                  noise=False, duration=None, feedback_seconds=0.0):
    """Estimated peak memory (bytes) and run time (s) of a simulation, before anything is allocated.

    Parameters
    ----------
    n, m : int
        Vehicles and thrusters per vehicle.
    total, n_rec : int
        Steps of dt and recorded samples.
    method, hold : str
    open_loop : bool
        An open-loop schedule (tables per kernel chunk, or one call per
        right-hand side of the adaptive method).
    schedule_width : int
        Columns of the schedule table (1, or N for different designs).
    noise : bool
        Sensor noise (slower kernel; the adaptive solver restarts at every noise step).
    duration : float, optional
        Simulated time (s), for the adaptive method.
    feedback_seconds : float, optional
        Seconds per vehicle and step of a feedback evaluated in Python once
        per step (a thrust function of the state, the MPC's QP); the kernel
        is then called once per step.

    Returns
    -------
    tuple of (float, float)
        ``(nbytes, seconds)``: conservative (about twice the measured cost).
    """
    n, m, total, n_rec = float(n), float(m), float(total), float(n_rec)
    per_vehicle = 62 + 30 * m                              # setup arrays, float64 values
    nbytes = 8 * 3 * n * per_vehicle + 8 * n               # + copies for the kernel layout; list of vehicles
    nbytes += 8 * n * n_rec * (N_STATES + 2 * m)           # records
    if method == "adaptive":
        nbytes += 8 * 2 * n * n_rec * N_STATES + 8 * 16 * n * N_STATES    # solver output and stages
    if open_loop and method == "rk4":
        rows = (3 if hold == "none" else 1) * total + 1
        nbytes += 2 * min(8 * rows * m * schedule_width, _SCHEDULE_BYTES) + 8 * 40 * min(rows, 2e6)
    if method == "rk4":
        rate = min(_RK4_RATE * n, _RK4_BATCH_RATE) * (_RK4_STAGE_FACTOR if (hold == "none" or noise) else 1.0)
        seconds = _RK4_OVERHEAD + n * total / rate
        if open_loop:
            seconds += ((3 if hold == "none" else 1) * total + 1) * schedule_width * _SCHEDULE_ROW_SECONDS
        if feedback_seconds:
            seconds += n * total * float(feedback_seconds) + total * _STEP_CALL_SECONDS
    else:
        sim = float(duration) if duration is not None else 0.0
        seconds = 0.5 + n * sim * _ADAPTIVE_PER_SIM_SECOND
        if noise:
            seconds += n * total * _ADAPTIVE_PER_NOISE_STEP
        if open_loop:
            seconds += sim * _ADAPTIVE_CALLS_PER_SIM_SECOND * _ADAPTIVE_SCHEDULE_CALL * schedule_width
    return nbytes, seconds


def _digest(value):
    """A setting for the provenance record: small values as they are, large arrays by shape and SHA-256."""
    if value is None:
        return None
    if isinstance(value, dict):
        return {str(k): _digest(v) for k, v in value.items()}
    arr = np.asarray(value)
    if arr.dtype == object:
        return str(value)
    if arr.size <= 64:
        return arr.tolist()
    data = np.ascontiguousarray(arr, dtype=float)
    return {"shape": list(arr.shape), "sha256": hashlib.sha256(data.tobytes()).hexdigest()}


def _provenance(first, vehicles, scen, model, seed, settings):
    if vehicles is not None:
        designs = {}
        for v in vehicles:
            designs.setdefault(id(v), v)
        if len(designs) > 1:
            params = [{"name": v.name, "parameters": {k: float(x) for k, x in v.parameter_values.items()}}
                      for v in designs.values()]
            text = json.dumps(params, sort_keys=True)
            settings["designs"] = (params if len(params) <= 20 else
                                   {"count": len(params), "sha256": hashlib.sha256(text.encode()).hexdigest()})
    return provenance("simulation", vehicle=first, model=model, seed=seed, settings=settings,
                      call="ionocraft.simulation.simulate")


# --------------------------------------------------------------------------- API

def _starts_rolled(scen, initial_state):
    """Whether a run starts at |roll| >= 90 deg (the scenario's start, or the given initial states)."""
    try:
        x0 = np.asarray(scen.x0() if initial_state is None else initial_state, dtype=float)
        return bool(np.any(np.abs(x0[..., 8]) >= math.pi / 2))
    except (TypeError, ValueError, IndexError):
        return False                    # a malformed initial state is refused, with its own line, later


def _check_controller(spec, scen, method, hold, controllers, controllable_subsystem, mpc_horizon):
    """One line for a controller that cannot fly this run (from its spec: :mod:`ionocraft.control.registry`)."""
    name = spec.name
    if scen.maneuver is not None and not spec.maneuvers:
        fliers = ", ".join(s.name for s in controller_specs() if s.maneuvers)
        raise ParameterError(f"scenario {scen.name!r} is an attitude maneuver, flown by a controller of attitude "
                             f"maneuvers ({fliers}): add --controller {scen.flown_by or fliers.split(', ')[0]}")
    if name != "lqr" and scen.controller != "lqr":
        raise ParameterError(f"scenario {scen.name!r} is open loop: controller {name!r} does not apply")
    if spec.sampled and method != "rk4":
        raise ParameterError(f"controller {name!r} acts once per step (the right-hand side would jump at every "
                             "step under an adaptive solver): use method 'rk4'")
    if spec.hold_step and hold == "none":
        raise ParameterError(f"controller {name!r} acts once per step: hold must be 'step' (--hold step)")
    if spec.own_design and (controllers is not None or controllable_subsystem):
        raise ParameterError(f"controller {name!r} designs its own gains: controllers and controllable_subsystem "
                             "do not apply")
    if spec.integral and controllable_subsystem:
        raise ParameterError(f"controller {name!r} needs a controllable linearization: controllable_subsystem "
                             "(--controllable-subsystem) does not apply")
    if mpc_horizon is not None:
        if "mpc_horizon" not in spec.options:
            owners = [s.name for s in controller_specs() if "mpc_horizon" in s.options]
            raise ParameterError(f"mpc_horizon (--mpc-horizon) goes with controller {owners[0]!r} "
                                 f"(--controller {owners[0]})")
        if isinstance(mpc_horizon, bool) or not isinstance(mpc_horizon, (int, np.integer)) or mpc_horizon < 1:
            raise ParameterError(f"MPC horizon must be a whole number of steps >= 1, got {mpc_horizon!r}")


def simulate(vehicle, scenario=None, duration=None, dt=None, model="paper", method="rk4",
             hold=None, n_vehicles=1, controllers=None, Q=None, R=None, controllable_subsystem=False,
             initial_state=None, reference=None, thrust_gain=None, mass_scale=None, inertia_scale=None,
             damping=None, sensor_noise_std=None, uncertainty=None, seed=0, actuation="thrust", record_every=None,
             attitude_limit=None, yaw_frame=True, rtol=1e-10, atol=1e-12, progress=None,
             allow_long=False, thrust=None, thrust_times=None, thrust_interpolation="previous", controller="lqr",
             mpc_horizon=None, actuator=None, waypoints=None, wind=None, gust=None):
    """Simulate a scenario for one or many vehicles in closed loop.

    Parameters
    ----------
    vehicle : Vehicle or list of Vehicle
        One vehicle (repeated `n_vehicles` times, for Monte Carlo) or a list
        of designs (one simulated vehicle each).
    scenario : str or Scenario, optional
        Name of a registered scenario (default ``'hover-recovery'``, or none
        when `thrust` is given).
    duration : float, optional
        Simulated time (s); default the scenario's.
    dt : float, optional
        Step of the RK4 integrator and control period (s); default the
        scenario's (1e-3 s; ``bracket-yaw``: at most 1/500 of a cycle).
    model : {'paper', 'rigid_body'}, optional
    method : {'rk4', 'adaptive'}, optional
    hold : {'step', 'none'}, optional
        RK4 only: ``'step'`` computes the control once per step and holds it
        (a digital controller at 1/dt, default for feedback scenarios);
        ``'none'`` re-evaluates the feedback at every RK4 stage and the
        open-loop schedule at the stage times (default for open-loop
        scenarios).  The adaptive method always evaluates both continuously.
    n_vehicles : int, optional
        Copies of `vehicle` to simulate (with independent random errors).
    controllers : HoverLQR or list of HoverLQR, optional
        Controllers to use instead of designing :func:`ionocraft.control.lqr.hover_lqr`.
    Q, R : optional
        LQR weights passed to :func:`ionocraft.control.lqr.hover_lqr`.
    controllable_subsystem : bool, optional
        Allow an LQR on the controllable part of an uncontrollable linearization.
    initial_state, reference : array_like, shape (12,) or (N, 12), optional
        Override the scenario's initial state and hover reference.
    thrust_gain : array_like, shape (M,) or (N, M), optional
        Thrust mismatch: applied thrust = gain x limited command.
    mass_scale : array_like, shape () or (N,), optional
        Plant mass / nominal mass (the controller keeps the nominal model).
    inertia_scale : array_like, shape (3,) or (N, 3), optional
        Plant inertia / nominal inertia, per axis.
    damping : array_like, shape (6,) or (N, 6), optional
        Plant damping coefficients x, y, z (N s/m), roll, pitch, yaw
        (N m s/rad) instead of the vehicle file's (the controller keeps the
        nominal model).
    sensor_noise_std : array_like, shape (12,) or (N, 12), optional
        Std of additive measurement noise per state (SI).
    uncertainty : Uncertainty, optional
        Random errors drawn per vehicle with `seed`.
    seed : int, optional
        Seed for the random errors and the sensor noise (default 0).
    actuation : {'thrust', 'voltage', 'current'}, optional
        How thrust is commanded: directly, or as the voltage / current of each
        thruster's supply (needs thruster electrics in the vehicle file).
    record_every : int, optional
        Record every k-th step; default 1 when that keeps the records small,
        else the smallest k that keeps them under ~480 MB.
    attitude_limit : float, optional
        Stop a vehicle whose ``|pitch|`` or ``|roll|`` exceeds this (rad).  Default
        pi/2 for the scenarios; for an open-loop `thrust`, only where the
        model's Euler angles are singular (the ``rigid_body`` model at
        ``|pitch| = pi/2``; never for the ``paper`` model, whose angles are
        decoupled double integrators).
    yaw_frame : bool, optional
        Rotate horizontal position and velocity errors into the heading frame
        before the gain (default True), so the hover LQR works at any yaw.
    rtol, atol : float, optional
        Tolerances of the adaptive integrator.
    progress : bool, optional
        Show progress on stderr (:func:`ionocraft.io.progress.progress_bar`);
        default: only for runs estimated to take more than a few seconds.
    allow_long : bool, optional
        Run even when the estimate exceeds :data:`ionocraft.io.progress.LONG_SECONDS`
        (``--yes``); a run that does not fit in memory is refused anyway.
    thrust : array_like, callable or ThrustInput, optional
        Fly open loop with these thrust commands (N) instead of a scenario:
        an array (rows x thrusters; without `thrust_times` one row per step),
        a function ``f(t)`` or ``f(t, state)`` returning the M thrusts, or a
        :class:`~ionocraft.simulation.thrust_input.ThrustInput` (for example
        from :func:`~ionocraft.simulation.thrust_input.read_thrust_file`).
        The actuation (limits, supply, thrust mismatch) acts on them; the
        run starts at hover at the origin unless `initial_state` says
        otherwise.
    thrust_times : array_like, optional
        Time (s) of each row of a `thrust` array, from 0, increasing.
    thrust_interpolation : {'previous', 'linear'}, optional
        Between the rows of a `thrust` array: hold the previous row
        (default, a zero-order hold) or interpolate linearly.
    controller : str, optional
        How the feedback scenarios fly, one of :data:`CONTROLLERS` (the
        registry's: :mod:`ionocraft.control.registry`, one module each in
        :mod:`ionocraft.control.controllers`, whose docstrings say what each
        does).  ``'lqr'`` (default) clips each thruster's hover-LQR command
        to its limits; ``'lqr-allocation'`` sends a command that leaves the
        limits through the constrained allocator of
        :mod:`ionocraft.control.allocation`; ``'lqr-integral'`` adds integral
        action on x, y, z and yaw (method ``'rk4'``); ``'mpc'``: linear MPC at
        hover with the thrust limits as hard constraints (OSQP, one
        warm-started QP per vehicle and step); ``'geometric'``: the SO(3)
        controller of Lee et al. 2010; ``'cascaded'``: the PX4/Betaflight
        cascade (position P, velocity PI, attitude P on the quaternion error,
        body-rate PI).  The last three act once per step (method ``'rk4'``,
        hold ``'step'``), see the sensor noise, fly every model and the
        attitude maneuvers (``flip``).
    mpc_horizon : int, optional
        Prediction steps of the MPC (default
        :data:`ionocraft.control.mpc.DEFAULT_HORIZON`).
    actuator : ActuatorModel, optional
        Thruster dynamics (:mod:`ionocraft.model.actuators`: first-order lag,
        rate limit) for every vehicle, instead of the vehicle files'
        ``[actuator]`` tables (default: those, or none).  With actuator
        dynamics the control is held over each step (hold ``'step'``, method
        ``'rk4'``).
    waypoints : Waypoints or array_like, shape (K, 13), optional
        A moving hover reference (:mod:`ionocraft.simulation.reference`):
        each row a time (s) then the 12 reference states (only x, y, z, yaw
        nonzero), held from its time; instead of the scenario's reference.
        The duration defaults to the last waypoint's time; its target is the
        last waypoint.  Feedback scenarios with the LQR controllers, method
        ``'rk4'``.
    wind : array_like, shape (3,) or (N, 3), optional
        Steady wind velocity (m/s, world frame x, y, z) instead of the
        vehicle files' ``[wind]`` tables (:mod:`ionocraft.model.environment`);
        it acts through the drag (damping) terms, on the airspeed: a vehicle
        without translational damping feels none.  The controllers are
        designed in still air.
    gust : Gust or dict, optional
        A 1-cosine gust (:class:`ionocraft.model.environment.Gust`: peak
        velocity m/s world, start, duration s) added to the wind at each RK4
        stage's time, instead of the vehicle files' ``[wind]`` gust.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ParameterError
        Bad options.
    WorkTooLargeError
        (a ParameterError) The run would not fit in memory, or would take
        very long without `allow_long`.
    UncontrollableError
        LQR refused on an uncontrollable linearization (see `controllable_subsystem`).
    HoverInfeasibleError
        The vehicle cannot hover.
    """
    if model not in SIMULATION_MODELS:
        raise ParameterError(f"unknown model {model!r}; models are: {', '.join(SIMULATION_MODELS)}")
    quaternion = model == "quaternion"
    if method not in METHODS:
        raise ParameterError(f"unknown method {method!r}; methods are: {', '.join(METHODS)}")
    if hold is not None and hold not in _HOLDS:
        raise ParameterError(f"hold must be 'step' or 'none', got {hold!r}")
    if actuation not in ACTUATIONS:
        raise ParameterError(f"unknown actuation {actuation!r}; allowed: {', '.join(ACTUATIONS)}")
    if waypoints is not None:
        if not isinstance(waypoints, Waypoints):
            try:
                table = np.asarray(waypoints, dtype=float)
            except (TypeError, ValueError):
                raise ParameterError("waypoints must be a Waypoints or rows of (time, 12 states)") from None
            if table.ndim != 2 or table.shape[1] != 1 + N_STATES:
                raise ParameterError(f"waypoints must have rows of a time and {N_STATES} states, got shape "
                                     f"{table.shape}")
            waypoints = Waypoints.from_table(table[:, 0], table[:, 1:])
        if reference is not None:
            raise ParameterError("give a reference or waypoints, not both")
        if thrust is not None or method != "rk4":
            raise ParameterError("waypoints move the reference of the controller between steps: they need a "
                                 "feedback scenario and method 'rk4'")
        reference = waypoints.states[0]
        if duration is None and waypoints.duration is not None:
            duration = waypoints.duration
    spec = controller_spec(controller)          # unknown: one line naming the known ones
    thrust_input = None
    if thrust is not None:
        if scenario is not None:
            raise ParameterError("give a scenario or an open-loop thrust, not both")
        if controllers is not None or Q is not None or R is not None or controller != "lqr":
            raise ParameterError("an open-loop thrust run has no controller: controller, controllers, Q and R do "
                                 "not apply")
        thrust_input = ThrustInput.of(thrust, thrust_times, thrust_interpolation)
        if thrust_input.state_dependent:
            if method != "rk4":
                raise ParameterError("a thrust function of the state is evaluated once per step: use method 'rk4'")
            if hold == "none":
                raise ParameterError("a thrust function of the state is evaluated once per step: hold must be "
                                     "'step'")
            hold = "step"
        scen = thrust_scenario(thrust_input, dt)
    elif thrust_times is not None:
        raise ParameterError("thrust_times goes with thrust (an array of thrust commands)")
    else:
        scen = get_scenario("hover-recovery" if scenario is None else scenario)
    scen.check_model(model)
    _check_controller(spec, scen, method, hold, controllers, controllable_subsystem, mpc_horizon)
    if spec.hold_step:
        hold = "step"
    open_loop = scen.controller != "lqr"
    first, n, listed = _vehicle_count(vehicle, n_vehicles)
    actuators = _actuators(listed if listed is not None else [first], actuator)
    if any(a is not None and a.active for a in actuators):
        if method != "rk4":
            raise ParameterError("actuator dynamics advance once per step: use method 'rk4'")
        if hold == "none":
            raise ParameterError("actuator dynamics advance once per step: hold must be 'step' (--hold step)")
        hold = "step"
    else:
        actuators = None
    if hold is None:
        hold = "none" if open_loop else "step"
    duration_given = duration is not None
    duration = scen.default_duration(first) if duration is None else float(duration)
    dt = scen.default_dt(first) if dt is None else float(dt)
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    if not (math.isfinite(dt) and 0 < dt <= duration):
        raise ParameterError(f"dt must be > 0 s and at most the duration, got {dt}")
    steps = duration / dt
    total = int(round(steps)) if steps < 2 ** 62 else int(steps)
    if abs(total * dt - duration) > 1e-9 * duration:
        if duration_given:
            raise ParameterError(f"duration {duration} s is not a whole number of steps of {dt} s")
        total = int(math.ceil(steps))
    m = max(v.n_thrusters for v in listed) if listed is not None else first.n_thrusters
    if thrust_input is not None:
        if listed is not None and len({v.n_thrusters for v in listed}) > 1:
            raise ParameterError("an open-loop thrust table needs designs with the same number of thrusters")
        thrust_input.check(m, dt, duration)
    if attitude_limit is None and quaternion:
        pitch_limit = roll_limit = math.inf        # no attitude is singular: only a non-finite state stops a run
    elif attitude_limit is None:
        if thrust_input is not None:
            pitch_limit = math.pi / 2 if model == "rigid_body" else math.inf
            roll_limit = math.inf
        else:
            pitch_limit = roll_limit = math.pi / 2
            # rigid_body: only pitch is singular, so a controller that flies any attitude, or a run that
            # starts beyond 90 deg of roll (roll-recovery), is not stopped there
            if model == "rigid_body" and (spec.needs_rotation or _starts_rolled(scen, initial_state)):
                roll_limit = math.inf
    else:
        try:
            pitch_limit = roll_limit = float(attitude_limit)
        except (TypeError, ValueError):
            raise ParameterError(f"attitude_limit must be a number (rad), got {attitude_limit!r}") from None
        if not pitch_limit > 0:
            raise ParameterError(f"attitude_limit must be > 0 rad, got {attitude_limit!r}")
    limits_rad = (pitch_limit, roll_limit)
    if record_every is None:
        per_record = n * (N_STATES + 2 * m)
        record_every = _record_step(total, max(1, math.ceil((total + 1) * per_record / _MAX_RECORD_VALUES)))
    if isinstance(record_every, bool) or int(record_every) != record_every or int(record_every) < 1:
        raise ParameterError(f"record_every must be a whole number >= 1, got {record_every!r}")
    record_every = int(record_every)
    if total % record_every:
        raise ParameterError(f"record_every {record_every} does not divide the {total:,} steps, so the last step "
                             f"would not be recorded; use {_record_step(total, record_every)} (or another divisor "
                             f"of {total:,})")
    n_rec = total // record_every + 1
    width = 1 if listed is None else (1 if len({id(v) for v in listed}) == 1 else n)
    noise_given = sensor_noise_std if sensor_noise_std is not None else (uncertainty or Uncertainty()).sensor_noise_std
    try:
        has_noise = bool(np.any(np.asarray(noise_given, dtype=float) != 0))
    except (TypeError, ValueError):
        raise ParameterError("sensor_noise_std must be numbers (SI, one per state or one for all)") from None
    if thrust_input is not None and thrust_input.state_dependent:
        feedback = _FUNCTION_FEEDBACK_SECONDS
    elif spec.law == "feedback" and not open_loop:
        feedback = spec.step_seconds * ((DEFAULT_HORIZON if mpc_horizon is None else int(mpc_horizon)) / 20
                                        if "mpc_horizon" in spec.options else 1.0)
    else:
        feedback = 0.0
    if thrust_input is not None and has_noise:
        raise ParameterError("sensor noise acts through feedback, and an open-loop thrust run has none (a thrust "
                             "function of the state sees the true state): drop the sensor noise")
    nbytes, seconds = estimate_work(n, m, total, n_rec, method, hold, open_loop, width, has_noise, duration,
                                    feedback_seconds=feedback)
    record_bytes = 8.0 * n * n_rec * (N_STATES + 2 * m)
    what = f"simulating {n:,} vehicle{'s' if n > 1 else ''} x {total:,} steps of {dt:g} s"
    avail = available_memory()
    if avail is not None and nbytes > MEMORY_FRACTION * avail:
        if record_bytes > nbytes / 2:
            hint = (f"its {n_rec:,} records take {format_bytes(record_bytes)}: record fewer samples "
                    "(record_every, --record-every) or use fewer vehicles")
        else:
            hint = f"each vehicle needs about {format_bytes(nbytes / n)}: use fewer vehicles"
    else:
        hint = "use fewer vehicles, a larger dt or a shorter duration"
    check_work(what, seconds=seconds, nbytes=nbytes, allow_long=allow_long, hint=hint)
    vehicles = listed if listed is not None else [first] * n
    design_model = "rigid_body" if quaternion else model       # the linearizations' model
    try:
        # a feedback controller designed on the hover linearization gets the LQR's poles for the run's checks
        # (the step against the fastest pole) and the LQR's refusal of an uncontrollable one
        setup = _setup(vehicles, scen, design_model, controllers, Q, R, controllable_subsystem, initial_state,
                       reference, thrust_gain, mass_scale, inertia_scale, damping, sensor_noise_std, uncertainty,
                       seed, actuation, integral=spec.integral,
                       design_lqr=spec.law == "lqr" or spec.needs_linearization)
    except UncontrollableError as exc:
        if spec.law == "lqr":
            raise
        raise needs_full_state(first.name, exc, f"the {spec.name.upper()}") from None
    if spec.law == "feedback":
        setup["K"][:] = 0.0                 # the feedback's thrust is the whole command (the law's open-loop row)
        setup["u_ff"][:] = 0.0
    if spec.allocate and not open_loop:
        setup["alloc_H"] = allocation_metric(setup["alloc"])
    # an attitude maneuver's timing comes from the vehicles' torque margins (the geometric rule)
    maneuver = scen.maneuver(geometric_controller(vehicles)) if scen.maneuver is not None else None
    setup["wind"] = _winds(vehicles, wind, n)
    setup["gust"] = _gusts(vehicles, gust, n)
    if waypoints is not None:
        if scen.controller != "lqr":
            raise ParameterError(f"scenario {scen.name!r} is open loop: waypoints do not apply")
        setup["waypoints"] = waypoints
    if actuators is not None:
        per = actuators * n if len(actuators) == 1 else actuators
        factors = np.zeros((n, 4, m))
        factors[:, 2:, :] = np.inf
        if actuation == "thrust" and any(a is not None and a.slew_limited for a in per):
            raise ParameterError("a voltage slew limit acts on the EHD supply: fly with --actuation voltage (or "
                                 "current), which needs the vehicle's [electrical] data")
        for i, a in enumerate(per):
            if a is not None:
                factors[i] = np.array(a.step_factors(dt))[:, None]
        setup["actuator"] = factors
    feedback_ctrl = None
    if spec.law == "feedback" and not open_loop:
        context = FeedbackContext(vehicles=vehicles, reference=setup["x_ref"], dt=dt, m=m, model=design_model, Q=Q,
                                  R=R, yaw_frame=yaw_frame, noise_std=setup["noise"], seed=seed, maneuver=maneuver,
                                  options={} if mpc_horizon is None else {"mpc_horizon": mpc_horizon})
        feedback_ctrl = spec.feedback_factory()(context)
        setup["schedule"] = feedback_ctrl
    rec_time = np.arange(n_rec) * record_every * dt
    out_x = np.full((n, n_rec, N_STATES), np.nan)
    out_ucmd = np.full((n, n_rec, m), np.nan)
    out_uapp = np.full((n, n_rec, m), np.nan)
    show = progress
    # the quaternion model's own attitude states (quaternion, body rates), recorded beside the paper states
    out_attitude = np.full((n, n_rec, 7), np.nan) if quaternion else None
    if method == "rk4":
        sat_count, sat_any, steps_done, stop_code = _run_rk4(
            setup, n, m, total, dt, model, _HOLDS[hold], seed, yaw_frame, actuation, record_every,
            limits_rad, out_x, out_ucmd, out_uapp, show, seconds, out_attitude)
        run_time = steps_done * dt
    else:
        sat_count, sat_any, run_time, stop_code = _run_adaptive(
            setup, n, m, total, dt, model, seed, yaw_frame, actuation, record_every, limits_rad,
            out_x, out_ucmd, out_uapp, rtol, atol, show, seconds, out_attitude)
    if waypoints is not None:
        setup["x_ref"] = np.tile(waypoints.states[-1], (n, 1))    # the run's target: the last waypoint
    limits = np.stack([setup["lo"], setup["hi"]], axis=-1)
    stop = [_stop_text(int(c), float(t), limits_rad, model) for c, t in zip(stop_code, run_time)]
    unc = uncertainty or Uncertainty()
    settings = {
        "scenario": scen.name, "scenario_description": scen.description,
        "controller": controller if scen.controller == "lqr" else scen.controller,
        "duration": duration, "dt": dt, "steps": total, "record_every": record_every, "method": method,
        "hold": hold if method == "rk4" else "continuous", "n_vehicles": n,
        "uncertainty": {"thrust_gain_std": unc.thrust_gain_std, "mass_std": unc.mass_std,
                        "inertia_std": unc.inertia_std, "sensor_noise_std": _digest(unc.sensor_noise_std)},
        "sensor_noise_std": _digest(sensor_noise_std), "damping": _digest(damping),
        "thrust_gain": _digest(thrust_gain), "mass_scale": _digest(mass_scale),
        "inertia_scale": _digest(inertia_scale), "initial_state": _digest(setup["x0"][0] if n == 1 else
                                                                          setup["x0"]),
        "reference": _digest(setup["x_ref"][0] if n == 1 else setup["x_ref"]), "actuation": actuation,
        "Q": _digest(Q), "R": _digest(R), "controllable_subsystem": bool(controllable_subsystem),
        "controllers": None if controllers is None else "given by the caller",
        "attitude_limit": (pitch_limit if pitch_limit == roll_limit else
                           {"pitch_rad": pitch_limit, "roll_rad": roll_limit}), "yaw_frame": bool(yaw_frame),
        "settling": scen.settling_text(),
    }
    if method == "adaptive":
        settings.update(rtol=rtol, atol=atol, solver="DOP853")
    if waypoints is not None:
        settings["waypoints"] = waypoints.provenance()
    if np.any(setup["wind"] != 0):
        settings["wind_m_per_s"] = _digest(setup["wind"][0] if n == 1 else setup["wind"])
    if np.any(setup["gust"][:, 4] > 0):
        rows = np.unique(setup["gust"], axis=0)
        settings["gust"] = [{"velocity_m_per_s": r[:3].tolist(), "start_s": float(r[3]), "duration_s": float(r[4]),
                             "shape": "1-cosine"} for r in rows]
    if actuators is not None:
        distinct = {id(a): a for a in actuators if a is not None}
        settings["actuator"] = [a.to_dict() for a in distinct.values()]
    if feedback_ctrl is not None:
        settings.update(feedback_ctrl.settings())
    if thrust_input is not None:
        settings["controller"] = "none (open-loop thrust)"
        settings["thrust"] = thrust_input.provenance()
    if maneuver is not None:
        settings["maneuver"] = {"kind": "flip (full turn about body pitch, minimum jerk)",
                                "start_s": maneuver.start, "duration_s": maneuver.duration,
                                "angle_rad": maneuver.angle}
    record = _provenance(first, listed, scen, model, seed, settings)
    return SimulationResult(
        time=rec_time, states=out_x, thrust_commanded=out_ucmd, thrust_applied=out_uapp,
        reference=setup["x_ref"], thrust_limits=limits, saturated_time=sat_count * dt,
        saturated_any_time=sat_any * dt, run_time=np.asarray(run_time, dtype=float), stop_reason=stop,
        scenario=scen.name, model=model, method=method, dt=dt,
        vehicle_names=[v.name for v in vehicles], yaw_target=scen.yaw_target, initial_state=setup["x0"],
        hold=hold if method == "rk4" else "continuous", record_every=record_every, settling=scen.settling,
        plant=setup["plant"], provenance=record, fastest_pole=setup["fastest_pole"], attitude=out_attitude)


#: Arrays of a run's setup that only the kernel layout reads: :func:`_kernel_layout` takes them out of the
#: setup (the result keeps its own copies of what it reports: the plant dict, the reference, the limits),
#: so that their vehicle-first copies do not stay beside the layout's during the run (about 1.2 kB per vehicle:
#: 114 MB of the peak memory of 100,000 vehicles).
_LAID_OUT = ("K", "u_ff", "gain", "act", "noise", "params", "alloc", "alloc_H", "K_integral", "actuator")


def _kernel_layout(setup, seed, yaw_frame, actuation, model, dt=0.0):
    """The kernel's controller and plant, structure-of-arrays layout (vehicle index last).

    The arrays of :data:`_LAID_OUT` leave `setup` (they are in the layout now).
    """
    from .kernel import MODEL_CODES, Plant

    def last(arr):
        return np.ascontiguousarray(np.moveaxis(arr, 0, -1))

    ctrl = make_controller(setup["K"], setup["u_ff"], setup["lo"], setup["hi"], reference=setup["x_ref"],
                           thrust_gain=setup["gain"], electrics=setup["act"], noise_std=setup["noise"],
                           actuation=actuation, yaw_frame=yaw_frame, seed=seed,
                           allocation_metric=setup.get("alloc_H"), integral_gain=setup.get("K_integral"), dt=dt,
                           actuator=setup.get("actuator"))
    plant = Plant(model=MODEL_CODES[model], params=last(setup["params"]), alloc=last(setup["alloc"]),
                  wind=last(setup["wind"]), gust=last(setup["gust"]))
    for key in _LAID_OUT:
        setup.pop(key, None)
    return ctrl, plant


#: Open-loop schedules are evaluated this fraction of dt inside each step (start and end stages), so a
#: schedule that jumps at a step boundary (the end of a maneuver) is seen from the correct side.
_INSIDE = 1e-9


def _stage_times(a, b, dt, rows_per_step):
    """Times of the schedule rows of steps a..b: per step its start (1 row), or start, middle, end (3 rows).

    The start of a step is taken just after its time and the end just before
    the next step's, by ``_INSIDE * dt``; the last row is the start of step b.
    """
    k = np.arange(a, b + 1, dtype=float)
    eps = _INSIDE * dt
    if rows_per_step == 1:
        return k * dt + eps
    out = np.empty(3 * (b - a) + 1)
    out[0::3] = k * dt + eps
    out[1::3] = (k[:-1] + 0.5) * dt
    out[2::3] = k[1:] * dt - eps
    return out


def _kernel_state(x0, model):
    """The kernel's initial states (rows, N) of paper states (N, 12): a copy, which the kernel advances in place."""
    return np.array((quaternion_state(x0) if model == "quaternion" else x0).T, order="C")


def _run_rk4(setup, n, m, total, dt, model, hold, seed, yaw_frame, actuation, record_every,
             limits, out_x, out_ucmd, out_uapp, progress, expected, out_attitude=None):
    from .kernel import EXACT_TRIG_EVERY, Records, simulate_kernel

    ctrl, plant = _kernel_layout(setup, seed, yaw_frame, actuation, model, dt)
    no_schedule = np.zeros((0, m, 1))
    state = _kernel_state(setup["x0"], model)
    out = Records(states=out_x, thrust_commanded=out_ucmd, thrust_applied=out_uapp,
                  saturated_steps=np.zeros((n, m), dtype=np.int64), saturated_any_steps=np.zeros(n, dtype=np.int64),
                  steps_done=np.zeros(n, dtype=np.int64), stop_code=np.zeros(n, dtype=np.int64),
                  attitude=np.zeros((n, 0, 7)) if out_attitude is None else out_attitude)
    show = progress if progress is not None else expected > AUTO_SECONDS
    schedule = setup["schedule"]
    # chunks (for the progress bar, and to bound the schedule tables) start at multiples of the
    # exact-trig period, so results do not depend on the chunking
    chunk = max(EXACT_TRIG_EVERY, -(-total // 50 // EXACT_TRIG_EVERY) * EXACT_TRIG_EVERY) if show else total
    rows_per_step = 3 if hold == 1 else 1
    pitch_limit, roll_limit = limits
    state_input = None if schedule is None else schedule.state_input
    waypoints = setup.get("waypoints")
    if state_input is not None:
        # a thrust function of the state: one kernel step at a time, its row from the step's starting state
        with progress_bar(total, "simulating", unit="step", show=show) as bar:
            for a in range(total + 1):
                if waypoints is not None:
                    ref = waypoints.reference_at(a * dt + _INSIDE * dt)
                    ctrl.x_ref[:] = ref[:, None]
                    if hasattr(schedule, "reference"):      # a feedback controller's own reference
                        schedule.reference = np.broadcast_to(ref, (n, N_STATES))
                table = schedule.state_table(a * dt, state)
                simulate_kernel(state, ctrl, table, plant, out, step0=a, n_steps=1 if a < total else 0,
                                total_steps=total, dt=dt, hold=hold, record_every=record_every,
                                pitch_limit=pitch_limit, roll_limit=roll_limit, stepped=True)
                if a < total:
                    bar.update(1)
        return out.saturated_steps, out.saturated_any_steps, out.steps_done, out.stop_code
    if schedule is not None:
        max_rows = _SCHEDULE_BYTES / (8 * m * schedule.width)
        chunk = min(chunk, max(EXACT_TRIG_EVERY, int(max_rows / rows_per_step) // EXACT_TRIG_EVERY * EXACT_TRIG_EVERY))
    chunk = max(int(chunk), 1)
    starts = set(range(0, total, chunk))
    if waypoints is not None:
        starts.update(waypoints.steps(dt, total))      # the reference changes between kernel calls
    starts = sorted(starts)
    with progress_bar(total, "simulating", unit="step", show=show) as bar:
        for a, b in zip(starts, starts[1:] + [total]):
            if waypoints is not None:
                ctrl.x_ref[:] = waypoints.reference_at(a * dt + _INSIDE * dt)[:, None]
            table = no_schedule if schedule is None else schedule.table(_stage_times(a, b, dt, rows_per_step))
            simulate_kernel(state, ctrl, table, plant, out, step0=a, n_steps=b - a, total_steps=total, dt=dt,
                            hold=hold, record_every=record_every, pitch_limit=pitch_limit, roll_limit=roll_limit)
            bar.update(b - a)
    return out.saturated_steps, out.saturated_any_steps, out.steps_done, out.stop_code


def _run_adaptive(setup, n, m, total, dt, model, seed, yaw_frame, actuation, record_every,
                  limits, out_x, out_ucmd, out_uapp, rtol, atol, progress, expected, out_attitude=None):
    """One solve_ivp over the whole horizon (restarted only when a vehicle diverges).

    The quaternion model's states (13 per vehicle) are recorded as paper states in `out_x` and as
    quaternion and body rates in `out_attitude`.
    """
    from scipy.integrate import solve_ivp

    from .kernel import STOP_ATTITUDE, STOP_NONFINITE, adaptive_functions

    quaternion = model == "quaternion"
    ns = len(QUATERNION_STATE_NAMES) if quaternion else N_STATES
    ctrl, plant = _kernel_layout(setup, seed, yaw_frame, actuation, model)
    closed_loop_rhs, closed_loop_thrust = adaptive_functions(bool(ctrl.features & FEATURE_ALLOCATE), actuation,
                                                             bool(ctrl.has_noise), quaternion)

    def paper(x):
        """Paper states (..., 12) of the solver's states (..., ns)."""
        return euler_state(x) if quaternion else x
    no_schedule = np.zeros((0, m, 1))
    schedule = setup["schedule"]
    stop_code = np.zeros(n, dtype=np.int64)
    run_time = np.full(n, total * dt)
    t_end = total * dt
    rec_times = np.arange(total // record_every + 1) * record_every * dt
    show = progress if progress is not None else expected > AUTO_SECONDS

    def subset(idx):
        """The controller and plant of vehicles idx (contiguous copies)."""
        pick = {name: np.ascontiguousarray(getattr(ctrl, name)[..., idx]) for name in PER_VEHICLE_FIELDS}
        return (ctrl._replace(**pick),
                plant._replace(params=np.ascontiguousarray(plant.params[:, idx]),
                               wind=np.ascontiguousarray(plant.wind[:, idx]),
                               gust=np.ascontiguousarray(plant.gust[:, idx]),
                               alloc=np.ascontiguousarray(plant.alloc[..., idx])))

    gusty = bool(np.any(plant.gust[4] > 0))
    # where the gust starts and ends (its second derivative jumps there): segment edges too
    gust_edges = [e for s_, d_ in zip(plant.gust[3], plant.gust[4]) if d_ > 0 for e in (s_, s_ + d_)]
    breaks = sorted({b for b in [*(schedule.breaks if schedule is not None else []), *gust_edges]
                     if 0 < b < t_end})
    edges = [0.0, *breaks, t_end]

    def schedule_at(t, lo=0.0, hi=t_end):
        """The schedule at t, taken inside the segment [lo, hi] (a jump at its ends is seen from inside)."""
        if schedule is None:
            return no_schedule
        eps = _INSIDE * (hi - lo)
        return schedule.table([min(max(t, lo + eps), hi - eps)])

    bound = np.array(limits, dtype=float)           # |pitch|, |roll| limits (rad)
    checked = np.isfinite(bound)

    def margin(x):
        """Per vehicle: the smallest distance (rad) of |pitch|, |roll| below their limits."""
        return np.min(bound[checked] - np.abs(paper(x)[:, [6, 8]][:, checked]), axis=1)

    active = np.arange(n)
    x_start = np.ascontiguousarray(_kernel_state(setup["x0"], model).T)
    t_start = 0.0
    with progress_bar(total, "simulating (adaptive)", unit="step", show=show) as bar:
        while active.size and t_start < t_end:
            idx = active
            sub_ctrl, sub_plant = subset(idx)
            seg_lo = max(e for e in edges if e <= t_start)
            seg_hi = min(e for e in edges if e > t_start)

            def rhs(t, y, idx=idx, sub_ctrl=sub_ctrl, sub_plant=sub_plant, seg=(seg_lo, seg_hi)):
                out = np.empty((ns, idx.size))
                at_t = sub_plant if not gusty else sub_plant._replace(
                    wind=np.ascontiguousarray(air_velocity(sub_plant.wind, sub_plant.gust, t)))
                closed_loop_rhs(np.ascontiguousarray(y.reshape(idx.size, ns).T), min(int(t / dt), total), 0,
                                sub_ctrl, schedule_at(t, *seg), at_t, idx.astype(np.int64),
                                out)
                done = min(int(t / dt), total)
                if done > bar.n:
                    bar.update(done - bar.n)
                return out.T.ravel()

            def attitude(t, y, idx=idx):
                return float(np.min(margin(y.reshape(idx.size, ns))))

            attitude.terminal = True
            slack = 1e-9 * record_every * dt
            in_seg = np.flatnonzero((rec_times >= t_start - slack) & (rec_times <= seg_hi + slack))
            t_eval = np.unique(np.clip(np.append(rec_times[in_seg], seg_hi), t_start, seg_hi))
            sol = solve_ivp(rhs, (t_start, seg_hi), x_start[idx].ravel(), method="DOP853", t_eval=t_eval,
                            rtol=rtol, atol=atol, events=attitude if checked.any() else None)
            ys = sol.y.T.reshape(-1, idx.size, ns)
            rec_index = np.round(sol.t / (record_every * dt)).astype(int)
            is_record = np.abs(sol.t - rec_times[np.minimum(rec_index, rec_times.size - 1)]) <= slack
            out_x[np.ix_(idx, rec_index[is_record])] = np.transpose(paper(ys[is_record]), (1, 0, 2))
            if quaternion:
                att = np.array(ys[is_record][..., 6:13])
                att[..., :4] /= np.linalg.norm(att[..., :4], axis=-1, keepdims=True)
                out_attitude[np.ix_(idx, rec_index[is_record])] = np.transpose(att, (1, 0, 2))
            if sol.status == 1 and sol.t_events[0].size:
                t_hit = float(sol.t_events[0][0])
                x_hit = sol.y_events[0][0].reshape(idx.size, ns)
                left = margin(x_hit)
                bad = left <= 1e-9 * bound[checked].min()
                if not bad.any():
                    bad = left == left.min()
                stop_code[idx[bad]] = STOP_ATTITUDE
                run_time[idx[bad]] = t_hit
                x_start[idx] = x_hit
                t_start = t_hit
                active = idx[~bad]
                continue
            if sol.status < 0:
                stop_code[idx] = STOP_NONFINITE
                run_time[idx] = float(sol.t[-1]) if sol.t.size else t_start
                break
            x_start[idx] = sol.y[:, -1].reshape(idx.size, ns)
            t_start = seg_hi
        if total > bar.n:
            bar.update(total - bar.n)
    # Thrusts at the record times, from the recorded states (same law; schedule at the record time).
    sat_count = np.zeros((n, m))
    sat_any = np.zeros(n)
    for r, t in enumerate(rec_times):
        ids = np.where(np.all(np.isfinite(out_x[:, r]), axis=1))[0]
        if not ids.size:
            continue
        sub_ctrl, _ = subset(ids)
        ucmd = np.empty((m, ids.size))
        uapp = np.empty((m, ids.size))
        lim = np.zeros((m, ids.size), dtype=np.int64)
        closed_loop_thrust(np.ascontiguousarray(out_x[ids, r].T), min(int(round(t / dt)), total), 0,
                           sub_ctrl, schedule_at(t), ids.astype(np.int64), ucmd, uapp, lim)
        out_ucmd[ids, r] = ucmd.T
        out_uapp[ids, r] = uapp.T
        if r < len(rec_times) - 1:
            sat_count[ids] += lim.T * record_every
            sat_any[ids] += (lim.sum(axis=0) > 0) * record_every
    return sat_count, sat_any, run_time, stop_code
