"""Names and units of the paper's 12-state vector and of the body wrench.

The state order is the paper's (eqs. 2-4)::

    [x, x_dot, y, y_dot, z, z_dot, pitch, pitch_dot, roll, roll_dot, yaw, yaw_dot]

Positions are in the world frame (z up), angles are z-y-x Euler angles
(``R = Rz(yaw) Ry(pitch) Rx(roll)``, eq. 5).  The paper writes pitch as
theta, roll as psi and yaw as phi; this package uses the words.

>>> STATE_NAMES[6], STATE_UNITS[6]
('pitch', 'rad')
>>> state_index('yaw_dot')
11
"""

from __future__ import annotations

from ..errors import ParameterError

__all__ = [
    "STATE_NAMES",
    "STATE_UNITS",
    "N_STATES",
    "WRENCH_NAMES",
    "WRENCH_UNITS",
    "DAMPING_NAMES",
    "DAMPING_UNITS",
    "state_index",
    "input_names",
    "QUATERNION_STATE_NAMES",
    "QUATERNION_STATE_UNITS",
]

#: The 12 states of the ``paper`` and ``rigid_body`` models, in the paper's order: world position,
#: velocity, and the pitch, roll, yaw angles and their rates.
STATE_NAMES = (
    "x", "x_dot", "y", "y_dot", "z", "z_dot",
    "pitch", "pitch_dot", "roll", "roll_dot", "yaw", "yaw_dot",
)
#: SI unit of each of :data:`STATE_NAMES`.
STATE_UNITS = (
    "m", "m/s", "m", "m/s", "m", "m/s",
    "rad", "rad/s", "rad", "rad/s", "rad", "rad/s",
)
#: Number of states (12).
N_STATES = len(STATE_NAMES)

#: The state of the ``quaternion`` model: world position and velocity, the attitude quaternion
#: (body to world, scalar first) and the body rates about x (roll), y (pitch), z (yaw).
QUATERNION_STATE_NAMES = (
    "x", "y", "z", "x_dot", "y_dot", "z_dot", "quaternion_w", "quaternion_x", "quaternion_y", "quaternion_z",
    "roll_rate_body", "pitch_rate_body", "yaw_rate_body",
)
QUATERNION_STATE_UNITS = ("m", "m", "m", "m/s", "m/s", "m/s", "", "", "", "", "rad/s", "rad/s", "rad/s")

#: Rows of the allocation matrix: body force and body torque about the centre of mass.
WRENCH_NAMES = ("force_x", "force_y", "force_z", "torque_roll_x", "torque_pitch_y", "torque_yaw_z")
WRENCH_UNITS = ("N", "N", "N", "N m", "N m", "N m")

#: Damping coefficients: world-frame translational, then rotational (body rates).
DAMPING_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
DAMPING_UNITS = ("N s/m", "N s/m", "N s/m", "N m s/rad", "N m s/rad", "N m s/rad")

# Index constants used by the numerical code.
X, X_DOT, Y, Y_DOT, Z, Z_DOT = range(6)
PITCH, PITCH_DOT, ROLL, ROLL_DOT, YAW, YAW_DOT = range(6, 12)


def state_index(name):
    """Index of a state in the paper's state vector.

    Parameters
    ----------
    name : str
        One of :data:`STATE_NAMES`.

    Returns
    -------
    int

    Raises
    ------
    ParameterError
        If `name` is not a state name.
    """
    try:
        return STATE_NAMES.index(name)
    except ValueError:
        raise ParameterError(
            f"unknown state {name!r}; states are: {', '.join(STATE_NAMES)}"
        ) from None


def input_names(n_thrusters):
    """Input names ``thrust_1`` ... ``thrust_N`` (N, one per thruster).

    Parameters
    ----------
    n_thrusters : int

    Returns
    -------
    list of str

    >>> input_names(2)
    ['thrust_1', 'thrust_2']
    """
    return [f"thrust_{i + 1}" for i in range(int(n_thrusters))]
