"""Rigid-airframe kinematics: rotation body -> world, z-y-x Euler kinematics, gyroscopic torque.

The one source of these equations.  Each is a plain function of the
cosines and sines of the Euler angles (``cp, sp`` pitch, ``cr, sr`` roll,
``cy, sy`` yaw), rates and inertias using only ``+ - * /``, so the same
code runs on floats, NumPy arrays, SymPy expressions and the truncated
Taylor series of :mod:`ionocraft.analysis.taylor`, and compiles with numba
(:func:`make_kinematics` applies a decorator to each).  The dynamic models
of :mod:`ionocraft.model.dynamics`, the structural invariants of
:mod:`ionocraft.analysis.conserved` and the cycling loop of
:mod:`ionocraft.control.schedule` are built on them.  (The allocation
matrix, thrust to body wrench, is :meth:`ionocraft.model.vehicle.Vehicle.allocation_matrix`.)

Conventions (the paper's eq. 5): ``R = Rz(yaw) Ry(pitch) Rx(roll)`` maps body
to world, z up; body rates ``w = E(roll, pitch) [roll', pitch', yaw']``::

    w_x = roll' - yaw' sin(pitch)
    w_y = pitch' cos(roll) + yaw' sin(roll) cos(pitch)
    w_z = -pitch' sin(roll) + yaw' cos(roll) cos(pitch)

singular at pitch = +-90 deg.  The attitude as a unit quaternion ``q = (w, x,
y, z)`` (scalar first, Hamilton product, body to world: ``v_world = q v_body
q*``) has no singular attitude; :func:`quaternion_from_euler` and
:func:`euler_from_quaternion` convert in the same z-y-x convention
(``q = q_z(yaw) q_y(pitch) q_x(roll)``), :func:`rotate_by_quaternion` and
:func:`quaternion_rate` (``q' = q (0, w) / 2``, body rates) are its
kinematics.

>>> import numpy as np
>>> w = body_rates(np.cos(0.2), np.sin(0.2), np.cos(0.1), np.sin(0.1), 0.3, -0.4, 0.5)
>>> [round(float(v), 12) for v in euler_rates(np.cos(0.2), np.sin(0.2), np.cos(0.1), np.sin(0.1), *w)]
[0.3, -0.4, 0.5]
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "rotate_body_to_world",
    "body_rates",
    "body_rate_coupling",
    "euler_rates",
    "gyroscopic_torque",
    "make_kinematics",
    "rotation_body_to_world",
    "rotate_by_quaternion",
    "quaternion_rate",
    "quaternion_from_euler",
    "euler_from_quaternion",
    "make_euler_from_quaternion",
    "atan2_arithmetic",
]


def rotate_body_to_world(cp, sp, cr, sr, cy, sy, vx, vy, vz):
    """``R v`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body to world, eq. 5).

    Parameters
    ----------
    cp, sp, cr, sr, cy, sy : float, array or expression
        Cosine and sine of pitch (about body y), roll (about body x) and
        yaw (about z).
    vx, vy, vz : float, array or expression
        A vector in body axes (such as the body force, N).

    Returns
    -------
    tuple of 3
        Its world components (x, y, z up).
    """
    return (cy * cp * vx + (cy * sp * sr - sy * cr) * vy + (cy * sp * cr + sy * sr) * vz,
            sy * cp * vx + (sy * sp * sr + cy * cr) * vy + (sy * sp * cr - cy * sr) * vz,
            -sp * vx + cp * sr * vy + cp * cr * vz)


def body_rates(cp, sp, cr, sr, pitch_dot, roll_dot, yaw_dot):
    """Body angular rates ``w = E(roll, pitch) [roll', pitch', yaw']`` (z-y-x Euler kinematics).

    Parameters
    ----------
    cp, sp, cr, sr : float, array or expression
        Cosine and sine of pitch and of roll.
    pitch_dot, roll_dot, yaw_dot : float, array or expression
        Euler-angle rates (rad/s).

    Returns
    -------
    tuple of 3
        ``w_x`` (roll), ``w_y`` (pitch), ``w_z`` (yaw) body rates (rad/s).
    """
    return (roll_dot - yaw_dot * sp,
            pitch_dot * cr + yaw_dot * sr * cp,
            -pitch_dot * sr + yaw_dot * cr * cp)


def body_rate_coupling(cp, sp, cr, sr, pitch_dot, roll_dot, yaw_dot):
    """``E'(roll, pitch) eta'``: the part of ``w'`` that does not involve the Euler-angle accelerations.

    ``w' = E eta'' + E' eta'`` with ``eta = (roll, pitch, yaw)`` (the time
    derivative of :func:`body_rates`).

    Parameters
    ----------
    cp, sp, cr, sr : float, array or expression
        Cosine and sine of pitch and of roll.
    pitch_dot, roll_dot, yaw_dot : float, array or expression
        Euler-angle rates (rad/s).

    Returns
    -------
    tuple of 3
        Components about body x, y, z (rad/s^2).
    """
    return (-yaw_dot * pitch_dot * cp,
            (-pitch_dot * roll_dot * sr + yaw_dot * roll_dot * cr * cp
             - yaw_dot * pitch_dot * sr * sp),
            (-pitch_dot * roll_dot * cr - yaw_dot * roll_dot * sr * cp
             - yaw_dot * pitch_dot * cr * sp))


def euler_rates(cp, sp, cr, sr, rate_x, rate_y, rate_z):
    """Euler-angle rates from body rates, ``eta' = E(roll, pitch)^-1 w`` (inverse of :func:`body_rates`).

    Also maps body angular accelerations (less :func:`body_rate_coupling`)
    to Euler-angle accelerations.  Divides by ``cos(pitch)``.

    Parameters
    ----------
    cp, sp, cr, sr : float, array or expression
        Cosine and sine of pitch and of roll.
    rate_x, rate_y, rate_z : float, array or expression
        Body rates about x (roll), y (pitch), z (yaw) (rad/s).

    Returns
    -------
    tuple of 3
        ``pitch', roll', yaw'`` (rad/s), the paper's order.
    """
    yaw_dot = (sr * rate_y + cr * rate_z) / cp
    pitch_dot = cr * rate_y - sr * rate_z
    roll_dot = rate_x + sp * yaw_dot
    return pitch_dot, roll_dot, yaw_dot


def gyroscopic_torque(rate_x, rate_y, rate_z, inertia_x, inertia_y, inertia_z):
    """``w x (J w)`` for principal inertia J: Euler's equations read ``J w' = tau - w x J w - D w``.

    Parameters
    ----------
    rate_x, rate_y, rate_z : float, array or expression
        Body rates (rad/s).
    inertia_x, inertia_y, inertia_z : float, array or expression
        Principal inertia about body x (roll), y (pitch), z (yaw) (kg m^2).

    Returns
    -------
    tuple of 3
        Components about body x, y, z (N m).
    """
    return ((inertia_z - inertia_y) * rate_y * rate_z,
            (inertia_x - inertia_z) * rate_z * rate_x,
            (inertia_y - inertia_x) * rate_x * rate_y)


def rotate_by_quaternion(qw, qx, qy, qz, vx, vy, vz):
    """``q v q*``: a body vector in world axes, the attitude a unit quaternion (scalar first).

    The rotation matrix of :func:`rotate_body_to_world` written in the
    quaternion's components (for a unit quaternion they are the same
    rotation); only ``+ - *``.

    Parameters
    ----------
    qw, qx, qy, qz : float, array or expression
        Unit quaternion, body to world.
    vx, vy, vz : float, array or expression
        A vector in body axes.

    Returns
    -------
    tuple of 3
        Its world components.
    """
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return ((1.0 - 2.0 * (yy + zz)) * vx + 2.0 * (xy - wz) * vy + 2.0 * (xz + wy) * vz,
            2.0 * (xy + wz) * vx + (1.0 - 2.0 * (xx + zz)) * vy + 2.0 * (yz - wx) * vz,
            2.0 * (xz - wy) * vx + 2.0 * (yz + wx) * vy + (1.0 - 2.0 * (xx + yy)) * vz)


def quaternion_rate(qw, qx, qy, qz, rate_x, rate_y, rate_z):
    """``q' = q (0, w) / 2``: the quaternion's derivative under body rates w (rad/s).

    Parameters
    ----------
    qw, qx, qy, qz : float, array or expression
        Attitude quaternion, body to world, scalar first.
    rate_x, rate_y, rate_z : float, array or expression
        Body rates about x (roll), y (pitch), z (yaw) (rad/s).

    Returns
    -------
    tuple of 4
        ``qw', qx', qy', qz'`` (1/s).
    """
    return (0.5 * (-qx * rate_x - qy * rate_y - qz * rate_z),
            0.5 * (qw * rate_x + qy * rate_z - qz * rate_y),
            0.5 * (qw * rate_y + qz * rate_x - qx * rate_z),
            0.5 * (qw * rate_z + qx * rate_y - qy * rate_x))


_FUNCTIONS = {"rotate_body_to_world": rotate_body_to_world, "body_rates": body_rates,
              "body_rate_coupling": body_rate_coupling, "euler_rates": euler_rates,
              "gyroscopic_torque": gyroscopic_torque, "rotate_by_quaternion": rotate_by_quaternion,
              "quaternion_rate": quaternion_rate}


def make_kinematics(jit=None):
    """The kinematic functions of this module, each passed through a decorator.

    None of them calls another, so a compiler (``numba.njit``) can compile
    each on its own and call it from compiled model functions.

    Parameters
    ----------
    jit : callable, optional
        Decorator applied to each function; default none (the plain functions).

    Returns
    -------
    dict
        Name (``rotate_body_to_world``, ``body_rates``, ``body_rate_coupling``,
        ``euler_rates``, ``gyroscopic_torque``, ``rotate_by_quaternion``,
        ``quaternion_rate``) to function.
    """
    if jit is None:
        return dict(_FUNCTIONS)
    return {name: jit(fn) for name, fn in _FUNCTIONS.items()}


def rotation_body_to_world(pitch, roll, yaw):
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll) of eq. 5 (body to world).

    Vectorized: angles of shape (...) give an array (..., 3, 3).

    Parameters
    ----------
    pitch, roll, yaw : float or array_like
        Euler angles (rad): pitch about body y, roll about body x, yaw about z.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)

    >>> bool(np.allclose(rotation_body_to_world(0.0, 0.0, np.pi / 2) @ [1, 0, 0], [0, 1, 0]))
    True
    """
    pitch, roll, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (pitch, roll, yaw)))
    trig = (np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll), np.cos(yaw), np.sin(yaw))
    # column j is R e_j (x 1 and + 0 are exact: the entries of the rotation itself)
    columns = [np.stack(rotate_body_to_world(*trig, *e), -1) for e in np.eye(3)]
    return np.stack(columns, -1)


def quaternion_from_euler(roll, pitch, yaw):
    """The unit quaternion (scalar first) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, vectorized.

    Parameters
    ----------
    roll, pitch, yaw : float or array_like
        Euler angles (rad), z-y-x as everywhere in the package.

    Returns
    -------
    numpy.ndarray, shape (..., 4)
        ``(w, x, y, z)`` with ``w >= 0`` for ``|angles|`` within pi (the product
        ``q_z(yaw) q_y(pitch) q_x(roll)``).

    >>> q = quaternion_from_euler(0.0, np.pi / 2, 0.0)
    >>> [round(float(c), 12) for c in q]
    [0.707106781187, 0.0, 0.707106781187, 0.0]
    """
    roll, pitch, yaw = np.broadcast_arrays(*(0.5 * np.asarray(a, dtype=float) for a in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([cy * cp * cr + sy * sp * sr,
                     cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr,
                     sy * cp * cr - cy * sp * sr], axis=-1)


#: Cephes' minimax coefficients of atan on [-0.42, 0.42] (``atan.c``, S. L. Moshier; peak relative error 1.8e-16).
_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
           -1.228866684490136173410e2, -6.485021904942025371773e1)
_ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
           4.853903996359136964868e2, 1.945506571482613964425e2)
_PI_2_LO = 6.123233995736765886130e-17            # pi/2 - float(pi/2)


def atan2_arithmetic(y, x):
    """``atan2(y, x)`` (rad, in [-pi, pi]) by arithmetic only: Cephes' rational atan with range reduction.

    No call of a math library, only comparisons, one division and a rational
    function, so that a compiled loop over vehicles vectorizes it (the
    simulation kernel's Euler angles of the quaternion model); within 2 ulp
    of ``math.atan2`` for finite arguments (``tests/test_quaternion.py``).

    Parameters
    ----------
    y, x : float

    Returns
    -------
    float

    >>> import math
    >>> abs(atan2_arithmetic(-1.0, -2.0) - math.atan2(-1.0, -2.0)) < 1e-15
    True
    """
    ay = abs(y)
    ax = abs(x)
    swap = ay > ax                                    # atan(ay/ax) = pi/2 - atan(ax/ay): the ratio in [0, 1]
    num = ax if swap else ay
    den = ay if swap else ax
    r = num / den if den > 0.0 else 0.0
    mid = r > 0.66                                    # atan(r) = pi/4 + atan((r - 1) / (r + 1))
    u = (r - 1.0) / (r + 1.0) if mid else r
    z = u * u
    p = (((_ATAN_P[0] * z + _ATAN_P[1]) * z + _ATAN_P[2]) * z + _ATAN_P[3]) * z + _ATAN_P[4]
    q = ((((z + _ATAN_Q[0]) * z + _ATAN_Q[1]) * z + _ATAN_Q[2]) * z + _ATAN_Q[3]) * z + _ATAN_Q[4]
    a = u + u * z * p / q
    a = a + 0.25 * math.pi + 0.5 * _PI_2_LO if mid else a
    a = (0.5 * math.pi + _PI_2_LO) - a if swap else a
    a = math.pi - a if x < 0.0 else a
    return -a if (y < 0.0 or (y == 0.0 and math.copysign(1.0, y) < 0.0)) else a


def make_euler_from_quaternion(sqrt, atan2, select):
    """The z-y-x Euler angles of a quaternion's components, with the given elementary functions.

    The one source of the conversion: :func:`euler_from_quaternion` makes it
    with NumPy's functions (arrays), the simulation kernel with ``math``'s
    sqrt, :func:`atan2_arithmetic` and a scalar ``select`` (compiled).
    Pitch is ``atan2(-R20, |(R00, R10)|)``, the same angle as
    ``asin(-R20)`` but well conditioned near +-90 deg.

    Parameters
    ----------
    sqrt, atan2 : callable
        Elementwise square root and two-argument arc tangent.
    select : callable
        ``select(condition, a, b)``: a where the condition holds, else b
        (``numpy.where``, or a scalar ``a if condition else b``).

    Returns
    -------
    callable
        ``euler(qw, qx, qy, qz) -> (roll, pitch, yaw)`` (see :func:`euler_from_quaternion`).
    """

    def euler(qw, qx, qy, qz):
        norm = sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w, x, y, z = qw / norm, qx / norm, qy / norm, qz / norm
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r10 = 2.0 * (x * y + w * z)
        r20 = 2.0 * (x * z - w * y)                     # R[2, 0] = -sin(pitch)
        pitch = atan2(-r20, sqrt(r00 * r00 + r10 * r10))
        lock = select(r20 > 1.0 - 1e-12, True, r20 < -1.0 + 1e-12)
        # roll = atan2(R21, R22); at the gimbal lock, pitch = +-pi/2, R[0, 1] = +-sin(roll -+ yaw) and
        # R[1, 1] = cos(roll -+ yaw), and yaw := 0 (one arc tangent either way: its arguments are selected)
        up = select(r20 < 0, 1.0, -1.0)
        roll = atan2(select(lock, up * 2.0 * (x * y - w * z), 2.0 * (y * z + w * x)),
                     select(lock, 1.0 - 2.0 * (x * x + z * z), 1.0 - 2.0 * (x * x + y * y)))
        return roll, pitch, select(lock, 0.0, atan2(r10, r00))

    return euler


_euler_numpy = make_euler_from_quaternion(np.sqrt, np.arctan2, np.where)


def euler_from_quaternion(q):
    """z-y-x Euler angles (roll, pitch, yaw) of attitude quaternions, vectorized.

    Pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi].  At pitch = +-pi/2
    (gimbal lock) only roll - yaw (or roll + yaw) is defined: yaw is then
    reported as 0.  The quaternion need not be normalized.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        ``(w, x, y, z)``, body to world.

    Returns
    -------
    roll, pitch, yaw : numpy.ndarray, shape (...)

    >>> r, p, y = euler_from_quaternion(quaternion_from_euler(0.3, -0.2, 2.5))
    >>> [round(float(a), 12) for a in (r, p, y)]
    [0.3, -0.2, 2.5]
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll, pitch, yaw = _euler_numpy(w, x, y, z)
    return np.asarray(roll, dtype=float), np.asarray(pitch, dtype=float), np.asarray(yaw, dtype=float)
