"""Open-loop cycling runs of the nonholonomic yaw turn and their prediction from the Lie bracket.

:func:`simulate_cycling` flies a cycling thrust schedule (:mod:`ionocraft.control.schedule`)
open loop with :func:`scipy.integrate.solve_ivp` (DOP853) on the ``rigid_body``
model; :func:`bracket_prediction` predicts its net motion per cycle to second
order in the amplitude (the Levy area of the doubly integrated torques times
the bracket of the drift and the torque fields; see :mod:`ionocraft.simulation.maneuvers`).

>>> from ionocraft.control.schedule import cycling_schedule
>>> from ionocraft.model.vehicle import load_vehicle
>>> sch = cycling_schedule(load_vehicle("paper-ehdav", {"alpha": 0}), amplitude=0.05, frequency=5.0)
>>> run = simulate_cycling(sch)
>>> round(float(run.yaw_per_cycle[0] / (2 * np.pi * 0.05 ** 2)), 2)       # ~ area of the loop
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.control_affine import control_affine_form
from ..analysis.lie import lie_bracket, taylor_fields
from ..errors import ParameterError
from ..io.reprs import compact_repr
from ..model.dynamics import check_model, model_function
from ..model.states import N_STATES, STATE_NAMES

__all__ = ["ManeuverRun", "simulate_cycling", "bracket_prediction", "BracketPrediction"]

_ROLL, _PITCH, _YAW = STATE_NAMES.index("roll"), STATE_NAMES.index("pitch"), STATE_NAMES.index("yaw")


@dataclass(frozen=True, eq=False)
class ManeuverRun:
    """A simulated yaw maneuver.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Sample times (s).
    states : numpy.ndarray, shape (K, 12)
    thrust : numpy.ndarray, shape (K, N)
        Applied (clipped) thrusts (N).
    target_yaw : float
        Yaw change aimed at (rad).
    label : str
    yaw_per_cycle : numpy.ndarray
        Yaw change of each cycle (rad) (cycling maneuvers; empty otherwise).
    saturated : bool
        Whether any thrust was clipped.
    model : str
    """

    __repr__ = compact_repr

    t: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    target_yaw: float
    label: str
    yaw_per_cycle: np.ndarray
    saturated: bool
    model: str
    vehicle: object = field(repr=False, default=None)

    @property
    def yaw(self):
        """Yaw (rad) at the samples."""
        return self.states[:, _YAW]

    def time_to_reach(self, fraction=0.98):
        """First time (s) yaw reaches `fraction` of the target (NaN if never).

        Parameters
        ----------
        fraction : float, optional
            Fraction of the target (default 0.98).

        Returns
        -------
        float
        """
        goal = fraction * self.target_yaw
        hit = np.flatnonzero(self.yaw >= goal)
        if not hit.size:
            return math.nan
        i = hit[0]
        if i == 0:
            return float(self.t[0])
        y0, y1 = self.yaw[i - 1], self.yaw[i]
        return float(self.t[i - 1] + (goal - y0) / (y1 - y0) * (self.t[i] - self.t[i - 1]))

    def settling_time(self, band=0.02):
        """Time (s) after which yaw stays within ``band * target`` of the target (NaN if it never settles).

        Parameters
        ----------
        band : float, optional
            Relative band (default 0.02).

        Returns
        -------
        float
        """
        outside = np.abs(self.yaw - self.target_yaw) > band * abs(self.target_yaw)
        if outside[-1]:
            return math.nan
        idx = np.flatnonzero(outside)
        return float(self.t[0] if not idx.size else self.t[min(idx[-1] + 1, len(self.t) - 1)])

    def thrust_impulse(self, until=None):
        """Sum of thrust times time, ``int sum_i F_i dt`` (N s), up to `until` (default the end).

        Parameters
        ----------
        until : float, optional
            End time (s).

        Returns
        -------
        float
        """
        t, u = self._window(until)
        return float(np.trapezoid(u.sum(axis=1), t))

    def electrical_energy(self, until=None):
        """Electrical energy ``int sum_i V_i I_i dt`` (J) where every thruster has electrics, else None.

        Parameters
        ----------
        until : float, optional
            End time (s).

        Returns
        -------
        float or None
        """
        electrics = [getattr(th, "electrical", None) for th in self.vehicle.thrusters]
        if not electrics or any(e is None for e in electrics):
            return None
        t, u = self._window(until)
        power = np.zeros(len(t))
        for i, e in enumerate(electrics):
            volts = np.asarray(e.voltage_for_thrust(u[:, i]), dtype=float)
            amps = np.asarray(e.current_for_thrust(u[:, i]), dtype=float)
            power += volts * amps
        return float(np.trapezoid(power, t))

    def _window(self, until):
        if until is None or not np.isfinite(until):
            return self.t, self.thrust
        keep = self.t <= until
        return self.t[keep], self.thrust[keep]

    def metrics(self):
        """Time to turn, peaks, energy and drift, as a dict (SI units)."""
        settle = self.settling_time()
        end = settle if np.isfinite(settle) else None
        lo, hi = self.vehicle.thrust_limits.T
        return {
            "label": self.label,
            "target_yaw_deg": math.degrees(self.target_yaw),
            "final_yaw_deg": math.degrees(float(self.yaw[-1])),
            "time_to_98pct_s": self.time_to_reach(0.98),
            "settling_time_2pct_s": settle,
            "peak_roll_deg": math.degrees(float(np.max(np.abs(self.states[:, _ROLL])))),
            "peak_pitch_deg": math.degrees(float(np.max(np.abs(self.states[:, _PITCH])))),
            "thrust_impulse_Ns": self.thrust_impulse(end),
            "electrical_energy_J": self.electrical_energy(end),
            "saturated": bool(self.saturated),
            "peak_thrust_fraction_of_max": float(np.max(self.thrust / hi)) if np.all(np.isfinite(hi)) else None,
            "horizontal_drift_m": float(np.hypot(self.states[-1, 0], self.states[-1, 2])),
            "altitude_change_m": float(self.states[-1, 4]),
            "duration_s": float(self.t[-1]),
        }


def _integrate(vehicle, thrust_of, t_end, model, state0, samples, rtol, atol, breaks=()):
    from scipy.integrate import solve_ivp

    # one state at a time: the model's scalar (math) instance on floats, not the NumPy one on arrays
    # of shape (12,), whose per-call overhead was most of a sweep's time (the same equations)
    fn = model_function(check_model(model), "math")
    alloc = vehicle.allocation_matrix()
    params = (float(vehicle.mass), *map(float, vehicle.inertia), *map(float, vehicle.damping), float(vehicle.gravity))

    def rhs(t, x):
        wrench = alloc @ thrust_of(t, x)
        return np.array(fn(*x.tolist(), *wrench.tolist(), *params))

    x = np.zeros(N_STATES) if state0 is None else np.asarray(state0, dtype=float).copy()
    edges = sorted({0.0, float(t_end), *[b for b in breaks if 0 < b < t_end]})
    ts, xs = [np.array([0.0])], [x[None, :]]
    for t0, t1 in zip(edges[:-1], edges[1:]):
        n = max(int(round(samples * (t1 - t0) / t_end)), 8)
        grid = np.linspace(t0, t1, n + 1)
        sol = solve_ivp(rhs, (t0, t1), x, t_eval=grid, rtol=rtol, atol=atol, method="DOP853")
        if not sol.success:
            raise ParameterError(f"integration failed: {sol.message}")
        ts.append(sol.t[1:])
        xs.append(sol.y.T[1:])
        x = sol.y[:, -1]
    return np.concatenate(ts), np.vstack(xs)


def simulate_cycling(schedule, model="rigid_body", state0=None, samples_per_cycle=400, extra_time=0.0,
                     rtol=1e-10, atol=1e-13):
    """Simulate a cycling schedule open loop (``solve_ivp``, DOP853).

    Parameters
    ----------
    schedule : CyclingSchedule
    model : {'paper', 'rigid_body'}, optional
        Default ``rigid_body`` (in ``paper`` the loop cannot turn the vehicle).
    state0 : array_like, shape (12,), optional
        Initial state; default hover at the origin.
    samples_per_cycle : int, optional
        Output samples per cycle (default 400).
    extra_time : float, optional
        Hover time simulated after the last cycle (s), default 0.
    rtol, atol : float, optional
        Integrator tolerances.

    Returns
    -------
    ManeuverRun
    """
    vehicle = schedule.vehicle
    t_end = schedule.duration + float(extra_time)
    breaks = [k * schedule.period for k in range(1, schedule.n_cycles + 1)]
    t, x = _integrate(vehicle, lambda t_, x_: schedule(t_), t_end, model, state0,
                      samples_per_cycle * t_end / schedule.period, rtol, atol, breaks)
    u = schedule(t)
    ends = [np.argmin(np.abs(t - b)) for b in [0.0] + breaks]
    per_cycle = np.diff(x[ends, _YAW])
    return ManeuverRun(t=t, states=x, thrust=u, target_yaw=float(x[ends[-1], _YAW] - x[0, _YAW]),
                       label=f"roll/pitch cycling a={schedule.amplitude:.3g} rad, {schedule.frequency:.3g} Hz, "
                             f"{schedule.n_cycles} cycles",
                       yaw_per_cycle=per_cycle, saturated=schedule.saturated, model=model, vehicle=vehicle)


@dataclass(frozen=True, eq=False)
class BracketPrediction:
    """Second-order (bracket) prediction of one cycle's net motion.

    Attributes
    ----------
    displacement : numpy.ndarray, shape (12,)
        Predicted change of the state over one cycle: ``levy_area * bracket``.
    yaw : float
        Its yaw component (rad).
    levy_area : float
        ``1/2 oint (xi_roll dxi_pitch - xi_pitch dxi_roll)`` of the doubly
        integrated torques ((N m s^2)^2).
    bracket : numpy.ndarray, shape (12,)
        ``[[f, g_roll], [f, g_pitch]]`` at hover (per (N m s^2)^2).
    """

    __repr__ = compact_repr

    displacement: np.ndarray
    yaw: float
    levy_area: float
    bracket: np.ndarray


def bracket_prediction(schedule, model="rigid_body", samples=8001):
    """Predict one cycle's yaw change from the Lie bracket ``[[f, g_roll], [f, g_pitch]]``.

    Parameters
    ----------
    schedule : CyclingSchedule
        Its applied (clipped) thrusts give the body torques of one cycle.
    model : {'paper', 'rigid_body'}, optional
    samples : int, optional
        Quadrature points per cycle (default 8001).

    Returns
    -------
    BracketPrediction
    """
    from scipy.integrate import cumulative_trapezoid

    vehicle = schedule.vehicle
    form = control_affine_form(vehicle, model)
    fields = taylor_fields(form, order=3, wrench=True)
    f = fields["f"]
    ad_roll = lie_bracket(f, fields["torque_roll_x"])
    ad_pitch = lie_bracket(f, fields["torque_pitch_y"])
    bracket = lie_bracket(ad_roll, ad_pitch).value
    t = np.linspace(0.0, schedule.period, int(samples))
    torque = schedule(t) @ vehicle.allocation_matrix().T
    hover_torque = schedule(-1.0) @ vehicle.allocation_matrix().T
    tau = torque[:, 3:5] - hover_torque[3:5]
    rate = cumulative_trapezoid(tau, t, axis=0, initial=0.0)       # int tau
    xi = cumulative_trapezoid(rate, t, axis=0, initial=0.0)        # int int tau
    integrand = xi[:, 0] * rate[:, 1] - xi[:, 1] * rate[:, 0]
    area = 0.5 * float(np.trapezoid(integrand, t))
    disp = area * bracket
    return BracketPrediction(displacement=disp, yaw=float(disp[_YAW]), levy_area=area, bracket=bracket)
