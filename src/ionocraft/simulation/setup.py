"""A run's per-vehicle arrays: the plant, the controllers' gains, the schedules, wind, gusts and actuators.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..control.lqr import INTEGRATED_STATES, batch_hover_lqr, hover_lqr, integral_hover_lqr
from ..errors import HoverInfeasibleError, IonocraftError, ParameterError
from ..model.dynamics import PARAMETER_ROWS, euler_state, parameter_matrix
from ..model.environment import Gust, wind_gust, wind_velocity
from ..model.linearization import batch_jacobians, jacobians
from ..model.states import (
    N_STATES,
)
from ..model.thruster import electrics_arrays
from ..model.trim import batch_hover_trim, hover_trim
from ..model.vehicle import BatchVehicles
from .options import Uncertainty


def _per_vehicle(value, n, shape, name):
    """Broadcast an option to (n, *shape)."""
    arr = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(arr, (n,) + shape).copy()
    except ValueError:
        raise ParameterError(f"{name} must broadcast to {(n,) + shape}, got shape {arr.shape}") from None


def designs_of(vehicles):
    """One :class:`~ionocraft.model.vehicle.Vehicle` per design: a list as it is, a BatchVehicles' designs made.

    For the paths that need a design as an object (a feedback controller's own design, an open-loop plan,
    the EHD supply's data); the LQR runs of a batch never call it.
    """
    if isinstance(vehicles, BatchVehicles):
        return [vehicles.vehicle(j) for j in range(vehicles.n_designs)]
    return vehicles


def batch_hover_controllers(batch, model):
    """The default hover LQRs of a BatchVehicles: one batched trim, linearization and Riccati solve.

    Raises the first infeasible or uncontrollable design's error (named by its index).
    """
    trim = batch_hover_trim(batch)
    bad = np.flatnonzero(~np.asarray(trim.feasible, dtype=bool))
    if bad.size:
        j = int(bad[0])
        raise HoverInfeasibleError(f"{batch.name} (design {j}): {trim.errors[j] or 'cannot hover'}")
    a, b = batch_jacobians(batch, trim.thrust, model)
    return batch_hover_lqr(batch, trim.thrust, a, b, model=model)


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


def _same_vehicles(vehicles):
    """(vehicle, indices) per distinct vehicle object of a list, in order of first appearance."""
    groups = {}
    for i, v in enumerate(vehicles):
        groups.setdefault(id(v), (v, []))[1].append(i)
    return list(groups.values())


def _setup(vehicles, scenario, model, controllers, Q, R, controllable_subsystem, initial_state, reference,
           thrust_gain, mass_scale, inertia_scale, damping, sensor_noise_std, uncertainty, seed, actuation,
           integral=False, design_lqr=True):
    """Per-vehicle arrays for the kernel (`design_lqr` False: a feedback scenario without the LQR, K = 0)."""
    batch = vehicles if isinstance(vehicles, BatchVehicles) else None
    n = batch.n_designs if batch is not None else len(vehicles)
    m = batch.n_thrusters if batch is not None else max(v.n_thrusters for v in vehicles)
    rng = np.random.default_rng(seed)
    unc = uncertainty or Uncertainty()
    if batch is not None:              # the designs' arrays as they are: no per-design objects
        mass, inertia = np.array(batch.mass, dtype=float), np.array(batch.inertia, dtype=float)
    else:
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
    plant_damping = (np.array(batch.damping, dtype=float) if batch is not None
                     else np.array([v.damping for v in vehicles], dtype=float))
    if damping is not None:
        plant_damping = _per_vehicle(damping, n, (6,), "damping")
        if np.any(plant_damping < 0) or not np.all(np.isfinite(plant_damping)):
            raise ParameterError("damping coefficients must be finite and >= 0")
    params = parameter_matrix(mass, inertia, plant_damping,
                              batch.gravity if batch is not None else [v.gravity for v in vehicles])
    alloc = np.zeros((n, 6, m))
    lo = np.zeros((n, m))
    hi = np.zeros((n, m))
    if batch is not None:
        alloc[:] = batch.allocation_matrix()
        lo[:], hi[:] = batch.min_thrust, batch.max_thrust
    else:
        for v, idx in _same_vehicles(vehicles):       # (a Monte Carlo: one vehicle, N times)
            alloc[idx, :, : v.n_thrusters] = v.allocation_matrix()
            lo[idx, : v.n_thrusters], hi[idx, : v.n_thrusters] = v.thrust_limits.T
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
    elif scenario.controller == "lqr" and batch is not None and controllers is None and Q is None and R is None \
            and not integral and not controllable_subsystem:
        ctrls = batch_hover_controllers(batch, model)      # one batched trim, linearization and Riccati solve
        for i, ctrl in enumerate(ctrls):
            K[i], u_ff[i] = ctrl.K, ctrl.hover_thrust
            fastest = max(fastest, float(np.max(np.abs(ctrl.closed_loop_eigenvalues))))
    elif scenario.controller == "lqr":
        if batch is not None:
            vehicles = designs_of(batch)   # designs one by one (integral action, weights, or given controllers)
        cache = {}
        if controllers is None and Q is None and R is None and not integral:
            cache = _batched_lqrs(vehicles, model)
        pairs = {}                     # (vehicle, controller) -> its vehicles' indices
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
            pairs.setdefault((id(v), id(ctrl)), (v, ctrl, []))[2].append(i)
        for v, ctrl, idx in pairs.values():
            K[idx, : v.n_thrusters] = ctrl.K
            if integral:
                k_integral[idx, : v.n_thrusters] = ctrl.K_integral
            u_ff[idx, : v.n_thrusters] = ctrl.hover_thrust
            poles = getattr(ctrl, "closed_loop_eigenvalues", None)
            if poles is not None and np.size(poles):
                fastest = max(fastest, float(np.max(np.abs(poles))))
    else:
        if batch is not None:
            vehicles = designs_of(batch)   # an open-loop plan is made per design
        schedule = _Schedule(scenario, vehicles, m)
        if schedule.state_input is None:
            schedule.table([0.0])      # plan (and refuse a vehicle that cannot fly it) before the run
        else:
            schedule.state_table(0.0, np.ascontiguousarray(x0.T))   # a function that fails, fails before the run
    act = _electrics(designs_of(vehicles) if (batch is not None and actuation != "thrust") else vehicles,
                     actuation, m) if actuation != "thrust" else np.zeros((n, 4, m))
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
    out = np.zeros((n, 3))
    for v, idx in _same_vehicles(vehicles):
        out[idx] = wind_velocity(v)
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
    out = np.zeros((n, 5))
    for v, idx in _same_vehicles(vehicles):
        g = wind_gust(v)
        out[idx] = np.zeros(5) if g is None else g.row()
    return out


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
