"""The ``quaternion`` model's maneuvers and measures: flips, tilt.

The ``quaternion`` model (:func:`ionocraft.model.dynamics.quaternion_state_derivative`:
the rigid body with a unit quaternion and body rates, no singular attitude)
is a model of the one simulation kernel (:mod:`ionocraft.simulation.kernel`):
every controller and option of the Euler models flies it, the control law
seeing its paper state (position, Euler angles and their rates from the
quaternion).  A run stops only where a state is no longer finite (or beyond
an ``attitude_limit`` when one is given).  :func:`flip_maneuver` makes the
attitude trajectory of a flip (a full turn about the body pitch axis) for
the geometric controller's attitude mode; :func:`tilt_angle` measures how
far the body z axis is from up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["FlipManeuver", "flip_maneuver", "tilt_angle"]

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
