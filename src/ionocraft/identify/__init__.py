"""System identification: from flight logs (and thrust-stand data) back to the vehicle file.

The package is callable: ``ionocraft.identify(vehicle, log, estimate=[...])``
is :func:`ionocraft.identify.fit.identify`.

:func:`identify` fits vehicle parameters, inertias, thrust gains and offsets,
damping and initial states to a flight log (:mod:`~ionocraft.identify.log`)
by an equation-error start and an output-error fit through the one simulation
engine (:mod:`~ionocraft.identify.fit`), with standard errors, bootstrap
intervals and the combinations the log cannot separate;
:mod:`~ionocraft.identify.validate` replays the identified vehicle against
logs and writes its vehicle file; :mod:`~ionocraft.identify.design` designs a
D-optimal thrust input; :mod:`~ionocraft.identify.bench` fits thrust-stand data.
"""

from __future__ import annotations

import sys
import types

from .. import lazy_exports

_WHERE = {
    "identify": "fit", "IdentifyResult": "fit", "read_log": "log", "FlightLog": "log", "estimands": "plant",
    "replay": "plant", "validate": "validate", "write_vehicle_file": "validate", "design_input": "design",
    "fit_thrust_stand": "bench", "identify_many": "many",
}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)


class _CallablePackage(types.ModuleType):
    """This package, callable: ``ionocraft.identify(vehicle, log, estimate=[...])`` runs :func:`identify`."""

    def __call__(self, *args, **kwargs):
        return self.__getattr__("identify")(*args, **kwargs)


sys.modules[__name__].__class__ = _CallablePackage
