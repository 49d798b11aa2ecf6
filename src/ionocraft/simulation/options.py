"""What a simulation run may ask for, checked in one place: the options, their cross-checks, the work estimate.

:func:`resolve_options` takes the keywords of :func:`ionocraft.simulation.simulate`,
checks each and every combination (one :class:`~ionocraft.errors.ParameterError`
line naming the option, before any work), resolves the defaults (the
scenario's duration and step, the hold, the records, the attitude limits)
and returns one :class:`SimulationOptions`.  A controller's own refusals come
from its declaration (:mod:`ionocraft.control.registry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.mpc import DEFAULT_HORIZON  # OSQP itself is imported by HoverMPC, for MPC runs
from ..control.registry import get as controller_spec
from ..control.registry import names as controller_names
from ..control.registry import specs as controller_specs
from ..errors import ParameterError, check_seed
from ..model.actuators import ActuatorModel, actuator_model
from ..model.dynamics import SIMULATION_MODELS
from ..model.faults import Fault, fault_changes, parse_fault
from ..model.states import (
    N_STATES,
)
from ..model.vehicle import BatchVehicles, Vehicle
from .reconfigure import detections as _detections
from .reference import Waypoints
from .scenarios import get_scenario, thrust_scenario
from .thrust_input import ThrustInput

__all__ = ["SimulationOptions", "resolve_options", "Uncertainty", "estimate_work", "METHODS", "ACTUATIONS", "CONTROLLERS"]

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
# The adaptive method's thrusts at the records: one law call per record in Python after the solve,
# measured 0.05-0.1 ms a record (2.5 M records, the automatic thinning's most, took 2-4 min).
#: Steps of dt up to which the adaptive method's metrics and saturated steps are taken at every step
#: (its dense output sampled there, a law call each); beyond, on the records.
ADAPTIVE_EVERY_STEP_LIMIT = 200_000
_ADAPTIVE_PER_RECORD = 2e-4          # s per recorded sample
_ADAPTIVE_PER_VEHICLE_RECORD = 1e-6  # s per vehicle and recorded sample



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



def _record_step(total, needed):
    """The smallest divisor of `total` that is at least `needed`: records every so many steps, the last included.

    >>> _record_step(5000, 167), _record_step(5000, 1), _record_step(4999, 2), _record_step(25 * 10**14, 833333334)
    (200, 1, 4999, 976562500)
    """
    needed = max(1, int(needed))
    if needed >= total:
        return max(total, 1)
    if total > 10**14:
        # too many steps to try every divisor: from its factors (trial division up to 1e6; the cofactor left
        # is then 1 or prime when below 1e12), else the first divisor within a million above `needed`
        factors, rest, p = {}, total, 2
        while p <= 10**6 and p * p <= rest:
            while rest % p == 0:
                factors[p] = factors.get(p, 0) + 1
                rest //= p
            p += 1 if p == 2 else 2
        if rest < 10**12:
            if rest > 1:
                factors[rest] = factors.get(rest, 0) + 1
            divisors = [1]
            for q, e in factors.items():
                divisors = [d * q**i for d in divisors for i in range(e + 1)]
            return min(d for d in divisors if d >= needed)
        return next((d for d in range(needed, min(total, needed + 10**6)) if total % d == 0), total)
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
        # a law call per step of dt (metrics, saturation and the records' thrusts), or beyond the limit per record
        seconds += adaptive_record_seconds(n, total + 1 if total <= ADAPTIVE_EVERY_STEP_LIMIT else n_rec)
    return nbytes, seconds


def adaptive_record_seconds(n, n_rec):
    """Estimated seconds of the adaptive method's thrusts at the records (a law call per record, after the solve).

    >>> round(adaptive_record_seconds(1, 2_500_001))
    503
    """
    return float(n_rec) * (_ADAPTIVE_PER_RECORD + float(n) * _ADAPTIVE_PER_VEHICLE_RECORD)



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


def _vehicle_count(vehicle, n_vehicles):
    """(first vehicle, number of simulated vehicles, vehicles or None), without building a list of copies.

    A :class:`~ionocraft.model.vehicle.BatchVehicles` is kept as it is (its designs are arrays; only the
    first is made a Vehicle, for the scenario's defaults and the provenance).
    """
    if isinstance(vehicle, BatchVehicles):
        bad = np.flatnonzero(~np.asarray(vehicle.valid, dtype=bool))
        if bad.size:
            raise ParameterError(f"design {int(bad[0])} of the batch is invalid: {vehicle.errors[int(bad[0])]}")
        if vehicle.n_designs < 1 or n_vehicles not in (1, vehicle.n_designs):
            raise ParameterError("with a batch of designs, n_vehicles must be 1 or the number of designs")
        return vehicle.vehicle(0), vehicle.n_designs, vehicle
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


@dataclass(frozen=True)
class SimulationOptions:
    """Every option of one run, checked and resolved by :func:`resolve_options`.

    The keywords of :func:`ionocraft.simulation.simulate` as resolved (the
    scenario's duration and step, the hold, the records, the waypoints'
    reference), then what the checks derived: ``scen`` (the Scenario),
    ``spec`` (the controller's :class:`~ionocraft.control.registry.ControllerSpec`),
    ``thrust_input`` (an open-loop thrust), ``excitation`` (a thrust table added to the controller's
    command: a thrust given with a feedback scenario), ``quaternion`` (the 13-state model), ``open_loop``,
    ``first`` (the first vehicle), ``n`` (vehicles), ``listed`` (the designs
    given as a list, or None), ``actuators``, ``total`` (steps), ``m``
    (thrusters), ``pitch_limit`` and ``roll_limit`` (rad), ``n_rec``
    (records), ``width`` (distinct schedule columns), ``has_noise``,
    ``feedback`` (estimated seconds per vehicle-step of a feedback outside
    the kernel).
    """

    vehicle: object
    scenario: object
    duration: object
    dt: object
    model: object
    method: object
    hold: object
    n_vehicles: object
    controllers: object
    Q: object
    R: object
    controllable_subsystem: object
    initial_state: object
    reference: object
    thrust_gain: object
    mass_scale: object
    inertia_scale: object
    damping: object
    sensor_noise_std: object
    uncertainty: object
    seed: object
    actuation: object
    record_every: object
    attitude_limit: object
    yaw_frame: object
    rtol: object
    atol: object
    progress: object
    allow_long: object
    thrust: object
    thrust_times: object
    thrust_interpolation: object
    controller: object
    mpc_horizon: object
    actuator: object
    waypoints: object
    wind: object
    gust: object
    faults: object
    detection_delay: object
    fault_changes: object
    fault_events: object
    detections: object
    quaternion: object
    spec: object
    thrust_input: object
    excitation: object
    scen: object
    open_loop: object
    first: object
    n: object
    listed: object
    actuators: object
    duration_given: object
    total: object
    m: object
    pitch_limit: object
    roll_limit: object
    limits_rad: object
    n_rec: object
    width: object
    has_noise: object
    feedback: object

    @property
    def vehicles(self):
        """One Vehicle per simulated vehicle."""
        return self.listed if self.listed is not None else [self.first] * self.n


#: The fields of :class:`SimulationOptions`, in order.
_FIELDS = tuple(SimulationOptions.__dataclass_fields__)


def _resolve_faults(faults, method, n, m, total, dt, seed):
    """The faults as Fault objects, their changes by step and the arcing events drawn (None, [], {}: none)."""
    if faults is None or (isinstance(faults, (list, tuple)) and not faults):
        return None, [], {}
    items = [faults] if isinstance(faults, (str, Fault, dict)) else list(faults)
    out = []
    for f in items:
        if isinstance(f, Fault):
            out.append(f)
        elif isinstance(f, str):
            out.append(parse_fault(f))
        elif isinstance(f, dict):
            try:
                out.append(Fault(**f))
            except TypeError:
                raise ParameterError(f"a fault dict takes thruster, kind, at, until, value, rate, duration; got "
                                     f"{sorted(f)}") from None
        else:
            raise ParameterError(f"faults must be Fault objects, dicts or 'thruster=2,kind=off,at=0.5' strings, "
                                 f"got {type(f).__name__}")
    if method != "rk4":
        raise ParameterError("faults switch the plant between steps: fly them with method rk4 (--method rk4)")
    changes, events = fault_changes(out, n, m, total, dt, seed)
    return out, changes, events


#: The most steps a run can count (the steps are counted exactly in a double up to here).
_MAX_STEPS = 2.0 ** 53


def resolve_options(vehicle, scenario=None, duration=None, dt=None, model="paper", method="rk4",
             hold=None, n_vehicles=1, controllers=None, Q=None, R=None, controllable_subsystem=False,
             initial_state=None, reference=None, thrust_gain=None, mass_scale=None, inertia_scale=None,
             damping=None, sensor_noise_std=None, uncertainty=None, seed=0, actuation="thrust", record_every=None,
             attitude_limit=None, yaw_frame=True, rtol=1e-10, atol=1e-12, progress=None,
             allow_long=False, thrust=None, thrust_times=None, thrust_interpolation="previous", controller="lqr",
             mpc_horizon=None, actuator=None, waypoints=None, wind=None, gust=None, faults=None,
             detection_delay=None):
    """Check every option of a run and resolve its defaults: the :class:`SimulationOptions` of :func:`simulate`.

    Parameters
    ----------
    vehicle, scenario, duration, dt, model, method, hold, n_vehicles, controllers, Q, R : see simulate
    controllable_subsystem, initial_state, reference, thrust_gain, mass_scale, inertia_scale : see simulate
    damping, sensor_noise_std, uncertainty, seed, actuation, record_every, attitude_limit : see simulate
    yaw_frame, rtol, atol, progress, allow_long, thrust, thrust_times, thrust_interpolation : see simulate
    controller, mpc_horizon, actuator, waypoints, wind, gust, faults, detection_delay : see simulate
        The keywords of :func:`ionocraft.simulation.simulate`, whose docstring
        says what each means.

    Returns
    -------
    SimulationOptions

    Raises
    ------
    ParameterError
        A bad option or combination, in one line naming the option.
    """
    if model not in SIMULATION_MODELS:
        raise ParameterError(f"unknown model {model!r}; models are: {', '.join(SIMULATION_MODELS)}")
    seed = check_seed(seed)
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
        if (thrust is not None and scenario is None) or method != "rk4":
            raise ParameterError("waypoints move the reference of the controller between steps: they need a "
                                 "feedback scenario and method 'rk4'")
        reference = waypoints.states[0]
        if duration is None and waypoints.duration is not None:
            duration = waypoints.duration
    spec = controller_spec(controller)          # unknown: one line naming the known ones
    thrust_input = excitation = None
    if thrust is not None and scenario is not None:
        # a feedback scenario with the thrust added to its controller's command: an excitation (system
        # identification, disturbance tests), flown by every controller
        excitation = ThrustInput.of(thrust, thrust_times, thrust_interpolation)
        if excitation.state_dependent:
            raise ParameterError("a thrust function of the state is a feedback of its own: an excitation added to "
                                 "a scenario's controller is a table of thrusts (rows of time, thrusts)")
        scen = get_scenario(scenario)
        if scen.controller != "lqr":
            raise ParameterError(f"scenario {scen.name!r} is open loop: an excitation thrust goes with a feedback "
                                 "scenario (or fly the thrust alone, without a scenario)")
    elif thrust is not None:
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
    batch = listed if isinstance(listed, BatchVehicles) else None
    # a batch's designs come from one vehicle file: its [actuator] table is the first design's
    actuators = _actuators(listed if listed is not None and batch is None else [first], actuator)
    if batch is not None and len(actuators) == 1 and n > 1:
        actuators = actuators * n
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
    if not steps <= _MAX_STEPS:                 # (a denormal dt: inf steps)
        raise ParameterError(f"dt {dt:g} s is too small for a duration of {duration:g} s: {steps:.3g} steps, at most "
                             f"2**53 can be counted; use dt >= {duration / _MAX_STEPS:.3g} s")
    total = int(round(steps))
    if abs(total * dt - duration) > 1e-9 * duration:
        if duration_given:
            raise ParameterError(f"duration {duration} s is not a whole number of steps of {dt} s")
        total = int(math.ceil(steps))
    m = (batch.n_thrusters if batch is not None else
         max(v.n_thrusters for v in listed) if listed is not None else first.n_thrusters)
    for given in (thrust_input, excitation):
        if given is not None:
            if batch is None and listed is not None and len({v.n_thrusters for v in listed}) > 1:
                raise ParameterError("a thrust table needs designs with the same number of thrusters")
            given.check(m, dt, duration)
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
    width = (1 if listed is None or n == 1 else n if batch is not None
             else (1 if len({id(v) for v in listed}) == 1 else n))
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
    if waypoints is not None and scen.controller != "lqr":
        raise ParameterError(f"scenario {scen.name!r} is open loop: waypoints do not apply")
    if faults is None and scen.faults:
        faults = list(scen.faults)          # the scenario's own failure
        if detection_delay is None:
            detection_delay = scen.detection_delay
    faults, fault_changes, fault_events = _resolve_faults(faults, method, n, m, total, dt, seed)
    detections = _detections(faults, detection_delay, total, dt)
    values = locals()
    return SimulationOptions(**{name: values[name] for name in _FIELDS})
