"""The keys a vehicle file's tables may hold, and the one check that refuses any other.

A misspelt key (``max_thust`` for ``max_thrust``) must not be read as "no
limit": every table of a vehicle file is checked when the file is loaded
(:func:`ionocraft.model.vehicle.vehicle_from_spec`), and a key that is not
its table's is refused in one line that names the table, suggests the
nearest known key and lists the allowed ones.  Besides a table's own keys,
every table may hold

- the free-text keys :data:`FREE_TEXT_KEYS` (``source``, ``notes``): where
  the numbers come from, remarks;
- the user's own keys, whose names start with :data:`USER_KEY_PREFIX`
  (``x_``): kept in ``Vehicle.spec`` (a thruster's also in
  ``Thruster.extra``) and ignored by the model.

The keys of each table are listed once: here for the top level, a thruster,
a ``[parameters]`` entry and ``[power]``; the others next to the code that
reads them (``[damping]``: :data:`ionocraft.model.states.DAMPING_NAMES`,
``[electrical]``: :data:`ionocraft.model.thruster.ELECTRICAL_KEYS`,
``[actuator]``: :data:`ionocraft.model.actuators.ACTUATOR_KEYS`, ``[wind]``:
:data:`ionocraft.model.environment.WIND_KEYS`).

>>> check_keys({"max_thust": 1.0}, ("position", "max_thrust"), "thruster 2")
Traceback (most recent call last):
...
ionocraft.errors.VehicleFileError: thruster 2: unknown key 'max_thust' (did you mean 'max_thrust'?); allowed: \
position, max_thrust, source, notes, or your own keys starting with x_
>>> check_keys({"max_thrust": 1.0, "x_part_number": "A7", "notes": "spare"}, ("max_thrust",), "thruster 1")
"""

from __future__ import annotations

import difflib
from types import MappingProxyType

from ..errors import VehicleFileError

__all__ = ["FREE_TEXT_KEYS", "USER_KEY_PREFIX", "TOP_LEVEL_KEYS", "THRUSTER_KEYS", "PARAMETER_KEYS", "POWER_KEYS",
           "is_extra_key", "check_keys"]

#: Free-text keys every table may hold (where the numbers come from, remarks).
FREE_TEXT_KEYS = ("source", "notes")

#: A key of the user's own starts with this: kept, and ignored by the model.
USER_KEY_PREFIX = "x_"

#: Keys of the top level of a vehicle file (the tables among them checked by their own lists).
TOP_LEVEL_KEYS = ("name", "description", "mass", "gravity", "inertia", "parameters", "damping", "electrical",
                  "thruster", "actuator", "wind", "power")

#: Keys of a ``[[thruster]]`` table.
THRUSTER_KEYS = ("position", "direction", "reaction_torque", "min_thrust", "max_thrust", "name", "electrical")

#: Keys of a ``[parameters]`` entry written as a table (``arm = { value = 0.28, unit = "m" }``).
PARAMETER_KEYS = ("value", "unit", "symbol", "range", "description", "source")

#: Keys of a vehicle file's ``[power]`` table (numbers or expressions of the parameters) and their units.
POWER_KEYS = MappingProxyType({"battery_energy": "J", "supply_efficiency": "-", "avionics_power": "W",
                               "source": ""})


def is_extra_key(key):
    """True for a key every table may hold: a free-text one or one of the user's own (``x_...``).

    Parameters
    ----------
    key : object
        A key of a vehicle file's table.

    Returns
    -------
    bool

    >>> is_extra_key("x_batch"), is_extra_key("notes"), is_extra_key("max_thust")
    (True, True, False)
    """
    return key in FREE_TEXT_KEYS or (isinstance(key, str) and key.startswith(USER_KEY_PREFIX))


def check_keys(table, known, where):
    """Refuse a key of `table` that is not in `known`, free text or the user's own.

    Parameters
    ----------
    table : mapping
        The table as read from the file.
    known : sequence of str, or mapping of str to unit
        Its keys (a mapping's non-empty units are shown in the message).
    where : str
        How the table is named in the message (``"thruster 2"``, ``"[wind]"``).

    Raises
    ------
    VehicleFileError
        For the first unknown key, in one line: the nearest known key
        (:func:`difflib.get_close_matches`) and the allowed keys.
    """
    for key in table:
        if key in known or is_extra_key(key):
            continue
        names = list(dict.fromkeys([*known, *FREE_TEXT_KEYS]))
        close = difflib.get_close_matches(str(key), names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        units = known if isinstance(known, (dict, MappingProxyType)) else {}
        allowed = ", ".join(f"{k} ({units[k]})" if units.get(k) else k for k in names)
        raise VehicleFileError(f"{where}: unknown key {key!r}{hint}; allowed: {allowed}, "
                               f"or your own keys starting with {USER_KEY_PREFIX}")
