"""The model layer: what a vehicle is and how it moves.

- :mod:`~ionocraft.model.states`: the 12 states (names, units, frames) and the input names.
- :mod:`~ionocraft.model.expressions`: the safe expression language of vehicle files (one evaluator for
  floats, arrays of designs and SymPy).
- :mod:`~ionocraft.model.thruster`: EHD thruster laws (Townsend corona current, thrust from current and
  voltage, supply limits).
- :mod:`~ionocraft.model.vehicle`: vehicle files (TOML) parsed and validated into arrays for n designs;
  a :class:`~ionocraft.model.vehicle.Vehicle` is the n = 1 view. Thrusters (position, direction, limits)
  give the allocation matrix.
- :mod:`~ionocraft.model.schema`: the keys each table of a vehicle file may hold (the user's own ``x_...``
  keys and ``source`` / ``notes`` in every table); any other key is refused on load, with the nearest one.
- :mod:`~ionocraft.model.airframe`: rotation body -> world and Euler-rate kinematics (NumPy, SymPy and
  compiled backends from one source).
- :mod:`~ionocraft.model.dynamics`: the paper's model and the rigid-body model, from one source.
- :mod:`~ionocraft.model.trim`: hover trim (one design or n).
- :mod:`~ionocraft.model.linearization`: exact hover Jacobians A, B (one design or n) and the symbolic ones.

This layer imports only the base (:mod:`ionocraft.errors`, :mod:`ionocraft.units`, :mod:`ionocraft.io`).
"""
