"""Any control-affine system ``x' = f(x) + sum_i g_i(x) u_i``: from a TOML file or SymPy, its brackets and STLC.

The Lie-bracket tests of :mod:`ionocraft.analysis.lie` are not about vehicles
only.  A *system file* states a control-affine system in the package's safe
expression language (:mod:`ionocraft.model.expressions`: numbers, names,
``+ - * / **``, ``sin cos tan asin acos atan atan2 sqrt exp log abs``, the
constants ``pi`` and ``e``; nothing is passed to ``eval``)::

    name = "x1' = u, x2' = x1^2"
    source = "Sussmann 1983, SIAM J. Control Optim. 21(5): not STLC at 0"
    states = ["x1", "x2"]
    drift = ["0", "x1**2"]             # one expression per state
    inputs = [["1", "0"]]              # one list of n expressions per input
    published_stlc = "no"              # optional: the answer in the source (reported, never used)

    [point]                            # optional: default the origin
    x1 = 0

    [parameters]                       # optional: names usable in the expressions
    a = 2.5

:func:`load_system` reads it (bad files: one :class:`~ionocraft.errors.ParameterError`
line), :func:`control_affine_system` builds one from SymPy expressions or
strings, and :func:`system_accessibility` gives the accessibility rank at the
point and, with ``stlc=True``, the small-time local controllability verdict
of :mod:`ionocraft.analysis.stlc`.  Brackets are exact (SymPy), in the
Lyndon basis (:mod:`ionocraft.analysis.lyndon`); ``ionocraft lie --system
FILE`` is the command.

>>> import sympy as sp
>>> x, y, z = sp.symbols("x y z")
>>> brockett = control_affine_system([x, y, z], [0, 0, 0], [[1, 0, -y], [0, 1, x]], name="Brockett")
>>> res = system_accessibility(brockett, depth=2, stlc=True)
>>> res.rank, res.stlc, res.stlc_condition
(3, 'yes', 'chow')
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..model.expressions import CONSTANTS, FUNCTIONS, evaluate
from ..model.vehicle import read_toml
from .conserved import ConservedQuantity, format_linear
from .lie import DEFAULT_RTOL
from .lyndon import bracket_text, lyndon_brackets, lyndon_count
from .stlc import BracketTrees, accept, stlc_verdict, word_tree

__all__ = ["ControlAffineSystem", "control_affine_system", "load_system", "system_accessibility",
           "system_invariants", "SystemAccessibilityResult", "SYSTEM_KEYS", "MAX_DEPTH"]

#: The keys a system file may have.
SYSTEM_KEYS = ("name", "source", "states", "drift", "inputs", "point", "parameters", "published_stlc")
#: Largest bracket depth of :func:`system_accessibility` (brackets of up to 7 fields).
MAX_DEPTH = 6
#: Brackets computed at most (the Lyndon basis grows fast with the inputs).
MAX_BRACKETS = 5000


@dataclass(frozen=True, eq=False)
class ControlAffineSystem:
    """``x' = f(x) + sum_i g_i(x) u_i`` with named states, evaluated at a point.

    Attributes
    ----------
    name : str
    states : tuple of str
    symbols : tuple of sympy.Symbol
    drift : sympy.Matrix, shape (n, 1)
    inputs : tuple of sympy.Matrix, each (n, 1)
    point : numpy.ndarray, shape (n,)
    parameters : dict
        Name to value (float), already substituted in the expressions.
    source : str
        Where the system (and its known answer) comes from.
    published_stlc : str or None
        The STLC answer the source gives, if the file states it.
    path : str or None
        The file it was read from.
    """

    name: str
    states: tuple
    symbols: tuple
    drift: object
    inputs: tuple
    point: np.ndarray
    parameters: dict = field(default_factory=dict)
    source: str = ""
    published_stlc: str | None = None
    path: str | None = None
    expressions: tuple = ()

    def with_values(self, parameters=None, point=None):
        """The same system with some parameters or point coordinates changed (names must exist).

        Parameters
        ----------
        parameters, point : mapping, optional
            Name to a number or an expression of the constants.

        Returns
        -------
        ControlAffineSystem
        """
        params, at = dict(self.parameters), dict(zip(self.states, self.point))
        for given, table, what in ((parameters, params, "parameter"), (point, at, "state")):
            for name, value in dict(given or {}).items():
                if name not in table:
                    raise ParameterError(f"unknown {what} {name!r} of {self.name}; known: {', '.join(table) or 'none'}")
                table[name] = value
        drift, inputs = self.expressions
        return control_affine_system(self.states, drift, inputs, point=at, parameters=params, name=self.name,
                                     source=self.source, published_stlc=self.published_stlc, path=self.path)

    @property
    def n_states(self):
        return len(self.states)

    @property
    def n_inputs(self):
        return len(self.inputs)


def _sympy():
    import sympy

    return sympy


def _check_name(name, what, taken):
    if not isinstance(name, str) or not name.isidentifier():
        raise ParameterError(f"{what} name {name!r} is not a plain name (letters, digits, _; not starting with "
                             "a digit)")
    if name in FUNCTIONS or name in CONSTANTS:
        raise ParameterError(f"{what} name {name!r} is a function or constant of the expression language")
    if name in taken:
        raise ParameterError(f"{what} name {name!r} is used twice")


def control_affine_system(states, drift, inputs, point=None, parameters=None, name="system", source="",
                          published_stlc=None, path=None):
    """A :class:`ControlAffineSystem` from SymPy expressions or expression strings.

    Parameters
    ----------
    states : sequence of str or sympy.Symbol
        The n state names.
    drift : sequence
        n expressions (SymPy, numbers, or strings of the expression
        language in the state and parameter names).
    inputs : sequence of sequences
        One list of n expressions per input: the input fields ``g_i``.
    point : mapping or sequence, optional
        State values of the evaluation point (default the origin); a mapping
        may name only some states.
    parameters : mapping, optional
        Name to a number (or an expression of the constants), substituted in
        the expressions.
    name, source : str, optional
    published_stlc : {'yes', 'no', None}, optional
        The STLC answer the source gives (informational).
    path : str, optional

    Returns
    -------
    ControlAffineSystem

    Raises
    ------
    ParameterError
        For names that clash or are not plain names, lengths that do not
        match, expressions outside the language or not finite at the point.
    """
    sp = _sympy()
    names = [str(s) for s in states]
    if not names:
        raise ParameterError("a system needs at least one state")
    taken = set()
    for s in names:
        _check_name(s, "state", taken)
        taken.add(s)
    params = {}
    for key, value in dict(parameters or {}).items():
        _check_name(key, "parameter", taken | set(params))
        try:
            params[key] = float(evaluate(value, {}))
        except ParameterError as exc:
            raise ParameterError(f"parameter {key}: {exc}") from None
    symbols = tuple(sp.Symbol(s, real=True) for s in names)
    scope = dict(zip(names, symbols))
    scope.update({k: sp.nsimplify(v, rational=True) for k, v in params.items()})     # exact: zeros stay zeros
    n = len(names)

    def expression(value, where):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ParameterError(f"{where}: expected a finite number, got {value}")
            return sp.nsimplify(value, rational=True)
        if isinstance(value, sp.Basic):
            expr = value.subs({sp.Symbol(k): v for k, v in scope.items() if isinstance(k, str)})
            expr = expr.subs({s: symbols[names.index(str(s))] for s in expr.free_symbols if str(s) in names})
            unknown = sorted(str(s) for s in expr.free_symbols if s not in symbols)
            if unknown:
                raise ParameterError(f"{where}: unknown name(s) {', '.join(unknown)}; states are "
                                     f"{', '.join(names)}" + (f", parameters {', '.join(params)}" if params else ""))
            return expr
        if isinstance(value, str):
            try:
                return evaluate(value, scope, symbolic=True)
            except ParameterError as exc:
                known = f"states {', '.join(names)}" + (f", parameters {', '.join(params)}" if params else "")
                raise ParameterError(f"{where}: {exc} ({known})") from None
        raise ParameterError(f"{where}: expected an expression (a string or a number), got {value!r}")

    def column(values, where):
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
            raise ParameterError(f"{where} must be a list of {n} expressions, one per state")
        if len(values) != n:
            raise ParameterError(f"{where} has {len(values)} entries; the system has {n} states "
                                 f"({', '.join(names)})")
        return sp.Matrix([expression(v, f"{where}[{i + 1}] ({names[i]})") for i, v in enumerate(values)])

    f = column(drift, "drift")
    if isinstance(inputs, (str, bytes)) or not hasattr(inputs, "__len__") or len(inputs) == 0:
        raise ParameterError("inputs must be a list of input fields, each a list of one expression per state")
    g = tuple(column(col, f"inputs[{i + 1}]") for i, col in enumerate(inputs))
    x0 = np.zeros(n)
    if point is not None:
        if isinstance(point, dict):
            for key, value in point.items():
                if key not in names:
                    raise ParameterError(f"point: unknown state {key!r}; states are {', '.join(names)}")
                x0[names.index(key)] = evaluate(value, {})
        else:
            values = list(point)
            if len(values) != n:
                raise ParameterError(f"point has {len(values)} values; the system has {n} states")
            x0[:] = [evaluate(v, {}) for v in values]
    if published_stlc is not None and published_stlc not in ("yes", "no"):
        raise ParameterError(f"published_stlc must be 'yes' or 'no', got {published_stlc!r}")
    system = ControlAffineSystem(name=str(name), states=tuple(names), symbols=symbols, drift=f, inputs=g, point=x0,
                                 parameters=params, source=str(source), published_stlc=published_stlc, path=path,
                                 expressions=(tuple(drift), tuple(tuple(c) for c in inputs)))
    at = _at_point(system)
    for label, mat in [("drift", f)] + [(f"inputs[{i + 1}]", c) for i, c in enumerate(g)]:
        try:
            vals = [complex(e.subs(at).evalf()) for e in mat]
        except (TypeError, ValueError):
            raise ParameterError(f"{label} does not evaluate to numbers at the point") from None
        if not all(math.isfinite(v.real) and abs(v.imag) < 1e-12 for v in vals):
            raise ParameterError(f"{label} is not finite and real at the point "
                                 f"({', '.join(f'{s}={v:g}' for s, v in zip(names, x0))})")
    return system


def _at_point(system):
    sp = _sympy()
    return {s: sp.nsimplify(v, rational=True) for s, v in zip(system.symbols, system.point)}


def load_system(path):
    """Read a system file (TOML, :data:`SYSTEM_KEYS`); bad files raise one-line ParameterErrors.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ControlAffineSystem
    """
    label = os.fspath(path)
    data = read_toml(path, label, what="system file", error=ParameterError)
    unknown = sorted(set(data) - set(SYSTEM_KEYS))
    if unknown:
        raise ParameterError(f"system file {label}: unknown key(s) {', '.join(unknown)}; allowed: "
                             f"{', '.join(SYSTEM_KEYS)}")
    for key in ("states", "drift", "inputs"):
        if key not in data:
            raise ParameterError(f"system file {label}: missing {key!r} (needs states, drift and inputs)")
    if not isinstance(data["states"], list):
        raise ParameterError(f"system file {label}: states must be a list of names")
    for key in ("point", "parameters"):
        if key in data and not isinstance(data[key], dict):
            raise ParameterError(f"system file {label}: [{key}] must be a table of NAME = value")
    try:
        return control_affine_system(data["states"], data["drift"], data["inputs"], point=data.get("point"),
                                     parameters=data.get("parameters"),
                                     name=data.get("name", os.path.splitext(os.path.basename(label))[0]),
                                     source=data.get("source", ""), published_stlc=data.get("published_stlc"),
                                     path=label)
    except ParameterError as exc:
        raise ParameterError(f"system file {label}: {exc}") from None


# --------------------------------------------------------------------------- invariants

def system_invariants(system, n_points=8, seed=1):
    """Functions of the state that no input changes and that evolve on their own (exact where it can be).

    The system files' counterpart of the vehicles' search
    (:func:`ionocraft.analysis.conserved.structural_invariants`):

    * the largest family of states that no input field moves (their
      components are identically zero in every ``g_i``) and whose drift
      components depend on the family's states only: they evolve on their
      own (``autonomous``), whatever the inputs; a state whose component is
      identically zero in the drift too is ``conserved``.  Exact (SymPy:
      zero expressions and free symbols).
    * a linear first integral ``c . x`` common to every field (``c . f = 0``
      and ``c . g_i = 0`` identically, its coefficients from the fields at
      random states, then checked at others; relative tolerance 1e-9).

    Either one is a direction no bracket reaches (its differential
    annihilates every bracket of the fields it annihilates), so at an
    equilibrium the system is not accessible, hence not STLC.

    Parameters
    ----------
    system : ControlAffineSystem
    n_points : int, optional
        Random states of the linear search (and as many to check it).
    seed : int, optional

    Returns
    -------
    list of ConservedQuantity
    """
    sp = _sympy()
    n = system.n_states
    x = list(system.symbols)
    fields = [list(system.drift)] + [list(g) for g in system.inputs]
    zero = [[sp.simplify(fl[i]) == 0 for i in range(n)] for fl in fields]
    family = {i for i in range(n) if all(z[i] for z in zero[1:])}
    while True:
        keep = {i for i in family if not (sp.simplify(fields[0][i]).free_symbols & {x[j] for j in range(n)
                                                                                    if j not in family})}
        if keep == family:
            break
        family = keep
    out = []
    for i in sorted(family):
        name = system.states[i]
        drift = sp.simplify(fields[0][i])
        if zero[0][i]:
            out.append(ConservedQuantity(
                name=name, expression=name, kind="conserved", rate=f"d/dt {name} = 0",
                reason=f"{name}' is identically zero in the drift and in every input field, so every bracket's "
                       f"{name} component is zero too and nothing moves {name}",
                covector={name: 1.0}, explains=[name], rate_terms={}))
        else:
            out.append(ConservedQuantity(
                name=name, expression=name, kind="autonomous", rate=f"d/dt {name} = {drift}",
                reason=f"no input field moves {name} and its drift depends only on "
                       f"{', '.join(system.states[j] for j in sorted(family))}, so {name} evolves on its own",
                covector={name: 1.0}, explains=[name]))
    # linear first integrals common to all fields, outside the family's conserved states
    rng = np.random.default_rng(seed)
    exprs = [sp.lambdify(x, sp.Matrix(fl), "numpy") for fl in fields]
    scale = np.maximum(np.abs(np.asarray(system.point, dtype=float)), 1.0)

    def columns(count):
        cols = []
        for _ in range(count):
            pt = np.asarray(system.point, dtype=float) + rng.uniform(-1, 1, n) * scale
            with np.errstate(all="ignore"):
                cols.extend(np.asarray(e(*pt), dtype=float).reshape(n) for e in exprs)
        return np.array(cols).T          # n x (points * fields)

    try:
        fit, check = columns(n_points), columns(n_points)
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return out
    if not (np.all(np.isfinite(fit)) and np.all(np.isfinite(check))):
        return out
    taken = [i for i, q in enumerate(out) if q.kind == "conserved"]
    basis = np.eye(n)[:, [i for i in range(n) if i not in [system.states.index(out[k].name) for k in taken]]]
    if basis.shape[1]:
        reduced = basis.T @ fit
        u, sv, _ = np.linalg.svd(reduced, full_matrices=True)
        big = sv.max(initial=0.0)
        null = u[:, int(np.sum(sv > 1e-9 * max(big, 1e-300))):] if big > 0 else u
        for k in range(null.shape[1]):
            c = basis @ null[:, k]
            if np.count_nonzero(np.abs(c) > 1e-9) <= 1:
                continue                # a single state: found exactly above
            c = c / c[np.argmax(np.abs(c))]
            size = np.abs(check).max(initial=0.0)
            if np.abs(c @ check).max(initial=0.0) > 1e-9 * max(size, 1e-300):
                continue
            used = np.abs(c) > 1e-12
            text = format_linear(list(c[used]), [system.states[i] for i in np.flatnonzero(used)])
            out.append(ConservedQuantity(
                name=f"first_integral_{k + 1}", expression=text, kind="conserved", rate="d/dt = 0",
                reason=f"{text} is a first integral of every field (c . f = 0 and c . g_i = 0 at every state "
                       "checked), so nothing changes it",
                covector={system.states[i]: float(c[i]) for i in np.flatnonzero(used)}))
    return out


# --------------------------------------------------------------------------- accessibility and STLC

@dataclass(frozen=True, eq=False)
class SystemAccessibilityResult:
    """Result of :func:`system_accessibility` (the vehicles' :class:`~ionocraft.analysis.lie.AccessibilityResult`
    keys where they apply)."""

    system: ControlAffineSystem
    rank: int
    depth: int
    rank_by_depth: dict
    new_directions: list
    missing_states: list
    n_brackets: int
    n_pruned: int
    seconds: float
    stlc: str | None = None
    stlc_reason: str | None = None
    stlc_condition: str | None = None
    stlc_bracket: str | None = None
    stlc_theta: float | None = None
    stlc_symmetrization: dict | None = None
    conserved: list = field(default_factory=list)

    @property
    def n_states(self):
        return self.system.n_states

    @property
    def accessible(self):
        return self.rank == self.n_states

    def to_dict(self):
        s = self.system
        out = {"system": s.name, "source": s.source, "file": s.path, "states": list(s.states),
               "point": {k: float(v) for k, v in zip(s.states, s.point)}, "parameters": dict(s.parameters),
               "n_inputs": s.n_inputs, "depth": self.depth, "accessibility_rank": self.rank,
               "n_states": self.n_states, "accessible": self.accessible, "missing_states": list(self.missing_states),
               "rank_by_depth": {str(k): v for k, v in self.rank_by_depth.items()},
               "brackets": self.new_directions, "n_brackets": self.n_brackets, "n_pruned": self.n_pruned,
               "seconds": self.seconds, "conserved": [q.to_dict() for q in self.conserved]}
        if self.stlc is not None:
            out.update({"stlc": self.stlc, "stlc_reason": self.stlc_reason, "stlc_condition": self.stlc_condition,
                        "stlc_bracket": self.stlc_bracket, "stlc_theta": self.stlc_theta,
                        "stlc_symmetrization": self.stlc_symmetrization, "published_stlc": s.published_stlc})
        return out

    def summary(self):
        s = self.system
        at = ", ".join(f"{k}={v:g}" for k, v in zip(s.states, s.point))
        lines = [f"Lie-algebra accessibility of {s.name} at {at}, brackets of depth <= {self.depth}"]
        if s.source:
            lines.append(f"  source: {s.source}")
        lines.append(f"  {s.n_states} states ({', '.join(s.states)}), {s.n_inputs} input(s); "
                     f"{self.n_brackets} Lyndon-basis brackets, {self.n_pruned} identically zero, {self.seconds:.2f} s")
        lines.append(f"  rank {self.rank} of {self.n_states} (" + ("accessible" if self.accessible
                                                                   else "NOT accessible") + ")")
        lines.append("  rank by depth: " + ", ".join(f"{d}: {r}" for d, r in self.rank_by_depth.items()))
        lines.append("  brackets that add a direction (depth, bracket, value at the point):")
        for d in self.new_directions:
            value = ", ".join(f"{k} {v:.4g}" for k, v in d["value"].items())
            lines.append(f"    {d['depth']}  {d['bracket']}  {value}")
        if self.missing_states:
            lines.append(f"  never reached (depth <= {self.depth}): {', '.join(self.missing_states)}")
        if self.conserved:
            lines.append("  structural invariants (no input changes them):")
            for q in self.conserved:
                lines.append("    " + q.describe())
        if self.stlc is not None:
            lines.append(f"  small-time locally controllable: {self.stlc} ({self.stlc_reason})")
            if s.published_stlc is not None:
                lines.append(f"  published answer: {s.published_stlc}")
        return "\n".join(lines)


def system_accessibility(system, depth=4, rtol=None, stlc=False):
    """Accessibility rank (and, with `stlc`, small-time local controllability) of a system at its point.

    Parameters
    ----------
    system : ControlAffineSystem
    depth : int, optional
        Largest bracket depth (number of bracket operations), 0 to :data:`MAX_DEPTH`.
    rtol : float, optional
        Relative rank tolerance (default 1e-9).
    stlc : bool, optional
        Also decide small-time local controllability (:func:`ionocraft.analysis.stlc.stlc_verdict`).

    Returns
    -------
    SystemAccessibilityResult
    """
    sp = _sympy()
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or not 0 <= depth <= MAX_DEPTH:
        raise ParameterError(f"depth must be an integer from 0 to {MAX_DEPTH}, got {depth!r}")
    depth = int(depth)
    rtol = DEFAULT_RTOL if rtol is None else float(rtol)
    if not 0 < rtol < 1:
        raise ParameterError(f"rtol must be between 0 and 1, got {rtol!r}")
    m = system.n_inputs
    count = lyndon_count(m + 1, depth + 1)
    if count > MAX_BRACKETS:
        raise ParameterError(f"{count:,} brackets of {m + 1} fields up to depth {depth} is too many "
                             f"(at most {MAX_BRACKETS:,}); use a smaller --depth")
    start = time.perf_counter()
    x = sp.Matrix(system.symbols)
    at = _at_point(system)
    n = system.n_states
    drift_zero = all(sp.simplify(e) == 0 for e in system.drift)

    def bracket(X, Y, order=None):
        return (Y.jacobian(x) * X - X.jacobian(x) * Y).applyfunc(lambda e: sp.expand(sp.simplify(e)))

    def value(fld):
        return np.array([float(sp.N(e.subs(at))) for e in fld], dtype=float)

    def is_zero(fld):
        return all(e == 0 for e in fld)

    base = {0: None if drift_zero else system.drift}
    base.update({i + 1: g for i, g in enumerate(system.inputs)})
    trees = BracketTrees(base, bracket, value, depth + 1, is_zero=is_zero)
    names = ["f"] + [f"g{i + 1}" for i in range(m)]
    basis = lyndon_brackets(m + 1, depth + 1)
    factors = {w: (left, right) for w, left, right in basis if left is not None}
    brackets, columns = [], []
    n_pruned = 0
    for word, _left, _right in basis:
        tree = word_tree(word, factors)
        text = bracket_text(word, names)
        brackets.append((word, tree, text))
        if trees.field(tree) is None:
            n_pruned += 1
            continue
        columns.append((len(word) - 1, text, trees.value(tree, n)))
    q = np.zeros((n, 0))
    rank_by_depth, new_directions = {}, []
    for d in range(depth + 1):
        for dd, text, v in columns:
            if dd != d or not np.any(v):
                continue
            before = q.shape[1]
            q, _ = accept(q, v, rtol)
            if q.shape[1] > before:
                new_directions.append({"depth": d, "bracket": text,
                                       "value": {system.states[i]: float(v[i]) for i in range(n) if v[i] != 0}})
        rank_by_depth[d] = q.shape[1]
    rank = q.shape[1]
    missing = []
    if rank < n:
        u, _, _ = np.linalg.svd(q, full_matrices=True) if rank else (np.eye(n), None, None)
        null = u[:, rank:]
        missing = [system.states[i] for i in range(n) if np.linalg.norm(null[i]) > 1e-8]
    found = system_invariants(system) if rank < n else []
    invariant = None
    if found:
        q = found[0]
        invariant = q.reason
    verdict = None
    if stlc:
        A = np.array(system.drift.jacobian(x).subs(at).evalf(), dtype=float).reshape(n, n)
        B = np.column_stack([value(g) for g in system.inputs]) if m else np.zeros((n, 0))
        verdict = stlc_verdict(n=n, n_inputs=m, brackets=brackets, trees=trees, A=A, B=B, rtol=rtol, depth=depth,
                               accessibility_rank=rank, names=names, drift_identically_zero=drift_zero,
                               drift_at_point=value(system.drift), invariant=invariant)
    seconds = time.perf_counter() - start
    extra = {} if verdict is None else {"stlc": verdict.verdict, "stlc_reason": verdict.reason,
                                        "stlc_condition": verdict.condition, "stlc_bracket": verdict.bracket,
                                        "stlc_theta": verdict.theta, "stlc_symmetrization": verdict.symmetrization}
    return SystemAccessibilityResult(system=system, rank=rank, depth=depth, rank_by_depth=rank_by_depth,
                                     new_directions=new_directions, missing_states=missing,
                                     n_brackets=len(basis), n_pruned=n_pruned, seconds=seconds, conserved=found,
                                     **extra)
