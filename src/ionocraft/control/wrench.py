"""The compiled wrench laws' common parts: what they measure, their gains' rows, the wrench to thrusts.

A controller with ``law="wrench"`` (:mod:`ionocraft.control.registry`:
``geometric``, ``cascaded``) computes a body wrench (collective thrust f,
torques M about body x, y, z) from the measured state as a rotation, and
the least-norm inverse of the allocation rows (force z, torques x, y, z)
turns it into thrusts.  Its module gives the law in the form the kernel
compiles (``make_kernel_law``, scalar Python over the vehicles of a block,
NumPy-free, as :mod:`ionocraft.control.law`), and its gains as rows
(``kernel_gains``); this module gives what they share:

* :func:`make_measure`: the measured state of the kernel's state, as a
  ``quaternion``-model state (13 rows: position, velocity, quaternion w, x,
  y, z, body rates), with the run's sensor noise added the way
  :class:`ionocraft.control.feedback.StepFeedback` adds it (the same
  counter-based normals; a quaternion's angle channels rotate it by those
  small angles in the body frame);
* :data:`GAIN_ROWS`: the rows of the wrench part of
  :attr:`ionocraft.control.law.Controller.options` (per vehicle);
* :func:`make_helpers`: scalar functions of rotations (the matrix of a
  quaternion, the desired attitude of a force at a heading, the quaternion
  of a rotation matrix);
* the maneuver rows of the schedule table (:data:`MANEUVER_ROWS`), written
  by :class:`WrenchSchedule`, and the law's thrusts, which the kernel writes
  as the compiled law's feed-forward row (its gain is zero), so that the
  allocator, the actuation, the actuator dynamics and the thrust mismatch
  are the law's.

The NumPy controllers (``make_feedback`` of the same modules) stay as the
reference the compiled laws are tested against.

>>> sorted(GAIN_ROWS)[:3]
['damping', 'gravity', 'inertia']
>>> GAIN_ROWS["wrench_inverse"][0] == WRENCH_ROWS
True
"""

from __future__ import annotations

import math

import numpy as np

from ..model.airframe import make_kinematics
from .law import WRENCH_ROWS

__all__ = ["GAIN_ROWS", "WRENCH_ROWS", "MANEUVER_ROWS", "gain_rows", "make_helpers", "make_measure",
           "WrenchSchedule"]

#: Rows of the wrench part (per vehicle): name to (first row, count).  The gains' meaning is the law's
#: (``k_attitude`` is N m per unit attitude error for ``geometric``, 1/s for ``cascaded``); the integrals
#: and their bounds are the cascade's (velocity in m, rates in rad; bounds: the largest integral).
GAIN_ROWS = {
    "mass": (0, 1), "gravity": (1, 1), "inertia": (2, 3), "damping": (5, 6), "k_position": (11, 1),
    "k_velocity": (12, 1), "k_velocity_integral": (13, 1), "k_attitude": (14, 3), "k_rate": (17, 3),
    "k_rate_integral": (20, 3), "velocity_integral_bound": (23, 1), "rate_integral_bound": (24, 3),
    "velocity_integral": (27, 3), "rate_integral": (30, 3), "wrench_inverse": (WRENCH_ROWS, None),
}
assert max(a + (n or 0) for a, n in GAIN_ROWS.values()) == WRENCH_ROWS

#: Rows of a maneuver in the schedule table after the M thrust rows: active (1 or 0), R_d row by row (9),
#: Omega_d (3, rad/s), Omega_d' (3, rad/s^2), the collective thrust f in units of the weight m g (1).
MANEUVER_ROWS = 17


def gain_rows(wrench_inverse, **parts):
    """The wrench part of the options of N vehicles, vehicle index first: shape (N, WRENCH_ROWS + 4 M).

    Parameters
    ----------
    wrench_inverse : array_like, shape (N, M, 4)
        Least-norm thrusts (N) per unit of force z, torque x, y, z.
    **parts : array_like
        Any of :data:`GAIN_ROWS` (shape (N,) or (N, count)); the others are 0.

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    KeyError
        A part that is not in :data:`GAIN_ROWS`.

    >>> gain_rows(np.zeros((2, 4, 4)), mass=[1.0, 2.0]).shape
    (2, 49)
    """
    inv = np.asarray(wrench_inverse, dtype=float)
    n, m = inv.shape[:2]
    out = np.zeros((n, WRENCH_ROWS + 4 * m))
    for name, value in parts.items():
        first, count = GAIN_ROWS[name]
        out[:, first:first + count] = np.asarray(value, dtype=float).reshape(n, count)
    out[:, WRENCH_ROWS:] = inv.reshape(n, 4 * m)
    return out


def make_helpers(scalar):
    """Scalar functions of rotations, each decorated with `scalar` (e.g. numba's njit; identity: interpreted).

    Parameters
    ----------
    scalar : callable
        The decorator.

    Returns
    -------
    dict
        ``rotation(qw, qx, qy, qz)``: the 9 entries (row by row) of the rotation
        (body to world) of a quaternion, normalized here;
        ``desired_attitude(fx, fy, fz, yaw, r01, r11, r21)``: the 9 entries of
        :func:`ionocraft.control.geometric.desired_attitude` (the body z axis
        along the force at the heading; where the heading lies along it, the
        current attitude's body y axis ``(r01, r11, r21)`` is kept);
        ``quaternion_of(m00, ..., m22)``: the unit quaternion ``(w, x, y, z)``
        of a rotation matrix (Shepperd's method, as SciPy's ``from_matrix``);
        ``maneuver_at(schedule, r, m, col)``: a maneuver's 16 references of a
        schedule row; ``relative(r.., d..)``: the 9 entries of ``R^T R_d``;
        ``times(e.., vx, vy, vz)``: that matrix times a vector;
        ``thrusts(opt, w0, m, f, mx, my, mz, u, b)``: the wrench's least-norm
        thrusts into ``u[:, b]``.

    >>> h = make_helpers(lambda f: f)
    >>> [round(c, 12) for c in h["rotation"](1.0, 0.0, 0.0, 0.0)]
    [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    """

    @scalar
    def rotation(qw, qx, qy, qz):
        inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w = qw * inv
        x = qx * inv
        y = qy * inv
        z = qz * inv
        return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
                2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
                2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))

    @scalar
    def desired_attitude(fx, fy, fz, yaw, r01, r11, r21):
        size = math.sqrt(fx * fx + fy * fy + fz * fz)
        if size > 0.0:
            b3x = fx / size
            b3y = fy / size
            b3z = fz / size
        else:
            b3x = 0.0
            b3y = 0.0
            b3z = 1.0
        b1x = math.cos(yaw)
        b1y = math.sin(yaw)
        b2x = -b3z * b1y
        b2y = b3z * b1x
        b2z = b3x * b1y - b3y * b1x
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        if n2 > 1e-9:
            b2x /= n2
            b2y /= n2
            b2z /= n2
        else:
            b2x = r01
            b2y = r11
            b2z = r21
        c1x = b2y * b3z - b2z * b3y
        c1y = b2z * b3x - b2x * b3z
        c1z = b2x * b3y - b2y * b3x
        return c1x, b2x, b3x, c1y, b2y, b3y, c1z, b2z, b3z

    @scalar
    def quaternion_of(m00, m01, m02, m10, m11, m12, m20, m21, m22):
        trace = m00 + m11 + m22
        if trace >= m00 and trace >= m11 and trace >= m22:
            w = 0.5 * math.sqrt(1.0 + trace)
            s = 0.25 / w
            x = (m21 - m12) * s
            y = (m02 - m20) * s
            z = (m10 - m01) * s
        elif m00 >= m11 and m00 >= m22:
            x = 0.5 * math.sqrt(1.0 + m00 - m11 - m22)
            s = 0.25 / x
            w = (m21 - m12) * s
            y = (m01 + m10) * s
            z = (m02 + m20) * s
        elif m11 >= m22:
            y = 0.5 * math.sqrt(1.0 - m00 + m11 - m22)
            s = 0.25 / y
            w = (m02 - m20) * s
            x = (m01 + m10) * s
            z = (m12 + m21) * s
        else:
            z = 0.5 * math.sqrt(1.0 - m00 - m11 + m22)
            s = 0.25 / z
            w = (m10 - m01) * s
            x = (m02 + m20) * s
            y = (m12 + m21) * s
        inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        return w * inv, x * inv, y * inv, z * inv

    @scalar
    def maneuver_at(schedule, r, m, col):
        """The maneuver's references of schedule row r (:data:`MANEUVER_ROWS` after the M thrust rows):
        R_d (9, row by row), Omega_d (3), Omega_d' (3), f / (m g)."""
        a = m + 1
        return (schedule[r, a, col], schedule[r, a + 1, col], schedule[r, a + 2, col], schedule[r, a + 3, col],
                schedule[r, a + 4, col], schedule[r, a + 5, col], schedule[r, a + 6, col], schedule[r, a + 7, col],
                schedule[r, a + 8, col], schedule[r, a + 9, col], schedule[r, a + 10, col],
                schedule[r, a + 11, col], schedule[r, a + 12, col], schedule[r, a + 13, col],
                schedule[r, a + 14, col], schedule[r, a + 15, col])

    @scalar
    def relative(r00, r01, r02, r10, r11, r12, r20, r21, r22, d00, d01, d02, d10, d11, d12, d20, d21, d22):
        """The 9 entries of R^T R_d (the desired attitude in the body frame), row by row."""
        return (r00 * d00 + r10 * d10 + r20 * d20, r00 * d01 + r10 * d11 + r20 * d21,
                r00 * d02 + r10 * d12 + r20 * d22, r01 * d00 + r11 * d10 + r21 * d20,
                r01 * d01 + r11 * d11 + r21 * d21, r01 * d02 + r11 * d12 + r21 * d22,
                r02 * d00 + r12 * d10 + r22 * d20, r02 * d01 + r12 * d11 + r22 * d21,
                r02 * d02 + r12 * d12 + r22 * d22)

    @scalar
    def times(e00, e01, e02, e10, e11, e12, e20, e21, e22, vx, vy, vz):
        """The product of a 3 x 3 matrix (row by row) and a vector (a world vector in the body frame by R^T R_d)."""
        return (e00 * vx + e01 * vy + e02 * vz, e10 * vx + e11 * vy + e12 * vz, e20 * vx + e21 * vy + e22 * vz)

    @scalar
    def thrusts(opt, w0, m, f, mx, my, mz, u, b):
        """u[:, b] = the least-norm thrusts of the wrench (f, M) (the inverse's rows of the wrench part)."""
        inv0 = w0 + WRENCH_ROWS
        for j in range(m):
            k0 = inv0 + 4 * j
            u[j, b] = opt[k0, b] * f + opt[k0 + 1, b] * mx + opt[k0 + 2, b] * my + opt[k0 + 3, b] * mz

    return {"rotation": rotation, "desired_attitude": desired_attitude, "quaternion_of": quaternion_of,
            "maneuver_at": maneuver_at, "relative": relative, "times": times, "thrusts": thrusts}


def make_measure(jit, scalar, sensor_noise, quaternion_model, noise):
    """``measure(c, x, step, vehicles, nb, xm)``: the measured ``quaternion``-model states xm (13, nb).

    Parameters
    ----------
    jit, scalar : callable
        Decorators of the array function and of the scalar one (numba's inlining and njit, or identity).
    sensor_noise : callable
        The law's ``sensor_noise(seed, vehicle, step, channel)`` (:func:`ionocraft.control.law.make_law`).
    quaternion_model : bool
        The kernel's states `x` are ``quaternion``-model states (13 rows), else paper states (12 rows).
    noise : bool or None
        Sensor noise is drawn (``c.noise_std``, paper channels, as :class:`ionocraft.control.feedback.StepFeedback`);
        None: as ``c.has_noise`` says, at run time.

    Returns
    -------
    callable
    """

    body_rates = make_kinematics(scalar)["body_rates"]

    @scalar
    def quaternion_of_euler(roll, pitch, yaw):
        # (the scalar form of ionocraft.model.airframe.quaternion_from_euler, which is NumPy's)
        cr = math.cos(0.5 * roll)
        sr = math.sin(0.5 * roll)
        cp = math.cos(0.5 * pitch)
        sp = math.sin(0.5 * pitch)
        cy = math.cos(0.5 * yaw)
        sy = math.sin(0.5 * yaw)
        return (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr, cy * sp * cr + sy * cp * sr,
                sy * cp * cr - cy * sp * sr)

    fixed_noise = -1 if noise is None else int(bool(noise))

    @jit
    def measure(c, x, step, vehicles, nb, xm):
        noise_std = c.noise_std
        seed = c.seed
        drawing = fixed_noise == 1 or (fixed_noise < 0 and c.has_noise)
        z = np.zeros(12)
        for b in range(nb):
            if drawing:
                for j in range(12):
                    s = noise_std[j, b]
                    z[j] = s * sensor_noise(seed, vehicles[b], step, j) if s != 0.0 else 0.0
            if quaternion_model:
                for i in range(3):
                    xm[i, b] = x[i, b] + z[2 * i]
                    xm[3 + i, b] = x[3 + i, b] + z[2 * i + 1]
                qw = x[6, b]
                qx = x[7, b]
                qy = x[8, b]
                qz = x[9, b]
                if drawing:
                    dw, dx, dy, dz = quaternion_of_euler(z[8], z[6], z[10])     # a small rotation, body frame
                    xm[6, b] = qw * dw - qx * dx - qy * dy - qz * dz
                    xm[7, b] = qw * dx + qx * dw + qy * dz - qz * dy
                    xm[8, b] = qw * dy - qx * dz + qy * dw + qz * dx
                    xm[9, b] = qw * dz + qx * dy - qy * dx + qz * dw
                else:
                    xm[6, b] = qw
                    xm[7, b] = qx
                    xm[8, b] = qy
                    xm[9, b] = qz
                xm[10, b] = x[10, b] + z[9]
                xm[11, b] = x[11, b] + z[7]
                xm[12, b] = x[12, b] + z[11]
            else:
                for i in range(3):
                    xm[i, b] = x[2 * i, b] + z[2 * i]
                    xm[3 + i, b] = x[2 * i + 1, b] + z[2 * i + 1]
                pitch = x[6, b] + z[6]
                roll = x[8, b] + z[8]
                yaw = x[10, b] + z[10]
                pitch_dot = x[7, b] + z[7]
                roll_dot = x[9, b] + z[9]
                yaw_dot = x[11, b] + z[11]
                qw, qx, qy, qz = quaternion_of_euler(roll, pitch, yaw)
                xm[6, b] = qw
                xm[7, b] = qx
                xm[8, b] = qy
                xm[9, b] = qz
                rx, ry, rz = body_rates(math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll),
                                        pitch_dot, roll_dot, yaw_dot)
                xm[10, b] = rx
                xm[11, b] = ry
                xm[12, b] = rz

    return measure


class WrenchSchedule:
    """The schedule table of a compiled wrench law: ``table(times) -> (T, M [+ MANEUVER_ROWS], V)``.

    Rows 0 .. M-1 are an open-loop thrust table added to the law's command
    (a thrust file; zeros without one), then, with a maneuver, its rows
    (:data:`MANEUVER_ROWS`), evaluated at the step the row's time lies in.

    Parameters
    ----------
    m : int
        Thrusters.
    dt : float
        The step (s).
    maneuver : object, optional
        ``active(t)`` and ``attitude(t, mass, gravity) -> (R_d, Omega_d, Omega_d', f)``
        (:class:`ionocraft.simulation.quaternion.FlipManeuver`); f in proportion to m g.
    excitation : object, optional
        An open-loop thrust table (``table(times)``, ``width``, ``breaks``).
    hold : {'step', 'none'}, optional
        The law is evaluated once per step (the maneuver at the step's time) or at
        every RK4 stage (at the stage's time).
    """

    state_input = None

    def __init__(self, m, dt, maneuver=None, excitation=None, hold="step"):
        self.m = int(m)
        self.dt = float(dt)
        self.per_step = hold != "none"
        self.maneuver = maneuver
        self.excitation = excitation
        self.width = 1 if excitation is None else excitation.width
        self.breaks = [] if excitation is None else list(excitation.breaks)
        if maneuver is not None and hasattr(maneuver, "start"):
            # the maneuver's references start and end there (an adaptive solver's segments end there)
            self.breaks = sorted({*self.breaks, float(maneuver.start), float(maneuver.start + maneuver.duration)})

    def table(self, times):
        """The rows (T, M [+ MANEUVER_ROWS], V) at the times (s).

        Parameters
        ----------
        times : array_like of float

        Returns
        -------
        numpy.ndarray
        """
        times = np.asarray(times, dtype=float)
        thrust = (np.zeros((times.size, self.m, 1)) if self.excitation is None
                  else np.asarray(self.excitation.table(times), dtype=float))
        if self.maneuver is None:
            return np.ascontiguousarray(thrust)
        out = np.zeros((times.size, self.m + MANEUVER_ROWS, thrust.shape[2]))
        out[:, :self.m] = thrust
        one = np.ones(1)
        for i, t in enumerate(times):
            t_step = round(t / self.dt) * self.dt if self.per_step else t     # the step's time (hold step)
            if self.maneuver.active(t_step):
                Rd, w_d, w_d_dot, f = self.maneuver.attitude(t_step, one, one)
                row = out[i, self.m:]
                row[0] = 1.0
                row[1:10] = np.asarray(Rd, dtype=float)[0].reshape(9, 1)
                row[10:13] = np.asarray(w_d, dtype=float)[0].reshape(3, 1)
                row[13:16] = np.asarray(w_d_dot, dtype=float)[0].reshape(3, 1)
                row[16] = float(np.asarray(f, dtype=float).reshape(-1)[0])
        return out
