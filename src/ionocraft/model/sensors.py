"""What a vehicle's sensors read: one output equation per sensor, written once for every backend.

Each sensor is a function of the state (paper order), of the body wrench and
of the vehicle's parameters, written with ``+ - * /`` and ``numpy.sin`` /
``numpy.cos`` only, so that it runs on floats, NumPy arrays and the Taylor
arithmetic of :mod:`ionocraft.analysis.taylor` (the observability test of
:mod:`ionocraft.analysis.observability` differentiates it exactly).  Frames
and kinematics come from :mod:`ionocraft.model.airframe` (``R = Rz(yaw)
Ry(pitch) Rx(roll)``, body to world), the accelerations from the dynamic
model itself (:func:`ionocraft.model.dynamics.model_function`).

============= ===================================== ===============================================================
sensor        outputs                               equation
============= ===================================== ===============================================================
gyro          ``rate_x, rate_y, rate_z`` (rad/s)    body angular rates, ``w = E(roll, pitch) eta_dot``
accelerometer ``specific_force_x/y/z`` (m/s^2)      ``R^T (a + g e_z)``: the thrust and drag per mass
                                                    in the body frame (gravity alone reads nothing)
magnetometer  ``heading`` (rad)                     yaw (the heading of the body x axis)
altimeter     ``altitude`` (m)                      z
position      ``position_x/y/z`` (m)                x, y, z (motion capture, GPS)
attitude      ``tracked_pitch/roll/yaw`` (rad)      pitch, roll, yaw (an external tracker)
flow          ``flow_x, flow_y`` (m/s)              the body-frame horizontal velocity ``(R^T v)_x, _y``
============= ===================================== ===============================================================

>>> import numpy as np
>>> from ionocraft.model.vehicle import load_vehicle
>>> v = load_vehicle("paper-ehdav")
>>> x = np.zeros(12)
>>> w = np.array([0.0, 0.0, v.mass * v.gravity, 0.0, 0.0, 0.0])     # hover: thrust balances weight
>>> [round(float(y), 6) for y in sensor_outputs(["accelerometer"], x, w, v)]   # reads g upward, not 0
[0.0, 0.0, 9.81]
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .airframe import body_rates, rotate_body_to_world
from .dynamics import PARAMETER_ARGS, model_function

__all__ = ["SENSORS", "sensor_outputs", "output_names", "check_sensors"]

#: Sensor name -> (what it is, output names, unit).
SENSORS = {
    "gyro": ("body angular rates", ("rate_x", "rate_y", "rate_z"), "rad/s"),
    "accelerometer": ("specific force in the body frame, R^T (a + g e_z)",
                      ("specific_force_x", "specific_force_y", "specific_force_z"), "m/s^2"),
    "magnetometer": ("heading (yaw)", ("heading",), "rad"),
    "altimeter": ("altitude z", ("altitude",), "m"),
    "position": ("position x, y, z (motion capture, GPS)", ("position_x", "position_y", "position_z"), "m"),
    "attitude": ("pitch, roll, yaw from an external tracker", ("tracked_pitch", "tracked_roll", "tracked_yaw"),
                 "rad"),
    "flow": ("body-frame horizontal velocity (optical flow)", ("flow_x", "flow_y"), "m/s"),
}


def check_sensors(names):
    """The sensor names as a list; an unknown or repeated name raises ParameterError (one line).

    Parameters
    ----------
    names : str or sequence of str
        Names of :data:`SENSORS` (a string: comma-separated).

    Returns
    -------
    list of str
    """
    if isinstance(names, str):
        names = [s.strip() for s in names.split(",") if s.strip()]
    names = list(names)
    if not names:
        raise ParameterError(f"give at least one sensor; sensors are {', '.join(SENSORS)}")
    for s in names:
        if s not in SENSORS:
            raise ParameterError(f"unknown sensor {s!r}; sensors are {', '.join(SENSORS)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"sensor listed twice in {', '.join(names)}")
    return names


def output_names(sensors):
    """The outputs of the sensors, in order, with units.

    Parameters
    ----------
    sensors : str or sequence of str

    Returns
    -------
    list of (str, str)
        (output name, unit).
    """
    return [(name, SENSORS[s][2]) for s in check_sensors(sensors) for name in SENSORS[s][1]]


def _world_to_body(cp, sp, cr, sr, cy, sy, vx, vy, vz):
    """``R^T v``: component j is the world vector dotted with body axis j (column j of R)."""
    out = []
    for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        ex, ey, ez = rotate_body_to_world(cp, sp, cr, sr, cy, sy, *axis)
        out.append(ex * vx + ey * vy + ez * vz)
    return out


def sensor_outputs(sensors, state, wrench, vehicle, model="paper"):
    """The readings of the sensors at a state and body wrench, concatenated (see the table above).

    Parameters
    ----------
    sensors : sequence of str
        Names of :data:`SENSORS`.
    state : sequence of 12
        State components, paper order (floats, arrays or Taylor series).
    wrench : sequence of 6
        Body force x, y, z (N) and torque x, y, z (N m).
    vehicle : Vehicle
        Mass, inertia, damping and gravity.
    model : {'paper', 'rigid_body'}, optional
        The dynamic model whose accelerations the accelerometer reads.

    Returns
    -------
    list
        One entry per output of :func:`output_names`.
    """
    sensors = check_sensors(sensors)
    x, x_dot, y, y_dot, z, z_dot, pitch, pitch_dot, roll, roll_dot, yaw, yaw_dot = state
    cp, sp, cr, sr, cy, sy = (np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll), np.cos(yaw), np.sin(yaw))
    out = []
    for s in sensors:
        if s == "gyro":
            out.extend(body_rates(cp, sp, cr, sr, pitch_dot, roll_dot, yaw_dot))
        elif s == "accelerometer":
            params = [float(p) for p in (vehicle.mass, *vehicle.inertia, *vehicle.damping, vehicle.gravity)]
            assert len(params) == len(PARAMETER_ARGS)
            d = model_function(model, "numpy")(*state, *wrench, *params)
            out.extend(_world_to_body(cp, sp, cr, sr, cy, sy, d[1], d[3], d[5] + vehicle.gravity))
        elif s == "magnetometer":
            out.append(yaw)
        elif s == "altimeter":
            out.append(z)
        elif s == "position":
            out.extend([x, y, z])
        elif s == "attitude":
            out.extend([pitch, roll, yaw])
        elif s == "flow":
            out.extend(_world_to_body(cp, sp, cr, sr, cy, sy, x_dot, y_dot, z_dot)[:2])
    return out
