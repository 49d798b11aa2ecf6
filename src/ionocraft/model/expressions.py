"""A small, safe arithmetic-expression evaluator for vehicle files.

Vehicle files may write a number as an expression of the vehicle's
parameters, for example ``direction = [0, "sin(alpha)", "cos(alpha)"]``.
Expressions are parsed with :mod:`ast` and only numbers, parameter names,
the constants ``pi``, ``e`` and ``deg`` (= pi/180), the operators
``+ - * / **`` and the functions listed in :data:`FUNCTIONS` are accepted.
Nothing is ever passed to :func:`eval`.

The same expression evaluates to a float (numeric route) or to a SymPy
expression (symbolic route), depending on the ``symbolic`` flag.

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

from ..errors import ParameterError

__all__ = ["evaluate", "FUNCTIONS", "CONSTANTS", "names_in"]

FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sqrt", "exp", "log",
             "radians", "degrees", "abs")
CONSTANTS = {"pi": math.pi, "e": math.e, "deg": math.pi / 180.0}

_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}


def _numeric_functions():
    return {
        "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin,
        "acos": math.acos, "atan": math.atan, "atan2": math.atan2, "sqrt": math.sqrt,
        "exp": math.exp, "log": math.log, "radians": math.radians,
        "degrees": math.degrees, "abs": abs,
    }


def _symbolic_functions():
    import sympy

    return {
        "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "asin": sympy.asin,
        "acos": sympy.acos, "atan": sympy.atan, "atan2": sympy.atan2, "sqrt": sympy.sqrt,
        "exp": sympy.exp, "log": sympy.log, "radians": lambda x: x * sympy.pi / 180,
        "degrees": lambda x: x * 180 / sympy.pi, "abs": sympy.Abs,
    }


def _symbolic_constants():
    import sympy

    return {"pi": sympy.pi, "e": sympy.E, "deg": sympy.pi / 180}


@lru_cache(maxsize=4096)
def _parse(text):
    """The AST of an expression (cached: vehicle files re-evaluate the same texts)."""
    if len(text) > 1000:
        raise ParameterError(f"expression too long ({len(text)} characters, at most 1000)")
    try:
        return ast.parse(text.strip(), mode="eval")
    except SyntaxError:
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
    if isinstance(value, bool):
        raise ParameterError(f"expected a number, got the boolean {value}")
    if isinstance(value, (int, float)):
        if symbolic:
            import sympy

            return sympy.nsimplify(value) if float(value).is_integer() else sympy.Float(value)
        result = float(value)
        if not math.isfinite(result):
            raise ParameterError(f"expected a finite number, got {value}")
        return result
    if not isinstance(value, str):
        raise ParameterError(f"expected a number or an expression string, got {value!r}")
    tree = _parse(value)
    functions = _symbolic_functions() if symbolic else _numeric_functions()
    constants = _symbolic_constants() if symbolic else CONSTANTS

    def visit(node):
        if isinstance(node, ast.Expression):
            return visit(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            if symbolic:
                import sympy

                return sympy.Integer(node.value) if isinstance(node.value, int) else sympy.Float(node.value)
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id in names:
                return names[node.id]
            if node.id in constants:
                return constants[node.id]
            known = sorted(set(names) | set(constants))
            raise ParameterError(
                f"unknown name {node.id!r} in {value!r}; known names: {', '.join(known)}"
            )
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = visit(node.left), visit(node.right)
            if isinstance(node.op, ast.Pow) and not symbolic and abs(right) > 64:
                raise ParameterError(f"exponent {right} too large in {value!r}")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](visit(node.operand))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in functions:
                raise ParameterError(
                    f"unknown function {node.func.id!r} in {value!r}; allowed: {', '.join(FUNCTIONS)}"
                )
            return functions[node.func.id](*[visit(a) for a in node.args])
        raise ParameterError(
            f"{value!r} is not plain arithmetic (numbers, parameter names, + - * / **, "
            f"and {', '.join(FUNCTIONS)})"
        )

    try:
        result = visit(tree)
    except ParameterError:
        raise
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise ParameterError(f"cannot evaluate {value!r}: {exc}") from None
    if symbolic:
        return result
    if isinstance(result, complex) or not math.isfinite(float(result)):
        raise ParameterError(f"{value!r} does not evaluate to a finite real number")
    return float(result)
