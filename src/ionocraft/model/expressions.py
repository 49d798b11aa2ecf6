"""A small, safe arithmetic-expression evaluator for vehicle files.

Vehicle files may write a number as an expression of the vehicle's
parameters, for example ``direction = [0, "sin(alpha)", "cos(alpha)"]``.
Expressions are parsed with :mod:`ast` and only numbers, parameter names,
the constants ``pi``, ``e`` and ``deg`` (= pi/180), the operators
``+ - * / **`` and the functions listed in :data:`FUNCTIONS` are accepted.
Nothing is ever passed to :func:`eval`.

One evaluator serves three routes: plain floats (:func:`evaluate`, Python's
``math`` functions), arrays of values, one per design (:func:`evaluate_array`,
NumPy ufuncs: a domain error gives NaN for that design) and SymPy
(``symbolic=True``).  The language, its checks and its error messages are
written once, in :func:`_walk`.

>>> evaluate("2 * sin(alpha)", {"alpha": 0.0})
0.0
>>> evaluate("10 * deg", {})
0.17453292519943295
>>> evaluate("__import__('os')", {})
Traceback (most recent call last):
...
ionocraft.errors.ParameterError: ...
"""

from __future__ import annotations

import ast
import math
import operator
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from .corona import make_peek

__all__ = ["evaluate", "evaluate_array", "FUNCTIONS", "CONSTANTS", "names_in"]

# name: (float route, array route, SymPy route as a function of the sympy module)
_FUNCTIONS = {
    "sin": (math.sin, np.sin, lambda sp: sp.sin),
    "cos": (math.cos, np.cos, lambda sp: sp.cos),
    "tan": (math.tan, np.tan, lambda sp: sp.tan),
    "asin": (math.asin, np.arcsin, lambda sp: sp.asin),
    "acos": (math.acos, np.arccos, lambda sp: sp.acos),
    "atan": (math.atan, np.arctan, lambda sp: sp.atan),
    "atan2": (math.atan2, np.arctan2, lambda sp: sp.atan2),
    "sqrt": (math.sqrt, np.sqrt, lambda sp: sp.sqrt),
    "exp": (math.exp, np.exp, lambda sp: sp.exp),
    "log": (math.log, np.log, lambda sp: sp.log),
    "radians": (math.radians, np.radians, lambda sp: (lambda x: x * sp.pi / 180)),
    "degrees": (math.degrees, np.degrees, lambda sp: (lambda x: x * 180 / sp.pi)),
    "abs": (abs, np.abs, lambda sp: sp.Abs),
    # Peek's corona onset voltage (V) of a wire emitter: peek_onset(radius m, gap m, air density ratio)
    "peek_onset": (make_peek(math.sqrt, math.log), make_peek(np.sqrt, np.log), lambda sp: make_peek(sp.sqrt, sp.log)),
}
_ARITY = {"atan2": 2, "peek_onset": 3}

#: The functions an expression may call (``sin``, ``sqrt``, ``peek_onset``, ...).
FUNCTIONS = tuple(_FUNCTIONS)
CONSTANTS = {"pi": math.pi, "e": math.e, "deg": math.pi / 180.0}

_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_ROUTES = ("float", "array", "symbolic")
_NUMERIC_TABLES = {route: {k: f[_ROUTES.index(route)] for k, f in _FUNCTIONS.items()} for route in _ROUTES[:2]}


@lru_cache(maxsize=4096)
def _parse(text):
    """The AST of an expression (cached: vehicle files re-evaluate the same texts)."""
    if len(text) > 1000:
        raise ParameterError(f"expression too long ({len(text)} characters, at most 1000)")
    if "\x00" in text:                 # (ast.parse raises ValueError for it on Python 3.11, not SyntaxError)
        raise ParameterError(f"{text!r} contains a NUL character (\\x00): it is not a number or an arithmetic "
                             "expression")
    try:
        return ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError):
        raise ParameterError(f"{text!r} is not a number or an arithmetic expression") from None


def names_in(text):
    """Names (parameters and constants) an expression refers to.

    Parameters
    ----------
    text : str or number
        An expression; a number refers to no names.

    Returns
    -------
    set of str

    >>> sorted(names_in("arm * cos(alpha)"))
    ['alpha', 'arm']
    """
    if not isinstance(text, str):
        return set()
    tree = _parse(text)
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} - called


def _walk(tree, value, names, route):
    """Evaluate a parsed expression on one route: ``'float'``, ``'array'`` or ``'symbolic'``.

    The float route raises Python's arithmetic errors (the caller turns them
    into :class:`~ionocraft.errors.ParameterError`); the array route, under ``np.errstate``,
    gives NaN or inf where a design's value is not a real number.
    """
    if route == "symbolic":
        import sympy

        functions = {k: f[2](sympy) for k, f in _FUNCTIONS.items()}
        constants = {"pi": sympy.pi, "e": sympy.E, "deg": sympy.pi / 180}
    else:
        functions = _NUMERIC_TABLES[route]
        constants = CONSTANTS

    def visit(node):
        if isinstance(node, ast.Expression):
            return visit(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            if route == "symbolic":
                import sympy

                return sympy.Integer(node.value) if isinstance(node.value, int) else sympy.Float(node.value)
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id in names:
                return np.asarray(names[node.id], dtype=float) if route == "array" else names[node.id]
            if node.id in constants:
                return constants[node.id]
            known = sorted(set(names) | set(constants))
            raise ParameterError(
                f"unknown name {node.id!r} in {value!r}; known names: {', '.join(known)}"
            )
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = visit(node.left), visit(node.right)
            if isinstance(node.op, ast.Pow) and route == "float" and abs(right) > 64:
                raise ParameterError(f"exponent {right} too large in {value!r}")
            result = _BINOPS[type(node.op)](left, right)
            if isinstance(node.op, ast.Pow) and route == "array":
                result = np.where(np.abs(right) > 64, np.nan, result)
            return result
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](visit(node.operand))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in functions:
                raise ParameterError(
                    f"unknown function {node.func.id!r} in {value!r}; allowed: {', '.join(FUNCTIONS)}"
                )
            arity = _ARITY.get(node.func.id, 1)
            if len(node.args) != arity:     # NumPy would take a second argument as `out`
                raise ParameterError(f"cannot evaluate {value!r}: {node.func.id}() takes {arity} "
                                     f"argument{'s' if arity > 1 else ''}, got {len(node.args)}")
            return functions[node.func.id](*[visit(a) for a in node.args])
        raise ParameterError(
            f"{value!r} is not plain arithmetic (numbers, parameter names, + - * / **, "
            f"and {', '.join(FUNCTIONS)})"
        )

    return visit(tree)


def _check_type(value):
    if isinstance(value, bool):
        raise ParameterError(f"expected a number, got the boolean {value}")
    if not isinstance(value, (int, float, str)):
        raise ParameterError(f"expected a number or an expression string, got {value!r}")


def evaluate(value, names, symbolic=False):
    """Evaluate a number or an expression string.

    Parameters
    ----------
    value : int, float or str
        A number, or an expression such as ``"arm * cos(alpha)"``.
    names : dict
        Values of the parameter names the expression may use.
    symbolic : bool, optional
        If True, return a SymPy expression (the values in `names` may be
        SymPy symbols).  Default False: return a float.

    Returns
    -------
    float or sympy.Expr

    Raises
    ------
    ParameterError
        For a syntax error, an unknown name or function, a construct that is
        not plain arithmetic, or a result that is not a finite real number.
    """
    _check_type(value)
    if not isinstance(value, str):
        if symbolic:
            import sympy

            return sympy.nsimplify(value) if float(value).is_integer() else sympy.Float(value)
        result = float(value)
        if not math.isfinite(result):
            raise ParameterError(f"expected a finite number, got {value}")
        return result
    tree = _parse(value)
    try:
        result = _walk(tree, value, names, "symbolic" if symbolic else "float")
    except ParameterError:
        raise
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise ParameterError(f"cannot evaluate {value!r}: {exc}") from None
    if symbolic:
        return result
    if isinstance(result, complex) or not math.isfinite(float(result)):
        raise ParameterError(f"{value!r} does not evaluate to a finite real number")
    return float(result)


def evaluate_array(value, names, size=None):
    """Evaluate a number or an expression over arrays of parameter values (one per design).

    The array route of the evaluator of :func:`evaluate`: the same language
    and the same errors for what is wrong with the expression itself; where
    :func:`evaluate` would raise for one design only (a domain error, a
    division by zero, an overflow, an exponent above 64) the result is NaN
    for that design.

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
    _check_type(value)
    with np.errstate(all="ignore"):
        if isinstance(value, str):
            result = _walk(_parse(value), value, names, "array")
        else:
            result = float(value)
        out = np.array(np.broadcast_to(np.asarray(result, dtype=float), shape), dtype=float)
    out[~np.isfinite(out)] = np.nan
    return out
