"""Closed-loop simulation of one or many vehicles: the public API.

:func:`simulate` runs a scenario (:mod:`ionocraft.simulation.scenarios`) for
N vehicles at once (Monte Carlo over thrust mismatch, mass and inertia error
and sensor noise, or a list of different designs); N = 1 is the ordinary
case.  Two integrators share one API and one closed-loop law:

``method='rk4'``
    fixed-step RK4 in a compiled kernel (:mod:`ionocraft.simulation.kernel`),
    control held over each step (``hold='step'``, a digital controller at
    1/dt) or re-evaluated at every RK stage (``hold='none'``).
``method='adaptive'``
    SciPy ``solve_ivp`` (DOP853 by default) over the whole horizon, control
    evaluated continuously (the same compiled law, called from the
    right-hand side); sensor noise and schedules are piecewise constant over
    each ``dt``.  The reference against which the fast path is tested.

The result (:class:`SimulationResult`) carries named time series of the
states and of the commanded and applied thrusts, saturation time per
thruster, and a stop reason per vehicle ("completed", or "diverged: ...").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..dynamics import check_model
from ..errors import ParameterError
from ..states import N_STATES, STATE_NAMES, STATE_UNITS, input_names
from .scenarios import get_scenario

__all__ = ["simulate", "SimulationResult", "Uncertainty", "METHODS", "ACTUATIONS"]

METHODS = ("rk4", "adaptive")
ACTUATIONS = ("thrust", "voltage", "current")
_HOLDS = {"step": 0, "none": 1}
_MAX_RECORD_VALUES = 60_000_000      # float64 values kept in memory for the records (~480 MB)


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


@dataclass(eq=False)
class SimulationResult:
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
        j = STATE_NAMES.index("yaw")
        if vehicle is None:
            err = self.states[:, :, j] - self.reference[:, None, j]
        else:
            err = self.states[vehicle, :, j] - self.reference[vehicle, j]
        return (err + np.pi) % (2 * np.pi) - np.pi

    def final_state(self, vehicle=0):
        """Last finite recorded state of a vehicle as {state name: value}."""
        rows = self.states[vehicle]
        ok = np.where(np.all(np.isfinite(rows), axis=1))[0]
        last = rows[ok[-1]] if ok.size else np.full(N_STATES, np.nan)
        return {n: float(v) for n, v in zip(STATE_NAMES, last)}

    def summary(self, vehicle=0):
        """JSON-ready summary of one vehicle's run."""
        yaw_err = self.yaw_error(vehicle)
        fin = np.isfinite(yaw_err)
        att = np.abs(self.states[vehicle][:, [STATE_NAMES.index("pitch"), STATE_NAMES.index("roll")]])
        return {
            "vehicle": self.vehicle_names[vehicle],
            "scenario": self.scenario,
            "model": self.model,
            "method": self.method,
            "dt": self.dt,
            "duration": float(self.time[-1]),
            "stop_reason": self.stop_reason[vehicle],
            "run_time": float(self.run_time[vehicle]),
            "final_state": self.final_state(vehicle),
            "reference": {n: float(v) for n, v in zip(STATE_NAMES, self.reference[vehicle])},
            "max_abs_yaw_error": float(np.abs(yaw_err[fin]).max()) if fin.any() else None,
            "final_abs_yaw_error": float(abs(yaw_err[fin][-1])) if fin.any() else None,
            "max_abs_attitude": float(np.nanmax(att)) if np.isfinite(att).any() else None,
            "saturated_fraction": float(self.saturated_any_time[vehicle] / max(self.run_time[vehicle], 1e-300)),
            "saturated_fraction_per_thruster": self.saturated_fraction[vehicle].tolist(),
            "saturated_time_per_thruster": self.saturated_time[vehicle].tolist(),
            "settling_time": self.settling_time(vehicle),
        }

    def settling_time(self, vehicle=0, tolerance=0.02):
        """Time (s) after which every state stays within `tolerance` of its final error band.

        Uses a 2 % band of the largest initial error per state group (position,
        velocity, angle, rate), or absolute floors (1 mm, 1 mm/s, 1 mrad,
        1 mrad/s); None if the run did not settle or stopped.
        """
        if self.stop_reason[vehicle] != "completed":
            return None
        err = self.states[vehicle] - self.reference[vehicle]
        err[:, STATE_NAMES.index("yaw")] = self.yaw_error(vehicle)
        floors = np.array([1e-3, 1e-3] * 3 + [1e-3, 1e-3] * 3)
        band = np.maximum(tolerance * np.abs(err).max(axis=0), floors)
        outside = np.any(np.abs(err) > band, axis=1)
        if outside[-1]:
            return None
        idx = np.where(outside)[0]
        return float(self.time[idx[-1] + 1]) if idx.size else 0.0

    def to_csv(self, path, vehicle=0):
        """Write one vehicle's time series (time, states, commanded and applied thrusts) as CSV."""
        from ..outputs import atomic_write

        names = self.input_names
        header = ["time_s"] + [f"{n}_{u.replace('/', '_per_')}" for n, u in zip(STATE_NAMES, STATE_UNITS)] \
            + [f"{n}_commanded_N" for n in names] + [f"{n}_applied_N" for n in names]
        data = np.column_stack([self.time, self.states[vehicle], self.thrust_commanded[vehicle],
                                self.thrust_applied[vehicle]])

        def write(tmp):
            np.savetxt(tmp, data, delimiter=",", header=",".join(header), comments="", fmt="%.10g")

        atomic_write(path, write)

    def to_npz(self, path):
        """Write every array (all vehicles) and the metadata to a compressed NPZ."""
        from ..outputs import atomic_write

        def write(tmp):
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, time=self.time, states=self.states, thrust_commanded=self.thrust_commanded,
                    thrust_applied=self.thrust_applied, reference=self.reference,
                    thrust_limits=self.thrust_limits, saturated_time=self.saturated_time,
                    run_time=self.run_time, stop_reason=np.array(self.stop_reason),
                    state_names=np.array(STATE_NAMES), input_names=np.array(self.input_names),
                    scenario=self.scenario, model=self.model, method=self.method, dt=self.dt)

        atomic_write(path, write)


# --------------------------------------------------------------------------- setup

def _as_vehicles(vehicle, n_vehicles):
    from ..vehicle import Vehicle

    if isinstance(vehicle, Vehicle):
        if int(n_vehicles) < 1:
            raise ParameterError(f"n_vehicles must be >= 1, got {n_vehicles}")
        return [vehicle] * int(n_vehicles), False
    vehicles = list(vehicle)
    if not vehicles or not all(isinstance(v, Vehicle) for v in vehicles):
        raise ParameterError("vehicle must be a Vehicle or a non-empty list of Vehicles")
    if n_vehicles not in (1, len(vehicles)):
        raise ParameterError("with a list of vehicles, n_vehicles must be 1 or the list's length")
    return vehicles, True


def _per_vehicle(value, n, shape, name):
    """Broadcast an option to (n, *shape)."""
    arr = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(arr, (n,) + shape).copy()
    except ValueError:
        raise ParameterError(f"{name} must broadcast to {(n,) + shape}, got shape {arr.shape}") from None


def _electrics(vehicles, actuation, m):
    """act array (N, 8, M) for the kernel: nominal and plant electrics per thruster.

    Rows: k = beta d / mu (N/A), Townsend C (A/V^2), onset V0 (V), max voltage (V),
    then the plant's k, C, V0 (equal to the nominal ones here), and a spare row.
    """
    n = len(vehicles)
    act = np.zeros((n, 8, m))
    if actuation == "thrust":
        return act
    from ..thruster import electrics_arrays

    for i, v in enumerate(vehicles):
        e = electrics_arrays(v)
        if not np.all(e.defined):
            raise ParameterError(
                f"{v.name}: actuation {actuation!r} needs electrical data (gap, onset_voltage, townsend_C, "
                "max_voltage) for every thruster; add an [electrical] table to the vehicle file")
        cols = slice(0, v.n_thrusters)
        act[i, 0, cols] = e.thrust_per_current
        act[i, 1, cols] = e.townsend_C
        act[i, 2, cols] = e.onset_voltage
        act[i, 3, cols] = e.max_voltage
        act[i, 4:7, cols] = act[i, 0:3, cols]
    return act


def _setup(vehicles, scenario, model, controllers, Q, R, controllable_subsystem, initial_state, reference,
           thrust_gain, mass_scale, inertia_scale, damping, sensor_noise_std, uncertainty, seed, actuation,
           times_s):
    """Per-vehicle arrays for the kernel."""
    from ..lqr import hover_lqr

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
    params = np.zeros((n, 11))
    params[:, 0] = mass
    params[:, 1:4] = inertia
    params[:, 4:10] = [v.damping for v in vehicles]
    if damping is not None:
        params[:, 4:10] = _per_vehicle(damping, n, (6,), "damping")
        if np.any(params[:, 4:10] < 0) or not np.all(np.isfinite(params[:, 4:10])):
            raise ParameterError("damping coefficients must be finite and >= 0")
    params[:, 10] = [v.gravity for v in vehicles]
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
    x0 = _per_vehicle(scenario.x0() if initial_state is None else initial_state, n, (N_STATES,), "initial_state")
    x_ref = _per_vehicle(scenario.x_ref() if reference is None else reference, n, (N_STATES,), "reference")
    K = np.zeros((n, m, N_STATES))
    u_ff = np.zeros((n, m))
    sched = np.zeros((1, 0, m))
    if scenario.controller == "lqr":
        cache = {}
        for i, v in enumerate(vehicles):
            if controllers is not None:
                ctrl = controllers[i] if isinstance(controllers, (list, tuple)) else controllers
            else:
                if id(v) not in cache:
                    cache[id(v)] = hover_lqr(v, Q=Q, R=R, model=model,
                                             controllable_subsystem=controllable_subsystem)
                ctrl = cache[id(v)]
            K[i, : v.n_thrusters] = ctrl.K
            u_ff[i, : v.n_thrusters] = ctrl.hover_thrust
    else:
        tables = {}
        sched = np.zeros((n, len(times_s), m))
        for i, v in enumerate(vehicles):
            if id(v) not in tables:
                tables[id(v)] = np.asarray(scenario.schedule(v, times_s), dtype=float)
            sched[i, :, : v.n_thrusters] = tables[id(v)]
        if len({id(v) for v in vehicles}) == 1:
            sched = sched[:1]
    act = _electrics(vehicles, actuation, m)
    return dict(params=params, alloc=alloc, lo=lo, hi=hi, gain=gain, K=K, u_ff=u_ff, sched=sched,
                noise=noise, x0=x0, x_ref=x_ref, act=act, m=m)


def _stop_text(code, t, limit):
    from .kernel import STOP_ATTITUDE, STOP_NONFINITE

    if code == STOP_NONFINITE:
        return f"diverged: non-finite state at t = {t:.4g} s"
    if code == STOP_ATTITUDE:
        return f"diverged: pitch or roll beyond {math.degrees(limit):.0f} deg at t = {t:.4g} s"
    return "completed"


# --------------------------------------------------------------------------- API

def simulate(vehicle, scenario="hover-recovery", duration=None, dt=None, model="paper", method="rk4",
             hold="step", n_vehicles=1, controllers=None, Q=None, R=None, controllable_subsystem=False,
             initial_state=None, reference=None, thrust_gain=None, mass_scale=None, inertia_scale=None,
             damping=None, sensor_noise_std=None, uncertainty=None, seed=0, actuation="thrust", record_every=None,
             attitude_limit=math.pi / 2, yaw_frame=True, rtol=1e-10, atol=1e-12, progress=None):
    """Simulate a scenario for one or many vehicles in closed loop.

    Parameters
    ----------
    vehicle : Vehicle or list of Vehicle
        One vehicle (repeated `n_vehicles` times, for Monte Carlo) or a list
        of designs (one simulated vehicle each).
    scenario : str or Scenario, optional
        Name of a registered scenario (default ``'hover-recovery'``).
    duration : float, optional
        Simulated time (s); default the scenario's.
    dt : float, optional
        Step of the RK4 integrator and control period (s); default the
        scenario's (1e-3 s; ``bracket-yaw``: at most 1/500 of a cycle, since
        its open-loop schedule is held over each step).
    model : {'paper', 'rigid_body'}, optional
    method : {'rk4', 'adaptive'}, optional
    hold : {'step', 'none'}, optional
        RK4 only: control held over each step (default) or re-evaluated at
        every stage.  The adaptive method always evaluates it continuously.
    n_vehicles : int, optional
        Copies of `vehicle` to simulate (with independent random errors).
    controllers : HoverLQR or list of HoverLQR, optional
        Controllers to use instead of designing :func:`ionocraft.lqr.hover_lqr`.
    Q, R : optional
        LQR weights passed to :func:`ionocraft.lqr.hover_lqr`.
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
        Stop a vehicle whose pitch or roll exceeds this (rad), default pi/2.
    yaw_frame : bool, optional
        Rotate horizontal position and velocity errors into the heading frame
        before the gain (default True), so the hover LQR works at any yaw.
    rtol, atol : float, optional
        Tolerances of the adaptive integrator.
    progress : bool, optional
        Show a progress bar on stderr; default: only for runs expected to take
        more than a few seconds.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ParameterError
        Bad options.
    UncontrollableError
        LQR refused on an uncontrollable linearization (see `controllable_subsystem`).
    HoverInfeasibleError
        The vehicle cannot hover.
    """
    check_model(model)
    if method not in METHODS:
        raise ParameterError(f"unknown method {method!r}; methods are: {', '.join(METHODS)}")
    if hold not in _HOLDS:
        raise ParameterError(f"hold must be 'step' or 'none', got {hold!r}")
    if actuation not in ACTUATIONS:
        raise ParameterError(f"unknown actuation {actuation!r}; allowed: {', '.join(ACTUATIONS)}")
    scen = get_scenario(scenario)
    if scen.model is not None and scen.model != model:
        raise ParameterError(f"scenario {scen.name!r} needs --model {scen.model}")
    vehicles, _ = _as_vehicles(vehicle, n_vehicles)
    duration_given = duration is not None
    duration = scen.default_duration(vehicles[0]) if duration is None else float(duration)
    dt = scen.default_dt(vehicles[0]) if dt is None else float(dt)
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    if not (math.isfinite(dt) and 0 < dt <= duration):
        raise ParameterError(f"dt must be > 0 s and at most the duration, got {dt}")
    total = int(round(duration / dt))
    if abs(total * dt - duration) > 1e-9 * duration:
        if duration_given:
            raise ParameterError(f"duration {duration} s is not a whole number of steps of {dt} s")
        total = int(math.ceil(duration / dt))
    n = len(vehicles)
    m = max(v.n_thrusters for v in vehicles)
    if record_every is None:
        per_record = n * (N_STATES + 2 * m)
        record_every = max(1, math.ceil((total + 1) * per_record / _MAX_RECORD_VALUES))
    record_every = int(record_every)
    if record_every < 1:
        raise ParameterError("record_every must be >= 1")
    times_s = np.arange(total + 1) * dt
    setup = _setup(vehicles, scen, model, controllers, Q, R, controllable_subsystem, initial_state,
                   reference, thrust_gain, mass_scale, inertia_scale, damping, sensor_noise_std, uncertainty, seed,
                   actuation, times_s)
    n_rec = total // record_every + 1
    rec_time = np.arange(n_rec) * record_every * dt
    out_x = np.full((n, n_rec, N_STATES), np.nan)
    out_ucmd = np.full((n, n_rec, m), np.nan)
    out_uapp = np.full((n, n_rec, m), np.nan)
    if method == "rk4":
        sat_count, sat_any, steps_done, stop_code = _run_rk4(
            setup, n, m, total, dt, model, _HOLDS[hold], seed, yaw_frame, actuation, record_every,
            attitude_limit, out_x, out_ucmd, out_uapp, progress)
        run_time = steps_done * dt
    else:
        sat_count, sat_any, run_time, stop_code = _run_adaptive(
            setup, n, m, total, dt, model, seed, yaw_frame, actuation, record_every, attitude_limit,
            out_x, out_ucmd, out_uapp, rtol, atol)
    limits = np.stack([setup["lo"], setup["hi"]], axis=-1)
    stop = [_stop_text(int(c), float(t), attitude_limit) for c, t in zip(stop_code, run_time)]
    return SimulationResult(
        time=rec_time, states=out_x, thrust_commanded=out_ucmd, thrust_applied=out_uapp,
        reference=setup["x_ref"], thrust_limits=limits, saturated_time=sat_count * dt,
        saturated_any_time=sat_any * dt, run_time=np.asarray(run_time, dtype=float), stop_reason=stop,
        scenario=scen.name, model=model, method=method, dt=dt,
        vehicle_names=[v.name for v in vehicles], yaw_target=scen.yaw_target)


def _kernel_layout(setup, seed, yaw_frame, actuation):
    """The kernel's structure-of-arrays layout (vehicle index last) and scalar options."""
    from .kernel import ACTUATION_CODES

    def last(arr):
        return np.ascontiguousarray(np.moveaxis(arr, 0, -1))

    noise = setup["noise"]
    return dict(
        x_ref=last(setup["x_ref"]), params=last(setup["params"]), alloc=last(setup["alloc"]),
        lo=last(setup["lo"]), hi=last(setup["hi"]), gain=last(setup["gain"]), K=last(setup["K"]),
        u_ff=last(setup["u_ff"]), sched=last(setup["sched"]), noise=last(noise), act=last(setup["act"]),
        has_noise=bool(np.any(noise != 0)), seed=np.uint64(int(seed) % 2**64), yaw_frame=bool(yaw_frame),
        mode=ACTUATION_CODES[actuation])


def _run_rk4(setup, n, m, total, dt, model, hold, seed, yaw_frame, actuation, record_every,
             attitude_limit, out_x, out_ucmd, out_uapp, progress):
    from .kernel import EXACT_TRIG_EVERY, MODEL_CODES, simulate_kernel

    lay = _kernel_layout(setup, seed, yaw_frame, actuation)
    state = np.ascontiguousarray(setup["x0"].T)
    sat_count = np.zeros((n, m), dtype=np.int64)
    sat_any = np.zeros(n, dtype=np.int64)
    steps_done = np.zeros(n, dtype=np.int64)
    stop_code = np.zeros(n, dtype=np.int64)
    show = progress if progress is not None else n * total > 300_000_000
    # chunks (for the progress bar) start at multiples of the exact-trig period,
    # so results do not depend on the chunking
    chunk = max(EXACT_TRIG_EVERY, -(-total // 50 // EXACT_TRIG_EVERY) * EXACT_TRIG_EVERY) if show else total
    bar = _progress_bar(total, "simulating", show)
    for a in range(0, total, max(chunk, 1)):
        b = min(total, a + chunk)
        simulate_kernel(state, lay["x_ref"], a, b - a, total, dt, MODEL_CODES[model], hold, lay["params"],
                        lay["alloc"], lay["lo"], lay["hi"], lay["gain"], lay["K"], lay["u_ff"], lay["sched"],
                        lay["noise"], lay["has_noise"], lay["seed"], lay["yaw_frame"], lay["mode"], lay["act"],
                        record_every, attitude_limit, out_x, out_ucmd, out_uapp, sat_count, sat_any,
                        steps_done, stop_code)
        bar.update(b - a)
    bar.close()
    return sat_count, sat_any, steps_done, stop_code


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress_bar(total, label, show):
    if not show:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return _NoBar()
    return tqdm(total=total, desc=label, unit="step", unit_scale=True, leave=False)


def _run_adaptive(setup, n, m, total, dt, model, seed, yaw_frame, actuation, record_every,
                  attitude_limit, out_x, out_ucmd, out_uapp, rtol, atol):
    """One solve_ivp over the whole horizon (restarted only when a vehicle diverges)."""
    from scipy.integrate import solve_ivp

    from .kernel import MODEL_CODES, STOP_ATTITUDE, STOP_NONFINITE, closed_loop_rhs, closed_loop_thrust

    lay = _kernel_layout(setup, seed, yaw_frame, actuation)
    code = MODEL_CODES[model]
    stop_code = np.zeros(n, dtype=np.int64)
    run_time = np.full(n, total * dt)
    t_end = total * dt
    rec_times = np.arange(total // record_every + 1) * record_every * dt
    per_vehicle = ("x_ref", "params", "alloc", "lo", "hi", "gain", "K", "u_ff", "noise", "act")

    def subset(idx):
        return {k: np.ascontiguousarray(lay[k][..., idx]) for k in per_vehicle}

    def law_args(sub):
        return (sub["alloc"], sub["lo"], sub["hi"], sub["gain"], sub["K"], sub["u_ff"], sub["x_ref"], lay["sched"],
                sub["noise"], lay["has_noise"], lay["seed"], lay["yaw_frame"], lay["mode"], sub["act"])

    active = np.arange(n)
    x_start = setup["x0"].copy()
    t_start = 0.0
    while active.size:
        idx = active
        sub = subset(idx)

        def rhs(t, y, idx=idx, sub=sub):
            out = np.empty((N_STATES, idx.size))
            closed_loop_rhs(np.ascontiguousarray(y.reshape(idx.size, N_STATES).T), min(int(t / dt), total),
                            code, sub["params"], *law_args(sub), idx.astype(np.int64), out)
            return out.T.ravel()

        def attitude(t, y, idx=idx):
            x = y.reshape(idx.size, N_STATES)
            return attitude_limit - np.max(np.abs(x[:, [6, 8]]))

        attitude.terminal = True
        t_eval = rec_times[rec_times >= t_start - 1e-12]
        sol = solve_ivp(rhs, (t_start, t_end), x_start[idx].ravel(), method="DOP853", t_eval=t_eval,
                        rtol=rtol, atol=atol, events=attitude)
        ys = sol.y.T.reshape(-1, idx.size, N_STATES)
        rec_index = np.round(sol.t / (record_every * dt)).astype(int)
        out_x[np.ix_(idx, rec_index)] = np.transpose(ys, (1, 0, 2))
        if sol.status == 1 and sol.t_events[0].size:
            t_hit = float(sol.t_events[0][0])
            x_hit = sol.y_events[0][0].reshape(idx.size, N_STATES)
            bad = np.max(np.abs(x_hit[:, [6, 8]]), axis=1) >= attitude_limit * (1 - 1e-9)
            stop_code[idx[bad]] = STOP_ATTITUDE
            run_time[idx[bad]] = t_hit
            x_start[idx] = x_hit
            t_start = t_hit
            active = idx[~bad]
            if bad.any():
                continue
        elif sol.status < 0:
            stop_code[idx] = STOP_NONFINITE
            run_time[idx] = float(sol.t[-1]) if sol.t.size else 0.0
        break
    # Thrusts at the record times, from the recorded states (same law, same step index).
    sat_count = np.zeros((n, m))
    sat_any = np.zeros(n)
    for r, t in enumerate(rec_times):
        ids = np.where(np.all(np.isfinite(out_x[:, r]), axis=1))[0]
        if not ids.size:
            continue
        sub = subset(ids)
        ucmd = np.empty((m, ids.size))
        uapp = np.empty((m, ids.size))
        lim = np.zeros((m, ids.size), dtype=np.int64)
        closed_loop_thrust(np.ascontiguousarray(out_x[ids, r].T), min(int(round(t / dt)), total),
                           *law_args(sub), ids.astype(np.int64), ucmd, uapp, lim)
        out_ucmd[ids, r] = ucmd.T
        out_uapp[ids, r] = uapp.T
        if r < len(rec_times) - 1:
            sat_count[ids] += lim.T * record_every
            sat_any[ids] += (lim.sum(axis=0) > 0) * record_every
    return sat_count, sat_any, run_time, stop_code
