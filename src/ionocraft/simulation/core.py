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

import hashlib
import json
import sys

import numpy as np

from ..control.allocation import allocation_metric
from ..control.feedback import FeedbackContext
from ..control.geometric import geometric_controller
from ..control.lqr import needs_full_state
from ..control.registry import wrench_laws
from ..control.wrench import WrenchSchedule
from ..errors import ParameterError, UncontrollableError
from ..io.outputs import (
    provenance,
)
from ..io.progress import (
    AUTO_SECONDS,
    MEMORY_FRACTION,
    available_memory,
    check_work,
    format_bytes,
    format_duration,
)
from ..model.dynamics import PARAMETER_ROWS
from ..model.states import (
    N_STATES,
)
from ..model.vehicle import BatchVehicles
from .metrics import METRIC_ACC_INITIAL, metric_spec, step_metrics
from .options import (
    _HOLDS,
    ACTUATIONS,
    CONTROLLERS,
    METHODS,
    SimulationOptions,
    Uncertainty,
    adaptive_record_seconds,
    estimate_work,
    resolve_options,
)
from .reconfigure import detection_provenance, reconfigured_gains
from .result import VEHICLE_METRICS, SimulationResult
from .runners import _run_adaptive, _run_rk4, _stop_text
from .scenarios import thrust_scenario
from .setup import _gusts, _Schedule, _setup, _winds, designs_of

__all__ = ["simulate", "run", "SimulationOptions", "resolve_options", "SimulationResult", "Uncertainty", "METHODS",
           "ACTUATIONS", "CONTROLLERS", "estimate_work", "VEHICLE_METRICS"]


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
    if isinstance(vehicles, BatchVehicles):          # the designs' parameters, as a list of designs would give
        params = [{"name": vehicles.name, "parameters": {k: float(x[j]) for k, x in vehicles.parameters.items()}}
                  for j in range(vehicles.n_designs)]
        if len({json.dumps(p, sort_keys=True) for p in params}) > 1:
            text = json.dumps(params, sort_keys=True)
            settings["designs"] = (params if len(params) <= 20 else
                                   {"count": len(params), "sha256": hashlib.sha256(text.encode()).hexdigest()})
    elif vehicles is not None:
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


def simulate(vehicle, scenario=None, duration=None, dt=None, model="paper", method="rk4",
             hold=None, n_vehicles=1, controllers=None, Q=None, R=None, controllable_subsystem=False,
             initial_state=None, reference=None, thrust_gain=None, mass_scale=None, inertia_scale=None,
             damping=None, sensor_noise_std=None, uncertainty=None, seed=0, actuation="thrust", record_every=None,
             attitude_limit=None, yaw_frame=True, rtol=1e-10, atol=1e-12, progress=None,
             allow_long=False, thrust=None, thrust_times=None, thrust_interpolation="previous", controller="lqr",
             mpc_horizon=None, actuator=None, waypoints=None, wind=None, gust=None, faults=None,
             detection_delay=None):
    """Simulate a scenario for one or many vehicles in closed loop.

    Parameters
    ----------
    vehicle : Vehicle, list of Vehicle, or BatchVehicles
        One vehicle (repeated `n_vehicles` times, for Monte Carlo), a list
        of designs (one simulated vehicle each), or a batch of designs
        (:class:`~ionocraft.model.vehicle.BatchVehicles`, e.g. a sweep's:
        its arrays are flown as they are, and the default hover LQRs come
        from one batched trim, linearization and Riccati solve).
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
    faults : Fault, str, dict or a list of them, optional
        Thruster faults in flight (:class:`ionocraft.model.faults.Fault`, or
        ``"thruster=2,kind=off,at=0.5"``): a thruster off, stuck at a thrust,
        weakened, or arcing (random dropouts, drawn per vehicle from the seed),
        acting on the plant after the controller, which does not know of
        them; they switch at step boundaries (method rk4).  The faults and
        the arcing events drawn are in the provenance.
    detection_delay : float, optional
        Seconds after an ``off`` fault starts at which the controller knows
        the thruster is lost (:mod:`ionocraft.simulation.reconfigure`): the
        allocator drops it, the LQR-family laws switch to the gain designed
        for the remaining thrusters, the ``relaxed-hover`` controller to its
        spinning law.  Default None: no detection (an unaware controller).
        The switches are in the provenance (``settings["detection"]``).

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
    # every keyword as given (one list: resolve_options has the same signature, tests/test_simulation.py)
    return run(resolve_options(**locals()))


def run(o):
    """Fly a run of checked options (:class:`~ionocraft.simulation.options.SimulationOptions`): the SimulationResult.

    Parameters
    ----------
    o : SimulationOptions
        From :func:`~ionocraft.simulation.options.resolve_options` (what :func:`simulate` does).

    Returns
    -------
    SimulationResult
    """
    nbytes, seconds = estimate_work(o.n, o.m, o.total, o.n_rec, o.method, o.hold, o.open_loop, o.width, o.has_noise, o.duration,
                                    feedback_seconds=o.feedback)
    record_bytes = 8.0 * o.n * o.n_rec * (N_STATES + 2 * o.m)
    what = f"simulating {o.n:,} vehicle{'s' if o.n > 1 else ''} x {o.total:,} steps of {o.dt:g} s"
    avail = available_memory()
    if avail is not None and nbytes > MEMORY_FRACTION * avail:
        if record_bytes > nbytes / 2:
            hint = (f"its {o.n_rec:,} records take {format_bytes(record_bytes)}: record fewer samples "
                    "(record_every, --record-every) or use fewer vehicles")
        else:
            hint = f"each vehicle needs about {format_bytes(nbytes / o.n)}: use fewer vehicles"
    elif o.method == "adaptive" and adaptive_record_seconds(o.n, o.n_rec) > seconds / 2:
        hint = (f"the adaptive method evaluates the law once per record after the solve ({o.n_rec:,} records): "
                "record fewer samples (--record-every) or use a larger dt")
    else:
        hint = "use fewer vehicles, a larger dt or a shorter duration"
    check_work(what, seconds=seconds, nbytes=nbytes, allow_long=o.allow_long, hint=hint)
    if o.progress or (o.progress is None and seconds > AUTO_SECONDS):
        # before the setup (the controllers of many vehicles take a while): what is coming and how long
        print(f"{what}: about {format_duration(seconds)} (estimate)", file=sys.stderr, flush=True)
    vehicles = o.vehicles
    design_model = "rigid_body" if o.quaternion else o.model       # the linearizations' model
    try:
        # a feedback controller designed on the hover linearization gets the LQR's poles for the run's checks
        # (the step against the fastest pole) and the LQR's refusal of an uncontrollable one
        setup = _setup(vehicles, o.scen, design_model, o.controllers, o.Q, o.R, o.controllable_subsystem, o.initial_state,
                       o.reference, o.thrust_gain, o.mass_scale, o.inertia_scale, o.damping, o.sensor_noise_std, o.uncertainty,
                       o.seed, o.actuation, integral=o.spec.integral,
                       design_lqr=o.spec.law == "lqr" or o.spec.needs_linearization)
    except UncontrollableError as exc:
        if o.spec.law == "lqr":
            raise
        raise needs_full_state(o.first.name, exc, f"the {o.spec.name.upper()}") from None
    per_step = o.spec.law in ("feedback", "wrench")
    if per_step:
        setup["K"][:] = 0.0                 # the controller's thrust is the whole command (the law's open-loop or
        setup["u_ff"][:] = 0.0              # feed-forward row)
    if o.spec.allocate and not o.open_loop:
        setup["alloc_H"] = allocation_metric(setup["alloc"])
    # an attitude maneuver's timing comes from the vehicles' torque margins (the geometric rule)
    batch = vehicles if isinstance(vehicles, BatchVehicles) else None
    # the vehicle files' [wind] tables: a batch's designs share the first design's
    tables = [o.first] * o.n if batch is not None else vehicles
    if batch is not None and (per_step or o.scen.maneuver is not None or o.excitation is not None):
        vehicles = designs_of(batch)           # these controllers and plans are made per design
    maneuver = o.scen.maneuver(geometric_controller(vehicles)) if o.scen.maneuver is not None else None
    setup["wind"] = _winds(tables, o.wind, o.n)
    setup["gust"] = _gusts(tables, o.gust, o.n)
    if o.waypoints is not None:
        setup["waypoints"] = o.waypoints
    if o.fault_changes:
        setup["fault_changes"] = o.fault_changes
    if o.detections:
        if o.spec.law == "lqr":         # the gains of the remaining thrusters, per failure set, at setup
            for d in o.detections:
                d.gains = reconfigured_gains(designs_of(vehicles), d.failed, o.m, design_model, o.Q, o.R,
                                             o.spec.integral)
        setup["detections"] = o.detections
    if o.actuators is not None:
        per = o.actuators * o.n if len(o.actuators) == 1 else o.actuators
        factors = np.zeros((o.n, 4, o.m))
        factors[:, 2:, :] = np.inf
        if o.actuation == "thrust" and any(a is not None and a.slew_limited for a in per):
            raise ParameterError("a voltage slew limit acts on the EHD supply: fly with --actuation voltage (or "
                                 "current), which needs the vehicle's [electrical] data")
        for i, a in enumerate(per):
            if a is not None:
                factors[i] = np.array(a.step_factors(o.dt))[:, None]
        setup["actuator"] = factors
    feedback_ctrl = None
    wrench_settings = None
    excitation = None if o.excitation is None else _Schedule(thrust_scenario(o.excitation, o.dt), vehicles, o.m)
    if per_step and not o.open_loop:
        context = FeedbackContext(vehicles=vehicles, reference=setup["x_ref"], dt=o.dt, m=o.m, model=design_model, Q=o.Q,
                                  R=o.R, yaw_frame=o.yaw_frame, noise_std=setup["noise"], seed=o.seed, maneuver=maneuver,
                                  options={} if o.mpc_horizon is None else {"mpc_horizon": o.mpc_horizon},
                                  failure_sets=tuple(d.failed for d in o.detections),
                                  damping=setup["params"][:, PARAMETER_ROWS["damping"]].copy())
        # a wrench law compiles into the kernel, unless a thrust function of the state is added to it (then
        # its NumPy form flies, per step)
        if o.spec.law == "wrench" and (excitation is None or excitation.state_input is None):
            _, kernel_gains = o.spec.kernel_law()
            setup["wrench_gains"], wrench_settings = kernel_gains(context)
            setup["wrench_law"] = wrench_laws().index(o.spec.name) + 1
            setup["schedule"] = WrenchSchedule(o.m, o.dt, maneuver, excitation,
                                               hold=o.hold if o.method == "rk4" else "none")
        else:
            feedback_ctrl = o.spec.feedback_factory()(context)
            setup["schedule"] = feedback_ctrl
    if excitation is not None and "wrench_law" not in setup:
        # the thrust table added to the controller's command: the law adds its rows (the LQR controllers and the
        # wrench laws), a feedback controller adds them to its own command
        if feedback_ctrl is not None:
            feedback_ctrl.excitation = excitation
        else:
            setup["schedule"] = excitation
    rec_time = np.arange(o.n_rec) * o.record_every * o.dt
    out_x = np.full((o.n, o.n_rec, N_STATES), np.nan)
    out_ucmd = np.full((o.n, o.n_rec, o.m), np.nan)
    out_uapp = np.full((o.n, o.n_rec, o.m), np.nan)
    show = o.progress
    # the quaternion model's own attitude states (quaternion, body rates), recorded beside the paper states
    out_attitude = np.full((o.n, o.n_rec, 7), np.nan) if o.quaternion else None
    # the metrics measure against the run's target (a waypoint run's: its last waypoint) at every step
    target = np.tile(o.waypoints.states[-1], (o.n, 1)) if o.waypoints is not None else setup["x_ref"]
    setup["metric_spec"] = metric_spec(o.scen.settling, target, setup["x0"])
    metric_acc = np.tile(np.array(METRIC_ACC_INITIAL), (o.n, 1))
    metric_stride = 1                   # steps of dt between the steps the metrics are taken at
    # the supply law's arrays (the run lays them out for the kernel and drops them): the result converts its
    # thrust commands into the supply's voltage or current with them; one row when every vehicle shares it
    electrics = None
    if o.actuation != "thrust":
        electrics = setup["act"][:1].copy() if np.all(setup["act"] == setup["act"][:1]) else setup["act"].copy()
    if o.method == "rk4":
        sat_count, sat_any, steps_done, stop_code = _run_rk4(
            setup, o.n, o.m, o.total, o.dt, o.model, _HOLDS[o.hold], o.seed, o.yaw_frame, o.actuation, o.record_every,
            o.limits_rad, out_x, out_ucmd, out_uapp, show, seconds, out_attitude, metric_acc)
        run_time = steps_done * o.dt
    else:
        sat_count, sat_any, run_time, stop_code, metric_stride = _run_adaptive(
            setup, o.n, o.m, o.total, o.dt, o.model, o.seed, o.yaw_frame, o.actuation, o.record_every, o.limits_rad,
            out_x, out_ucmd, out_uapp, o.rtol, o.atol, show, seconds, out_attitude, metric_acc)
    if o.waypoints is not None:
        setup["x_ref"] = np.tile(o.waypoints.states[-1], (o.n, 1))    # the run's target: the last waypoint
    limits = np.stack([setup["lo"], setup["hi"]], axis=-1)
    texts = {}                          # (code, time) -> text: the completed vehicles of a Monte Carlo share one
    stop = [texts[key] if key in texts else texts.setdefault(key, _stop_text(*key, o.limits_rad, o.model))
            for key in zip(stop_code.tolist(), np.asarray(run_time, dtype=float).tolist())]
    unc = o.uncertainty or Uncertainty()
    settings = {
        "scenario": o.scen.name, "scenario_description": o.scen.description,
        "controller": o.controller if o.scen.controller == "lqr" else o.scen.controller,
        "duration": o.duration, "dt": o.dt, "steps": o.total, "record_every": o.record_every, "method": o.method,
        "hold": o.hold if o.method == "rk4" else "continuous", "n_vehicles": o.n,
        "uncertainty": {"thrust_gain_std": unc.thrust_gain_std, "mass_std": unc.mass_std,
                        "inertia_std": unc.inertia_std, "sensor_noise_std": _digest(unc.sensor_noise_std)},
        "sensor_noise_std": _digest(o.sensor_noise_std), "damping": _digest(o.damping),
        "thrust_gain": _digest(o.thrust_gain), "mass_scale": _digest(o.mass_scale),
        "inertia_scale": _digest(o.inertia_scale), "initial_state": _digest(setup["x0"][0] if o.n == 1 else
                                                                          setup["x0"]),
        "reference": _digest(setup["x_ref"][0] if o.n == 1 else setup["x_ref"]), "actuation": o.actuation,
        "Q": _digest(o.Q), "R": _digest(o.R), "controllable_subsystem": bool(o.controllable_subsystem),
        "controllers": None if o.controllers is None else "given by the caller",
        "attitude_limit": (o.pitch_limit if o.pitch_limit == o.roll_limit else
                           {"pitch_rad": o.pitch_limit, "roll_rad": o.roll_limit}), "yaw_frame": bool(o.yaw_frame),
        "settling": o.scen.settling_text(),
    }
    if o.method == "adaptive":
        settings.update(rtol=o.rtol, atol=o.atol, solver="DOP853")
    if o.waypoints is not None:
        settings["waypoints"] = o.waypoints.provenance()
    if np.any(setup["wind"] != 0):
        settings["wind_m_per_s"] = _digest(setup["wind"][0] if o.n == 1 else setup["wind"])
    if np.any(setup["gust"][:, 4] > 0):
        rows = np.unique(setup["gust"], axis=0)
        settings["gust"] = [{"velocity_m_per_s": r[:3].tolist(), "start_s": float(r[3]), "duration_s": float(r[4]),
                             "shape": "1-cosine"} for r in rows]
    if o.actuators is not None:
        distinct = {id(a): a for a in o.actuators if a is not None}
        settings["actuator"] = [a.to_dict() for a in distinct.values()]
    if feedback_ctrl is not None:
        settings.update(feedback_ctrl.settings())
    if wrench_settings is not None:
        settings.update(wrench_settings)
    if o.excitation is not None:
        settings["excitation"] = o.excitation.provenance()
    if o.faults:
        settings["faults"] = [f.to_dict() for f in o.faults]
        if o.fault_events:
            # the arcing dropouts drawn: their count per vehicle and thruster, the times of the first vehicles'
            shown = {f"vehicle {v} thruster {j}": [[round(a, 9), round(b, 9)] for a, b in ev]
                     for (v, j), ev in sorted(o.fault_events.items()) if v < 10}
            settings["fault_events"] = {"dropouts_per_vehicle": {
                str(j): int(sum(len(ev) for (v, jj), ev in o.fault_events.items() if jj == j))
                for j in sorted({jj for _, jj in o.fault_events})}, "first_vehicles": shown}
    if o.detection_delay is not None:
        settings["detection"] = detection_provenance(o.detection_delay, o.detections, o.spec)
    if o.thrust_input is not None:
        settings["controller"] = "none (open-loop thrust)"
        settings["thrust"] = o.thrust_input.provenance()
    if maneuver is not None:
        settings["maneuver"] = {"kind": "flip (full turn about body pitch, minimum jerk)",
                                "start_s": maneuver.start, "duration_s": maneuver.duration,
                                "angle_rad": maneuver.angle}
    record = _provenance(o.first, o.listed, o.scen, o.model, o.seed, settings)
    return SimulationResult(
        time=rec_time, states=out_x, thrust_commanded=out_ucmd, thrust_applied=out_uapp,
        reference=setup["x_ref"], thrust_limits=limits, saturated_time=sat_count * o.dt,
        saturated_any_time=sat_any * o.dt, run_time=np.asarray(run_time, dtype=float), stop_reason=stop,
        scenario=o.scen.name, model=o.model, method=o.method, dt=o.dt,
        vehicle_names=[batch.name] * o.n if batch is not None and vehicles is batch else [v.name for v in vehicles],
        yaw_target=o.scen.yaw_target, initial_state=setup["x0"],
        hold=o.hold if o.method == "rk4" else "continuous", record_every=o.record_every, settling=o.scen.settling,
        plant=setup["plant"], provenance=record, fastest_pole=setup["fastest_pole"], attitude=out_attitude,
        step_metrics=dict(step_metrics(metric_acc, stop_code == 0, o.dt, metric_stride), every_steps=metric_stride),
        actuation=o.actuation, electrics=electrics)   # stop code 0: completed
