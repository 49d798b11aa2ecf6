"""The air the vehicle flies in: a steady wind plus a discrete gust, from the vehicle file's ``[wind]`` table.

.. code-block:: toml

    [wind]
    velocity = [0.05, 0.0, 0.0]       # m/s, world frame x, y, z: the air's steady velocity
    gust_velocity = [0.1, 0.0, 0.0]   # m/s, world frame: the gust's peak (optional)
    gust_start = 0.5                  # s (optional, default 0)
    gust_duration = 0.2               # s (optional; 0 or absent: no gust)
    source = "assumption"             # a reference, or the word assumption

The wind acts through the drag (damping) terms of the model: the damping
force is ``-d (v - w(t))`` on the airspeed instead of ``-d v`` (in the
simulator's kernel; :func:`~ionocraft.simulation.core.simulate`, ``--wind``,
``--gust``).  The gust is the "1-cosine" discrete gust of the airworthiness
standards (MIL-F-8785C 3.7.5, EASA CS-25.341): ``w(t) = w_steady + g(t)
w_gust`` with ``g = (1 - cos(2 pi (t - t0) / T)) / 2`` for ``t0 <= t <= t0 +
T`` and 0 outside (:func:`gust_factor`, written once for the compiled
kernel and NumPy).  A vehicle without translational damping (the paper's
presets) feels none; ``examples/paper-ehdav-drag.toml`` has drag.

>>> from ionocraft.model.vehicle import load_vehicle
>>> wind_velocity(load_vehicle("paper-ehdav")).tolist()
[0.0, 0.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, VehicleFileError
from .actuators import sourced_table

__all__ = ["WIND_KEYS", "Gust", "air_velocity", "gust_factor", "wind_velocity", "wind_gust"]

#: Keys of the ``[wind]`` table and their units.
WIND_KEYS = {"velocity": "m/s, world frame [x, y, z]", "gust_velocity": "m/s, world frame [x, y, z]",
             "gust_start": "s", "gust_duration": "s", "source": ""}


def gust_factor(t, start, duration):
    """The 1-cosine gust's shape at time t: ``(1 - cos(2 pi (t - start) / duration)) / 2`` inside, 0 outside.

    Plain scalar arithmetic and ``math.cos`` (the simulator's kernel compiles this function).

    Parameters
    ----------
    t, start, duration : float
        Seconds; ``duration <= 0`` means no gust.

    Returns
    -------
    float
        In [0, 1]; 1 at the gust's middle.

    >>> gust_factor(0.6, 0.5, 0.2), gust_factor(0.4, 0.5, 0.2)
    (1.0, 0.0)
    """
    if not duration > 0.0 or t < start or t > start + duration:
        return 0.0
    return 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - start) / duration))


@dataclass(frozen=True)
class Gust:
    """A 1-cosine discrete gust (see the module): peak velocity (m/s, world), start and duration (s).

    Attributes
    ----------
    velocity : tuple of 3 float
    start : float
    duration : float
        0: no gust.
    """

    velocity: tuple = (0.0, 0.0, 0.0)
    start: float = 0.0
    duration: float = 0.0

    def __post_init__(self):
        try:
            vel = tuple(float(v) for v in self.velocity)
            start, duration = float(self.start), float(self.duration)
        except (TypeError, ValueError):
            raise ParameterError("a gust needs three numbers of velocity (m/s) and a start and duration (s)") from None
        if len(vel) != 3 or not all(math.isfinite(v) for v in vel):
            raise ParameterError(f"gust velocity must be three finite numbers (m/s, world x, y, z), "
                                 f"got {self.velocity!r}")
        if not (math.isfinite(start) and start >= 0):
            raise ParameterError(f"gust start must be a time >= 0 s, got {self.start!r}")
        if not (math.isfinite(duration) and duration >= 0):
            raise ParameterError(f"gust duration must be >= 0 s (0: no gust), got {self.duration!r}")
        object.__setattr__(self, "velocity", vel)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "duration", duration)

    @property
    def active(self):
        """Whether the gust blows at all (a duration > 0 and a velocity not zero)."""
        return self.duration > 0 and any(v != 0 for v in self.velocity)

    def at(self, t):
        """The gust's velocity (m/s, world) at time t (s), shape (3,)."""
        return gust_factor(float(t), self.start, self.duration) * np.array(self.velocity)

    def row(self):
        """The simulator's plant row: velocity x, y, z, start, duration (5,)."""
        return np.array([*self.velocity, self.start, self.duration if self.active else 0.0])

    def to_dict(self):
        """JSON-ready (provenance)."""
        return {"velocity_m_per_s": list(self.velocity), "start_s": self.start, "duration_s": self.duration,
                "shape": "1-cosine"}


def wind_velocity(vehicle):
    """The steady wind of a vehicle file's ``[wind]`` table (m/s, world frame), zeros without one.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    numpy.ndarray, shape (3,)

    Raises
    ------
    VehicleFileError
        An unknown key, a velocity that is not three finite numbers, or no ``source``.
    """
    table = sourced_table(vehicle, "wind", WIND_KEYS)
    if table is None:
        return np.zeros(3)
    where = f"{vehicle.name}: [wind]"
    value = table.get("velocity", [0.0, 0.0, 0.0])          # a table may hold only a gust
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)):
        raise VehicleFileError(f"{where} velocity must be three finite numbers (m/s, world frame [x, y, z]), "
                               f"got {value!r}")
    return np.array(value, dtype=float)


def wind_gust(vehicle):
    """The gust of a vehicle file's ``[wind]`` table, or None without one.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    Gust or None

    Raises
    ------
    VehicleFileError
        A gust velocity that is not three finite numbers, a negative start or duration.
    """
    table = sourced_table(vehicle, "wind", WIND_KEYS)
    if table is None or "gust_velocity" not in table:
        if table is not None and ("gust_start" in table or "gust_duration" in table):
            raise VehicleFileError(f"{vehicle.name}: [wind] gust_start and gust_duration need gust_velocity")
        return None
    try:
        return Gust(velocity=table["gust_velocity"], start=table.get("gust_start", 0.0),
                    duration=table.get("gust_duration", 0.0))
    except ParameterError as exc:
        raise VehicleFileError(f"{vehicle.name}: [wind] {exc}") from None


def air_velocity(wind, gust, t):
    """The air's velocity (3, n) at time t (s): steady wind (3, n) plus the gust rows' share (5, n).

    Parameters
    ----------
    wind : numpy.ndarray, shape (3, n)
    gust : numpy.ndarray, shape (5, n)
    t : float

    Returns
    -------
    numpy.ndarray, shape (3, n)
    """
    g = np.array([gust_factor(t, s, d) for s, d in zip(gust[3], gust[4])])
    return wind + g * gust[:3]
