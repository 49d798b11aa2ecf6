"""Jacobian linearization: exact numeric Jacobians and the symbolic A and B.

The Jacobians of each model are derived once with SymPy from the single
model source (:mod:`ionocraft.model.dynamics`) and compiled with ``lambdify``, so
the numeric A and B are exact (no finite differences) and vectorized over a
batch of states.  The thrust Jacobian is ``B = (d f / d wrench) @ allocation``.
:func:`batch_jacobians` evaluates the same compiled Jacobians over many designs
(:class:`~ionocraft.model.vehicle.BatchVehicles`) at once.

The symbolic route (:func:`symbolic_linearization`) evaluates the vehicle's
file with its parameters as SymPy symbols and gives A and B as SymPy
matrices in them: for the presets, eq. 21, eq. 32 (typo corrected) and the
A of eqs. 20 and 31 that the paper does not print.

>>> from ionocraft.model.vehicle import load_vehicle
>>> sys = linearize(load_vehicle("paper-ehdav"))
>>> sys.nstates, sys.ninputs, sys.state_labels[10]
(12, 4, 'yaw')
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from ..io.cache import cache_path, package_sources, read_cached, write_cached
from ..io.reprs import compact_repr
from .dynamics import PARAMETER_ARGS, check_model, check_state, check_thrust, symbolic_derivative
from .states import N_STATES, STATE_NAMES, input_names
from .trim import hover_state, hover_trim

__all__ = [
    "body_wrench",
    "jacobians",
    "batch_jacobians",
    "linearize",
    "symbolic_linearization",
    "SymbolicLinearization",
    "symbolic_model",
]

_WRENCH_SYMBOLS = ("F_x", "F_y", "F_z", "tau_x", "tau_y", "tau_z")
_DAMPING_SYMBOLS = ("B_x", "B_y", "B_z", "B_roll", "B_pitch", "B_yaw")


@lru_cache(maxsize=None)
def symbolic_model(model):
    """Generic symbolic model: (f, state symbols, wrench symbols, parameter symbols).

    The parameters are plain symbols named after
    :data:`ionocraft.model.dynamics.PARAMETER_ARGS`.
    """
    import sympy

    check_model(model)
    state = sympy.symbols(STATE_NAMES, real=True)
    wrench = sympy.symbols(_WRENCH_SYMBOLS, real=True)
    params = sympy.symbols(PARAMETER_ARGS, positive=True)
    mass, jx, jy, jz, *damping, gravity = params
    f = symbolic_derivative(model, state, wrench, mass, (jx, jy, jz), damping, gravity)
    return f, state, wrench, params


def _matrix_code(matrix, args):
    """A SymPy matrix compiled by ``lambdify``: its nonzero entries' Python source and where they go.

    Returns a JSON-ready record (source, shape, entry positions and the NumPy
    names the source uses), or None when the source uses a name that is not
    NumPy's own (then it is not reproducible from the record alone).
    """
    import sympy

    rows, cols = matrix.shape
    entries = [(i, j, matrix[i, j]) for i in range(rows) for j in range(cols) if matrix[i, j] != 0]
    fn = sympy.lambdify(args, [e for _, _, e in entries], modules="numpy", cse=True)
    names = sorted(fn.__code__.co_names)
    portable = all(fn.__globals__.get(n) is getattr(np, n, None) for n in names)
    return {"source": inspect.getsource(fn), "function": fn.__name__, "names": names, "shape": [rows, cols],
            "rows": [i for i, _, _ in entries], "cols": [j for _, j, _ in entries], "portable": portable}, fn


def _matrix_function(record, fn=None):
    """``g(*args)`` giving an array of shape ``batch + matrix.shape`` from a :func:`_matrix_code` record."""
    if fn is None:
        namespace = {name: getattr(np, name) for name in record["names"]}
        exec(compile(record["source"], "<ionocraft compiled jacobian>", "exec"), namespace)   # our own generated code
        fn = namespace[record["function"]]
    rows, cols = record["shape"]
    row_index = np.array(record["rows"], dtype=int)
    col_index = np.array(record["cols"], dtype=int)

    def evaluate(*values):
        shape = np.broadcast_shapes(*(np.shape(v) for v in values))
        out = np.zeros(shape + (rows, cols))
        if row_index.size:
            vals = fn(*values)
            out[..., row_index, col_index] = np.stack([np.broadcast_to(v, shape) for v in vals], axis=-1)
        return out

    return evaluate


#: The model's source files: what the compiled Jacobians (and every cached symbolic result of a model) depend on.
MODEL_SOURCES = package_sources(*(f"model/{name}" for name in ("linearization.py", "dynamics.py", "airframe.py",
                                                                "states.py")))


def _valid_records(records):
    return isinstance(records, list) and len(records) == 2 and all(isinstance(r, dict) for r in records)


@lru_cache(maxsize=None)
def _compiled_jacobians(model):
    """(dA, dB) functions of (states, wrench, parameters) for `model`, derived once with SymPy.

    The SymPy derivation and ``lambdify`` cost about 0.7 s (with the SymPy
    import); their generated source is kept in the results cache
    (:mod:`ionocraft.io.cache`, keyed by the ionocraft, SymPy and NumPy
    versions and :data:`MODEL_SOURCES`) and later runs execute it without
    SymPy: the same code, so the same numbers.
    """
    path = cache_path("jacobians", model, MODEL_SOURCES, label=model)
    records = read_cached(path, _valid_records)
    if records is not None:
        try:
            return tuple(_matrix_function(r) for r in records)
        except (ValueError, KeyError, TypeError, AttributeError, SyntaxError):
            pass             # a damaged record: derive again
    f, state, wrench, params = symbolic_model(model)
    args = (*state, *wrench, *params)
    compiled = [_matrix_code(f.jacobian(state), args), _matrix_code(f.jacobian(wrench), args)]
    if all(record["portable"] for record, _ in compiled):
        write_cached(path, [record for record, _ in compiled])
    return tuple(_matrix_function(record, fn) for record, fn in compiled)


def body_wrench(alloc, thrust, residue=None):
    """Body wrench ``alloc @ thrust`` with rounding residue set to exactly zero.

    A component smaller than its rounding-error bound ``residue (|alloc| |thrust|)``
    is the cancellation of balanced thrusts (the hover torque), not a torque:
    it is set to 0, so that Jacobians at an equilibrium keep their structural
    zeros (in the rigid-body model a torque residue of 1e-20 N m would
    otherwise couple roll to yaw at the 1e-12 level).

    Parameters
    ----------
    alloc : array_like, shape (..., 6, N)
        Allocation matrix (body wrench per N of each thruster).
    thrust : array_like, shape (..., N)
        Thrust per thruster (N).
    residue : float, optional
        Relative bound of rounding residue (default ``8 N eps``, the error
        bound of the sum; the Lie-bracket code uses a looser one).

    Returns
    -------
    numpy.ndarray, shape (..., 6)
        Body force (N) and torque (N m).
    """
    alloc = np.asarray(alloc, dtype=float)
    thrust = np.asarray(thrust, dtype=float)
    if residue is None:
        residue = 8 * alloc.shape[-1] * np.finfo(float).eps
    wrench = np.einsum("...ij,...j->...i", alloc, thrust)
    bound = residue * np.einsum("...ij,...j->...i", np.abs(alloc), np.abs(thrust))
    return np.where(np.abs(wrench) <= bound, 0.0, wrench)


def jacobians(vehicle, state=None, thrust=None, model="paper"):
    """Exact Jacobians A = df/dx and B = df/du at a state and thrust.

    Parameters
    ----------
    vehicle : Vehicle
    state : array_like, shape (..., 12), optional
        Linearization state; default the hover state.
    thrust : array_like, shape (..., N), optional
        Thrust per thruster (N); default the hover trim
        (:func:`ionocraft.model.trim.hover_trim`).
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    A : numpy.ndarray, shape (..., 12, 12)
    B : numpy.ndarray, shape (..., 12, N)
        Derivative with respect to the thrust of each thruster (per N).

    Raises
    ------
    HoverInfeasibleError
        If the default hover trim does not exist.
    """
    check_model(model)
    if thrust is None:
        thrust = hover_trim(vehicle).thrust
    if state is None:
        state = hover_state()
    state = check_state(state)
    thrust = check_thrust(vehicle, thrust)
    return _jacobians_at(model, np.moveaxis(state, -1, 0), vehicle.allocation_matrix(), thrust, vehicle.mass,
                         vehicle.inertia, vehicle.damping, vehicle.gravity)


def _jacobians_at(model, state, alloc, thrust, mass, inertia, damping, gravity):
    """A and B from the compiled Jacobians; `state` (12, ...), `inertia`/`damping` with the axis last."""
    wrench = body_wrench(alloc, thrust)
    jac_x, jac_w = _compiled_jacobians(model)
    args = (*state, *np.moveaxis(wrench, -1, 0), mass, *np.moveaxis(np.asarray(inertia), -1, 0),
            *np.moveaxis(np.asarray(damping), -1, 0), gravity)
    a = jac_x(*args)
    b = jac_w(*args) @ alloc
    return a, b


def batch_jacobians(vehicles, thrust, model="paper"):
    """Exact hover Jacobians A and B of many designs.

    The compiled Jacobians of :func:`jacobians`, evaluated once with arrays
    of masses, inertias, damping and wrenches, at the level hover state.

    Parameters
    ----------
    vehicles : ionocraft.model.vehicle.BatchVehicles
    thrust : array_like, shape (n, N)
        Thrust per thruster (N), e.g. ``batch_hover_trim(vehicles).thrust``.
        Rows with NaN give NaN matrices.
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    A : numpy.ndarray, shape (n, 12, 12)
    B : numpy.ndarray, shape (n, 12, N)
    """
    check_model(model)
    bv = vehicles
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape != (bv.n_designs, bv.n_thrusters):
        raise ParameterError(f"thrust must have shape ({bv.n_designs}, {bv.n_thrusters}), got {thrust.shape}")
    state = [np.zeros(bv.n_designs)] * N_STATES
    return _jacobians_at(model, state, bv.allocation_matrix(), thrust, bv.mass, bv.inertia, bv.damping, bv.gravity)


def linearize(vehicle, state=None, thrust=None, model="paper"):
    """Linearization as a :class:`control.StateSpace` with named states and inputs.

    Parameters
    ----------
    vehicle : Vehicle
    state : array_like, shape (12,), optional
        Default the hover state.
    thrust : array_like, shape (N,), optional
        Default the hover trim.
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    control.StateSpace
        ``dx/dt = A dx + B du`` for deviations dx, du from the operating
        point; all states are outputs (C = I, D = 0).
    """
    import control

    a, b = jacobians(vehicle, state, thrust, model)
    if a.ndim != 2:
        raise ParameterError("linearize takes one operating point; use jacobians() for a batch")
    names = list(STATE_NAMES)
    return control.ss(a, b, np.eye(N_STATES), np.zeros((N_STATES, vehicle.n_thrusters)),
                      states=names, inputs=input_names(vehicle.n_thrusters), outputs=names,
                      name=f"{vehicle.name} ({model}, linearized)")


@dataclass(frozen=True, eq=False)
class SymbolicLinearization:
    """Result of :func:`symbolic_linearization`.

    Attributes
    ----------
    A : sympy.Matrix, shape (12, 12)
    B : sympy.Matrix, shape (12, N)
    hover_thrust : list of sympy.Expr or None
        The unique symbolic hover thrusts, or None when not unique.
    symbols : dict
        Parameter name to SymPy symbol (plus ``gravity`` and damping symbols
        when they appear).
    assumptions : dict
        Parameter name to the open interval (lower, upper) it must lie in
        (None for unbounded), for the rank-condition analysis.
    model : str
    """

    __repr__ = compact_repr

    A: object
    B: object
    hover_thrust: list | None
    symbols: dict
    assumptions: dict
    model: str


def symbolic_linearization(vehicle, model="paper", damping="vehicle"):
    """A and B at hover as SymPy matrices in the vehicle's parameters.

    Parameters
    ----------
    vehicle : Vehicle
        Its file's expressions are evaluated with the parameters as symbols.
    model : {'paper', 'rigid_body'}, optional
    damping : {'vehicle', 'zero', 'symbolic'}, optional
        ``'vehicle'`` uses the file's damping (a number or an expression),
        ``'zero'`` neglects damping as the paper does for eqs. 20-21 and
        31-32, ``'symbolic'`` uses symbols ``B_x ... B_yaw``.

    Returns
    -------
    SymbolicLinearization
    """
    import sympy

    if damping not in ("vehicle", "zero", "symbolic"):
        raise ParameterError(f"damping must be 'vehicle', 'zero' or 'symbolic', got {damping!r}")
    f, state, wrench, params = symbolic_model(model)
    sv = vehicle.symbolic()
    if damping == "zero":
        damp = [sympy.Integer(0)] * 6
    elif damping == "symbolic":
        damp = list(sympy.symbols(_DAMPING_SYMBOLS, nonnegative=True))
    else:
        damp = sv.damping
    mass, jx, jy, jz, *dsym, gravity = params
    subs = {mass: sv.mass, jx: sv.inertia[0], jy: sv.inertia[1], jz: sv.inertia[2], gravity: sv.gravity}
    subs.update(dict(zip(dsym, damp)))
    hover = {s: 0 for s in state}
    hover_w = dict(zip(wrench, [0, 0, sv.mass * sv.gravity, 0, 0, 0]))
    a = f.jacobian(state).subs(hover).subs(hover_w).subs(subs)
    b = (f.jacobian(wrench).subs(hover).subs(hover_w).subs(subs)) * sv.allocation
    a = a.applyfunc(sympy.simplify)
    b = b.applyfunc(sympy.simplify)
    symbols = dict(sv.symbols)
    if damping == "symbolic":
        symbols.update({name: s for name, s in zip(_DAMPING_SYMBOLS, damp)})
    assumptions = {n: (p.lower, p.upper) for n, p in vehicle.parameters.items() if n in sv.symbols}
    return SymbolicLinearization(A=a, B=b, hover_thrust=_symbolic_hover(sv), symbols=symbols,
                                 assumptions=assumptions, model=model)


def _symbolic_hover(sv):
    import sympy

    n = sv.allocation.shape[1]
    u = sympy.symbols(f"u1:{n + 1}")
    target = sympy.Matrix([0, 0, sv.mass * sv.gravity, 0, 0, 0])
    try:
        solutions = sympy.linsolve((sv.allocation, target), *u)
    except (ValueError, NotImplementedError):
        return None
    if not solutions or len(solutions) != 1:
        return None
    (sol,) = solutions
    if any(s.free_symbols & set(u) for s in sol):
        return None
    return [sympy.simplify(s) for s in sol]
