"""Simulation in the ``quaternion`` model: any attitude, flips, the geometric controller.

The ``quaternion`` model (:func:`ionocraft.model.dynamics.quaternion_state_derivative`:
the rigid body with a unit quaternion and body rates, no singular attitude)
is integrated here by a fixed-step RK4 over N vehicles at once (NumPy, one
vectorized core: N = 1 is the single case), the quaternion renormalized
after each step.  The thrusts come from the package's one control law
(:mod:`ionocraft.control.law`, the kernel's, evaluated at the paper state of
each vehicle: position, Euler angles and their rates from the quaternion),
held over each step as in the kernel:

* ``lqr``, ``lqr-allocation``: the hover LQR, as in the Euler models (valid
  near hover; far from it the Euler error it sees is still defined, except at
  pitch = +-90 deg);
* ``geometric``: the SO(3) controller of :mod:`ionocraft.control.geometric`
  (Lee et al. 2010), whose thrust command is the law's open-loop row with a
  zero gain, so the constrained allocator, the actuation and the thrust
  mismatch are the law's own;
* an open-loop thrust schedule (``simulate(thrust=...)``, open-loop scenarios).

A run stops only where a state is no longer finite: the quaternion model
has no singular attitude.  :func:`flip_maneuver` makes the attitude
trajectory of a flip (a full turn about the body pitch axis) for the
geometric controller's attitude mode.

The law is compiled (the kernel's ``closed_loop_thrust``) when that is in
numba's cache or the run is long, otherwise interpreted by CPython from the
same source (the same bits; :func:`ionocraft.simulation.kernel.law_function`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.geometric import geometric_thrust
from ..errors import ParameterError
from ..io.progress import progress_bar
from ..model.dynamics import euler_state, model_function, quaternion_rhs, quaternion_state
from ..model.environment import air_velocity

__all__ = ["FlipManeuver", "flip_maneuver", "run_quaternion", "tilt_angle"]

#: Fraction of the pitch-torque margin at hover a flip's peak angular acceleration uses.
FLIP_TORQUE_FRACTION = 0.5
#: Peak of s'' for the minimum-jerk profile s = 10 r^3 - 15 r^4 + 6 r^5 on r in [0, 1].
_MIN_JERK_PEAK = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class FlipManeuver:
    """A full turn about the body pitch axis on a minimum-jerk profile, for the geometric attitude mode.

    Attributes
    ----------
    start : float
        Time (s) the flip begins (hover before it).
    duration : float
        Time (s) the turn takes.
    angle : float
        Total pitch rotation (rad), 2 pi for a flip.
    """

    start: float
    duration: float
    angle: float = 2 * math.pi

    def active(self, t):
        """Whether time t (s) is inside the turn."""
        return self.start <= t < self.start + self.duration

    def pitch(self, t):
        """Desired pitch rotation (rad), its rate (rad/s) and acceleration (rad/s^2) at time t."""
        r = min(max((t - self.start) / self.duration, 0.0), 1.0)
        s = r ** 3 * (10 - 15 * r + 6 * r * r)
        ds = 30 * r * r * (1 - r) ** 2 / self.duration
        dds = 60 * r * (1 - r) * (1 - 2 * r) / self.duration ** 2
        return self.angle * s, self.angle * ds, self.angle * dds

    def attitude(self, t, mass, gravity):
        """Attitude-mode references for N vehicles: ``(R_d, Omega_d, Omega_d', f)`` (see geometric_wrench)."""
        theta, rate, acc = self.pitch(t)
        c, s = math.cos(theta), math.sin(theta)
        n = mass.shape[0]
        R = np.broadcast_to(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), (n, 3, 3))
        w = np.broadcast_to(np.array([0.0, rate, 0.0]), (n, 3))
        dw = np.broadcast_to(np.array([0.0, acc, 0.0]), (n, 3))
        return R, w, dw, mass * gravity


def flip_maneuver(controller, start=0.05):
    """The flip a geometric controller can fly: its turn time from the pitch-torque margin.

    The minimum-jerk turn of 2 pi in T seconds peaks at ``2 pi 5.77 / T^2``
    rad/s^2; T is chosen so that this asks for :data:`FLIP_TORQUE_FRACTION`
    of the pitch torque the thrusters add from hover (``J w_R^2`` with the
    controller's default w_R), the largest T over the vehicles.

    Parameters
    ----------
    controller : GeometricController
    start : float, optional
        Hover time (s) before the flip.

    Returns
    -------
    FlipManeuver
    """
    w_pitch = float(np.min(controller.attitude_frequency[:, 1]))
    if not w_pitch > 0:
        raise ParameterError("a flip needs pitch authority")
    duration = math.sqrt(2 * math.pi * _MIN_JERK_PEAK / (FLIP_TORQUE_FRACTION * w_pitch ** 2))
    return FlipManeuver(start=float(start), duration=duration)


def tilt_angle(quaternion):
    """Angle (rad) between the body z axis and the world's up axis, in [0, pi] (..., 4) -> (...).

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)

    Returns
    -------
    numpy.ndarray

    >>> from ionocraft.model.airframe import quaternion_from_euler
    >>> round(float(tilt_angle(quaternion_from_euler(2.0, 0.0, 1.0))), 12)
    2.0
    """
    q = np.asarray(quaternion, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))


def run_quaternion(ctrl, params, alloc, wind, gust, x0, total, dt, record_every, law, *, geometric=None,
                   reference=None,
                   maneuver=None, schedule=None, out_x, out_ucmd, out_uapp, out_attitude, progress=False):
    """RK4 of the ``quaternion`` model for N vehicles under the control law (see the module).

    Parameters
    ----------
    ctrl : ionocraft.control.law.Controller
        The law's arrays (vehicle index last), as for the kernel.
    params : numpy.ndarray, shape (11, N)
        Plant parameters, :data:`ionocraft.model.dynamics.PARAMETER_ARGS` order.
    alloc : numpy.ndarray, shape (N, 6, M)
        Plant allocation matrices (thrust to body wrench).
    wind : numpy.ndarray, shape (N, 3)
        Steady air velocity (m/s, world).
    gust : numpy.ndarray, shape (N, 5)
        1-cosine gust per vehicle: peak velocity x, y, z (m/s), start, duration (s; 0: none).
    x0 : numpy.ndarray, shape (N, 12)
        Initial paper states.
    total : int
        Steps.
    dt : float
        Step (s).
    record_every : int
    law : callable
        ``law(states (12, n), step, row, ctrl, table, vehicles, u_cmd, u_app, limited)`` (the kernel's
        ``closed_loop_thrust``, compiled or interpreted).
    geometric : GeometricController, optional
        Fly the geometric controller (the law then only allocates and actuates its command).
    reference : numpy.ndarray, shape (N, 12), optional
        The geometric controller's reference (paper order).
    maneuver : FlipManeuver, optional
        Attitude mode while it is active (geometric controller).
    schedule : object, optional
        An open-loop schedule (``table(times) -> (T, M, V)``).
    out_x : numpy.ndarray, shape (N, R, 12)
    out_ucmd, out_uapp : numpy.ndarray, shape (N, R, M)
    out_attitude : numpy.ndarray, shape (N, R, 7)
        Recorded quaternion (w, x, y, z) and body rates (rad/s).
    progress : bool, optional

    Returns
    -------
    saturated_steps : numpy.ndarray, shape (N, M)
    saturated_any_steps, steps_done, stop_code : numpy.ndarray, shape (N,)
    """
    from .kernel import STOP_NONFINITE

    n = x0.shape[0]
    m = ctrl.feed_forward.shape[0]
    model = model_function("quaternion", "numpy")
    plant = [np.ascontiguousarray(row) for row in params]      # PARAMETER_ARGS, each (N,)
    steady = np.ascontiguousarray(np.asarray(wind, dtype=float).T)             # (3, N)
    gust_rows = np.ascontiguousarray(np.asarray(gust, dtype=float).T)         # (5, N)
    gusty = bool(np.any(gust_rows[4] > 0))
    alloc_t = np.ascontiguousarray(np.transpose(alloc, (1, 2, 0)))          # (6, M, N)
    x = np.ascontiguousarray(quaternion_state(x0).T)            # (13, N): components first
    vid = np.arange(n, dtype=np.int64)
    u_cmd = np.empty((m, n))
    u_app = np.empty((m, n))
    lim = np.zeros((m, n), dtype=np.int64)
    sat = np.zeros((n, m), dtype=np.int64)
    sat_any = np.zeros(n, dtype=np.int64)
    steps_done = np.zeros(n, dtype=np.int64)
    stop = np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
    no_table = np.zeros((0, m, 1))
    if geometric is not None:
        law_ctrl = ctrl._replace(K=np.zeros_like(ctrl.K), feed_forward=np.zeros_like(ctrl.feed_forward))
    else:
        law_ctrl = ctrl

    one = n == 1
    scalar_model = model_function("quaternion", "math")
    scalar_plant = [float(p[0]) for p in plant] if one else None

    def derivative(state, wrench, t):
        # the model's one source on component arrays (one vehicle: on floats, its math instance, which
        # rounds as NumPy does); the drag acts on the airspeed, the position moves with the ground speed
        air = air_velocity(steady, gust_rows, t) if gusty else steady
        if one:
            return np.array(quaternion_rhs(scalar_model, [float(c) for c in state[:, 0]], [float(w[0]) for w in wrench],
                                           scalar_plant, [float(a[0]) for a in air]))[:, None]
        return np.array(quaternion_rhs(model, list(state), wrench, plant, list(air)))

    with progress_bar(total, "simulating (quaternion)", unit="step", show=progress) as bar, \
            np.errstate(all="ignore"):
        for k in range(total + 1):
            t = k * dt
            paper = np.ascontiguousarray(euler_state(x.T).T)
            if geometric is not None:
                attitude = (maneuver.attitude(t, geometric.mass, geometric.gravity)
                            if maneuver is not None and maneuver.active(t) else None)
                table = np.ascontiguousarray(geometric_thrust(geometric, x.T, reference, attitude).T[None])
            elif schedule is not None:
                table = schedule.table([t + 1e-9 * dt])
            else:
                table = no_table
            lim[:] = 0
            law(paper, k, 0, law_ctrl, table, vid, u_cmd, u_app, lim)
            if k % record_every == 0:
                r = k // record_every
                out_x[active, r] = paper.T[active]
                out_ucmd[active, r] = u_cmd.T[active]
                out_uapp[active, r] = u_app.T[active]
                out_attitude[active, r] = x[6:13].T[active]
            if k == total:
                break
            sat[active] += lim.T[active]
            sat_any[active] += lim.T[active].any(axis=1)
            wrench = list((alloc_t * u_app[None]).sum(axis=1))            # body wrench (6 x (N,))
            k1 = derivative(x, wrench, t)
            k2 = derivative(x + 0.5 * dt * k1, wrench, t + 0.5 * dt)
            k3 = derivative(x + 0.5 * dt * k2, wrench, t + 0.5 * dt)
            k4 = derivative(x + dt * k3, wrench, t + dt)
            new = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            new[6:10] /= np.sqrt((new[6:10] ** 2).sum(axis=0))
            finite = np.isfinite(new).all(axis=0)
            diverged = active & ~finite
            stop[diverged] = STOP_NONFINITE
            steps_done[active] = k + 1
            active &= finite
            x = np.where(active[None], new, x)
            bar.update(1)
            if not active.any():
                break
    return sat, sat_any, steps_done, stop

