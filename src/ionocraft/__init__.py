"""ionocraft: design, analyze, control and simulate electrohydrodynamic aerial vehicles.

The package implements the system of "Controllability of an
Electrohydrodynamic Aerial Vehicle Using Angled Thrusters" and goes past it.
Submodules are imported lazily, so ``import ionocraft`` is cheap; the names
below are available as attributes.  The package is layered (see
``docs/architecture.md``): ``model`` (states, vehicle files, thrusters,
dynamics, trim, linearization), ``analysis`` (controllability, authority, Lie
brackets, sizing, tilt, the paper), ``control`` (LQR, the control law,
maneuvers), ``simulation``, ``sweep`` and ``report``, over the base modules
``errors``, ``units`` and ``io`` (files, provenance, progress).  The flat module
names of ionocraft 0.2 (``ionocraft.vehicle``, ``ionocraft.authority``, ...)
still import, with a :class:`DeprecationWarning` naming the new module.

>>> import ionocraft
>>> v = ionocraft.load_vehicle("paper-ehdav", {"alpha": 0.3})
>>> A, B = ionocraft.jacobians(v)
>>> ionocraft.controllability(A, B).rank
12
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__version__ = "0.2.0"

_EXPORTS = {
    "errors": ("IonocraftError", "VehicleError", "VehicleFileError", "ParameterError",
               "HoverInfeasibleError", "UncontrollableError"),
    "model.states": ("STATE_NAMES", "STATE_UNITS", "N_STATES", "state_index", "input_names"),
    "model.vehicle": ("Vehicle", "Thruster", "Parameter", "load_vehicle", "vehicle_from_spec",
                      "available_presets"),
    "model.dynamics": ("MODELS", "state_derivative", "vehicle_derivative"),
    "model.airframe": ("rotation_body_to_world",),
    "model.trim": ("hover_trim", "HoverTrim"),
    "model.linearization": ("jacobians", "linearize", "symbolic_linearization"),
    "analysis.linear_controllability": ("kalman_matrix", "controllability", "pbh_test",
                                        "kalman_decomposition", "rank_conditions"),
    "analysis.summary": ("analyze",),
}
#: ionocraft 0.2's flat modules -> the module(s) that now hold their names.
MOVED_MODULES = {
    "outputs": ("io.outputs",), "progress": ("io.progress",),
    "states": ("model.states",), "expressions": ("model.expressions",), "thruster": ("model.thruster",),
    "vehicle": ("model.vehicle",), "dynamics": ("model.dynamics", "model.airframe"), "trim": ("model.trim",),
    "linearization": ("model.linearization",),
    "linear_controllability": ("analysis.linear_controllability",), "gramian": ("analysis.gramian",),
    "wrench_set": ("analysis.wrench_set",), "authority": ("analysis.authority",),
    "lie": ("analysis.lie", "analysis.control_affine", "analysis.taylor", "analysis.lyndon"),
    "conserved": ("analysis.conserved",), "sizing": ("analysis.sizing",), "fitting": ("analysis.fitting",),
    "tilt": ("analysis.tilt",), "paper": ("analysis.paper",),
    "batch": ("model.vehicle", "model.trim", "model.linearization", "analysis.linear_controllability"),
    "lqr": ("control.lqr",), "maneuvers": ("control.schedule", "control.planner", "simulation.maneuvers"),
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Import ``ionocraft.<old name>`` as a view of the module(s) that now hold it, with a warning."""

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, name = fullname.partition(".")
        if prefix != __name__ or name not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, _MovedModuleLoader(MOVED_MODULES[name]))


class _MovedModuleLoader(importlib.abc.Loader):
    def __init__(self, homes):
        self.homes = [f"{__name__}.{home}" for home in homes]

    def create_module(self, spec):
        warnings.warn(f"{spec.name} moved to {' and '.join(self.homes)}; import it from there",
                      DeprecationWarning, stacklevel=2)   # warn() skips importlib's frames: the importing line
        if len(self.homes) == 1:
            return importlib.import_module(self.homes[0])
        return None

    def exec_module(self, module):
        if len(self.homes) == 1:
            return
        homes = [importlib.import_module(home) for home in self.homes]

        def __getattr__(name):
            for home in homes:
                if hasattr(home, name):
                    return getattr(home, name)
            raise AttributeError(f"module {module.__name__!r} has no attribute {name!r}")

        module.__getattr__ = __getattr__
        module.__all__ = [n for home in homes for n in getattr(home, "__all__", ())]


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())

_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE) + ["__version__"]


def lazy_exports(package, where, names):
    """``__getattr__`` and ``__dir__`` for a package whose names are imported on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    where : mapping of str to str
        Name -> the submodule (relative to `package`) that defines it.
    names : list of str
        What ``dir(package)`` lists.

    Returns
    -------
    tuple of (callable, callable)
    """
    def __getattr__(name):
        if name in where:
            module = sys.modules[package]
            value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
            setattr(module, name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return names

    return __getattr__, __dir__


__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__ + ["identify"])
_lazy_getattr = __getattr__


def __getattr__(name):
    """The lazy names, and ``identify``: the identification package, itself callable
    (``ionocraft.identify(vehicle, log, estimate=[...])`` is :func:`ionocraft.identify.fit.identify`)."""
    if name == "identify":
        return importlib.import_module(f"{__name__}.identify")
    return _lazy_getattr(name)
