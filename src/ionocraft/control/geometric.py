"""Geometric tracking control on SO(3) (Lee, Leok and McClamroch 2010), batched over vehicles.

The controller of T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking
control of a quadrotor UAV on SE(3)", IEEE CDC 2010 (eqs. 11-16), the
default controller of RotorPy.  It acts on the attitude as a rotation
matrix, so it has no singular attitude: it recovers from any tilt short of
exactly upside down and tracks flips.  With ``R`` the attitude (body to
world), ``Omega`` the body rates and ``e3`` the world's up axis:

* position mode: ``F = -k_x e_x - k_v e_v + m g e3 + m a_d + D v`` (the
  model's linear drag ``D v`` is compensated), collective thrust
  ``f = F . R e3``, desired attitude ``R_d = [b2_d x b3_d, b2_d, b3_d]``
  with ``b3_d = F / |F|`` and ``b2_d`` normal to ``b3_d`` and the heading
  ``b1_d = (cos yaw_d, sin yaw_d, 0)``;
* attitude mode (a maneuver gives ``R_d``, ``Omega_d``, ``Omega_d'`` and
  ``f``): the same attitude law;
* attitude law: ``e_R = vee(R_d^T R - R^T R_d) / 2``,
  ``e_Omega = Omega - R^T R_d Omega_d``,
  ``M = -k_R e_R - k_Omega e_Omega + Omega x J Omega + D_rot Omega
  - J (hat(Omega) R^T R_d Omega_d - R^T R_d Omega_d')``.

Gains are per axis, ``k_R = J w_R^2``, ``k_Omega = 2 zeta J w_R`` and
``k_x = m w_p^2``, ``k_v = 2 zeta m w_p`` (RotorPy scales its attitude
gains by the inertia the same way).  By default ``w_R`` on each axis is
``sqrt(tau / J)`` with ``tau`` the torque the thrusters add about that
axis from hover before one reaches a limit (along the least-norm thrust
direction of that torque): an attitude error of ``|e_R| = 1`` (90 deg)
asks for about that torque.  ``w_p`` is a fifth of the slower of roll and
pitch.  The wrench ``(f, M)`` becomes thrusts by the least-norm inverse of
the allocation rows (force z, torques x, y, z); the simulator sends them
through the constrained allocator of :mod:`ionocraft.control.allocation`
(thrust and roll/pitch torque before yaw).

NumPy only; every function takes a leading batch axis (N vehicles, N = 1
the single case).

>>> import numpy as np
>>> from ionocraft.model.vehicle import load_vehicle
>>> from ionocraft.model.dynamics import quaternion_state
>>> v = load_vehicle("paper-ehdav")
>>> ctrl = geometric_controller([v])
>>> u = geometric_thrust(ctrl, quaternion_state(np.zeros((1, 12))), np.zeros((1, 12)))
>>> bool(np.allclose(u, v.weight / (4 * np.cos(v.parameters["alpha"].value)), rtol=1e-12))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.airframe import rotate_by_quaternion
from ..model.trim import hover_trim

__all__ = ["GeometricController", "geometric_controller", "geometric_wrench", "geometric_thrust",
           "attitude_errors", "desired_attitude", "rotation_of_quaternions", "cross", "DEFAULT_DAMPING_RATIO",
           "POSITION_FRACTION"]

#: Damping ratio of the attitude and position loops.
DEFAULT_DAMPING_RATIO = 1.0
#: Position-loop frequency as a fraction of the slower of the roll and pitch loops (time-scale separation).
POSITION_FRACTION = 0.2
#: Rows of the allocation matrix the controller's wrench sets: force z, torque x, y, z.
_ROWS = (2, 3, 4, 5)


@dataclass(frozen=True)
class GeometricController:
    """Gains and plant data of the geometric controller for N vehicles (SI, vehicle index first).

    Attributes
    ----------
    mass : numpy.ndarray, shape (N,)
        kg.
    inertia : numpy.ndarray, shape (N, 3)
        kg m^2 about body x, y, z.
    gravity : numpy.ndarray, shape (N,)
        m/s^2.
    damping : numpy.ndarray, shape (N, 6)
        The model's damping (x, y, z in N s/m; roll, pitch, yaw in N m s/rad), compensated.
    k_position, k_velocity : numpy.ndarray, shape (N,)
        N/m and N s/m.
    k_attitude, k_rate : numpy.ndarray, shape (N, 3)
        N m (per unit e_R) and N m s/rad, about body x, y, z.
    attitude_frequency : numpy.ndarray, shape (N, 3)
        w_R per axis (rad/s); 0 where the thrusters give no torque about it.
    position_frequency : numpy.ndarray, shape (N,)
        w_p (rad/s).
    wrench_inverse : numpy.ndarray, shape (N, M, 4)
        Least-norm thrusts (N) per unit (force z, torque x, y, z).
    """

    mass: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray
    damping: np.ndarray
    k_position: np.ndarray
    k_velocity: np.ndarray
    k_attitude: np.ndarray
    k_rate: np.ndarray
    attitude_frequency: np.ndarray
    position_frequency: np.ndarray
    wrench_inverse: np.ndarray

    @property
    def n(self):
        """Number of vehicles N."""
        return int(self.mass.shape[0])

    def to_dict(self):
        """The gains for provenance (first vehicle; lists)."""
        return {"attitude_frequency_rad_per_s": self.attitude_frequency[0].tolist(),
                "position_frequency_rad_per_s": float(self.position_frequency[0]),
                "k_position_N_per_m": float(self.k_position[0]), "k_velocity_N_s_per_m": float(self.k_velocity[0]),
                "k_attitude_N_m": self.k_attitude[0].tolist(), "k_rate_N_m_s": self.k_rate[0].tolist()}


def _torque_margins(alloc, lo, hi, hover):
    """Per vehicle and body axis: torque (N m) along the least-norm thrust direction before a limit (N, 3)."""
    rows = alloc[:, list(_ROWS), :]                       # (N, 4, M)
    inv = np.linalg.pinv(rows)                            # (N, M, 4)
    out = np.zeros((alloc.shape[0], 3))
    for axis in range(3):
        d = inv[:, :, 1 + axis]                           # thrust change per N m about the axis
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(d > 0, (hi - hover) / d, np.where(d < 0, (lo - hover) / d, np.inf))
            down = np.where(d > 0, (hover - lo) / d, np.where(d < 0, (hover - hi) / d, np.inf))
        reach = np.minimum(up.min(axis=1), down.min(axis=1))
        active = np.abs(d).max(axis=1) > 0
        out[:, axis] = np.where(active & np.isfinite(reach), np.maximum(reach, 0.0), 0.0)
    return out, inv


def geometric_controller(vehicles, attitude_frequency=None, position_frequency=None,
                         damping_ratio=DEFAULT_DAMPING_RATIO):
    """The geometric controller's gains for vehicles (see the module for the rule).

    Parameters
    ----------
    vehicles : sequence of Vehicle
        One per simulated vehicle (the nominal designs the controller knows).
    attitude_frequency : float or array_like of 3, optional
        w_R (rad/s) about body x, y, z; default from the torque margins.
    position_frequency : float, optional
        w_p (rad/s); default :data:`POSITION_FRACTION` of the slower of roll and pitch.
    damping_ratio : float, optional
        zeta of both loops (default 1).

    Returns
    -------
    GeometricController

    Raises
    ------
    ParameterError
        Frequencies or damping that are not positive numbers, or a vehicle
        with no roll or pitch torque at hover.
    """
    vehicles = list(vehicles)
    if not vehicles:
        raise ParameterError("geometric_controller needs at least one vehicle")
    try:
        zeta = float(damping_ratio)
    except (TypeError, ValueError):
        raise ParameterError(f"damping_ratio must be a number, got {damping_ratio!r}") from None
    if not zeta > 0:
        raise ParameterError(f"damping_ratio must be > 0, got {damping_ratio!r}")
    distinct = {id(v): v for v in vehicles}
    rows = {}
    for key, v in distinct.items():
        trim = hover_trim(v)
        rows[key] = (v.mass, np.asarray(v.inertia, dtype=float), v.gravity, np.asarray(v.damping, dtype=float),
                     v.allocation_matrix(), v.thrust_limits[:, 0], v.thrust_limits[:, 1], trim.thrust)
    pick = [rows[id(v)] for v in vehicles]
    m_count = {len(r[7]) for r in pick}
    if len(m_count) > 1:
        raise ParameterError("the geometric controller needs designs with the same number of thrusters")
    mass, inertia, gravity, damping, alloc, lo, hi, hover = (np.array([r[k] for r in pick], dtype=float)
                                                             for k in range(8))
    margins, inv = _torque_margins(alloc, lo, hi, hover)
    if attitude_frequency is None:
        with np.errstate(invalid="ignore"):
            w_r = np.sqrt(margins / inertia)
    else:
        try:
            w_r = np.broadcast_to(np.asarray(attitude_frequency, dtype=float), (3,)) * np.ones((len(vehicles), 3))
        except (TypeError, ValueError):
            raise ParameterError("attitude_frequency must be one number or three (rad/s)") from None
        if not np.all(np.isfinite(w_r) & (w_r > 0)):
            raise ParameterError(f"attitude_frequency must be > 0 rad/s, got {attitude_frequency!r}")
    bad = np.flatnonzero(np.min(w_r[:, :2], axis=1) <= 0)
    if bad.size:
        raise ParameterError(f"{vehicles[int(bad[0])].name}: the thrusters give no roll or pitch torque from "
                             "hover within their limits, so the geometric controller has no attitude authority")
    if position_frequency is None:
        w_p = POSITION_FRACTION * np.min(w_r[:, :2], axis=1)
    else:
        try:
            w_p = float(position_frequency) * np.ones(len(vehicles))
        except (TypeError, ValueError):
            raise ParameterError(f"position_frequency must be a number (rad/s), got {position_frequency!r}") from None
        if not (np.all(np.isfinite(w_p)) and np.all(w_p > 0)):
            raise ParameterError(f"position_frequency must be > 0 rad/s, got {position_frequency!r}")
    return GeometricController(
        mass=mass, inertia=inertia, gravity=gravity, damping=damping,
        k_position=mass * w_p ** 2, k_velocity=2 * zeta * mass * w_p,
        k_attitude=inertia * w_r ** 2, k_rate=2 * zeta * inertia * w_r,
        attitude_frequency=w_r, position_frequency=w_p, wrench_inverse=inv)


def _vee(s):
    """The vector of skew-symmetric matrices (..., 3, 3) -> (..., 3)."""
    return np.stack([s[..., 2, 1], s[..., 0, 2], s[..., 1, 0]], axis=-1)


def _rotation(q):
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4), scalar first (the columns R e_j)."""
    w, x, y, z = q.T
    out = np.empty((q.shape[0], 3, 3))
    for j in range(3):
        e = [0.0, 0.0, 0.0]
        e[j] = 1.0
        col = rotate_by_quaternion(w, x, y, z, *e)
        for i in range(3):
            out[:, i, j] = col[i]
    return out


def _cross(a, b):
    """Row-wise cross products of (N, 3) arrays (np.cross costs more than the arithmetic here)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def attitude_errors(R, R_desired, rates, rates_desired=None):
    """Lee's attitude and rate errors ``e_R = vee(R_d^T R - R^T R_d) / 2``, ``e_Omega``.

    Parameters
    ----------
    R, R_desired : array_like, shape (..., 3, 3)
        Attitudes, body to world.
    rates : array_like, shape (..., 3)
        Body rates (rad/s).
    rates_desired : array_like, shape (..., 3), optional
        Desired body rates in the desired frame (default 0).

    Returns
    -------
    e_R, e_Omega : numpy.ndarray, shape (..., 3)
        ``|e_R| = sin(angle)`` of the rotation between them about its axis.

    >>> from ionocraft.model.airframe import rotation_body_to_world
    >>> e_R, _ = attitude_errors(rotation_body_to_world(0.0, 0.3, 0.0), np.eye(3), np.zeros(3))
    >>> [round(float(c), 12) for c in e_R]
    [0.29552020666, 0.0, 0.0]
    """
    R = np.asarray(R, dtype=float)
    Rd = np.asarray(R_desired, dtype=float)
    rel = np.swapaxes(R, -1, -2) @ Rd                     # R^T R_d
    e_R = 0.5 * _vee(np.swapaxes(rel, -1, -2) - rel)
    e_w = np.asarray(rates, dtype=float)
    if rates_desired is not None:
        e_w = e_w - np.einsum("...ij,...j->...i", rel, np.asarray(rates_desired, dtype=float))
    return e_R, e_w


def desired_attitude(force, yaw, R):
    """The attitude that points the body z axis along a desired force at a heading, (N, 3, 3).

    ``R_d = [b2_d x b3_d, b2_d, b3_d]`` with ``b3_d = F / |F|`` (up for a zero
    force) and ``b2_d`` normal to ``b3_d`` and to the heading
    ``b1_d = (cos yaw, sin yaw, 0)``; where the heading lies along ``b3_d``
    (a 90 deg tilt) the current attitude's ``b2`` is kept.

    Parameters
    ----------
    force : array_like, shape (N, 3)
        Desired force (N, world frame).
    yaw : array_like, shape (N,)
        Desired heading (rad).
    R : array_like, shape (N, 3, 3)
        The current attitudes (body to world).

    Returns
    -------
    numpy.ndarray, shape (N, 3, 3)
    """
    F = np.asarray(force, dtype=float)
    R = np.asarray(R, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    size = np.linalg.norm(F, axis=1)
    b3d = np.where(size[:, None] > 0, F / np.where(size > 0, size, 1.0)[:, None], [0.0, 0.0, 1.0])
    b1d = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    b2 = _cross(b3d, b1d)
    n2 = np.linalg.norm(b2, axis=1)
    # heading along b3_d (a vertical desired thrust never is; a 90 deg one may): keep the current b2
    b2 = np.where(n2[:, None] > 1e-9, b2 / np.where(n2 > 1e-9, n2, 1.0)[:, None], R[:, :, 1])
    return np.stack([_cross(b2, b3d), b2, b3d], axis=2)


def rotation_of_quaternions(q):
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) (scalar first; normalized here).

    Parameters
    ----------
    q : array_like, shape (N, 4)

    Returns
    -------
    numpy.ndarray, shape (N, 3, 3)
    """
    q = np.asarray(q, dtype=float)
    return _rotation(q / np.linalg.norm(q, axis=1, keepdims=True))


def cross(a, b):
    """Row-wise cross products of (N, 3) arrays.

    Parameters
    ----------
    a, b : numpy.ndarray, shape (N, 3) (or broadcastable)

    Returns
    -------
    numpy.ndarray, shape (N, 3)
    """
    return _cross(a, b)


def geometric_wrench(ctrl, state, reference, attitude=None):
    """The controller's collective thrust (N) and body torque (N m), shape (N, 4).

    Parameters
    ----------
    ctrl : GeometricController
    state : array_like, shape (N, 13)
        ``quaternion``-model states (:data:`ionocraft.model.states.QUATERNION_STATE_NAMES`).
    reference : array_like, shape (N, 12)
        Paper-order references: position x, y, z (m), their rates (m/s) and yaw (rad) are read.
    attitude : tuple, optional
        Attitude mode: ``(R_d (N, 3, 3), Omega_d (N, 3) rad/s, Omega_d' (N, 3) rad/s^2, f (N,) N)``
        (a maneuver such as a flip), instead of the position loop.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``f, M_x, M_y, M_z``.
    """
    x = np.asarray(state, dtype=float)
    ref = np.asarray(reference, dtype=float)
    pos, vel, q, w = x[:, 0:3], x[:, 3:6], x[:, 6:10], x[:, 10:13]
    R = _rotation(q / np.linalg.norm(q, axis=1, keepdims=True))
    b3 = R[:, :, 2]
    J = ctrl.inertia
    if attitude is None:
        e_x = pos - ref[:, [0, 2, 4]]
        e_v = vel - ref[:, [1, 3, 5]]
        F = (-ctrl.k_position[:, None] * e_x - ctrl.k_velocity[:, None] * e_v + ctrl.damping[:, :3] * vel)
        F[:, 2] += ctrl.mass * ctrl.gravity
        f = np.einsum("ni,ni->n", F, b3)
        Rd = desired_attitude(F, ref[:, 10], R)
        w_d = np.zeros_like(w)
        w_d_dot = np.zeros_like(w)
    else:
        Rd, w_d, w_d_dot, f = (np.asarray(a, dtype=float) for a in attitude)
    e_R, e_w = attitude_errors(R, Rd, w, w_d)
    rel = np.swapaxes(R, 1, 2) @ Rd
    w_d_body = np.einsum("nij,nj->ni", rel, w_d)
    feed = J * (np.einsum("nij,nj->ni", rel, w_d_dot) - _cross(w, w_d_body))
    M = (-ctrl.k_attitude * e_R - ctrl.k_rate * e_w + _cross(w, J * w) + ctrl.damping[:, 3:] * w + feed)
    return np.concatenate([f[:, None], M], axis=1)


def geometric_thrust(ctrl, state, reference, attitude=None):
    """Thrust commands (N, M) of the controller's wrench: least-norm through the allocation rows.

    Parameters
    ----------
    ctrl : GeometricController
    state : array_like, shape (N, 13)
    reference : array_like, shape (N, 12)
    attitude : tuple, optional
        See :func:`geometric_wrench`.

    Returns
    -------
    numpy.ndarray, shape (N, M)
        Thrusts (N), not yet limited (the simulator's allocator does that).
    """
    wrench = geometric_wrench(ctrl, state, reference, attitude)
    return np.einsum("nmk,nk->nm", ctrl.wrench_inverse, wrench)
