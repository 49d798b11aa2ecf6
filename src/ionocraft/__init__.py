"""ionocraft: design, analyze, control and simulate electrohydrodynamic aerial vehicles.

The package implements the system of "Controllability of an
Electrohydrodynamic Aerial Vehicle Using Angled Thrusters" and goes past it.
Submodules are imported lazily, so ``import ionocraft`` is cheap; the names
below are available as attributes.

>>> import ionocraft
>>> v = ionocraft.load_vehicle("paper-ehdav", {"alpha": 0.3})
>>> A, B = ionocraft.jacobians(v)
>>> ionocraft.controllability(A, B).rank
12
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0"

_EXPORTS = {
    "errors": ("IonocraftError", "VehicleError", "VehicleFileError", "ParameterError",
               "HoverInfeasibleError", "UncontrollableError"),
    "states": ("STATE_NAMES", "STATE_UNITS", "N_STATES", "state_index", "input_names"),
    "vehicle": ("Vehicle", "Thruster", "Parameter", "load_vehicle", "vehicle_from_spec",
                "available_presets"),
    "dynamics": ("MODELS", "state_derivative", "vehicle_derivative", "rotation_body_to_world"),
    "trim": ("hover_trim", "HoverTrim"),
    "linearization": ("jacobians", "linearize", "symbolic_linearization"),
    "linear_controllability": ("kalman_matrix", "controllability", "pbh_test", "kalman_decomposition",
                        "rank_conditions"),
    "analysis": ("analyze",),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE) + ["__version__"]


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ionocraft' has no attribute {name!r}")


def __dir__():
    return __all__
