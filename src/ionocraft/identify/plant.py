"""What can be estimated, and the batched replay of a log through the one simulation engine.

Estimable names (:func:`estimands`):

- any parameter of the vehicle file (``alpha``, ``mass``, ``arm``, ...);
- ``inertia_roll``, ``inertia_pitch``, ``inertia_yaw`` (kg m^2): the plant's
  principal inertia itself (instead of what the file derives);
- ``gain`` (every thruster's thrust gain, applied = gain x limited command) or
  ``gain_1`` ... ``gain_M`` per thruster; ``offset_1`` ... ``offset_M`` (N),
  added to each thruster's command;
- ``damping_x`` ... ``damping_yaw`` (:data:`ionocraft.model.states.DAMPING_NAMES`);
- ``yaw_coupling`` (N m per N): a reaction torque of alternating sign
  (``+, -, +, -``, a rotor's drag torque C) added to the thrusters';
- ``initial_<state>`` (``initial_pitch``, ``initial_yaw_dot``, ...): the
  initial state.

:func:`replay` flies K parameter vectors (rows) over the log's thrust in ONE
call of :func:`ionocraft.simulation.core.simulate`: a list of K vehicles,
with per-vehicle inertia scale, thrust gain, damping and initial state, and an
open-loop scenario whose schedule adds each vehicle's offsets and starts at
its own time (a multiple-shooting segment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ParameterError
from ..model.states import DAMPING_NAMES, DAMPING_UNITS, STATE_NAMES, STATE_UNITS
from ..model.vehicle import batch_vehicles
from ..simulation.core import simulate
from ..simulation.scenarios import Scenario

__all__ = ["Estimand", "estimands", "plants", "replay", "ESTIMABLE_EXTRA"]

_AXES = ("roll", "pitch", "yaw")
#: Names beyond the vehicle file's parameters (with {k} a thruster number, {state} a state name).
ESTIMABLE_EXTRA = ("inertia_roll", "inertia_pitch", "inertia_yaw", "gain", "gain_{k}", "offset_{k}",
                   *(f"damping_{n}" for n in DAMPING_NAMES), "yaw_coupling", "initial_{state}")


@dataclass(frozen=True)
class Estimand:
    """One estimated quantity: its name, kind, index, unit, start value and scale.

    Attributes
    ----------
    name : str
    kind : {'parameter', 'inertia', 'gain', 'offset', 'damping', 'coupling', 'initial'}
    index : int
        Axis, thruster (-1: all), damping term or state index.
    unit : str
    start : float
        The vehicle's (or the log's) value.
    scale : float
        A typical magnitude (the sensitivities are taken per scale).
    lower, upper : float
        Bounds (0 for masses, inertias, gains, damping; a parameter's range; else infinite).
    """

    name: str
    kind: str
    index: int
    unit: str
    start: float
    scale: float
    lower: float = -math.inf
    upper: float = math.inf


def estimands(vehicle, names, x0=None):
    """Resolve estimable names for `vehicle` (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
    names : sequence of str
    x0 : array_like, shape (12,), optional
        Start of the initial states (default zeros).

    Returns
    -------
    list of Estimand

    Raises
    ------
    ParameterError
        A name the vehicle does not have (one line listing what can be estimated), or a repeated name.
    """
    m = vehicle.n_thrusters
    x0 = np.zeros(len(STATE_NAMES)) if x0 is None else np.asarray(x0, dtype=float)
    hover = vehicle.weight / max(m, 1)
    out = []
    for name in names:
        name = str(name).strip()
        if any(e.name == name for e in out):
            raise ParameterError(f"--estimate names {name!r} twice")
        if name in vehicle.parameters:
            p = vehicle.parameters[name]
            typical = 0.1 if p.unit == "rad" else abs(p.value) or 1.0
            out.append(Estimand(name, "parameter", -1, p.unit or "-", float(p.value), max(abs(p.value), typical),
                                -math.inf if p.lower is None else float(p.lower),
                                math.inf if p.upper is None else float(p.upper)))
        elif name.startswith("inertia_") and name[8:] in _AXES:
            j = _AXES.index(name[8:])
            out.append(Estimand(name, "inertia", j, "kg m^2", float(vehicle.inertia[j]),
                                float(vehicle.inertia[j]), 0.0))
        elif name == "gain":
            out.append(Estimand(name, "gain", -1, "-", 1.0, 1.0, 0.0))
        elif name.startswith(("gain_", "offset_")) and name.split("_", 1)[1].isdigit():
            k = int(name.split("_", 1)[1])
            if not 1 <= k <= m:
                raise ParameterError(f"{name}: the vehicle has thrusters 1 to {m}")
            if name.startswith("gain_"):
                out.append(Estimand(name, "gain", k - 1, "-", 1.0, 1.0, 0.0))
            else:
                out.append(Estimand(name, "offset", k - 1, "N", 0.0, 0.1 * hover))
        elif name.startswith("damping_") and name[8:] in DAMPING_NAMES:
            j = DAMPING_NAMES.index(name[8:])
            typical = vehicle.mass * 1.0 if j < 3 else float(vehicle.inertia[j - 3]) * 1.0
            out.append(Estimand(name, "damping", j, DAMPING_UNITS[j], float(vehicle.damping[j]),
                                max(abs(float(vehicle.damping[j])), typical), 0.0))
        elif name == "yaw_coupling":
            arm = float(np.max(np.linalg.norm([t.position for t in vehicle.thrusters], axis=1)))
            out.append(Estimand(name, "coupling", -1, "N m/N", 0.0, 0.01 * arm or 1e-4))
        elif name.startswith("initial_") and name[8:] in STATE_NAMES:
            j = STATE_NAMES.index(name[8:])
            typical = {"m": 1e-3, "m/s": 1e-2, "rad": 1e-2, "rad/s": 0.1}[STATE_UNITS[j]]
            out.append(Estimand(name, "initial", j, STATE_UNITS[j], float(x0[j]), typical))
        else:
            allowed = ", ".join(list(vehicle.parameters) + list(ESTIMABLE_EXTRA))
            raise ParameterError(f"vehicle {vehicle.name!r} has no parameter {name!r} to estimate; estimable: "
                                 f"{allowed}")
    if not out:
        raise ParameterError("name at least one quantity to estimate (--estimate NAME,...)")
    return out


def plants(vehicle, est, theta, x0, share=False):
    """The simulated plants of K parameter vectors.

    Parameters
    ----------
    vehicle : Vehicle
    est : list of Estimand
    theta : array_like, shape (K, P)
        One row of estimated values per plant.
    x0 : array_like, shape (12,) or (K, 12)
        Initial states (the estimated ``initial_...`` replace their entries).
    share : bool, optional
        Plants of one design share one Vehicle object (a Monte Carlo run: one schedule for all); default
        each plant its own object (a schedule per plant: offsets, shooting segments).

    Returns
    -------
    dict
        ``vehicles`` (list of K Vehicle), ``inertia`` (K, 3), ``inertia_scale`` (K, 3), ``gain`` (K, M),
        ``offset`` (K, M), ``damping`` (K, 6), ``x0`` (K, 12), ``mass`` (K,), ``alloc`` (K, 6, M),
        ``gravity`` (K,), ``limits`` (K, M, 2).
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    k = theta.shape[0]
    m = vehicle.n_thrusters
    values = {e.name: theta[:, i] for i, e in enumerate(est) if e.kind == "parameter"}
    batch = batch_vehicles(vehicle, values) if values else batch_vehicles(vehicle, {
        next(iter(vehicle.parameters)): np.full(k, next(iter(vehicle.parameters.values())).value)})
    if not np.all(batch.valid):
        j = int(np.flatnonzero(~batch.valid)[0])
        raise ParameterError(f"the estimate left the vehicle's valid designs: {batch.errors[j]}")
    for i, e in enumerate(est):
        if e.kind == "coupling":
            sign = np.array([1.0 if j % 2 == 0 else -1.0 for j in range(m)])
            batch = replace(batch, reaction_torque=batch.reaction_torque + theta[:, i:i + 1] * sign)
    inertia = np.array(batch.inertia, dtype=float)
    gain = np.ones((k, m))
    offset = np.zeros((k, m))
    damping = np.array(batch.damping, dtype=float)
    x = np.tile(np.asarray(x0, dtype=float), (k, 1)) if np.ndim(x0) == 1 else np.array(x0, dtype=float)
    for i, e in enumerate(est):
        col = theta[:, i]
        if e.kind == "inertia":
            inertia[:, e.index] = col
        elif e.kind == "gain":
            if e.index < 0:
                gain *= col[:, None]
            else:
                gain[:, e.index] *= col
        elif e.kind == "offset":
            offset[:, e.index] = col
        elif e.kind == "damping":
            damping[:, e.index] = col
        elif e.kind == "initial":
            x[:, e.index] = col
    if np.any(inertia <= 0) or np.any(gain < 0) or np.any(damping < 0):
        raise ParameterError("the estimate made an inertia <= 0, a gain or a damping < 0")
    # one Vehicle per distinct design (a shallow copy, its own object, for each repeat: the replay's schedule
    # tells the vehicles apart by identity)
    design_cols = [i for i, e in enumerate(est) if e.kind in ("parameter", "coupling")]
    made, vehicles = {}, []
    for j in range(k):
        key = theta[j, design_cols].tobytes()
        if key in made:
            vehicles.append(made[key] if share else replace(made[key]))
        else:
            made[key] = batch.vehicle(j)
            vehicles.append(made[key])
    return dict(vehicles=vehicles, inertia=inertia,
                inertia_scale=inertia / np.asarray(batch.inertia, dtype=float), gain=gain, offset=offset,
                damping=damping, x0=x, mass=np.array(batch.mass, dtype=float),
                alloc=batch.allocation_matrix(), gravity=np.array(batch.gravity, dtype=float),
                limits=batch.thrust_limits)


def replay(vehicle, est, theta, x0, log, model="paper", start=None, steps=None, sub=1):
    """Fly K parameter vectors over the log's thrust commands in one simulate call.

    Parameters
    ----------
    vehicle : Vehicle
    est : list of Estimand
    theta : array_like, shape (K, P)
    x0 : array_like, shape (12,) or (K, 12)
        Initial states (of each vehicle's segment).
    log : FlightLog
    model : str, optional
        ``'paper'`` or ``'rigid_body'``.
    start : array_like of int, shape (K,), optional
        The log row each vehicle starts at (a multiple-shooting segment; default 0).
    steps : int, optional
        Log rows to fly (default: the whole log from row 0).
    sub : int, optional
        RK4 steps per log period (the simulation step is the log's period / sub).

    Returns
    -------
    states : numpy.ndarray, shape (K, steps + 1, 12)
        The states at the log rows ``start .. start + steps``.
    ok : numpy.ndarray of bool, shape (K,)
        False for a run that diverged.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    k = theta.shape[0]
    start = np.zeros(k, dtype=int) if start is None else np.asarray(start, dtype=int)
    # one schedule for all (the Monte Carlo path of simulate) unless the vehicles need their own
    own = bool(np.any(start != 0)) or any(e.kind == "offset" for e in est)
    p = plants(vehicle, est, theta, x0, share=not own)
    dt_log = log.dt
    steps = log.n_samples - 1 if steps is None else int(steps)
    t0 = log.time[start]
    index = {id(v): i for i, v in reversed(list(enumerate(p["vehicles"])))}     # shared: the first's
    times_log, thrust, offset = log.time, log.thrust, p["offset"]

    def schedule(v, times):
        i = index[id(v)]
        rows = np.clip(np.searchsorted(times_log, np.asarray(times) + t0[i] + 1e-9 * dt_log, side="right") - 1,
                       0, times_log.size - 1)
        return thrust[rows] + offset[i]

    scen = Scenario(name="identify-replay", description=f"replay of log {log.source}", duration=steps * dt_log,
                    controller="open-loop", schedule=schedule, dt=dt_log / sub)
    res = simulate(p["vehicles"], scenario=scen, duration=steps * dt_log / sub * sub, dt=dt_log / sub,
                   model=model, hold="step", initial_state=p["x0"], inertia_scale=p["inertia_scale"],
                   thrust_gain=p["gain"], damping=p["damping"], record_every=sub, attitude_limit=math.inf,
                   progress=False, allow_long=True)
    ok = np.array([s == "completed" for s in res.stop_reason], dtype=bool)
    states = res.states
    if not uniform(log):
        # a log of uneven rows: the simulated states at its own times (linear between the records)
        out = np.empty((k, steps + 1, states.shape[2]))
        for i in range(k):
            rel = log.time[start[i]:start[i] + steps + 1] - t0[i]
            for j in range(states.shape[2]):
                out[i, :rel.size, j] = np.interp(rel, res.time, states[i, :, j])
        states = out
    return states, ok


def uniform(log):
    """Whether the log's rows are evenly spaced (to 1e-6 of a period)."""
    step = np.diff(log.time)
    return bool(np.all(np.abs(step - log.dt) <= 1e-6 * log.dt))
