"""``cascaded``: the cascaded attitude-rate controller of PX4 and Betaflight, compiled.

The structure of PX4's multicopter controllers (``mc_pos_control``,
``mc_att_control``, ``mc_rate_control``) and of Betaflight's, for any
thruster layout.  With ``R`` the attitude (body to world), ``w`` the body
rates, ``e3`` up and ``J`` the inertia:

1. position P: ``v_sp = k_p (p_ref - p) + v_ref``;
2. velocity PI: ``a_sp = k_v (v_sp - v) + k_vi int(v_sp - v)``, desired force
   ``F = m (a_sp + g e3) + D v`` (hover-thrust feed-forward ``m g``, drag
   compensated); collective thrust ``f = F . R e3``; attitude setpoint
   ``R_d`` with the body z axis along ``F`` at the reference heading
   (:func:`ionocraft.control.geometric.desired_attitude`);
3. attitude P on the quaternion error: ``q_e = q^-1 q_d`` (shortest way,
   ``q_e.w >= 0``), ``w_sp = k_att 2 vec(q_e) + R^T R_d w_d``;
4. rate PI: angular acceleration ``alpha = k_rate (w_sp - w) + k_ri int(w_sp - w)
   + R^T R_d w_d' - w x R^T R_d w_d``, torque ``M = J alpha + w x J w + D_rot w``;
5. the wrench ``(f, M)`` through the least-norm inverse of the allocation
   rows (force z, torques x, y, z), then the constrained allocator of the
   compiled law.

A maneuver (the ``flip`` scenario) gives ``R_d``, ``w_d``, ``w_d'`` and ``f``
instead of steps 1-2 (attitude mode).  Both integrators advance once per
step (the controller is sampled: method ``rk4``, control held over the step)
and are clamped (anti-windup): the velocity integral's acceleration to
:data:`VELOCITY_INTEGRAL_LIMIT` g, the rate integral's to
:data:`RATE_INTEGRAL_LIMIT` of ``w_R^2``.

**Gains, the stated rule.**  Per body axis ``w_R = sqrt(tau / J)`` with
``tau`` the torque the thrusters add from hover before a limit (the
geometric controller's rule, :func:`ionocraft.control.geometric.geometric_controller`),
and ``w_p`` = :data:`ionocraft.control.geometric.POSITION_FRACTION` of the slower of roll and
pitch.  Each loop pair is critically damped at that frequency: the inner
loop's ``k_rate = 2 w_R`` and the outer ``k_att = w_R / 2`` give
``theta'' + 2 w_R theta' + w_R^2 theta = ...`` (natural frequency ``w_R``,
damping ratio 1); likewise ``k_v = 2 w_p``, ``k_p = w_p / 2``.  The
integral gains are :data:`INTEGRAL_FRACTION` of ``k w`` (slow against the
loop: they remove offsets, not shape the response).

The kernel compiles the law (:func:`make_kernel_law`, over the vehicles of
a block, :mod:`ionocraft.control.wrench`; the integrators are rows of its
options, advanced once per step); :class:`CascadedFeedback` is the same law
in NumPy, once per step, the reference it is tested against.

>>> import numpy as np
>>> from ionocraft.model.vehicle import load_vehicle
>>> g = cascaded_gains([load_vehicle("paper-ehdav")])
>>> bool(np.allclose(g.k_rate * g.k_attitude, g.attitude_frequency ** 2))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..feedback import StepFeedback
from ..geometric import cross, desired_attitude, geometric_controller, rotation_of_quaternions
from ..registry import ControllerSpec
from ..wrench import WRENCH_ROWS, gain_rows, make_helpers

SPEC = ControllerSpec(
    name="cascaded", order=60, law="wrench", allocate=True, needs_linearization=False, needs_rotation=True,
    maneuvers=True, sampled=True, hold_step=True, own_design=True, step_seconds=6e-5,
    summary="PX4/Betaflight cascade: position P, velocity PI with hover-thrust feed-forward, attitude P on the "
            "quaternion error, body-rate PI, the wrench through the allocator (any attitude, flips)")

__all__ = ["CascadedGains", "cascaded_gains", "CascadedFeedback", "INTEGRAL_FRACTION",
           "VELOCITY_INTEGRAL_LIMIT", "RATE_INTEGRAL_LIMIT", "kernel_gains", "make_kernel_law"]

#: Integral gain as a fraction of ``k w`` (k the loop's proportional gain, w its frequency).
INTEGRAL_FRACTION = 0.1
#: Largest acceleration of the velocity integral, as a fraction of g.
VELOCITY_INTEGRAL_LIMIT = 0.3
#: Largest angular acceleration of the rate integral, as a fraction of ``w_R^2``.
RATE_INTEGRAL_LIMIT = 0.3


@dataclass(frozen=True)
class CascadedGains:
    """Gains and plant data of the cascade for N vehicles (SI, vehicle index first).

    Attributes
    ----------
    mass, gravity : numpy.ndarray, shape (N,)
        kg, m/s^2.
    inertia : numpy.ndarray, shape (N, 3)
        kg m^2 about body x, y, z.
    damping : numpy.ndarray, shape (N, 6)
        The model's damping (compensated).
    k_position, k_velocity : numpy.ndarray, shape (N,)
        1/s: velocity setpoint per m of error, acceleration per m/s.
    k_velocity_integral : numpy.ndarray, shape (N,)
        1/s^2.
    k_attitude, k_rate : numpy.ndarray, shape (N, 3)
        1/s: rate setpoint per rad of error, angular acceleration per rad/s.
    k_rate_integral : numpy.ndarray, shape (N, 3)
        1/s^2.
    attitude_frequency : numpy.ndarray, shape (N, 3)
        w_R (rad/s).
    position_frequency : numpy.ndarray, shape (N,)
        w_p (rad/s).
    wrench_inverse : numpy.ndarray, shape (N, M, 4)
        Least-norm thrusts (N) per unit (force z, torque x, y, z).
    """

    mass: np.ndarray
    gravity: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    k_position: np.ndarray
    k_velocity: np.ndarray
    k_velocity_integral: np.ndarray
    k_attitude: np.ndarray
    k_rate: np.ndarray
    k_rate_integral: np.ndarray
    attitude_frequency: np.ndarray
    position_frequency: np.ndarray
    wrench_inverse: np.ndarray

    def to_dict(self):
        """The gains for provenance (first vehicle; lists)."""
        return {"rule": "critically damped loop pairs at w_R = sqrt(torque margin / J) and w_p",
                "attitude_frequency_rad_per_s": self.attitude_frequency[0].tolist(),
                "position_frequency_rad_per_s": float(self.position_frequency[0]),
                "k_position_per_s": float(self.k_position[0]), "k_velocity_per_s": float(self.k_velocity[0]),
                "k_velocity_integral_per_s2": float(self.k_velocity_integral[0]),
                "k_attitude_per_s": self.k_attitude[0].tolist(), "k_rate_per_s": self.k_rate[0].tolist(),
                "k_rate_integral_per_s2": self.k_rate_integral[0].tolist()}


def cascaded_gains(vehicles, attitude_frequency=None, position_frequency=None):
    """The cascade's gains for vehicles, by the rule of the module.

    Parameters
    ----------
    vehicles : sequence of Vehicle
        One per simulated vehicle (the nominal designs).
    attitude_frequency : float or array_like of 3, optional
        w_R (rad/s); default from the torque margins.
    position_frequency : float, optional
        w_p (rad/s); default ``POSITION_FRACTION`` of the slower of roll and pitch.

    Returns
    -------
    CascadedGains

    Raises
    ------
    ParameterError
        As :func:`ionocraft.control.geometric.geometric_controller` (no roll or
        pitch authority, bad frequencies).
    """
    base = geometric_controller(vehicles, attitude_frequency=attitude_frequency,
                                position_frequency=position_frequency)
    w_r = base.attitude_frequency
    w_p = base.position_frequency
    k_rate = 2.0 * w_r
    k_v = 2.0 * w_p
    return CascadedGains(
        mass=base.mass, gravity=base.gravity, inertia=base.inertia, damping=base.damping,
        k_position=0.5 * w_p, k_velocity=k_v, k_velocity_integral=INTEGRAL_FRACTION * k_v * w_p,
        k_attitude=0.5 * w_r, k_rate=k_rate, k_rate_integral=INTEGRAL_FRACTION * k_rate * w_r,
        attitude_frequency=w_r, position_frequency=w_p, wrench_inverse=base.wrench_inverse)


def _bound(gain, limit):
    """The largest integral per component: ``|gain x integral| <= limit`` (0 where the gain is 0)."""
    gain = np.asarray(gain, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(gain > 0, limit / np.where(gain > 0, gain, 1.0), 0.0)


def kernel_gains(context):
    """The law's rows of :attr:`ionocraft.control.law.Controller.options` and its settings for the provenance.

    Parameters
    ----------
    context : ionocraft.control.feedback.FeedbackContext
        The simulated vehicles (their nominal designs).

    Returns
    -------
    rows : numpy.ndarray, shape (N, WRENCH_ROWS + 4 M)
        :func:`ionocraft.control.wrench.gain_rows` (the integrals start at 0).
    settings : dict
    """
    g = cascaded_gains(context.vehicles)
    rows = gain_rows(g.wrench_inverse, mass=g.mass, gravity=g.gravity, inertia=g.inertia, damping=g.damping,
                     k_position=g.k_position, k_velocity=g.k_velocity, k_velocity_integral=g.k_velocity_integral,
                     k_attitude=g.k_attitude, k_rate=g.k_rate, k_rate_integral=g.k_rate_integral,
                     velocity_integral_bound=_bound(g.k_velocity_integral, VELOCITY_INTEGRAL_LIMIT * g.gravity),
                     rate_integral_bound=_bound(g.k_rate_integral, RATE_INTEGRAL_LIMIT * g.attitude_frequency ** 2))
    return rows, {"cascaded": g.to_dict()}


def make_kernel_law(jit, scalar):
    """``law(c, schedule, row, step, vehicles, xm, nb)``: the cascade's thrusts, into ``c.feed_forward``.

    Parameters
    ----------
    jit, scalar : callable
        Decorators of the array function and of the scalar helpers (numba's inlining and njit).

    Returns
    -------
    callable
        As :func:`ionocraft.control.controllers.geometric.make_kernel_law`; the integrals
        advance once per step (``c.memory_step`` row 0 holds the step they were last advanced at).
    """
    h = make_helpers(scalar)
    rotation = h["rotation"]
    desired_attitude = h["desired_attitude"]
    maneuver_at, relative, times, thrusts = h["maneuver_at"], h["relative"], h["times"], h["thrusts"]
    quaternion_of = h["quaternion_of"]

    @scalar
    def clamp(value, bound):
        return bound if value > bound else (-bound if value < -bound else value)

    @jit
    def law(c, schedule, row, step, vehicles, xm, nb):
        opt = c.options
        x_ref = c.x_ref
        u = c.feed_forward
        last = c.memory_step
        dt = c.integral_dt
        m = u.shape[0]
        w0 = opt.shape[0] - WRENCH_ROWS - 4 * m
        n_rows = schedule.shape[0]
        r = row if row < n_rows else n_rows - 1
        maneuvers = n_rows > 0 and schedule.shape[1] > m
        per_vehicle = schedule.shape[2] > 1
        for b in range(nb):
            advance = last[0, b] != step
            last[0, b] = step
            mass = opt[w0, b]
            gravity = opt[w0 + 1, b]
            jx = opt[w0 + 2, b]
            jy = opt[w0 + 3, b]
            jz = opt[w0 + 4, b]
            wx = xm[10, b]
            wy = xm[11, b]
            wz = xm[12, b]
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation(xm[6, b], xm[7, b], xm[8, b], xm[9, b])
            col = vehicles[b] if per_vehicle else 0
            if maneuvers and schedule[r, m, col] > 0.5:          # attitude mode: the maneuver's references
                (d00, d01, d02, d10, d11, d12, d20, d21, d22, wdx, wdy, wdz, adx, ady, adz,
                 f) = maneuver_at(schedule, r, m, col)
                f *= mass * gravity
            else:                                                 # position P, velocity PI
                kp = opt[w0 + 11, b]
                kv = opt[w0 + 12, b]
                kvi = opt[w0 + 13, b]
                bound = opt[w0 + 23, b]
                ex = kp * (x_ref[0, b] - xm[0, b]) + x_ref[1, b] - xm[3, b]      # velocity errors (m/s)
                ey = kp * (x_ref[2, b] - xm[1, b]) + x_ref[3, b] - xm[4, b]
                ez = kp * (x_ref[4, b] - xm[2, b]) + x_ref[5, b] - xm[5, b]
                if advance:
                    opt[w0 + 27, b] = clamp(opt[w0 + 27, b] + dt * ex, bound)
                    opt[w0 + 28, b] = clamp(opt[w0 + 28, b] + dt * ey, bound)
                    opt[w0 + 29, b] = clamp(opt[w0 + 29, b] + dt * ez, bound)
                fx = mass * (kv * ex + kvi * opt[w0 + 27, b]) + opt[w0 + 5, b] * xm[3, b]
                fy = mass * (kv * ey + kvi * opt[w0 + 28, b]) + opt[w0 + 6, b] * xm[4, b]
                fz = mass * (kv * ez + kvi * opt[w0 + 29, b]) + opt[w0 + 7, b] * xm[5, b] + mass * gravity
                f = fx * r02 + fy * r12 + fz * r22
                d00, d01, d02, d10, d11, d12, d20, d21, d22 = desired_attitude(fx, fy, fz, x_ref[10, b], r01, r11, r21)
                wdx = wdy = wdz = adx = ady = adz = 0.0
            # rel = R^T R_d, the desired attitude in the body frame, and its quaternion (the shorter way)
            e00, e01, e02, e10, e11, e12, e20, e21, e22 = relative(r00, r01, r02, r10, r11, r12, r20, r21, r22,
                                                                   d00, d01, d02, d10, d11, d12, d20, d21, d22)
            qw, qx, qy, qz = quaternion_of(e00, e01, e02, e10, e11, e12, e20, e21, e22)
            sign = -2.0 if qw < 0.0 else 2.0
            bx, by, bz = times(e00, e01, e02, e10, e11, e12, e20, e21, e22, wdx, wdy, wdz)   # feed-forward rates in the body frame
            ax, ay, az = times(e00, e01, e02, e10, e11, e12, e20, e21, e22, adx, ady, adz)
            ewx = opt[w0 + 14, b] * sign * qx + bx - wx            # rate errors (rad/s)
            ewy = opt[w0 + 15, b] * sign * qy + by - wy
            ewz = opt[w0 + 16, b] * sign * qz + bz - wz
            if advance:
                opt[w0 + 30, b] = clamp(opt[w0 + 30, b] + dt * ewx, opt[w0 + 24, b])
                opt[w0 + 31, b] = clamp(opt[w0 + 31, b] + dt * ewy, opt[w0 + 25, b])
                opt[w0 + 32, b] = clamp(opt[w0 + 32, b] + dt * ewz, opt[w0 + 26, b])
            alx = opt[w0 + 17, b] * ewx + opt[w0 + 20, b] * opt[w0 + 30, b] + ax - (wy * bz - wz * by)
            aly = opt[w0 + 18, b] * ewy + opt[w0 + 21, b] * opt[w0 + 31, b] + ay - (wz * bx - wx * bz)
            alz = opt[w0 + 19, b] * ewz + opt[w0 + 22, b] * opt[w0 + 32, b] + az - (wx * by - wy * bx)
            mx = jx * alx + (wy * jz * wz - wz * jy * wy) + opt[w0 + 8, b] * wx
            my = jy * aly + (wz * jx * wx - wx * jz * wz) + opt[w0 + 9, b] * wy
            mz = jz * alz + (wx * jy * wy - wy * jx * wx) + opt[w0 + 10, b] * wz
            thrusts(opt, w0, m, f, mx, my, mz, u, b)

    return law


class CascadedFeedback(StepFeedback):
    """The cascade, evaluated once per step with its two integrators; attitude mode during a maneuver."""

    def __init__(self, context, gains=None):
        super().__init__(context)
        self.gains = cascaded_gains(context.vehicles) if gains is None else gains
        n = self.gains.mass.shape[0]
        self.velocity_integral = np.zeros((n, 3))          # m (integral of the velocity error)
        self.rate_integral = np.zeros((n, 3))              # rad (integral of the rate error)
        self._last_step = None

    def thrust(self, t, step, quaternion_states, paper_states):
        g = self.gains
        x = quaternion_states
        pos, vel, w = x[:, 0:3], x[:, 3:6], x[:, 10:13]
        R = rotation_of_quaternions(x[:, 6:10])
        advance = step != self._last_step
        self._last_step = step
        maneuver = self.maneuver
        attitude = (maneuver.attitude(t, g.mass, g.gravity)
                    if maneuver is not None and maneuver.active(t) else None)
        ref = self.reference
        if attitude is None:
            v_sp = g.k_position[:, None] * (ref[:, [0, 2, 4]] - pos) + ref[:, [1, 3, 5]]
            e_v = v_sp - vel
            if advance:
                self.velocity_integral = _clamped(self.velocity_integral + self.dt * e_v, g.k_velocity_integral,
                                                  VELOCITY_INTEGRAL_LIMIT * g.gravity[:, None])
            a_sp = g.k_velocity[:, None] * e_v + g.k_velocity_integral[:, None] * self.velocity_integral
            F = g.mass[:, None] * a_sp + g.damping[:, :3] * vel
            F[:, 2] += g.mass * g.gravity                  # hover-thrust feed-forward
            f = np.einsum("ni,ni->n", F, R[:, :, 2])
            Rd = desired_attitude(F, ref[:, 10], R)
            w_d = np.zeros_like(w)
            w_d_dot = np.zeros_like(w)
        else:
            Rd, w_d, w_d_dot, f = (np.asarray(a, dtype=float) for a in attitude)
        rel = np.swapaxes(R, 1, 2) @ Rd                     # the desired attitude in the body frame
        q_e = Rotation.from_matrix(rel).as_quat()            # x, y, z, w
        e_att = 2.0 * np.where(q_e[:, 3:] < 0, -q_e[:, :3], q_e[:, :3])     # rad, about body x, y, z
        w_ff = np.einsum("nij,nj->ni", rel, w_d)
        w_sp = g.k_attitude * e_att + w_ff
        e_w = w_sp - w
        if advance:
            self.rate_integral = _clamped(self.rate_integral + self.dt * e_w, g.k_rate_integral,
                                          RATE_INTEGRAL_LIMIT * g.attitude_frequency ** 2)
        alpha = (g.k_rate * e_w + g.k_rate_integral * self.rate_integral
                 + np.einsum("nij,nj->ni", rel, w_d_dot) - cross(w, w_ff))
        J = g.inertia
        M = J * alpha + cross(w, J * w) + g.damping[:, 3:] * w
        wrench = np.concatenate([np.asarray(f, dtype=float).reshape(-1, 1) * np.ones((x.shape[0], 1)), M], axis=1)
        return np.einsum("nmk,nk->nm", g.wrench_inverse, wrench)

    def settings(self):
        return {"cascaded": self.gains.to_dict()}


def _clamped(integral, gain, limit):
    """The integral with ``|gain x integral| <= limit`` per component (anti-windup)."""
    gain = np.asarray(gain, dtype=float)
    bound = _bound(gain[:, None] if gain.ndim == 1 else gain, limit)
    return np.clip(integral, -bound, bound)


#: the spec's factory: ``make_feedback(context)`` (see :mod:`ionocraft.control.registry`)
make_feedback = CascadedFeedback
