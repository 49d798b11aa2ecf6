"""The air the vehicle flies in: a steady wind, from the vehicle file's ``[wind]`` table.

.. code-block:: toml

    [wind]
    velocity = [0.05, 0.0, 0.0]   # m/s, world frame x, y, z: the air's velocity
    source = "assumption"         # a reference, or the word assumption

The wind acts through the drag (damping) terms of the model: the damping
force is ``-d (v - w)`` on the airspeed instead of ``-d v`` (in the
simulator's kernel; :func:`ionocraft.simulation.simulate`, ``--wind``).  A
vehicle without translational damping (the paper's presets) feels none;
``examples/paper-ehdav-drag.toml`` has drag.

>>> from ionocraft.model.vehicle import load_vehicle
>>> wind_velocity(load_vehicle("paper-ehdav")).tolist()
[0.0, 0.0, 0.0]
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import VehicleFileError
from .actuators import sourced_table

__all__ = ["WIND_KEYS", "wind_velocity"]

#: Keys of the ``[wind]`` table and their units.
WIND_KEYS = {"velocity": "m/s, world frame [x, y, z]", "source": ""}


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
    value = table.get("velocity")
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)):
        raise VehicleFileError(f"{where} velocity must be three finite numbers (m/s, world frame [x, y, z]), "
                               f"got {value!r}")
    return np.array(value, dtype=float)
