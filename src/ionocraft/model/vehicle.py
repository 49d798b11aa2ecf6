"""One model of a vehicle: a rigid body carrying thrusters.

A :class:`Vehicle` is rigid-body data (mass, gravity, principal inertia,
damping) plus N :class:`Thruster` objects, each with a body-frame position,
a unit thrust direction, a reaction-torque coefficient and thrust limits.
Everything the analysis needs about actuation follows from the 6 x N
:meth:`Vehicle.allocation_matrix`, which maps thrusts (N) to the body wrench
``[force_x, force_y, force_z, torque_roll_x, torque_pitch_y, torque_yaw_z]``
(N, N m; torque about the centre of mass).  The paper's quadcopter and EHDAV
are presets of this model (``presets/*.toml``), not special code paths.

Vehicle files are TOML; a key that a table does not know is refused on load
(:func:`check_vehicle_keys`; the user's own ``x_...`` keys and ``source`` /
``notes`` are allowed everywhere, :mod:`ionocraft.model.schema`).  Any number
in them may be an expression of the vehicle's ``[parameters]`` (see
:mod:`ionocraft.model.expressions`), so a preset
can be re-evaluated with new parameter values (``--set alpha=0``) and can be
turned into SymPy expressions of its parameters (:meth:`Vehicle.symbolic`).
A parameter's own value may be an expression of other parameters (a derived
parameter, such as ``arm = { value = "2*half_arm" }``): it follows them
when they are overridden, unless it is overridden itself.  The principal
moments of inertia must be a rigid body's (triangle inequalities, see
:func:`inertia_triangle_violations`).

One parse and validation serves one design and many: :func:`batch_vehicles`
evaluates the file over arrays of parameter values into a
:class:`BatchVehicles` (every check a mask, an invalid design keeps the
message the single-design API raises), and :func:`vehicle_from_spec` is the
same code with n = 1, evaluated with plain floats, its first error raised.
The allocation column (:func:`wrench_column`) is written once for floats,
arrays and SymPy.

>>> v = load_vehicle("paper-ehdav", {"alpha": 0.0})
>>> v.n_thrusters, v.allocation_matrix().shape
(4, (6, 4))
>>> round(v.parameters["alpha"].value, 3)
0.0
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from types import MappingProxyType

import numpy as np

from ..errors import IonocraftError, ParameterError, VehicleError, VehicleFileError
from ..io.outputs import jsonable
from ..io.reprs import compact_repr
from ..io.reprs import short_repr as _short_repr
from .actuators import ACTUATOR_KEYS
from .environment import WIND_KEYS
from .expressions import CONSTANTS, evaluate, evaluate_array, names_in
from .schema import PARAMETER_KEYS, POWER_KEYS, THRUSTER_KEYS, TOP_LEVEL_KEYS, check_keys, is_extra_key
from .states import DAMPING_NAMES
from .thruster import (
    BETA_IDEAL,
    DEFAULT_MOBILITY,
    ELECTRICAL_KEYS,
    LOSS_FACTORS,
    ThrusterElectrics,
    electrical_violations,
    max_thrust_from_supply,
    thrust_coefficient,
)

__all__ = [
    "Parameter",
    "Thruster",
    "Vehicle",
    "SymbolicVehicle",
    "BatchVehicles",
    "load_vehicle",
    "vehicle_from_spec",
    "batch_vehicles",
    "distinct_rows",
    "vehicle_identity",
    "wrench_column",
    "available_presets",
    "preset_path",
    "parse_assignments",
    "read_toml",
    "check_vehicle_keys",
    "DEFAULT_GRAVITY",
    "INERTIA_RTOL",
    "inertia_triangle_violations",
]

#: Standard gravity used when a vehicle file gives none (m/s^2).
DEFAULT_GRAVITY = 9.81

#: Relative tolerance of the triangle inequalities of the principal moments
#: of inertia (``J_z <= (J_x + J_y) (1 + INERTIA_RTOL)`` and the two others).
#: Flat-plate inertia sits exactly on the bound; measured inertias carry a few
#: per cent of error (the Crazyflie values of the paper-quadcopter preset,
#: Landry 2015, exceed it by 1.05 %), hence 2 %, not rounding only.
INERTIA_RTOL = 0.02

_TOP_KEYS_NUMERIC = ("mass", "gravity")
_IMPLICIT_UNITS = {"mass": "kg", "gravity": "m/s^2"}
_IMPLICIT_SYMBOLS = {"mass": "m", "gravity": "g"}


@dataclass(frozen=True)
class Parameter:
    """A named, overridable number of a vehicle description.

    Attributes
    ----------
    name : str
        Name used in ``--set NAME=VALUE`` and in expressions.
    value : float
        Current value, in `unit`.
    unit : str
        Unit of the value (SI), for display.
    description : str
        What the parameter is.
    symbol : str
        Name of the SymPy symbol on the symbolic route (for example ``l`` for
        ``arm``).
    lower, upper : float or None
        Open interval the value must lie in (``lower < value < upper``).
    source : str
        Where the default value comes from.
    expression : str or None
        For a derived parameter (its file value is an expression of other
        parameters, such as ``"2*b"``): that expression, which it follows
        when those parameters change.  None for a plain number and for a
        derived parameter that was overridden (``--set``), which then keeps
        its given value.
    """

    name: str
    value: float
    unit: str = ""
    description: str = ""
    symbol: str = ""
    lower: float | None = None
    upper: float | None = None
    source: str = ""
    expression: str | None = None

    def check(self, value):
        """Raise :class:`~ionocraft.errors.ParameterError` if `value` is outside the open range."""
        if self.lower is not None and not value > self.lower:
            raise ParameterError(self._range_message(value))
        if self.upper is not None and not value < self.upper:
            raise ParameterError(self._range_message(value))

    def _range_message(self, value):
        unit = f" {self.unit}" if self.unit else ""
        if self.upper is None:
            allowed = f"> {self.lower:.6g}{unit}"
        elif self.lower is None:
            allowed = f"< {self.upper:.6g}{unit}"
        else:
            allowed = f"strictly between {self.lower:.6g} and {self.upper:.6g}{unit}"
        derived = f" (= {self.expression})" if self.expression is not None else ""
        return f"parameter {self.name} = {value:.6g}{unit}{derived} is out of range: it must be {allowed}"


@dataclass(frozen=True, eq=False)
class Thruster:
    """One thruster of a vehicle.

    Attributes
    ----------
    position : numpy.ndarray, shape (3,)
        Point of application in the body frame (m), relative to the centre of mass.
    direction : numpy.ndarray, shape (3,)
        Unit thrust direction in the body frame (normalized on load).
    reaction_torque : float
        Torque about `direction` per unit thrust (N m / N): a rotor's drag
        torque, its sign the spin direction; 0 for an ion thruster.
    min_thrust, max_thrust : float
        Thrust limits (N).  An ion thruster only pushes: ``min_thrust = 0``.
    name : str
        Label for tables and plots.
    extra : mapping
        The thruster table's keys that the model does not read: the free-text
        ``source`` and ``notes`` and the user's own keys ``x_...`` (any other
        key is refused on load, see :mod:`ionocraft.model.schema`).
    electrical : ionocraft.model.thruster.ThrusterElectrics or None
        Gap, Townsend coefficients, loss factor, mobility and supply limit,
        from the vehicle's ``[electrical]`` table and/or this thruster's
        ``electrical`` table (None when the file gives neither).  When the
        thruster table has no ``max_thrust``, it is the thrust at
        ``max_voltage``.
    """

    position: np.ndarray
    direction: np.ndarray
    reaction_torque: float = 0.0
    min_thrust: float = 0.0
    max_thrust: float = math.inf
    name: str = ""
    extra: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    electrical: object = None

    def wrench_per_thrust(self):
        """Body wrench (force N, torque N m) produced by 1 N of this thruster's thrust."""
        return np.array(wrench_column(self.position, self.direction, self.reaction_torque))


@dataclass(frozen=True, eq=False)
class Vehicle:
    """A rigid body with thrusters; see the module docstring.

    Attributes
    ----------
    name : str
        Vehicle name.
    mass : float
        Mass (kg), > 0.
    gravity : float
        Gravitational acceleration (m/s^2), > 0, along -z of the world frame.
    inertia : numpy.ndarray, shape (3,)
        Principal moments of inertia (kg m^2) about body x (roll), y (pitch)
        and z (yaw).  The paper's J2, J1, J3.
    damping : numpy.ndarray, shape (6,)
        Linear damping coefficients, order :data:`ionocraft.model.states.DAMPING_NAMES`:
        world-frame x, y, z (N s/m), then roll, pitch, yaw (N m s/rad).
    thrusters : tuple of Thruster
    parameters : mapping of str to Parameter
        The overridable parameters and their current values.
    description : str
    source : str or None
        Preset name or path the vehicle was loaded from.
    spec : mapping
        The parsed vehicle file, kept so the vehicle can be re-evaluated with
        other parameter values (:meth:`with_parameters`).
    """

    name: str
    mass: float
    gravity: float
    inertia: np.ndarray
    damping: np.ndarray
    thrusters: tuple
    parameters: MappingProxyType
    description: str = ""
    source: str | None = None
    spec: MappingProxyType = field(default_factory=lambda: MappingProxyType({}), repr=False)

    def __repr__(self):
        """One line: name, thrusters, mass and the parameters that differ from the file's (``describe()``:
        everything)."""
        try:
            overrides = vehicle_identity(self)["overrides"]
        except Exception:            # a vehicle built by hand, without a file to compare with
            overrides = {}
        said = "" if not overrides else "overrides {" + ", ".join(
            f"{k!r}: {v:.6g}" for k, v in overrides.items()) + "}"
        return _short_repr(self, repr(self.name), f"{self.n_thrusters} thrusters", f"mass {self.mass:.3g} kg", said)

    @property
    def n_thrusters(self):
        """Number of thrusters N."""
        return len(self.thrusters)

    @property
    def weight(self):
        """Weight m g (N)."""
        return self.mass * self.gravity

    @property
    def thrust_limits(self):
        """Array (N, 2) of [min_thrust, max_thrust] per thruster (N)."""
        return np.array([[t.min_thrust, t.max_thrust] for t in self.thrusters], dtype=float)

    @property
    def parameter_values(self):
        """Dict of parameter name to current value (every parameter, derived ones included)."""
        return {name: p.value for name, p in self.parameters.items()}

    @property
    def defining_values(self):
        """Dict of parameter name to value for the parameters that are not derived.

        These are the values that, given as overrides to
        :func:`vehicle_from_spec` with :attr:`spec`, rebuild this vehicle:
        every plain (or overridden) parameter, but not the derived ones that
        follow their expression (``Parameter.expression`` not None), so that
        they keep following it when a parameter they depend on changes
        (:meth:`with_parameters`).
        """
        return {name: p.value for name, p in self.parameters.items() if p.expression is None}

    def allocation_matrix(self):
        """The 6 x N matrix from thrusts (N) to body wrench (N, N m).

        Rows: ``force_x, force_y, force_z, torque_roll_x, torque_pitch_y,
        torque_yaw_z`` (body frame, torque about the centre of mass).
        Column i is ``[d_i; r_i x d_i + k_i d_i]`` for position r_i, direction
        d_i and reaction-torque coefficient k_i.

        >>> v = load_vehicle("paper-quadcopter")
        >>> v.allocation_matrix()[2]
        array([1., 1., 1., 1.])
        """
        cached = self.__dict__.get("_allocation")
        if cached is None:
            rows = self._thruster_rows()
            cached = np.stack(wrench_column(rows["position"].T, rows["direction"].T, rows["reaction_torque"]))
            cached.flags.writeable = False
            self.__dict__["_allocation"] = cached      # the vehicle is immutable: compute once
        return cached.copy()

    def _thruster_rows(self):
        """This vehicle's numbers in the arrays of :class:`BatchVehicles` (one design, leading axis dropped)."""
        th = self.thrusters
        rows = dict(mass=self.mass, gravity=self.gravity, inertia=self.inertia, damping=self.damping,
                    position=np.array([t.position for t in th], dtype=float).reshape(-1, 3),
                    direction=np.array([t.direction for t in th], dtype=float).reshape(-1, 3),
                    reaction_torque=np.array([t.reaction_torque for t in th], dtype=float),
                    min_thrust=np.array([t.min_thrust for t in th], dtype=float),
                    max_thrust=np.array([t.max_thrust for t in th], dtype=float))
        rows["electrical"] = {k: np.array([getattr(t.electrical, k) if t.electrical is not None else np.nan
                                           for t in th]) for k in (*ELECTRICAL_KEYS, "max_thrust")}
        return rows

    def identity(self):
        """What identifies this vehicle in a provenance record: see :func:`vehicle_identity`."""
        return vehicle_identity(self)

    def with_parameters(self, values=None, **kwargs):
        """A new vehicle with some parameters set to new values.

        Parameters
        ----------
        values : mapping, optional
            Parameter name to value (number or expression string).
        **kwargs
            More name=value pairs (for names that are Python identifiers).

        Returns
        -------
        Vehicle
            Derived parameters that are not in `values` follow the new
            values of the parameters they are defined from; one that is in
            `values` takes that value.

        Raises
        ------
        ParameterError
            For an unknown name, a non-numeric value, or a value out of range.
        """
        merged = dict(self.defining_values)
        new = dict(values or {})
        new.update(kwargs)
        _check_names(new, self.parameters)
        merged.update(new)
        return vehicle_from_spec(self.spec, merged, source=self.source)     # the same (read-only) file content

    def with_thrusters(self, thrusters):
        """A copy of this vehicle with another tuple of thrusters."""
        return replace(self, thrusters=tuple(thrusters))

    def symbolic(self, keep_numeric=()):
        """The vehicle with its parameters as SymPy symbols.

        Parameters
        ----------
        keep_numeric : iterable of str, optional
            Parameters to substitute by their current value instead of a symbol.

        Returns
        -------
        SymbolicVehicle
            A derived parameter (``Parameter.expression`` not None) is its
            expression in the other parameters' symbols, not a symbol of its
            own, so derivatives through it are right.
        """
        return _symbolic_vehicle(self, set(keep_numeric))

    def describe(self):
        """A short multi-line text description (parameters and thrusters)."""
        lines = [f"vehicle {self.name}" + (f" ({self.source})" if self.source else "")]
        if self.description:
            lines.append(f"  {self.description}")
        lines.append(f"  mass {self.mass:.6g} kg, gravity {self.gravity:.6g} m/s^2, "
                     f"inertia roll/pitch/yaw {', '.join(f'{j:.4g}' for j in self.inertia)} kg m^2")
        if np.any(self.damping):
            lines.append("  damping " + ", ".join(f"{n} {d:.3g}" for n, d in zip(DAMPING_NAMES, self.damping)))
        for name, p in self.parameters.items():
            unit = f" {p.unit}" if p.unit else ""
            desc = f"  ({p.description})" if p.description else ""
            derived = f" (= {p.expression})" if p.expression is not None else ""
            lines.append(f"  parameter {name} = {p.value:.6g}{unit}{derived}{desc}")
        for i, t in enumerate(self.thrusters):
            pos = ", ".join(f"{c:+.4g}" for c in t.position)
            dirn = ", ".join(f"{c:+.4f}" for c in t.direction)
            lines.append(f"  thruster {i + 1}: position [{pos}] m, direction [{dirn}], "
                         f"reaction {t.reaction_torque:+.4g} N m/N, thrust [{t.min_thrust:.4g}, {t.max_thrust:.4g}] N")
            e = t.electrical
            if e is not None:
                lines.append(f"    electrical: gap {e.gap:.4g} m, onset {e.onset_voltage:.5g} V, "
                             f"C {e.townsend_C:.4g} A/V^2, beta {e.beta:.3g}, mobility {e.mobility:.3g} "
                             f"m^2/(V s), max {e.max_voltage:.5g} V")
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class SymbolicVehicle:
    """SymPy view of a vehicle: every quantity as an expression of its parameter symbols.

    Attributes
    ----------
    mass, gravity : sympy.Expr
    inertia : list of sympy.Expr
        About body x (roll), y (pitch), z (yaw).
    damping : list of sympy.Expr
        Order :data:`ionocraft.model.states.DAMPING_NAMES`.
    allocation : sympy.Matrix, shape (6, N)
    symbols : dict
        Parameter name to SymPy symbol.
    min_thrust, max_thrust : list of sympy.Expr
    """

    __repr__ = compact_repr

    mass: object
    gravity: object
    inertia: list
    damping: list
    allocation: object
    symbols: dict
    min_thrust: list
    max_thrust: list


# --------------------------------------------------------------------------- loading

def available_presets():
    """Names of the vehicle presets shipped with the package.

    >>> "paper-ehdav" in available_presets()
    True
    """
    folder = resources.files("ionocraft") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def preset_path(name):
    """Path of a preset's TOML file.

    Parameters
    ----------
    name : str
        Preset name, see :func:`available_presets`.

    Returns
    -------
    importlib.resources.abc.Traversable

    Raises
    ------
    VehicleFileError
        If there is no such preset.
    """
    folder = resources.files("ionocraft") / "presets"
    path = folder / f"{name}.toml"
    if not path.is_file():
        raise VehicleFileError(
            f"unknown vehicle {name!r}: presets are {', '.join(available_presets())}, "
            "or give the path of a .toml file"
        )
    return path


def read_toml(path, label, what="vehicle file", error=VehicleFileError):
    """The tables of a TOML file; a missing, unreadable or malformed one raises `error` with one line.

    Parameters
    ----------
    path : str or os.PathLike
    label : str
        How the file is named in the message.
    what : str, optional
        What the file is (``"vehicle file"``, ``"system file"``).
    error : type, optional
        The exception raised (default :class:`~ionocraft.errors.VehicleFileError`).

    Returns
    -------
    dict
    """
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise error(f"{what} {label} not found") from None
    except IsADirectoryError:
        raise error(f"{what} {label} is a directory, not a TOML file") from None
    except PermissionError:
        raise error(f"{what} {label} cannot be read (permission denied)") from None
    except UnicodeDecodeError:
        raise error(f"{what} {label} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {label} is not valid TOML: {exc}") from None


def load_vehicle(vehicle, overrides=None):
    """Load a vehicle from a preset name or a TOML file path.

    Parameters
    ----------
    vehicle : str, os.PathLike or Vehicle
        A preset name (see :func:`available_presets`), the path of a vehicle
        TOML file, or a :class:`Vehicle` (returned with the overrides applied).
    overrides : mapping, optional
        Parameter name to new value (number, or expression string such as
        ``"10*deg"``), as given by ``--set NAME=VALUE``.

    Returns
    -------
    Vehicle

    Raises
    ------
    VehicleFileError
        Unknown preset, missing file, malformed TOML, a key a table does not know
        (:func:`check_vehicle_keys`) or another schema error.
    VehicleError
        Physically invalid data (mass <= 0, max_thrust < min_thrust, ...).
    ParameterError
        Unknown override name, non-numeric value, value out of range.
    """
    if isinstance(vehicle, Vehicle):
        return vehicle.with_parameters(overrides) if overrides else vehicle
    text = os.fspath(vehicle)
    looks_like_path = text.endswith(".toml") or os.sep in text or "/" in text
    if not looks_like_path and text in available_presets():
        path, label = preset_path(text), f"preset {text!r}"
        source = text
    elif looks_like_path or os.path.exists(text):
        path, label, source = text, repr(text), text
    else:
        raise VehicleFileError(
            f"unknown vehicle {text!r}: presets are {', '.join(available_presets())}, "
            "or give the path of a .toml file"
        )
    spec = read_toml(path, label)
    try:
        return vehicle_from_spec(spec, overrides, source=source)
    except VehicleFileError as exc:
        raise VehicleFileError(f"{label}: {exc}") from None
    except VehicleError as exc:
        raise VehicleError(f"{label}: {exc}") from None


#: What the ``NAME`` of each command-line option parsed by :func:`parse_assignments` is.
_ASSIGNED = {"--set": "parameter", "--state": "state", "--initial": "state", "--reference": "state",
             "--q": "state", "--sensor-noise": "state", "--damping": "axis"}


def parse_assignments(items, option="--set"):
    """Parse ``NAME=VALUE`` strings (from ``--set``, or the command-line `option` named) into a dict.

    Values stay strings; they are evaluated (as numbers or safe expressions)
    when the vehicle is built.

    Parameters
    ----------
    items : iterable of str
        Strings of the form ``NAME=VALUE``.
    option : str, optional
        The option named in the error message (default ``--set``).

    Returns
    -------
    dict

    Raises
    ------
    ParameterError
        For an item without ``=``, with an empty name or value, or a name
        given twice (the last value does not silently win).

    >>> parse_assignments(["alpha=0.2", "mass = 1e-4"])
    {'alpha': '0.2', 'mass': '1e-4'}
    >>> parse_assignments(["alpha=0.1", "alpha=0.2"])
    Traceback (most recent call last):
    ...
    ionocraft.errors.ParameterError: --set alpha given twice (0.1, 0.2): give each parameter once
    """
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ParameterError(f"{option} expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name, value = name.strip(), value.strip()
        if not name or not value:
            raise ParameterError(f"{option} expects NAME=VALUE, got {item!r}")
        if name in out:
            noun = _ASSIGNED.get(option, "name")
            raise ParameterError(f"{option} {name} given twice ({out[name]}, {value}): give each {noun} once")
        out[name] = value
    return out


# --------------------------------------------------------------------------- building

def _require_table(spec, key, where):
    value = spec.get(key, {})
    if not isinstance(value, dict):
        raise VehicleFileError(f"{where}{key} must be a table")
    return value


def _parse_parameters(spec):
    """Declared [parameters] plus implicit ones (numeric top-level mass and gravity).

    A parameter whose value is an expression of other parameters is derived:
    its ``expression`` is kept and its value is NaN here (resolved, in
    dependency order, by :func:`_designs`).  Unknown names and cycles
    are refused here, whatever the overrides.
    """
    table = _require_table(spec, "parameters", "")
    params = {}
    raws = {}
    for name, entry in table.items():
        if not name.isidentifier():
            raise VehicleFileError(f"parameter name {name!r} is not a valid identifier")
        if isinstance(entry, dict):
            if "value" not in entry:
                raise VehicleFileError(f"parameter {name!r} has no 'value'")
            raw = entry["value"]
            lower = upper = None
            if "range" in entry:
                rng = entry["range"]
                if not (isinstance(rng, list) and len(rng) == 2):
                    raise VehicleFileError(f"parameter {name!r}: range must be [lower, upper]")
                lower, upper = (_range_bound(r, name) for r in rng)
            meta = dict(unit=str(entry.get("unit", "")), description=str(entry.get("description", "")),
                        symbol=str(entry.get("symbol", name)), lower=lower, upper=upper,
                        source=str(entry.get("source", "")))
        else:
            raw = entry
            meta = dict(symbol=name)
        raws[name] = raw
        params[name] = Parameter(name=name, value=math.nan, **meta)
    for key in _TOP_KEYS_NUMERIC:
        raw = spec.get(key, DEFAULT_GRAVITY if key == "gravity" else None)
        if not _is_number(raw):
            continue
        if key in params:
            raise VehicleFileError(
                f"{key} is both a number ({raw}) and a declared parameter; "
                f"write {key} = \"{key}\" to use the parameter")
        params[key] = Parameter(name=key, value=float(raw), unit=_IMPLICIT_UNITS[key],
                                symbol=_IMPLICIT_SYMBOLS[key], lower=0.0)
    known = set(params)
    for name, raw in raws.items():
        try:
            used = names_in(raw)
        except ParameterError as exc:
            raise VehicleFileError(f"parameter {name!r}: {exc}") from None
        unknown = sorted(used - known - set(CONSTANTS))
        if unknown:
            names = ", ".join(sorted(known | set(CONSTANTS)))
            raise VehicleFileError(f"parameter {name!r}: unknown name {unknown[0]!r} in {raw!r}; "
                                   f"known names: {names}")
        if used & known:          # derived: resolved in dependency order
            params[name] = replace(params[name], expression=raw.strip())
            continue
        try:
            value = evaluate(raw, {})
        except ParameterError as exc:
            raise VehicleFileError(f"parameter {name!r}: {exc}") from None
        params[name] = replace(params[name], value=value)
    _parameter_order(params)      # refuse cycles now, whatever the overrides
    return params


def _dependencies(p, params):
    """Names of the parameters a (derived) parameter's expression uses."""
    return names_in(p.expression) & set(params) if p.expression is not None else set()


def _parameter_order(params):
    """Parameter names in dependency order: every derived parameter after those it uses.

    Parameters
    ----------
    params : mapping of str to Parameter
        A derived parameter (``expression`` not None) depends on the
        parameters its expression names.

    Returns
    -------
    list of str
        The names, in file order where dependencies allow.

    Raises
    ------
    VehicleFileError
        If derived parameters refer to each other in a cycle (or one to itself).
    """
    order, done, path = [], set(), []

    def visit(name):
        if name in done:
            return
        if name in path:
            cycle = path[path.index(name):] + [name]
            where = "; ".join(f"{n} = {params[n].expression!r}" for n in dict.fromkeys(cycle))
            raise VehicleFileError(
                f"parameters defined in a cycle: {' -> '.join(cycle)} ({where}); "
                "give one of them a number")
        path.append(name)
        for dep in sorted(_dependencies(params[name], params)):
            visit(dep)
        path.pop()
        done.add(name)
        order.append(name)

    for name in params:
        visit(name)
    return order


def _range_bound(raw, name):
    if isinstance(raw, str) and raw.strip().lstrip("+-") in ("inf", "infinity"):
        return None
    try:
        return evaluate(raw, {})
    except ParameterError as exc:
        raise VehicleFileError(f"parameter {name!r} range: {exc}") from None


def _is_number(raw):
    return isinstance(raw, (int, float)) and not isinstance(raw, bool)


def _top_field(spec, key, params):
    """A top-level numeric field as an expression: implicit parameters refer to themselves."""
    raw = spec.get(key, DEFAULT_GRAVITY if key == "gravity" else None)
    return key if _is_number(raw) and key in params else raw


def _check_names(values, params):
    unknown = [n for n in values if n not in params]
    if unknown:
        valid = ", ".join(params) if params else "(none)"
        raise ParameterError(f"unknown parameter {unknown[0]!r}; this vehicle's parameters are: {valid}")


#: The magnitudes (SI) a vehicle's numbers may have, 0 and an infinite max_thrust apart.  Outside them
#: the analyses leave double precision: a tilt of 1e-310 rad (a denormal) or a mass of 1e-300 kg made
#: the controllability staircase and the Riccati solvers fail to converge (NumPy's LinAlgError), and
#: their squares and inverses overflow.  The vehicles modelled here are 1e-12 to 1e6 in every unit.
MAGNITUDES = (1e-30, 1e30)


def _outside_magnitudes(arr):
    """Per value: nonzero and finite with a magnitude outside :data:`MAGNITUDES` (NaN and inf are not judged)."""
    a = np.abs(np.asarray(arr, dtype=float))
    with np.errstate(invalid="ignore"):
        return (a > 0) & np.isfinite(a) & ((a < MAGNITUDES[0]) | (a > MAGNITUDES[1]))


def _magnitude_message(what, value, unit=""):
    unit = f" {unit}" if unit else ""
    lo, hi = MAGNITUDES
    size = "small" if abs(float(value)) < lo else "large"
    return (f"{what} = {float(value):.6g}{unit} is too {size} for the numerics: give 0 or a magnitude between "
            f"{lo:g} and {hi:g}{unit}")


def _override_error(name, raw):
    return ParameterError(f"parameter {name}: {raw!r} is not a number; give a number "
                          "or an arithmetic expression such as 0.3, 1e-6, pi/12 or 10*deg")


def _number(raw, names, what, symbolic=False):
    try:
        return evaluate(raw, names, symbolic=symbolic)
    except ParameterError as exc:
        raise VehicleFileError(f"{what}: {exc}") from None


def _vector(raw, names, what, length=3, symbolic=False):
    _check_vector(raw, what, length)
    return [_number(r, names, f"{what}[{i}]", symbolic) for i, r in enumerate(raw)]


def _check_vector(raw, what, length=3):
    if not isinstance(raw, list) or len(raw) != length:
        raise VehicleFileError(f"{what} must be a list of {length} numbers, got {raw!r}")


def _damping_raw(spec):
    raw = spec.get("damping", {})
    if isinstance(raw, list):
        if len(raw) != 6:
            raise VehicleFileError("damping must be a table with keys x, y, z, roll, pitch, yaw "
                                   "or a list of 6 numbers")
        return list(raw)
    if not isinstance(raw, dict):
        raise VehicleFileError("damping must be a table with keys x, y, z, roll, pitch, yaw")
    return [raw.get(k, 0.0) for k in DAMPING_NAMES]       # its keys: checked by check_vehicle_keys


def _thruster_tables(spec):
    tables = spec.get("thruster")
    if tables is None:
        raise VehicleFileError("no [[thruster]] tables: a vehicle needs at least one thruster")
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables) or not tables:
        raise VehicleFileError("thruster must be an array of tables ([[thruster]])")
    for i, t in enumerate(tables):
        for key in ("position", "direction"):
            if key not in t:
                raise VehicleFileError(f"thruster {i + 1} has no {key!r}")
    return tables


#: The tables of a vehicle file other than ``[parameters]`` and ``[[thruster]]``, and their keys.
_TABLE_KEYS = {"damping": DAMPING_NAMES, "electrical": ELECTRICAL_KEYS, "actuator": ACTUATOR_KEYS,
               "wind": WIND_KEYS, "power": POWER_KEYS}


def check_vehicle_keys(spec):
    """Refuse a key that is not its table's in any table of a vehicle file (see :mod:`ionocraft.model.schema`).

    Checked: the top level, each ``[parameters]`` entry written as a table,
    ``[damping]``, ``[electrical]``, each ``[[thruster]]`` and its
    ``electrical`` table, ``[actuator]``, ``[wind]`` and ``[power]``.  Every
    table may also hold the free-text ``source`` and ``notes`` and the
    user's own keys ``x_...``.  A table of the wrong type is left to the
    code that reads it (its own message).

    Parameters
    ----------
    spec : mapping
        The parsed vehicle file.

    Raises
    ------
    VehicleFileError
        One line: the table, the unknown key, the nearest known key and the allowed keys.

    >>> check_vehicle_keys({"mass": 1.0, "thruster": [{"position": [0, 0, 0], "max_thust": 1.0}]})
    Traceback (most recent call last):
    ...
    ionocraft.errors.VehicleFileError: thruster 1: unknown key 'max_thust' (did you mean 'max_thrust'?); ...
    """
    check_keys(spec, TOP_LEVEL_KEYS, "top level")
    table = spec.get("parameters")
    if isinstance(table, dict):
        for name, entry in table.items():
            if isinstance(entry, dict):
                check_keys(entry, PARAMETER_KEYS, f"parameter {name!r}")
    for key, known in _TABLE_KEYS.items():
        table = spec.get(key)
        if isinstance(table, dict):
            check_keys(table, known, f"[{key}]")
    tables = spec.get("thruster")
    if isinstance(tables, list):
        for i, table in enumerate(tables):
            if isinstance(table, dict):
                check_keys(table, THRUSTER_KEYS, f"thruster {i + 1}")
                if isinstance(table.get("electrical"), dict):
                    check_keys(table["electrical"], ELECTRICAL_KEYS, f"thruster {i + 1} electrical")


def vehicle_from_spec(spec, overrides=None, source=None):
    """Build a :class:`Vehicle` from a parsed vehicle file (a dict).

    The vehicle is the one design (n = 1) of :func:`batch_vehicles`'s parse
    and validation, evaluated with plain floats; its first error is raised.

    Parameters
    ----------
    spec : dict
        The TOML content; see the README for the schema.
    overrides : mapping, optional
        Parameter name to value (number or expression string).
    source : str, optional
        Where the spec came from (preset name or path), for messages.

    Returns
    -------
    Vehicle

    Raises
    ------
    VehicleFileError, VehicleError, ParameterError
        See :func:`load_vehicle`.
    """
    if not isinstance(spec, (dict, MappingProxyType)):
        raise VehicleFileError("a vehicle description must be a TOML table")
    check_vehicle_keys(spec)
    params = _parse_parameters(spec)
    given = {}
    if overrides:
        _check_names(overrides, params)
        for name, raw in overrides.items():
            try:
                given[name] = np.array([evaluate(raw, {})])
            except ParameterError:
                raise _override_error(name, raw) from None
    spec = spec if isinstance(spec, MappingProxyType) else MappingProxyType(dict(spec))
    return _designs(spec, params, given, follow=set(params), n=1, single=True, source=source).vehicle(0)


_INERTIA_AXES = ("J_x", "J_y", "J_z")


def inertia_triangle_violations(inertia):
    """Which triangle inequality of the principal moments of inertia fails, per design.

    A rigid body's principal moments satisfy ``J_x <= J_y + J_z``,
    ``J_y <= J_x + J_z`` and ``J_z <= J_x + J_y`` (equality for a flat
    plate); each is allowed a relative excess of :data:`INERTIA_RTOL`.

    Parameters
    ----------
    inertia : array_like, shape (..., 3)
        Principal moments (kg m^2) about body x (roll), y (pitch), z (yaw).

    Returns
    -------
    numpy.ndarray of bool, shape (..., 3)
        True where the moment about that axis exceeds the sum of the other two.

    >>> inertia_triangle_violations([0.01, 0.01, 0.5]).tolist()
    [False, False, True]
    """
    j = np.asarray(inertia, dtype=float)
    others = np.stack([j[..., 1] + j[..., 2], j[..., 0] + j[..., 2], j[..., 0] + j[..., 1]], axis=-1)
    with np.errstate(invalid="ignore"):
        return j > others * (1.0 + INERTIA_RTOL)


def _inertia_triangle_error(inertia):
    """The :class:`VehicleError` for principal moments (3,) that no rigid body has."""
    bad = inertia_triangle_violations(inertia)
    i = int(np.flatnonzero(bad)[0])
    a, b = (k for k in range(3) if k != i)
    ax = _INERTIA_AXES
    return VehicleError(
        f"inertia [{', '.join(f'{j:.6g}' for j in inertia)}] kg m^2 (roll x, pitch y, yaw z) is not a "
        f"rigid body's: {ax[i]} = {inertia[i]:.6g} kg m^2 is more than {ax[a]} + {ax[b]} = "
        f"{inertia[a] + inertia[b]:.6g} kg m^2; principal moments must satisfy J_x <= J_y + J_z, "
        f"J_y <= J_x + J_z and J_z <= J_x + J_y (equality for a flat plate; "
        f"{INERTIA_RTOL:.0%} allowed for measurement error)")


def wrench_column(position, direction, reaction_torque):
    """Body wrench of 1 N of thrust: ``[d; r x d + k d]`` (the allocation column).

    Plain arithmetic on the components, so it serves floats, NumPy arrays of
    many thrusters or designs, and SymPy expressions alike.

    Parameters
    ----------
    position : sequence of 3
        Components x, y, z of the thrust's point of application r (m, body
        frame, from the centre of mass); each a number or an array.
    direction : sequence of 3
        Components of the unit thrust direction d.
    reaction_torque : number or array
        Reaction-torque coefficient k (N m / N) about d.

    Returns
    -------
    tuple of 6
        ``force_x, force_y, force_z`` (N per N) and ``torque_roll_x,
        torque_pitch_y, torque_yaw_z`` (N m per N).

    >>> wrench_column((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5)
    (0.0, 0.0, 1.0, 0.0, -1.0, 0.5)
    """
    (rx, ry, rz), (dx, dy, dz), k = position, direction, reaction_torque
    return (dx, dy, dz, ry * dz - rz * dy + k * dx, rz * dx - rx * dz + k * dy, rx * dy - ry * dx + k * dz)


# --------------------------------------------------------------------------- electrical data
# An optional [electrical] table for all thrusters and/or an `electrical`
# table per thruster (its keys win), see ionocraft.model.thruster.  Values are
# numbers or expressions of the parameters; `beta` may also name a loss
# factor of ionocraft.model.thruster.LOSS_FACTORS.

_ELECTRICAL_REQUIRED = ("gap", "onset_voltage", "townsend_C", "max_voltage")


def _electrical_table(container, label, key):
    table = container.get(key)
    if table is None:
        return {}
    where = f"{label} " if label else ""
    if not isinstance(table, dict):
        raise VehicleFileError(f"{where}{key} must be a table ([electrical] or [thruster.electrical])")
    # its keys are checked by check_vehicle_keys; its numbers are the others than source, notes, x_...
    return {k: v for k, v in table.items() if not is_extra_key(k)}


def _merged_electrical(table, label, shared):
    merged = dict(shared or {})
    merged.update(_electrical_table(table, label, "electrical"))
    return merged


def _electrical_raw(merged, label):
    """The electrical table's raw values (numbers or expressions), a named beta replaced by its number."""
    missing = [k for k in _ELECTRICAL_REQUIRED if k not in merged]
    if missing:
        raise VehicleFileError(
            f"{label} electrical data has no {missing[0]!r}; an electrical table needs "
            f"{', '.join(_ELECTRICAL_REQUIRED)} (beta and mobility are optional)")
    out = {}
    for key, raw in merged.items():
        if key == "beta" and isinstance(raw, str) and raw.strip() in LOSS_FACTORS:
            raw = LOSS_FACTORS[raw.strip()]
        out[key] = raw
    return out


def _symbolic_electrical_max_thrust(merged, names, label):
    v = {key: _number(raw, names, f"{label} electrical {key}", symbolic=True)
         for key, raw in _electrical_raw(merged, label).items()}
    vmax, v0 = v["max_voltage"], v["onset_voltage"]
    return (thrust_coefficient(v["gap"], v.get("beta", 1), v.get("mobility", DEFAULT_MOBILITY))
            * v["townsend_C"] * vmax * (vmax - v0))


# --------------------------------------------------------------------------- n designs

@dataclass(frozen=True, eq=False)
class BatchVehicles:
    """Many designs of one vehicle file, as arrays (leading axis: design).

    Built by :func:`batch_vehicles` (and, for one design, by
    :func:`vehicle_from_spec`: a :class:`Vehicle` is design 0 of n = 1).
    Invalid designs (``valid`` False) carry the base vehicle's numbers in
    every array, so batched linear algebra never sees NaN; their
    ``errors`` entry says what is wrong (the message :func:`vehicle_from_spec`
    raises for that design).

    Attributes
    ----------
    base : Vehicle or None
        The vehicle the designs are variations of (None while a single
        vehicle is being built).
    parameters : dict of str to numpy.ndarray
        Every parameter's value per design, shape (n,) each.
    mass, gravity : numpy.ndarray, shape (n,)
        kg, m/s^2.
    inertia : numpy.ndarray, shape (n, 3)
        kg m^2 about body x (roll), y (pitch), z (yaw).
    damping : numpy.ndarray, shape (n, 6)
        Order :data:`ionocraft.model.states.DAMPING_NAMES`.
    position, direction : numpy.ndarray, shape (n, N, 3)
        Thruster positions (m, body frame) and unit thrust directions.
    reaction_torque, min_thrust, max_thrust : numpy.ndarray, shape (n, N)
        N m per N; N; N.
    valid : numpy.ndarray of bool, shape (n,)
    errors : list of (str or None)
        Why each invalid design is invalid (None for valid ones).
    electrical : dict of str to numpy.ndarray, or None
        Thruster electrics (:data:`ionocraft.model.thruster.ELECTRICAL_KEYS`
        and ``max_thrust``, the thrust at ``max_voltage``), shape (n, N)
        each, NaN for a thruster without electrical data; None when no
        thruster has any.
    swept : frozenset of str
        The parameters given per design (the others are the base vehicle's,
        or follow the swept ones when derived from them).
    name, description, source : str
        Of the vehicle file.
    spec : mapping
        The parsed vehicle file.
    parameter_info : mapping of str to Parameter
        Metadata (unit, range, expression) of every parameter.
    thruster_names : tuple of str
    thruster_extras : tuple of mapping
        Each thruster's :attr:`Thruster.extra` (``source``, ``notes``, ``x_...``).
    """

    base: object
    parameters: dict
    mass: np.ndarray
    gravity: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    position: np.ndarray
    direction: np.ndarray
    reaction_torque: np.ndarray
    min_thrust: np.ndarray
    max_thrust: np.ndarray
    valid: np.ndarray
    errors: list = field(repr=False)
    electrical: dict | None = field(default=None, repr=False)
    swept: frozenset = frozenset()
    name: str = "vehicle"
    description: str = ""
    source: str | None = None
    spec: MappingProxyType = field(default_factory=lambda: MappingProxyType({}), repr=False)
    parameter_info: MappingProxyType = field(default_factory=lambda: MappingProxyType({}), repr=False)
    thruster_names: tuple = ()
    thruster_extras: tuple = field(default=(), repr=False)

    def __repr__(self):
        """One line: name, designs (and how many are valid), thrusters, the swept parameters."""
        n, valid = self.n_designs, int(np.count_nonzero(self.valid))
        swept = f"swept {', '.join(sorted(self.swept))}" if self.swept else ""
        return _short_repr(self, repr(self.name), f"{n} designs" + ("" if valid == n else f" ({valid} valid)"),
                           f"{self.position.shape[1]} thrusters", swept)

    @property
    def n_designs(self):
        """Number of designs n."""
        return int(self.mass.shape[0])

    @property
    def n_thrusters(self):
        """Number of thrusters N (the same for every design)."""
        return int(self.position.shape[1])

    @property
    def weight(self):
        """Weight m g (N), shape (n,)."""
        return self.mass * self.gravity

    @property
    def thrust_limits(self):
        """Thrust limits (N), shape (n, N, 2): [min_thrust, max_thrust]."""
        return np.stack([self.min_thrust, self.max_thrust], axis=-1)

    def allocation_matrix(self):
        """The allocation matrices, shape (n, 6, N): thrusts (N) to body wrench (N, N m).

        Column i of design j is :func:`wrench_column` of its thruster i, as in
        :meth:`Vehicle.allocation_matrix`.
        """
        return np.stack(wrench_column(np.moveaxis(self.position, -1, 0), np.moveaxis(self.direction, -1, 0),
                                      self.reaction_torque), axis=1)

    def subset(self, index):
        """The designs selected by `index` (integer indices or a boolean mask).

        Parameters
        ----------
        index : array_like of int or bool
        """
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        per_design = {k: getattr(self, k)[index] for k in _PER_DESIGN}
        return replace(
            self, parameters={k: v[index] for k, v in self.parameters.items()},
            errors=[self.errors[i] for i in index],
            electrical=None if self.electrical is None else {k: v[index] for k, v in self.electrical.items()},
            **per_design)

    def vehicle(self, index):
        """Design `index` as a single :class:`Vehicle` (single-design API).

        Parameters
        ----------
        index : int

        Raises
        ------
        IonocraftError
            If the design is invalid (the reason in :attr:`errors`).
        """
        j = int(index)
        if not self.valid[j]:
            raise IonocraftError(self.errors[j])
        # a swept (given) parameter is overridden: it no longer follows its expression
        params = MappingProxyType({
            name: replace(p, value=float(self.parameters[name][j]),
                          expression=None if name in self.swept else p.expression)
            for name, p in self.parameter_info.items()})
        elec = self.electrical
        thrusters = []
        for i, (name, extra) in enumerate(zip(self.thruster_names, self.thruster_extras)):
            electrical = None
            if elec is not None and not np.isnan(elec["gap"][j, i]):
                electrical = ThrusterElectrics(**{k: float(elec[k][j, i]) for k in ELECTRICAL_KEYS})
            thrusters.append(Thruster(
                position=self.position[j, i].copy(), direction=self.direction[j, i].copy(),
                reaction_torque=float(self.reaction_torque[j, i]), min_thrust=float(self.min_thrust[j, i]),
                max_thrust=float(self.max_thrust[j, i]), name=name, extra=extra, electrical=electrical))
        return Vehicle(name=self.name, mass=float(self.mass[j]), gravity=float(self.gravity[j]),
                       inertia=self.inertia[j].copy(), damping=self.damping[j].copy(), thrusters=tuple(thrusters),
                       parameters=params, description=self.description, source=self.source, spec=self.spec)


_PER_DESIGN = ("mass", "gravity", "inertia", "damping", "position", "direction", "reaction_torque",
               "min_thrust", "max_thrust", "valid")


def batch_vehicles(vehicle, values):
    """Evaluate a vehicle file at many parameter values at once.

    The parse and validation of :func:`vehicle_from_spec`, over arrays: the
    file's expressions are evaluated once with NumPy over all designs
    (:func:`~ionocraft.model.expressions.evaluate_array`), every check runs
    as a mask, and an invalid design gets the message the single-design API
    raises for it.

    Parameters
    ----------
    vehicle : Vehicle
        The base vehicle; its file (``vehicle.spec``) is re-evaluated, with
        its current parameter values for the parameters not in `values`,
        except that a derived parameter (``Parameter.expression``) not in
        `values` follows the swept values of the parameters it is defined
        from (as :meth:`Vehicle.with_parameters` does).
    values : mapping of str to array_like
        Parameter name to one value per design (all of the same length n).

    Returns
    -------
    BatchVehicles

    Raises
    ------
    ParameterError
        For an unknown parameter name or arrays of different lengths.
    VehicleFileError
        If an expression of the file cannot be evaluated at all.

    >>> bv = batch_vehicles(load_vehicle("paper-ehdav"), {"mass": [67e-6, -1.0]})
    >>> bv.valid.tolist(), bv.allocation_matrix().shape
    ([True, False], (2, 6, 4))
    """
    params = vehicle.parameters
    _check_names(values, params)
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in values.items()}
    lengths = {a.shape for a in arrays.values()}
    if len(lengths) > 1 or any(len(s) != 1 for s in lengths):
        raise ParameterError("parameter arrays must be one-dimensional and of the same length")
    n = next(iter(lengths))[0] if lengths else 1
    return _designs(vehicle.spec, params, arrays, follow=set(arrays), n=n, single=False,
                    source=vehicle.source, base=vehicle)


def _hash_multipliers(k):
    """k fixed odd 64-bit integers (the hash of :func:`distinct_rows`)."""
    return np.random.default_rng(20240612).integers(0, 2**63, k, dtype=np.uint64) * np.uint64(2) + np.uint64(1)


def distinct_rows(x):
    """The bit-for-bit distinct rows of an array, for computing each distinct design once.

    Rows are grouped by a hash of their bits (each 64-bit word times a fixed
    odd integer, summed modulo 2**64: rows that differ in one word never
    share it) and every row is then compared bit for bit with its group's
    first row; the rows that differ (a collision, by chance) are grouped by
    an exact sort of their bits.  So
    ``x[first][inverse]`` equals `x` bit for bit, and a function applied row by
    row to ``x[first]`` and expanded with `inverse` gives exactly what it gives
    on `x`.

    Parameters
    ----------
    x : array_like, shape (n, ...)
        Float rows (the trailing axes are flattened).

    Returns
    -------
    first : numpy.ndarray of int, shape (k,)
        Index of one row of each group, k <= n.
    inverse : numpy.ndarray of int, shape (n,)
        Group of each row: ``x[first[inverse]]`` is `x`, bit for bit.

    >>> first, inverse = distinct_rows([[1.0, 2.0], [3.0, 4.0], [1.0, 2.0], [-0.0, 0.0], [0.0, 0.0]])
    >>> len(first), bool(inverse[0] == inverse[2]), bool(inverse[3] == inverse[4])
    (4, True, False)
    """
    x = np.ascontiguousarray(x, dtype=float)
    n = x.shape[0]
    x = x.reshape(n, math.prod(x.shape[1:]))
    if n < 2:
        return np.arange(n), np.arange(n)
    # a hash of the bits, not a weighted sum of the values: a sum loses the last bits of its terms, and
    # designs whose rows differ only there (a mass scaled out to rounding) all went to the exact sort
    bits = x.view(np.uint64)
    # (einsum, not BLAS: no BLAS for integers, and a large float matrix-vector product starts BLAS threads)
    key = np.einsum("ij,j->i", bits, _hash_multipliers(x.shape[1]))
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if first.size == n:                 # every hash once: every row distinct
        return np.arange(n), np.arange(n)
    inverse = inverse.reshape(n)
    differ = np.flatnonzero(np.any(bits != bits[first[inverse]], axis=1))
    if differ.size:                     # rows that share a hash but not their bits: grouped exactly
        _, more, again = np.unique(bits[differ], axis=0, return_index=True, return_inverse=True)
        inverse[differ] = first.size + again.reshape(-1)
        first = np.concatenate([first, differ[more]])
    return first, inverse


class _Failures:
    """The first error of each of n designs, in the order the checks run.

    For a single vehicle (``single``) the first error is raised at once, as a
    one-design check does.
    """

    def __init__(self, n, single):
        self.errors = [None] * n
        self.bad = np.zeros(n, dtype=bool)
        self.single = single

    def add(self, mask, error):
        """Record ``error(i)`` (an exception) for the designs in `mask` that have no error yet."""
        new = np.flatnonzero(np.asarray(mask, dtype=bool) & ~self.bad)
        if new.size == 0:
            return
        if self.single:
            raise error(int(new[0]))
        for i in new:
            self.errors[i] = error(int(i))
        self.bad[new] = True


def _designs(spec, params, given, follow, n, single, source=None, base=None):
    """Parse and validate a vehicle file for n designs (see :func:`batch_vehicles`).

    `params` are the file's parameters (values of the plain ones), `given`
    name -> array (n,) of the parameters set per design, `follow` the names
    whose values a derived parameter is re-evaluated from.  ``single``: one
    design, evaluated with plain floats (:func:`evaluate`) and its first
    error raised; otherwise NumPy over the designs and errors recorded.
    """
    fails = _Failures(n, single)
    names = {}
    point = {}          # single: the values as plain floats

    def number(raw, what):
        if single:
            try:
                return np.array([evaluate(raw, point)])
            except ParameterError as exc:
                raise VehicleFileError(f"{what}: {exc}") from None
        try:
            out = evaluate_array(raw, names, size=n)
        except ParameterError as exc:
            raise VehicleFileError(f"{what}: {exc}") from None
        fails.add(np.isnan(out), lambda i: _explain(raw, names, i, what))
        return out

    def vector(raw, what):
        _check_vector(raw, what)
        return np.stack([number(r, f"{what}[{i}]") for i, r in enumerate(raw)], axis=-1)

    varying = set(follow)
    for name in _parameter_order(params):
        p = params[name]
        if name in given:
            p = replace(p, expression=None)
            arr = given[name]
            fails.add(~np.isfinite(arr), lambda i: _override_error(name, float(arr[i])))
        elif p.expression is not None and _dependencies(p, params) & varying:
            varying.add(name)
            arr = number(p.expression, f"parameter {name!r}")
        else:
            arr = np.full(n, p.value)
        with np.errstate(invalid="ignore"):
            ok = np.ones(n, dtype=bool)
            if p.lower is not None:
                ok &= arr > p.lower
            if p.upper is not None:
                ok &= arr < p.upper
        fails.add(~ok, lambda i: ParameterError(p._range_message(float(arr[i]))))
        fails.add(_outside_magnitudes(arr), lambda i: ParameterError(_magnitude_message(f"parameter {name}", arr[i])))
        names[name] = arr
        point[name] = float(arr[0]) if single else None
    names = {name: names[name] for name in params}     # file order
    point = {name: point[name] for name in params}

    label = spec.get("name", source or "vehicle")
    if not isinstance(label, str):
        raise VehicleFileError("name must be a string")
    if "mass" not in spec:
        raise VehicleFileError("no 'mass' (kg)")
    if "inertia" not in spec:
        raise VehicleFileError("no 'inertia' (kg m^2, [roll x, pitch y, yaw z])")
    mass = number(_top_field(spec, "mass", names), "mass")
    gravity = number(_top_field(spec, "gravity", names), "gravity")
    inertia = vector(spec["inertia"], "inertia")
    damping = np.stack([number(d, f"damping {k}") for k, d in zip(DAMPING_NAMES, _damping_raw(spec))], axis=-1)
    with np.errstate(invalid="ignore"):
        fails.add(~(mass > 0), lambda i: VehicleError(f"mass must be > 0 kg, got {mass[i]:.6g}"))
        fails.add(~(gravity > 0), lambda i: VehicleError(f"gravity must be > 0 m/s^2, got {gravity[i]:.6g}"))
        for k, axis in enumerate(("roll x", "pitch y", "yaw z")):
            fails.add(~(inertia[:, k] > 0), lambda i: VehicleError(
                f"inertia about {axis} must be > 0 kg m^2, got {inertia[i, k]:.6g}"))
        fails.add(np.any(inertia_triangle_violations(inertia), axis=1), lambda i: _inertia_triangle_error(inertia[i]))
        for k, key in enumerate(DAMPING_NAMES):
            fails.add(damping[:, k] < 0, lambda i: VehicleError(f"damping {key} must be >= 0, got {damping[i, k]:.6g}"))

    fails.add(_outside_magnitudes(mass), lambda i: VehicleError(_magnitude_message("mass", mass[i], "kg")))
    fails.add(_outside_magnitudes(gravity), lambda i: VehicleError(_magnitude_message("gravity", gravity[i], "m/s^2")))
    for k, axis in enumerate(("roll x", "pitch y", "yaw z")):
        fails.add(_outside_magnitudes(inertia[:, k]), lambda i: VehicleError(
            _magnitude_message(f"inertia about {axis}", inertia[i, k], "kg m^2")))
    for k, key in enumerate(DAMPING_NAMES):
        fails.add(_outside_magnitudes(damping[:, k]), lambda i: VehicleError(
            _magnitude_message(f"damping {key}", damping[i, k])))

    shared_electrical = _electrical_table(spec, "", "electrical")
    tables = _thruster_tables(spec)
    pos, dirn, react, lo, hi, elec = [], [], [], [], [], []
    for t, table in enumerate(tables):
        what = f"thruster {t + 1}"
        pos.append(vector(table["position"], f"{what} position"))
        d = vector(table["direction"], f"{what} direction")
        norm = np.sqrt(np.vecdot(d, d))      # = np.linalg.norm of each 3-vector, bit for bit
        fails.add(~(norm > 1e-12), lambda i: VehicleError(f"{what}: direction {d[i].tolist()} has zero length"))
        dirn.append(d / np.where(norm > 1e-12, norm, 1.0)[:, None])
        react.append(number(table.get("reaction_torque", 0.0), f"{what} reaction_torque"))
        lo.append(number(table.get("min_thrust", 0.0), f"{what} min_thrust"))
        e = _electrics(_merged_electrical(table, what, shared_electrical), what, number, fails, n)
        elec.append(e)
        if "max_thrust" in table:
            cap = number(table["max_thrust"], f"{what} max_thrust")
            if e is not None:
                with np.errstate(invalid="ignore"):
                    over = cap > e["max_thrust"] * (1 + 1e-9)
                fails.add(over, lambda i: VehicleError(
                    f"{what}: max_thrust {cap[i]:.6g} N is more than the thrust at max_voltage "
                    f"{e['max_voltage'][i]:.6g} V ({e['max_thrust'][i]:.6g} N); lower max_thrust or "
                    "leave it out to take the electrical limit"))
        else:
            cap = e["max_thrust"] if e is not None else np.full(n, math.inf)
        with np.errstate(invalid="ignore"):
            fails.add(cap < lo[-1], lambda i: VehicleError(
                f"{what}: max_thrust {cap[i]:.6g} N is below min_thrust {lo[-1][i]:.6g} N"))
        for field_name, arr, unit in ((f"{what} min_thrust", lo[-1], "N"), (f"{what} max_thrust", cap, "N"),
                                      (f"{what} reaction_torque", react[-1], "N m / N")):
            fails.add(_outside_magnitudes(arr), lambda i, field_name=field_name, arr=arr, unit=unit: VehicleError(
                _magnitude_message(field_name, arr[i], unit)))
        for k in range(3):
            fails.add(_outside_magnitudes(pos[-1][:, k]), lambda i, k=k: VehicleError(
                _magnitude_message(f"{what} position[{k}]", pos[-1][i, k], "m")))
        hi.append(cap)
    fields = dict(mass=mass, gravity=gravity, inertia=inertia, damping=damping, position=np.stack(pos, axis=1),
                  direction=np.stack(dirn, axis=1), reaction_torque=np.stack(react, axis=1),
                  min_thrust=np.stack(lo, axis=1), max_thrust=np.stack(hi, axis=1))
    electrical = None
    if any(e is not None for e in elec):
        electrical = {k: np.stack([e[k] if e is not None else np.full(n, np.nan) for e in elec], axis=1)
                      for k in (*ELECTRICAL_KEYS, "max_thrust")}
    bad = fails.bad
    if bad.any():       # invalid designs carry the base vehicle's numbers
        ref = base._thruster_rows()
        for key, arr in fields.items():
            arr[bad] = ref[key]
        if electrical is not None:
            for key, arr in electrical.items():
                arr[bad] = ref["electrical"][key]
    return BatchVehicles(
        base=base, parameters=names, valid=~bad, errors=[None if e is None else str(e) for e in fails.errors],
        electrical=electrical, swept=frozenset(given), name=label, description=str(spec.get("description", "")),
        source=source, spec=spec, parameter_info=MappingProxyType(dict(params)),
        thruster_names=tuple(str(tb.get("name", f"thrust_{t + 1}")) for t, tb in enumerate(tables)),
        thruster_extras=tuple(MappingProxyType({k: v for k, v in tb.items() if k not in THRUSTER_KEYS})
                              for tb in tables),
        **fields)


def _explain(raw, names, i, what):
    """Why `raw` is not a finite number for design i: the float route's message."""
    try:
        evaluate(raw, {k: float(v[i]) for k, v in names.items()})
    except ParameterError as exc:
        return VehicleFileError(f"{what}: {exc}")
    return VehicleFileError(f"{what}: invalid design: a vehicle quantity is not a finite number")


def _electrics(merged, what, number, fails, n):
    """A thruster's electrical data per design (arrays (n,)), validated by the thruster law's rules; None without."""
    if not merged:
        return None
    values = {"beta": np.full(n, BETA_IDEAL), "mobility": np.full(n, DEFAULT_MOBILITY)}
    for key, raw in _electrical_raw(merged, what).items():
        values[key] = number(raw, f"{what} electrical {key}")
    values = {k: np.array(np.broadcast_to(np.asarray(values[k], dtype=float), (n,))) for k in ELECTRICAL_KEYS}
    todo = ~fails.bad
    first = np.full(n, -1)
    rules = electrical_violations(values)
    for r, (bad, _) in enumerate(rules):
        first[todo & bad & (first < 0)] = r
    with np.errstate(invalid="ignore", over="ignore"):
        max_thrust = max_thrust_from_supply(values)
    values["max_thrust"] = np.where(todo & (first < 0), max_thrust, np.nan)
    fails.add(first >= 0, lambda i: VehicleError(f"{what}: electrical {rules[first[i]][1](i)}"))
    return values


# --------------------------------------------------------------------------- symbolic

def _symbolic_vehicle(vehicle, keep_numeric):
    import sympy

    symbols = {}
    names = {}
    params = vehicle.parameters
    for name in _parameter_order(params):
        p = params[name]
        if name in keep_numeric:
            names[name] = sympy.nsimplify(p.value) if float(p.value).is_integer() else sympy.Float(p.value)
            continue
        if p.expression is not None:     # derived: its expression in the other parameters' symbols
            names[name] = _number(p.expression, names, f"parameter {name!r}", symbolic=True)
            continue
        positive = p.lower is not None and p.lower >= 0
        sym = sympy.Symbol(p.symbol or name, positive=True) if positive else sympy.Symbol(p.symbol or name, real=True)
        symbols[name] = sym
        names[name] = sym
    spec = vehicle.spec
    mass = _number(_top_field(spec, "mass", names), names, "mass", symbolic=True)
    gravity = _number(_top_field(spec, "gravity", names), names, "gravity", symbolic=True)
    inertia = _vector(spec["inertia"], names, "inertia", symbolic=True)
    damping = [_number(d, names, "damping", symbolic=True) for d in _damping_raw(spec)]
    columns, mins, maxs = [], [], []
    for i, table in enumerate(_thruster_tables(spec)):
        label = f"thruster {i + 1}"
        pos = sympy.Matrix(_vector(table["position"], names, f"{label} position", symbolic=True))
        dirn = sympy.Matrix(_vector(table["direction"], names, f"{label} direction", symbolic=True))
        norm = sympy.simplify(sympy.sqrt(sum(c**2 for c in dirn)))
        dirn = sympy.simplify(dirn / norm)
        k = _number(table.get("reaction_torque", 0.0), names, f"{label} reaction_torque", symbolic=True)
        columns.append(sympy.Matrix(wrench_column(pos, dirn, k)))
        mins.append(_number(table.get("min_thrust", 0.0), names, f"{label} min_thrust", symbolic=True))
        electrical = _merged_electrical(table, label, _electrical_table(spec, "", "electrical"))
        if "max_thrust" in table:
            maxs.append(_number(table["max_thrust"], names, f"{label} max_thrust", symbolic=True))
        elif electrical:
            maxs.append(_symbolic_electrical_max_thrust(electrical, names, label))
        else:
            maxs.append(sympy.oo)
    allocation = sympy.Matrix.hstack(*columns)
    return SymbolicVehicle(mass=mass, gravity=gravity, inertia=inertia, damping=damping,
                           allocation=allocation, symbols=symbols, min_thrust=mins, max_thrust=maxs)


# --------------------------------------------------------------------------- identity (provenance)

def vehicle_identity(vehicle):
    """What identifies a vehicle in a provenance record.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    dict
        ``name``, ``source`` (preset name or path), ``spec_sha256`` (SHA-256
        of the parsed vehicle file as canonical JSON: comments and layout do
        not count, every number does), ``parameters`` (every parameter's
        value) and ``overrides`` (the parameters whose value differs from the
        file's).

    >>> ident = vehicle_identity(load_vehicle("paper-ehdav", {"alpha": 0}))
    >>> ident["name"], ident["overrides"]
    ('paper-ehdav', {'alpha': 0.0})
    """
    cached = vehicle.__dict__.get("_identity")
    if cached is None:
        digest, defaults = _spec_facts(vehicle.spec, vehicle.source)
        values = {k: float(v) for k, v in vehicle.parameter_values.items()}
        overrides = {k: v for k, v in values.items() if k not in defaults or defaults[k] != v}
        cached = {"name": vehicle.name, "source": vehicle.source, "spec_sha256": digest, "parameters": values,
                  "overrides": overrides}
        vehicle.__dict__["_identity"] = cached        # the vehicle is immutable: once
    return json.loads(json.dumps(cached))             # a copy the caller may change


_SPEC_FACTS = {}


def _spec_facts(spec, source):
    """(SHA-256 of the parsed file, its default parameter values), once per file content object."""
    key = id(spec)
    hit = _SPEC_FACTS.get(key)
    if hit is not None and hit[0] is spec:
        return hit[1], hit[2]

    digest = hashlib.sha256(json.dumps(jsonable(spec, record=True), sort_keys=True,
                                       separators=(",", ":")).encode()).hexdigest()
    try:
        defaults = vehicle_from_spec(dict(spec), None, source=source).parameter_values
    except Exception:      # a file whose defaults alone are invalid: every value counts as given
        defaults = {}
    if len(_SPEC_FACTS) > 256:
        _SPEC_FACTS.clear()
    _SPEC_FACTS[key] = (spec, digest, defaults)       # keeps `spec` alive, so its id is not reused
    return digest, defaults
