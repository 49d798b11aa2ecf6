"""One model of a vehicle: a rigid body carrying thrusters.

A :class:`Vehicle` is rigid-body data (mass, gravity, principal inertia,
damping) plus N :class:`Thruster` objects, each with a body-frame position,
a unit thrust direction, a reaction-torque coefficient and thrust limits.
Everything the analysis needs about actuation follows from the 6 x N
:meth:`Vehicle.allocation_matrix`, which maps thrusts (N) to the body wrench
``[force_x, force_y, force_z, torque_roll_x, torque_pitch_y, torque_yaw_z]``
(N, N m; torque about the centre of mass).  The paper's quadcopter and EHDAV
are presets of this model (``presets/*.toml``), not special code paths.

Vehicle files are TOML; any number in them may be an expression of the
vehicle's ``[parameters]`` (see :mod:`ionocraft.model.expressions`), so a preset
can be re-evaluated with new parameter values (``--set alpha=0``) and can be
turned into SymPy expressions of its parameters (:meth:`Vehicle.symbolic`).
A parameter's own value may be an expression of other parameters (a derived
parameter, such as ``arm = { value = "2*half_arm" }``): it follows them
when they are overridden, unless it is overridden itself.  The principal
moments of inertia must be a rigid body's (triangle inequalities, see
:func:`inertia_triangle_violations`).

>>> v = load_vehicle("paper-ehdav", {"alpha": 0.0})
>>> v.n_thrusters, v.allocation_matrix().shape
(4, (6, 4))
>>> round(v.parameters["alpha"].value, 3)
0.0
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from types import MappingProxyType

import numpy as np

from ..errors import ParameterError, VehicleError, VehicleFileError
from .expressions import CONSTANTS, evaluate, names_in
from .states import DAMPING_NAMES
from .thruster import DEFAULT_MOBILITY, ELECTRICAL_KEYS, LOSS_FACTORS, ThrusterElectrics, thrust_coefficient

__all__ = [
    "Parameter",
    "Thruster",
    "Vehicle",
    "SymbolicVehicle",
    "load_vehicle",
    "vehicle_from_spec",
    "available_presets",
    "preset_path",
    "parse_assignments",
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
_THRUSTER_KEYS = ("position", "direction", "reaction_torque", "min_thrust", "max_thrust", "name",
                  "electrical")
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
        """Raise :class:`ParameterError` if `value` is outside the open range."""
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
        Keys of the thruster table this module does not interpret, kept for
        other modules.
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
        (rx, ry, rz), (dx, dy, dz) = self.position, self.direction
        k = self.reaction_torque
        return np.array([dx, dy, dz, ry * dz - rz * dy + k * dx, rz * dx - rx * dz + k * dy,
                         rx * dy - ry * dx + k * dz])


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
            cached = (np.stack([t.wrench_per_thrust() for t in self.thrusters], axis=1) if self.thrusters
                      else np.zeros((6, 0)))
            cached.flags.writeable = False
            self.__dict__["_allocation"] = cached      # the vehicle is immutable: compute once
        return cached.copy()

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


def _read_toml(path, label):
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise VehicleFileError(f"vehicle file {label} not found") from None
    except IsADirectoryError:
        raise VehicleFileError(f"vehicle file {label} is a directory, not a TOML file") from None
    except PermissionError:
        raise VehicleFileError(f"vehicle file {label} cannot be read (permission denied)") from None
    except UnicodeDecodeError:
        raise VehicleFileError(f"vehicle file {label} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise VehicleFileError(f"vehicle file {label} is not valid TOML: {exc}") from None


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
        Unknown preset, missing file, malformed TOML or schema error.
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
    spec = _read_toml(path, label)
    try:
        return vehicle_from_spec(spec, overrides, source=source)
    except VehicleFileError as exc:
        raise VehicleFileError(f"{label}: {exc}") from None
    except VehicleError as exc:
        raise VehicleError(f"{label}: {exc}") from None


def parse_assignments(items):
    """Parse ``NAME=VALUE`` strings (from ``--set``) into a dict.

    Values stay strings; they are evaluated (as numbers or safe expressions)
    when the vehicle is built.

    Parameters
    ----------
    items : iterable of str
        Strings of the form ``NAME=VALUE``.

    Returns
    -------
    dict

    Raises
    ------
    ParameterError
        For an item without ``=``, or with an empty name or value.

    >>> parse_assignments(["alpha=0.2", "mass = 1e-4"])
    {'alpha': '0.2', 'mass': '1e-4'}
    """
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name, value = name.strip(), value.strip()
        if not name or not value:
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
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
    dependency order, by :func:`_resolve_values`).  Unknown names and cycles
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


def _resolve_values(params, overrides):
    """Parameter values with the overrides applied, in dependency order, range-checked.

    A derived parameter that is not overridden is evaluated from the
    resolved values of the parameters it uses (and keeps its expression);
    an overridden one takes the override and loses its expression.
    """
    given = {}
    if overrides:
        _check_names(overrides, params)
        for name, raw in overrides.items():
            try:
                given[name] = evaluate(raw, {})
            except ParameterError:
                raise ParameterError(
                    f"parameter {name}: {raw!r} is not a number; give a number "
                    "or an arithmetic expression such as 0.3, 1e-6, pi/12 or 10*deg"
                ) from None
    values, resolved = {}, {}
    for name in _parameter_order(params):
        p = params[name]
        if name in given:
            p = replace(p, value=given[name], expression=None)
        elif p.expression is not None:
            try:
                p = replace(p, value=evaluate(p.expression, values))
            except ParameterError as exc:
                raise VehicleFileError(f"parameter {name!r}: {exc}") from None
        p.check(p.value)
        values[name] = p.value
        resolved[name] = p
    return {name: resolved[name] for name in params}


def _number(raw, names, what, symbolic=False):
    try:
        return evaluate(raw, names, symbolic=symbolic)
    except ParameterError as exc:
        raise VehicleFileError(f"{what}: {exc}") from None


def _vector(raw, names, what, length=3, symbolic=False):
    if not isinstance(raw, list) or len(raw) != length:
        raise VehicleFileError(f"{what} must be a list of {length} numbers, got {raw!r}")
    return [_number(r, names, f"{what}[{i}]", symbolic) for i, r in enumerate(raw)]


def _damping_raw(spec):
    raw = spec.get("damping", {})
    if isinstance(raw, list):
        if len(raw) != 6:
            raise VehicleFileError("damping must be a table with keys x, y, z, roll, pitch, yaw "
                                   "or a list of 6 numbers")
        return list(raw)
    if not isinstance(raw, dict):
        raise VehicleFileError("damping must be a table with keys x, y, z, roll, pitch, yaw")
    unknown = [k for k in raw if k not in DAMPING_NAMES]
    if unknown:
        raise VehicleFileError(f"unknown damping key {unknown[0]!r}; allowed: {', '.join(DAMPING_NAMES)}")
    return [raw.get(k, 0.0) for k in DAMPING_NAMES]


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


def vehicle_from_spec(spec, overrides=None, source=None):
    """Build a :class:`Vehicle` from a parsed vehicle file (a dict).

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
    params = _resolve_values(_parse_parameters(spec), overrides)
    names = {n: p.value for n, p in params.items()}
    name = spec.get("name", source or "vehicle")
    if not isinstance(name, str):
        raise VehicleFileError("name must be a string")
    if "mass" not in spec:
        raise VehicleFileError("no 'mass' (kg)")
    if "inertia" not in spec:
        raise VehicleFileError("no 'inertia' (kg m^2, [roll x, pitch y, yaw z])")
    mass = _number(_top_field(spec, "mass", names), names, "mass")
    gravity = _number(_top_field(spec, "gravity", names), names, "gravity")
    inertia = np.array(_vector(spec["inertia"], names, "inertia"))
    damping = np.array([_number(d, names, f"damping {k}") for k, d in zip(DAMPING_NAMES, _damping_raw(spec))])
    if not mass > 0:
        raise VehicleError(f"mass must be > 0 kg, got {mass:.6g}")
    if not gravity > 0:
        raise VehicleError(f"gravity must be > 0 m/s^2, got {gravity:.6g}")
    for axis, j in zip(("roll x", "pitch y", "yaw z"), inertia):
        if not j > 0:
            raise VehicleError(f"inertia about {axis} must be > 0 kg m^2, got {j:.6g}")
    _check_inertia_triangle(inertia)
    for k, d in zip(DAMPING_NAMES, damping):
        if d < 0:
            raise VehicleError(f"damping {k} must be >= 0, got {d:.6g}")
    shared_electrical = _electrical_table(spec, "", "electrical")
    thrusters = tuple(_build_thruster(t, i, names, shared_electrical)
                      for i, t in enumerate(_thruster_tables(spec)))
    return Vehicle(
        name=name, mass=mass, gravity=gravity, inertia=inertia, damping=damping,
        thrusters=thrusters, parameters=MappingProxyType(params),
        description=str(spec.get("description", "")), source=source,
        spec=spec if isinstance(spec, MappingProxyType) else MappingProxyType(dict(spec)),
    )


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


def _check_inertia_triangle(inertia):
    """Raise :class:`VehicleError` for principal moments no rigid body has."""
    bad = inertia_triangle_violations(inertia)
    if not bad.any():
        return
    i = int(np.flatnonzero(bad)[0])
    a, b = (k for k in range(3) if k != i)
    ax = _INERTIA_AXES
    raise VehicleError(
        f"inertia [{', '.join(f'{j:.6g}' for j in inertia)}] kg m^2 (roll x, pitch y, yaw z) is not a "
        f"rigid body's: {ax[i]} = {inertia[i]:.6g} kg m^2 is more than {ax[a]} + {ax[b]} = "
        f"{inertia[a] + inertia[b]:.6g} kg m^2; principal moments must satisfy J_x <= J_y + J_z, "
        f"J_y <= J_x + J_z and J_z <= J_x + J_y (equality for a flat plate; "
        f"{INERTIA_RTOL:.0%} allowed for measurement error)")


def _build_thruster(table, index, names, shared_electrical=None):
    label = f"thruster {index + 1}"
    position = np.array(_vector(table["position"], names, f"{label} position"))
    direction = np.array(_vector(table["direction"], names, f"{label} direction"))
    norm = float(np.linalg.norm(direction))
    if not norm > 1e-12:
        raise VehicleError(f"{label}: direction {direction.tolist()} has zero length")
    reaction = _number(table.get("reaction_torque", 0.0), names, f"{label} reaction_torque")
    min_thrust = _number(table.get("min_thrust", 0.0), names, f"{label} min_thrust")
    electrical = _build_electrics(_merged_electrical(table, label, shared_electrical), names, label)
    if "max_thrust" in table:
        max_thrust = _number(table["max_thrust"], names, f"{label} max_thrust")
        if electrical is not None and max_thrust > electrical.max_thrust * (1 + 1e-9):
            raise VehicleError(
                f"{label}: max_thrust {max_thrust:.6g} N is more than the thrust at max_voltage "
                f"{electrical.max_voltage:.6g} V ({electrical.max_thrust:.6g} N); lower max_thrust or "
                "leave it out to take the electrical limit")
    else:
        max_thrust = electrical.max_thrust if electrical is not None else math.inf
    if max_thrust < min_thrust:
        raise VehicleError(f"{label}: max_thrust {max_thrust:.6g} N is below min_thrust {min_thrust:.6g} N")
    name = table.get("name", f"thrust_{index + 1}")
    extra = {k: v for k, v in table.items() if k not in _THRUSTER_KEYS}
    return Thruster(position=position, direction=direction / norm, reaction_torque=reaction,
                    min_thrust=min_thrust, max_thrust=max_thrust, name=str(name),
                    extra=MappingProxyType(extra), electrical=electrical)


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
    unknown = [k for k in table if k not in ELECTRICAL_KEYS]
    if unknown:
        raise VehicleFileError(f"{where}electrical table: unknown key {unknown[0]!r}; allowed: "
                               + ", ".join(f"{k} ({u})" for k, u in ELECTRICAL_KEYS.items()))
    return table


def _merged_electrical(table, label, shared):
    merged = dict(shared or {})
    merged.update(_electrical_table(table, label, "electrical"))
    return merged


def _electrical_values(merged, names, label, symbolic=False):
    missing = [k for k in _ELECTRICAL_REQUIRED if k not in merged]
    if missing:
        raise VehicleFileError(
            f"{label} electrical data has no {missing[0]!r}; an electrical table needs "
            f"{', '.join(_ELECTRICAL_REQUIRED)} (beta and mobility are optional)")
    values = {}
    for key, raw in merged.items():
        if key == "beta" and isinstance(raw, str) and raw.strip() in LOSS_FACTORS:
            raw = LOSS_FACTORS[raw.strip()]
        values[key] = _number(raw, names, f"{label} electrical {key}", symbolic=symbolic)
    return values


def _build_electrics(merged, names, label):
    if not merged:
        return None
    values = _electrical_values(merged, names, label)
    try:
        return ThrusterElectrics(**values)
    except VehicleError as exc:
        raise VehicleError(f"{label}: {exc}") from None


def _symbolic_electrical_max_thrust(merged, names, label):
    v = _electrical_values(merged, names, label, symbolic=True)
    vmax, v0 = v["max_voltage"], v["onset_voltage"]
    return (thrust_coefficient(v["gap"], v.get("beta", 1), v.get("mobility", DEFAULT_MOBILITY))
            * v["townsend_C"] * vmax * (vmax - v0))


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
        torque = pos.cross(dirn) + k * dirn
        columns.append(dirn.col_join(torque))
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

