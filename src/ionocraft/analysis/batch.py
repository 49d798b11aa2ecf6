"""Batched analysis cores: many designs of one vehicle family at once, in NumPy.

A design sweep evaluates the same vehicle file at thousands of parameter
values.  Building one :class:`~ionocraft.model.vehicle.Vehicle` per design and
calling the single-design API costs about a millisecond per design; this
module does the same analysis with NumPy arrays over all designs at once
(N = 1 is the single case), with no per-design Python objects in the hot
path:

:func:`evaluate_array`
    the vehicle-file expression language (:mod:`ionocraft.model.expressions`)
    evaluated once over arrays of parameter values (same whitelist, nothing
    passed to :func:`eval`);
:func:`batch_vehicles`
    mass, inertia, damping, thruster geometry and limits of every design,
    validated like :func:`~ionocraft.model.vehicle.vehicle_from_spec` (an invalid
    design is marked, with the single-design API's own message);
:meth:`BatchVehicles.allocation_matrix`
    the 6 x N allocation matrices, shape (n, 6, N);
:func:`batch_hover_trim`
    the least-norm hover trim of :func:`~ionocraft.model.trim.hover_trim`
    (unique or least-norm case in closed form through a batched SVD; a
    design whose least-norm thrust breaks a limit but has redundant
    thrusters falls back to the single-design LP);
:func:`batch_jacobians`
    the exact hover A and B from the single model source (the compiled
    SymPy Jacobians of :mod:`ionocraft.model.linearization`, broadcast over designs);
:func:`batch_controllability_rank`
    the rank decision of :func:`~ionocraft.analysis.linear_controllability.controllability`:
    the same power-of-two state and input scaling (Ruiz equilibration of
    ``|A|^k |B|``, replicated step by step) and the same orthogonal
    staircase at the same tolerance ``1000 n eps ||[A_s, B_s]||_1``.

Each is tested against the single-design API on many designs
(``tests/test_batch.py``).

>>> import numpy as np
>>> from ionocraft.model.vehicle import load_vehicle
>>> v = load_vehicle("paper-ehdav")
>>> bv = batch_vehicles(v, {"alpha": np.array([0.0, 1e-6, 0.3])})
>>> trim = batch_hover_trim(bv)
>>> A, B = batch_jacobians(bv, trim.thrust)
>>> batch_controllability_rank(A, B).tolist()
[10, 12, 12]
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..errors import HoverInfeasibleError, IonocraftError, ParameterError, VehicleFileError
from ..model.expressions import CONSTANTS, FUNCTIONS, _parse
from ..model.states import N_STATES

__all__ = [
    "evaluate_array",
    "BatchVehicles",
    "batch_vehicles",
    "BatchHoverTrim",
    "batch_hover_trim",
    "batch_jacobians",
    "batch_state_scaling",
    "batch_controllability_rank",
]

_EPS = np.finfo(float).eps

_NUMPY_FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "atan2": np.arctan2, "sqrt": np.sqrt, "exp": np.exp, "log": np.log,
    "radians": np.radians, "degrees": np.degrees, "abs": np.abs,
}
assert set(_NUMPY_FUNCTIONS) == set(FUNCTIONS)

_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
           ast.Pow: np.power}
_UNARY = {ast.UAdd: np.positive, ast.USub: np.negative}


# --------------------------------------------------------------------------- expressions

def evaluate_array(value, names, size=None):
    """Evaluate a vehicle-file number or expression over arrays of parameter values.

    The language is that of :func:`ionocraft.model.expressions.evaluate` (numbers,
    parameter names, ``pi``, ``e``, ``deg``, ``+ - * / **`` and
    :data:`ionocraft.model.expressions.FUNCTIONS`); the expression is parsed once
    and evaluated with NumPy over all designs.  Where the scalar evaluator
    would raise for one design (a domain error, a division by zero, an
    overflow, an exponent above 64) the result is NaN for that design.

    Parameters
    ----------
    value : int, float or str
        A number or an expression such as ``"arm * cos(alpha)"``.
    names : dict
        Parameter name to a value or an array of values (one per design).
    size : int, optional
        Number of designs; the result is broadcast to shape (size,).  By
        default the broadcast shape of the arrays in `names`.

    Returns
    -------
    numpy.ndarray
        Float array of the broadcast shape; NaN where the value is not a
        finite real number.

    Raises
    ------
    ParameterError
        For a syntax error, an unknown name or function, or a construct that
        is not plain arithmetic (the same for every design).

    Examples
    --------
    >>> evaluate_array("2 * sin(alpha)", {"alpha": np.array([0.0, np.pi / 2])})
    array([0., 2.])
    >>> evaluate_array("sqrt(x)", {"x": np.array([4.0, -1.0])})
    array([ 2., nan])
    """
    if size is None:
        shapes = [np.shape(v) for v in names.values()]
        shape = np.broadcast_shapes(*shapes) if shapes else ()
    else:
        shape = (int(size),)
    if isinstance(value, bool):
        raise ParameterError(f"expected a number, got the boolean {value}")
    if isinstance(value, (int, float)):
        out = np.full(shape, float(value))
        out[~np.isfinite(out)] = np.nan
        return out
    if not isinstance(value, str):
        raise ParameterError(f"expected a number or an expression string, got {value!r}")
    tree = _parse(value)

    def visit(node):
        if isinstance(node, ast.Expression):
            return visit(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id in names:
                return np.asarray(names[node.id], dtype=float)
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            known = sorted(set(names) | set(CONSTANTS))
            raise ParameterError(f"unknown name {node.id!r} in {value!r}; known names: {', '.join(known)}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = visit(node.left), visit(node.right)
            result = _BINOPS[type(node.op)](left, right)
            if isinstance(node.op, ast.Pow):
                result = np.where(np.abs(right) > 64, np.nan, result)
            return result
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](visit(node.operand))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in _NUMPY_FUNCTIONS:
                raise ParameterError(
                    f"unknown function {node.func.id!r} in {value!r}; allowed: {', '.join(FUNCTIONS)}")
            arity = 2 if node.func.id == "atan2" else 1
            if len(node.args) != arity:     # NumPy would take a second argument as `out`
                raise ParameterError(f"cannot evaluate {value!r}: {node.func.id}() takes {arity} "
                                     f"argument{'s' if arity > 1 else ''}, got {len(node.args)}")
            return _NUMPY_FUNCTIONS[node.func.id](*[visit(a) for a in node.args])
        raise ParameterError(
            f"{value!r} is not plain arithmetic (numbers, parameter names, + - * / **, "
            f"and {', '.join(FUNCTIONS)})")

    with np.errstate(all="ignore"):
        try:
            result = visit(tree)
        except TypeError as exc:      # wrong number of function arguments
            raise ParameterError(f"cannot evaluate {value!r}: {exc}") from None
        out = np.array(np.broadcast_to(np.asarray(result, dtype=float), shape), dtype=float)
    out[~np.isfinite(out)] = np.nan
    return out


# --------------------------------------------------------------------------- vehicles

@dataclass(frozen=True, eq=False)
class BatchVehicles:
    """Many designs of one vehicle file, as arrays (leading axis: design).

    Invalid designs (``valid`` False) carry the base vehicle's numbers in
    every array, so batched linear algebra never sees NaN; their
    ``errors`` entry says what is wrong (the single-design API's message).

    Attributes
    ----------
    base : Vehicle
        The vehicle the designs are variations of.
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
        Thruster electrics (:data:`ionocraft.model.thruster.ELECTRICAL_KEYS`), shape
        (n, N) each, NaN for a thruster without electrical data; None when no
        thruster has any.
    swept : frozenset of str
        The parameters given per design (the others are the base vehicle's,
        or follow the swept ones when derived from them).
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

        Column i of design j is ``[d; r x d + k d]`` as in
        :meth:`ionocraft.model.vehicle.Vehicle.allocation_matrix`.
        """
        d = self.direction
        torque = np.cross(self.position, d) + self.reaction_torque[..., None] * d
        return np.concatenate([d, torque], axis=-1).transpose(0, 2, 1)

    def subset(self, index):
        """The designs selected by `index` (integer indices or a boolean mask).

        Parameters
        ----------
        index : array_like of int or bool
        """
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        take = {k: v[index] for k, v in self.parameters.items()}
        return BatchVehicles(
            base=self.base, parameters=take, mass=self.mass[index], gravity=self.gravity[index],
            inertia=self.inertia[index], damping=self.damping[index], position=self.position[index],
            direction=self.direction[index], reaction_torque=self.reaction_torque[index],
            min_thrust=self.min_thrust[index], max_thrust=self.max_thrust[index],
            valid=self.valid[index], errors=[self.errors[i] for i in index],
            electrical=None if self.electrical is None else {k: v[index] for k, v in self.electrical.items()},
            swept=self.swept)

    def vehicle(self, index):
        """Design `index` as a single :class:`~ionocraft.model.vehicle.Vehicle` (single-design API).

        Parameters
        ----------
        index : int

        Raises
        ------
        IonocraftError
            If the design is invalid (the reason in :attr:`errors`).
        """
        from dataclasses import replace
        from types import MappingProxyType

        from ..model.vehicle import Thruster, Vehicle

        j = int(index)
        if not self.valid[j]:
            raise IonocraftError(self.errors[j])
        base = self.base
        # a swept derived parameter is overridden (it no longer follows its expression)
        params = MappingProxyType({name: replace(p, value=float(self.parameters[name][j]),
                                                 expression=None if name in self.swept else p.expression)
                                   if name in self.parameters else p for name, p in base.parameters.items()})
        thrusters = []
        for i, t in enumerate(base.thrusters):
            electrical = t.electrical
            if self.electrical is not None and electrical is not None:
                from ..model.thruster import ELECTRICAL_KEYS, ThrusterElectrics

                electrical = ThrusterElectrics(**{k: float(self.electrical[k][j, i]) for k in ELECTRICAL_KEYS})
            thrusters.append(Thruster(
                position=self.position[j, i].copy(), direction=self.direction[j, i].copy(),
                reaction_torque=float(self.reaction_torque[j, i]), min_thrust=float(self.min_thrust[j, i]),
                max_thrust=float(self.max_thrust[j, i]), name=t.name, extra=t.extra, electrical=electrical))
        # the arrays were evaluated from the same file and parameters: the same vehicle
        # as base.with_parameters(...) without evaluating every expression again
        return Vehicle(name=base.name, mass=float(self.mass[j]), gravity=float(self.gravity[j]),
                       inertia=self.inertia[j].copy(), damping=self.damping[j].copy(), thrusters=tuple(thrusters),
                       parameters=params, description=base.description, source=base.source, spec=base.spec)


def batch_vehicles(vehicle, values):
    """Evaluate a vehicle file at many parameter values at once.

    Parameters
    ----------
    vehicle : Vehicle
        The base vehicle; its file (``vehicle.spec``) is re-evaluated, with
        its current parameter values for the parameters not in `values`,
        except that a derived parameter (``Parameter.expression``) not in
        `values` follows the swept values of the parameters it is defined
        from (as :meth:`~ionocraft.model.vehicle.Vehicle.with_parameters` does).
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
    """
    from ..model.vehicle import (_damping_raw, _dependencies, _parameter_order, _thruster_tables, _top_field,
                          inertia_triangle_violations)

    params = vehicle.parameters
    unknown = [k for k in values if k not in params]
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; this vehicle's parameters are: "
                             f"{', '.join(params) or '(none)'}")
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in values.items()}
    lengths = {a.shape for a in arrays.values()}
    if len(lengths) > 1 or any(len(s) != 1 for s in lengths):
        raise ParameterError("parameter arrays must be one-dimensional and of the same length")
    n = next(iter(lengths))[0] if lengths else 1
    names = {}
    varying = set(arrays)       # swept, or derived from a swept parameter
    bad = np.zeros(n, dtype=bool)
    for name in _parameter_order(params):
        p = params[name]
        arr = arrays.get(name)
        if arr is None and p.expression is not None and _dependencies(p, params) & varying:
            # derived and not swept: follows the swept values, as with_parameters does
            varying.add(name)
            try:
                arr = evaluate_array(p.expression, names, size=n)
            except ParameterError as exc:
                raise VehicleFileError(f"parameter {name!r}: {exc}") from None
        elif arr is None:
            arr = np.full(n, p.value)
        ok = np.isfinite(arr)
        if p.lower is not None:
            ok &= arr > p.lower
        if p.upper is not None:
            ok &= arr < p.upper
        bad |= ~ok
        names[name] = arr
    names = {name: names[name] for name in params}     # file order
    spec = vehicle.spec

    def number(raw, what):
        try:
            return evaluate_array(raw, names, size=n)
        except ParameterError as exc:
            raise VehicleFileError(f"{what}: {exc}") from None

    mass = number(_top_field(spec, "mass", names), "mass")
    gravity = number(_top_field(spec, "gravity", names), "gravity")
    inertia = np.stack([number(r, f"inertia[{i}]") for i, r in enumerate(spec["inertia"])], axis=-1)
    damping = np.stack([number(d, "damping") for d in _damping_raw(spec)], axis=-1)
    tables = _thruster_tables(spec)
    pos, dirn, react, lo, hi, elec = [], [], [], [], [], []
    for i, t in enumerate(tables):
        label = f"thruster {i + 1}"
        pos.append(np.stack([number(r, f"{label} position") for r in t["position"]], axis=-1))
        dirn.append(np.stack([number(r, f"{label} direction") for r in t["direction"]], axis=-1))
        react.append(number(t.get("reaction_torque", 0.0), f"{label} reaction_torque"))
        lo.append(number(t.get("min_thrust", 0.0), f"{label} min_thrust"))
        e, e_bad = _electrics(vehicle, t, label, number, n)
        elec.append(e)
        bad |= e_bad
        if "max_thrust" in t:
            cap = number(t["max_thrust"], f"{label} max_thrust")
            if e is not None:   # vehicle_from_spec refuses a max_thrust above the electrical limit
                with np.errstate(invalid="ignore"):
                    bad |= cap > e["max_thrust"] * (1 + 1e-9)
            hi.append(cap)
        else:
            hi.append(e["max_thrust"] if e is not None else np.full(n, math.inf))
    position = np.stack(pos, axis=1)
    direction = np.stack(dirn, axis=1)
    reaction = np.stack(react, axis=1)
    min_thrust = np.stack(lo, axis=1)
    max_thrust = np.stack(hi, axis=1)
    # "max_thrust absent" is +inf by design; every other non-finite value is an error.
    hi_ok = np.where(np.isinf(max_thrust) & (max_thrust > 0), True, np.isfinite(max_thrust))
    norm = np.linalg.norm(direction, axis=-1)
    with np.errstate(invalid="ignore"):
        bad |= ~(mass > 0) | ~(gravity > 0) | ~np.all(inertia > 0, axis=1)
        bad |= np.any(inertia_triangle_violations(inertia), axis=1)
        bad |= ~np.all(damping >= 0, axis=1)
        bad |= ~np.all(np.isfinite(position), axis=(1, 2)) | ~np.all(np.isfinite(reaction), axis=1)
        bad |= ~np.all(norm > 1e-12, axis=1) | ~np.all(np.isfinite(min_thrust), axis=1)
        bad |= ~np.all(hi_ok, axis=1) | np.any(max_thrust < min_thrust, axis=1)
    direction = direction / np.where(norm > 1e-12, norm, 1.0)[..., None]
    electrical = None
    if any(e is not None for e in elec):
        from ..model.thruster import ELECTRICAL_KEYS

        electrical = {k: np.stack([e[k] if e is not None else np.full(n, np.nan) for e in elec], axis=1)
                      for k in (*ELECTRICAL_KEYS, "max_thrust")}
    errors = [None] * n
    valid = ~bad
    if bad.any():
        base = _base_arrays(vehicle)
        for arr, ref in zip((mass, gravity, inertia, damping, position, direction, reaction,
                             min_thrust, max_thrust), base):
            arr[bad] = ref
        for i in np.flatnonzero(bad):
            design = {k: float(v[i]) for k, v in arrays.items()}
            try:
                vehicle.with_parameters(design)
            except IonocraftError as exc:
                errors[i] = str(exc)
            else:   # cannot happen if the checks above mirror vehicle_from_spec; keep it visible
                errors[i] = "invalid design: a vehicle quantity is not a finite number"
    if electrical is not None and bad.any():
        ref = np.array([[getattr(t.electrical, k) if t.electrical is not None else np.nan
                         for t in vehicle.thrusters] for k in ELECTRICAL_KEYS])
        for j, k in enumerate(ELECTRICAL_KEYS):
            electrical[k][bad] = ref[j]
        electrical["max_thrust"][bad] = [t.electrical.max_thrust if t.electrical is not None else np.nan
                                         for t in vehicle.thrusters]
    return BatchVehicles(base=vehicle, parameters=names, mass=mass, gravity=gravity, inertia=inertia,
                         damping=damping, position=position, direction=direction,
                         reaction_torque=reaction, min_thrust=min_thrust, max_thrust=max_thrust,
                         valid=valid, errors=errors, electrical=electrical, swept=frozenset(arrays))


def _electrics(vehicle, table, label, number, n):
    """Batched electrical data of one thruster (as vehicle_from_spec reads it) and the invalid designs."""
    try:
        from ..model.thruster import DEFAULT_MOBILITY, ELECTRICAL_KEYS, LOSS_FACTORS, thrust_coefficient
        from ..model.vehicle import _ELECTRICAL_REQUIRED, _electrical_table, _merged_electrical
    except ImportError:          # a vehicle module without electrical data
        return None, np.zeros(n, dtype=bool)
    merged = _merged_electrical(table, label, _electrical_table(vehicle.spec, "", "electrical"))
    if not merged:
        return None, np.zeros(n, dtype=bool)
    missing = [k for k in _ELECTRICAL_REQUIRED if k not in merged]
    if missing:
        raise VehicleFileError(f"{label} electrical data has no {missing[0]!r}; an electrical table needs "
                               f"{', '.join(_ELECTRICAL_REQUIRED)} (beta and mobility are optional)")
    values = {"beta": np.ones(n), "mobility": np.full(n, DEFAULT_MOBILITY)}
    for key, raw in merged.items():
        if key == "beta" and isinstance(raw, str) and raw.strip() in LOSS_FACTORS:
            raw = LOSS_FACTORS[raw.strip()]
        values[key] = number(raw, f"{label} electrical {key}")
    with np.errstate(invalid="ignore"):
        ok = np.ones(n, dtype=bool)
        for key in ELECTRICAL_KEYS:
            ok &= ~np.isnan(values[key])
        ok &= (values["gap"] > 0) & np.isfinite(values["gap"])
        ok &= (values["townsend_C"] > 0) & np.isfinite(values["townsend_C"])
        ok &= (values["onset_voltage"] >= 0) & np.isfinite(values["onset_voltage"])
        ok &= (values["beta"] > 0) & (values["beta"] <= 1)
        ok &= (values["mobility"] > 0) & np.isfinite(values["mobility"])
        ok &= values["max_voltage"] > values["onset_voltage"]
        vmax, v0 = values["max_voltage"], values["onset_voltage"]
        values["max_thrust"] = (thrust_coefficient(values["gap"], values["beta"], values["mobility"])
                                * values["townsend_C"] * vmax * (vmax - v0))
    return values, ~ok


def _base_arrays(vehicle):
    th = vehicle.thrusters
    return (vehicle.mass, vehicle.gravity, vehicle.inertia, vehicle.damping,
            np.array([t.position for t in th]), np.array([t.direction for t in th]),
            np.array([t.reaction_torque for t in th]), np.array([t.min_thrust for t in th]),
            np.array([t.max_thrust for t in th]))


# --------------------------------------------------------------------------- hover trim

@dataclass(frozen=True, eq=False)
class BatchHoverTrim:
    """Result of :func:`batch_hover_trim` (leading axis: design).

    Attributes
    ----------
    thrust : numpy.ndarray, shape (n, N)
        Hover thrust per thruster (N); NaN where hover is infeasible or the
        design is invalid.
    feasible : numpy.ndarray of bool, shape (n,)
        True where an admissible thrust holds level hover.
    margin : numpy.ndarray, shape (n,)
        Smallest distance (N) from a hover thrust to its nearest limit;
        negative where infeasible (minus the largest violation of the
        least-norm, or least-violation, thrust); NaN when no thrust at all
        gives the hover wrench, or the design is invalid.
    unique : numpy.ndarray of bool, shape (n,)
        True where the allocation has no null space.
    residual : numpy.ndarray, shape (n,)
        Relative residual ``|A u - w_hover| / (m g)`` of the least-norm thrust.
    errors : list of (str or None)
        Why hover is infeasible (the message of
        :class:`~ionocraft.errors.HoverInfeasibleError`) or the design is
        invalid; None where feasible.
    """

    thrust: np.ndarray
    feasible: np.ndarray
    margin: np.ndarray
    unique: np.ndarray
    residual: np.ndarray
    errors: list = field(repr=False)

    def subset(self, index):
        """The designs selected by integer `index`.

        Parameters
        ----------
        index : array_like of int
        """
        index = np.asarray(index)
        return BatchHoverTrim(thrust=self.thrust[index], feasible=self.feasible[index],
                              margin=self.margin[index], unique=self.unique[index],
                              residual=self.residual[index], errors=[self.errors[i] for i in index])


def batch_hover_trim(vehicles):
    """Least-norm admissible hover thrust of many designs (batched :func:`ionocraft.model.trim.hover_trim`).

    Per design, the allocation rows are scaled as in
    :func:`~ionocraft.model.trim.hover_trim` and the least-norm solution of
    ``A u = [0, 0, m g, 0, 0, 0]`` comes from one batched SVD.  When it lies
    within the thrust limits it is the trim (as in ``hover_trim``).  When it
    does not and the allocation is injective (unique trim), hover is
    infeasible, with the same message as ``hover_trim``.  When it does not
    and the thrusters are redundant, the design goes through ``hover_trim``
    itself (LP feasibility and bounded least norm).

    Parameters
    ----------
    vehicles : BatchVehicles

    Returns
    -------
    BatchHoverTrim
    """
    from ..model.trim import _format_force, _violations, hover_trim

    bv = vehicles
    n, m = bv.n_designs, bv.n_thrusters
    alloc = bv.allocation_matrix()
    weight = bv.weight
    arm = np.maximum(np.linalg.norm(bv.position, axis=-1).max(axis=1, initial=0.0), 1e-12)
    arm = np.maximum(arm, np.abs(bv.reaction_torque).max(axis=1, initial=0.0))
    scale = np.stack([np.ones(n), np.ones(n), np.ones(n), 1 / arm, 1 / arm, 1 / arm], axis=1) / weight[:, None]
    a_s = scale[:, :, None] * alloc
    w_s = scale[:, 2] * weight               # [0, 0, 1, 0, 0, 0] up to rounding, as in hover_trim
    u, s, vt = np.linalg.svd(a_s, full_matrices=False)
    smax = s[:, :1]
    cut = _EPS * max(6, m) * smax            # lstsq's rcond=None cutoff
    inv = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
    coef = u[:, 2, :] * w_s[:, None] * inv   # U^T w_s / s
    u0 = np.einsum("nkj,nk->nj", vt, coef)
    w_target = np.zeros((n, 6))
    w_target[:, 2] = w_s
    residual = np.linalg.norm(np.einsum("nij,nj->ni", a_s, u0) - w_target, axis=1)
    rank = np.sum(s > 1e-9 * smax, axis=1)
    unique = rank == m
    lo, hi = bv.min_thrust, bv.max_thrust
    tol = 1e-9 * weight[:, None]
    inside = ~np.any((u0 < lo - tol) | (u0 > hi + tol), axis=1)
    level = residual <= 1e-7
    with np.errstate(invalid="ignore"):
        dist = np.minimum(u0 - lo, hi - u0).min(axis=1)
    feasible = bv.valid & level & inside
    thrust = np.where(feasible[:, None], np.clip(u0, lo, hi), np.nan)
    clipped = np.minimum(thrust - lo, hi - thrust).min(axis=1)
    margin = np.where(feasible, clipped, np.where(level & bv.valid, dist, np.nan))
    errors = [None] * n
    name = bv.base.name
    for i in np.flatnonzero(~feasible):
        if not bv.valid[i]:
            errors[i] = bv.errors[i]
            continue
        if not level[i]:
            wrench = alloc[i] @ u0[i] - np.array([0.0, 0.0, weight[i], 0.0, 0.0, 0.0])
            errors[i] = (f"{name} cannot hover level: no combination of thrusts gives a vertical force "
                         f"m g = {_format_force(weight[i])} with zero torque (best residual force "
                         f"{_format_force(float(np.linalg.norm(wrench[:3])))}, torque "
                         f"{float(np.linalg.norm(wrench[3:])):.3g} N m)")
            continue
        if unique[i]:
            problems = _violations(SimpleNamespace(thrust_limits=np.stack([lo[i], hi[i]], axis=1)),
                                   u0[i], tol[i, 0])
            errors[i] = f"{name} cannot hover: " + "; ".join(problems)
            continue
        try:     # redundant thrusters: the single-design LP decides
            trim = hover_trim(bv.vehicle(i))
        except HoverInfeasibleError as exc:
            errors[i] = str(exc)
            if exc.required_thrust is not None:
                req = np.asarray(exc.required_thrust)
                margin[i] = np.minimum(req - lo[i], hi[i] - req).min()
        else:
            feasible[i] = True
            thrust[i] = trim.thrust
            margin[i] = trim.margin.min()
    return BatchHoverTrim(thrust=thrust, feasible=feasible, margin=margin, unique=unique,
                          residual=residual, errors=errors)


# --------------------------------------------------------------------------- linearization

def batch_jacobians(vehicles, thrust, model="paper"):
    """Exact hover Jacobians A and B of many designs.

    The compiled Jacobians of the single model source
    (:mod:`ionocraft.model.linearization`) are evaluated once with arrays of
    masses, inertias, damping and wrenches, at the level hover state.

    Parameters
    ----------
    vehicles : BatchVehicles
    thrust : array_like, shape (n, N)
        Thrust per thruster (N), e.g. :attr:`BatchHoverTrim.thrust`.  Rows
        with NaN give NaN matrices.
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    A : numpy.ndarray, shape (n, 12, 12)
    B : numpy.ndarray, shape (n, 12, N)
    """
    from ..model.dynamics import check_model
    from ..model.linearization import _compiled_jacobians, body_wrench

    check_model(model)
    bv = vehicles
    alloc = bv.allocation_matrix()
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape != (bv.n_designs, bv.n_thrusters):
        raise ParameterError(f"thrust must have shape ({bv.n_designs}, {bv.n_thrusters}), got {thrust.shape}")
    wrench = body_wrench(alloc, thrust)
    jac_x, jac_w = _compiled_jacobians(model)
    zeros = np.zeros(bv.n_designs)
    args = (*([zeros] * N_STATES), *wrench.T, bv.mass, *bv.inertia.T, *bv.damping.T, bv.gravity)
    a = jac_x(*args)
    b = jac_w(*args) @ alloc
    return a, b


# --------------------------------------------------------------------------- controllability

def _ruiz_sparse(values, row_of, n_rows, col_of, n_cols, iterations=40):
    """Batched :func:`ionocraft.analysis.linear_controllability._ruiz` on a nonzero pattern.

    `values` (nnz, n) are the absolute entries at (row_of, col_of), a pattern
    shared by the batch (entries may be 0; `row_of` sorted); the zeros
    elsewhere change no row or column maximum, so this is the same
    iteration, design by design, with the same stopping rule.
    """
    n = values.shape[1]
    rows = np.ones((n_rows, n))
    cols = np.ones((n_cols, n))
    if values.shape[0] == 0:
        return rows.T, cols.T
    order_c = np.argsort(col_of, kind="stable")
    r_keys, r_start = np.unique(row_of, return_index=True)
    c_keys, c_start = np.unique(col_of[order_c], return_index=True)
    active = np.arange(n)
    vals, act_rows, act_cols = values, rows, cols
    for _ in range(iterations):
        scaled = vals * act_rows[row_of] * act_cols[col_of]
        rmax = np.zeros((n_rows, active.size))
        cmax = np.zeros((n_cols, active.size))
        rmax[r_keys] = np.maximum.reduceat(scaled, r_start, axis=0)
        cmax[c_keys] = np.maximum.reduceat(scaled[order_c], c_start, axis=0)
        r = np.where(rmax > 0, 1 / np.sqrt(np.where(rmax > 0, rmax, 1)), 1.0)
        c = np.where(cmax > 0, 1 / np.sqrt(np.where(cmax > 0, cmax, 1)), 1.0)
        act_rows = act_rows * r
        act_cols = act_cols * c
        done = np.all(np.abs(np.log2(r)) < 0.5, axis=0) & np.all(np.abs(np.log2(c)) < 0.5, axis=0)
        if done.any():
            rows[:, active[done]] = act_rows[:, done]
            cols[:, active[done]] = act_cols[:, done]
            keep = ~done
            active, vals = active[keep], vals[:, keep]
            act_rows, act_cols = act_rows[:, keep], act_cols[:, keep]
        if active.size == 0:
            break
    if active.size:
        rows[:, active] = act_rows
        cols[:, active] = act_cols
    return 2.0 ** np.round(np.log2(rows.T)), 2.0 ** np.round(np.log2(cols.T))


def _gather(blocks):
    """Shared nonzero pattern of a list of (n, r, c_j) blocks side by side: (values (nnz, n), rows, cols)."""
    parts, rows_, cols_ = [], [], []
    offset = 0
    for blk in blocks:
        r_idx, c_idx = np.nonzero(np.any(blk != 0, axis=0))
        parts.append(blk[:, r_idx, c_idx].T)
        rows_.append(r_idx)
        cols_.append(c_idx + offset)
        offset += blk.shape[2]
    values = np.concatenate(parts, axis=0)
    row_of = np.concatenate(rows_)
    col_of = np.concatenate(cols_)
    order = np.argsort(row_of, kind="stable")
    return np.abs(values[order]), row_of[order], col_of[order], offset


def batch_state_scaling(A, B):
    """Power-of-two state and input scales of many systems (batched, exact replica).

    The scaling :func:`~ionocraft.analysis.linear_controllability.controllability`
    applies before deciding the rank: Ruiz equilibration of the normalized
    blocks ``|A|^k |B|`` for the states, then of ``rows * B`` for the inputs.

    Parameters
    ----------
    A : array_like, shape (n, k, k)
    B : array_like, shape (n, k, m)

    Returns
    -------
    rows : numpy.ndarray, shape (n, k)
        State scale (scaled state = rows * state).
    cols : numpy.ndarray, shape (n, m)
        Input scale.
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    n, k, _ = a.shape
    abs_a = np.abs(a)
    block = np.abs(b)
    blocks = []
    for _ in range(k):
        top = block.max(axis=(1, 2), initial=0.0)
        block = block / np.where(top > 0, top, 1.0)[:, None, None]   # x / 1 is exact
        blocks.append(block)
        if not block.any():      # every later block is zero too
            break
        block = abs_a @ block
    values, row_of, col_of, n_cols = _gather(blocks)
    rows, _ = _ruiz_sparse(values, row_of, k, col_of, n_cols)
    values, row_of, col_of, n_cols = _gather([rows[:, :, None] * b])
    _, cols = _ruiz_sparse(values, row_of, k, col_of, n_cols)
    return rows, cols


def _jacobi_svd(mat, active, sweeps=30):
    """One-sided Jacobi orthogonalization of the columns of each (r x c) matrix.

    Returns the rotated matrices: orthogonal columns whose norms are the
    singular values and whose directions are left singular vectors.
    """
    w = mat.copy()
    c = w.shape[2]
    if c < 2:
        return w
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _jacobi_sweeps(w, active, c, sweeps)


def _jacobi_sweeps(w, active, c, sweeps):
    for _ in range(sweeps):
        rotated = False
        for p in range(c - 1):
            for q in range(p + 1, c):
                wp, wq = w[:, :, p], w[:, :, q]
                alpha = np.einsum("ni,ni->n", wp, wp)
                beta = np.einsum("ni,ni->n", wq, wq)
                gamma = np.einsum("ni,ni->n", wp, wq)
                need = active & (np.abs(gamma) > _EPS * np.sqrt(alpha * beta)) & (gamma != 0)
                if not need.any():
                    continue
                rotated = True
                idx = np.flatnonzero(need)
                al, be, ga = alpha[idx], beta[idx], gamma[idx]
                zeta = (be - al) / (2 * ga)
                t = np.sign(zeta) / (np.abs(zeta) + np.hypot(1.0, zeta))
                t = np.where(zeta == 0, 1.0, t)
                cs = 1 / np.hypot(1.0, t)
                sn = cs * t
                xp, xq = wp[idx], wq[idx]
                w[idx, :, p] = cs[:, None] * xp - sn[:, None] * xq
                w[idx, :, q] = sn[:, None] * xp + cs[:, None] * xq
        if not rotated:
            break
    return w


def _project_out(basis, mat):
    """mat minus its projection on the orthonormal columns of `basis` (twice, for accuracy)."""
    for _ in range(2):
        mat = mat - basis @ (basis.transpose(0, 2, 1) @ mat)
    return mat


def _equilibrate_dense(mat):
    """Power-of-two row and column scales (n, r), (n, c) for a batch of matrices (n, r, c).

    Rows to unit max, then columns, then rows again: enough to bring every
    nonzero row and column to O(1) for a rank decision (rank is invariant
    under any row and column scaling).
    """
    m = np.abs(mat)

    def inverse_max(values, axis):
        top = values.max(axis=axis)
        return np.where(top > 0, 2.0 ** -np.round(np.log2(np.where(top > 0, top, 1.0))), 1.0)

    rows = inverse_max(m, 2)
    cols = inverse_max(m * rows[:, :, None], 1)
    rows = rows * inverse_max(m * rows[:, :, None] * cols[:, None, :], 2)
    return rows, cols


def _nilpotent_designs(a):
    """Boolean (n,): A^p = 0 for some p <= k (exactly), per design of a batch (n, k, k)."""
    n, k, _ = a.shape
    result = np.zeros(n, dtype=bool)
    candidates = np.flatnonzero(np.trace(a, axis1=1, axis2=2) == 0)    # a nilpotent matrix has trace 0
    if candidates.size == 0:
        return result
    base = a[candidates]
    power = base
    alive = np.ones(candidates.size, dtype=bool)
    for _ in range(k):
        zero = ~np.any(power != 0, axis=(1, 2))
        result[candidates[zero & alive]] = True
        alive &= ~zero
        if not alive.any():
            break
        power = power @ base
    return result


def batch_controllability_rank(A, B, rtol=None, method="svd"):
    """Kalman rank of many systems, decided as :func:`~ionocraft.analysis.linear_controllability.controllability` does.

    The systems are scaled with :func:`batch_state_scaling`; the rank is the
    dimension reached by the orthogonal controllability staircase on the
    scaled system, at tolerance ``rtol * max(||A_s||_1, ||B_s||_1)``.  Each
    staircase step keeps the singular values above the tolerance of the
    part of ``A_s V_new`` orthogonal to the basis found so far (the
    singular values of the sub-block the staircase works on, which are
    basis independent).

    Parameters
    ----------
    A : array_like, shape (n, k, k)
    B : array_like, shape (n, k, m)
    rtol : float, optional
        Relative tolerance; default ``1000 k eps``
        (:func:`~ionocraft.analysis.linear_controllability.default_rtol`).
    method : {'svd', 'jacobi'}, optional
        How each step's singular values are computed: LAPACK's batched SVD
        (default) or a one-sided Jacobi iteration vectorized over the
        designs (faster for large batches, as accurate).

    Returns
    -------
    numpy.ndarray of int, shape (n,)
        The rank; -1 for a system with non-finite entries.

    Examples
    --------
    >>> A = np.array([[[0.0, 1.0], [0.0, 0.0]]] * 2)
    >>> B = np.array([[[0.0], [1.0]], [[1.0], [0.0]]])
    >>> batch_controllability_rank(A, B).tolist()
    [2, 1]
    """
    from .linear_controllability import default_rtol

    if method not in ("svd", "jacobi"):
        raise ParameterError(f"method must be 'svd' or 'jacobi', got {method!r}")
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2] or b.ndim != 3 or b.shape[:2] != a.shape[:2]:
        raise ParameterError(f"A must have shape (n, k, k) and B (n, k, m), got {a.shape} and {b.shape}")
    n, k, m = b.shape
    finite = np.all(np.isfinite(a), axis=(1, 2)) & np.all(np.isfinite(b), axis=(1, 2))
    rank = np.full(n, -1, dtype=int)
    if not finite.any():
        return rank
    idx_f = np.flatnonzero(finite)
    a, b = a[idx_f], b[idx_f]
    rtol = default_rtol(k) if rtol is None else float(rtol)
    # Shortcut (PBH): a nilpotent A has the single eigenvalue 0, so (A, B) is
    # controllable iff [A, B] has full row rank, which any row and column scaling
    # preserves: equilibrate [A, B] (powers of two) and count its singular values.
    # Such designs (the undamped hover of every design of a sweep) are rank k
    # without the staircase; the others take the staircase below.
    nilpotent = _nilpotent_designs(a)
    if nilpotent.any():
        pbh = np.concatenate([a[nilpotent], b[nilpotent]], axis=2)
        r_s, c_s = _equilibrate_dense(pbh)
        pbh = pbh * r_s[:, :, None] * c_s[:, None, :]
        sv = np.linalg.svd(pbh, compute_uv=False)
        tol_pbh = rtol * np.maximum(np.abs(pbh).sum(axis=1).max(axis=1), 1e-300)
        full = np.zeros(a.shape[0], dtype=bool)
        full[np.flatnonzero(nilpotent)] = np.sum(sv > tol_pbh[:, None], axis=1) == k
        rank[idx_f[full]] = k
        idx_f, a, b = idx_f[~full], a[~full], b[~full]
        if idx_f.size == 0:
            return rank
    nf = a.shape[0]
    rows, cols = batch_state_scaling(a, b)
    a_s = rows[:, :, None] * a / rows[:, None, :]
    b_s = rows[:, :, None] * b * cols[:, None, :]
    norm = np.maximum(np.maximum(np.abs(a_s).sum(axis=1).max(axis=1), np.abs(b_s).sum(axis=1).max(axis=1)),
                      1e-300)
    tol = rtol * norm
    found = np.zeros(nf, dtype=int)
    basis = np.zeros((nf, k, 0))
    new = b_s
    active = np.ones(nf, dtype=bool)
    for _ in range(k):
        sub = new if basis.shape[2] == 0 else _project_out(basis, new)
        rows_nz = np.flatnonzero(np.any(sub != 0, axis=(0, 2)))    # rows zero in every design stay zero
        if rows_nz.size == 0:           # nothing new anywhere: every rank is final
            break
        if method == "svd":
            u_nz, s, _ = np.linalg.svd(sub[:, rows_nz, :], full_matrices=False)
            if s.shape[1] < m:          # fewer nonzero rows than columns
                s = np.concatenate([s, np.zeros((nf, m - s.shape[1]))], axis=1)
                u_nz = np.concatenate([u_nz, np.zeros((nf, rows_nz.size, m - u_nz.shape[2]))], axis=2)
            keep = s > tol[:, None]
            vecs = np.zeros((nf, k, m))
            vecs[:, rows_nz, :] = u_nz * keep[:, None, :]
        else:
            w = _jacobi_svd(sub, active)
            s = np.linalg.norm(w, axis=1)
            keep = s > tol[:, None]
            vecs = w / np.where(keep, s, 1.0)[:, None, :] * keep[:, None, :]
        rho = np.where(active, np.minimum(keep.sum(axis=1), k - found), 0)
        found += rho
        active &= (rho > 0) & (found < k)
        if not active.any():
            break
        vecs = vecs * active[:, None, None]      # finished designs add nothing more
        basis = np.concatenate([basis, vecs], axis=2)
        new = a_s @ vecs
    rank[idx_f] = found
    return rank
