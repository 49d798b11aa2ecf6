"""Which design to build: optimization of vehicle-file parameters over the sweep metrics.

An objective is a metric column of :mod:`ionocraft.sweep.metrics` (``acai``,
``acai_relative``, ``hover_power``, ``thrust_to_weight``,
``gramian_min_eig``, a ``closed_loop`` column, or a metric registered by the
user), maximized or minimized over box bounds on any vehicle parameters,
subject to constraints on other columns (``controllability_rank>=12``,
``hover_feasible``, ``hover_voltage<=2000``).  The optimizer is SciPy's
differential evolution (:func:`scipy.optimize.differential_evolution`), a
global, derivative-free method that suits the ACAI (a max of mins: not
smooth at its optimum): each generation's population is one
:class:`~ionocraft.sweep.metrics.DesignBatch`, so every metric runs on its
batched core, and constraints are handled by SciPy's feasibility rules
(Lampinen 2002).  The best design is then polished by Nelder-Mead within
the bounds (bounded Brent for one parameter, COBYQA with the constraints for
more; both derivative-free).  A design whose metric fails (no hover
for a metric that needs one) counts as violating the constraints.

Two objectives give a Pareto front by the epsilon-constraint method: the
second objective's attainable range is found first, and the first objective
is optimized with the second bounded at each of `n_points` levels across it
(every Pareto-optimal point, also on a non-convex front, is the optimum of
one such problem); dominated results are dropped.

>>> from ionocraft.model.vehicle import load_vehicle
>>> best = optimize_design(load_vehicle("paper-ehdav"), {"alpha": (0.0, 1.2)}, "acai", seed=1)
>>> round(best.parameters["alpha"], 6), best.feasible          # ionocraft tilt: 0.853606 rad
(0.853606, True)
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, check_seed
from ..io.outputs import provenance
from ..io.reprs import compact_repr
from ..model.expressions import evaluate
from ..model.vehicle import distinct_rows
from .metrics import evaluate_designs, get_metric, metric_names, resolve_metrics
from .robust import parse_spread, perturbations, perturbed_values

__all__ = ["DesignOptimum", "ParetoFront", "DesignProblem", "RobustProblem", "constraint_values", "parse_bounds",
           "parse_constraint",
           "optimize_design", "pareto_front"]

#: Constraint operators and the bounds (lo, hi) they give on a column's value v.
_OPERATORS = (">=", "<=", "==", ">", "<")
_CONSTRAINT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=|==|>|<)\s*(.+?)\s*$")
_NAME = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*$")
#: Relative polish tolerance on the parameters (of each bound's width).
POLISH_XTOL = 1e-9
#: Relative polish tolerance on the objective (Nelder-Mead stops when both hold).
POLISH_FTOL = 1e-12


def parse_bounds(vehicle, items):
    """Bounds of the varied parameters: ``NAME=LO:HI`` (numbers or expressions) or ``NAME`` (the file's range).

    Parameters
    ----------
    vehicle : Vehicle
    items : iterable of str

    Returns
    -------
    dict
        Name -> (lo, hi), in the order given.

    Raises
    ------
    ParameterError
        Unknown parameter, a malformed range, lo >= hi, or a parameter
        without a finite range given or in the vehicle file (unbounded).

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> parse_bounds(load_vehicle("paper-ehdav"), ["alpha=0:pi/4"])
    {'alpha': (0.0, 0.7853981633974483)}
    """
    params = vehicle.parameters
    out = {}
    for item in items:
        name, _, rng = str(item).partition("=")
        name = name.strip()
        if name not in params:
            raise ParameterError(f"--vary {item!r}: unknown parameter {name!r}; this vehicle's parameters are: "
                                 f"{', '.join(params) or '(none)'}")
        if name in out:
            raise ParameterError(f"--vary {name} given twice")
        if rng.strip():
            parts = rng.split(":")
            if len(parts) != 2:
                raise ParameterError(f"--vary {item!r}: expected NAME=LO:HI (numbers or expressions such as "
                                     "80*deg)")
            try:
                lo, hi = (float(evaluate(p.strip(), {})) for p in parts)
            except ParameterError:
                raise ParameterError(f"--vary {item!r}: LO and HI must be numbers or arithmetic expressions such "
                                     "as 1e-6, pi/12 or 10*deg") from None
        else:
            p = params[name]
            lo, hi = p.lower, p.upper
            if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
                raise ParameterError(f"--vary {name}: the vehicle file bounds it only "
                                     f"{'below' if lo is not None else 'above' if hi is not None else 'nowhere'}; "
                                     f"give a range, --vary {name}=LO:HI")
            pad = 1e-9 * (hi - lo)             # the file's range is open
            lo, hi = lo + pad, hi - pad
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParameterError(f"--vary {item!r}: needs finite LO < HI, got {lo:.6g}:{hi:.6g}")
        p = params[name]
        if (p.lower is not None and lo <= p.lower) or (p.upper is not None and hi >= p.upper):
            low = "-inf" if p.lower is None else f"{p.lower:.6g}"
            high = "inf" if p.upper is None else f"{p.upper:.6g}"
            raise ParameterError(f"--vary {item!r}: {name} must stay strictly between {low} and {high} (the vehicle "
                                 f"file's range), got {lo:.6g}:{hi:.6g}")
        out[name] = (float(lo), float(hi))
    if not out:
        raise ParameterError("nothing to optimize: give at least one --vary NAME=LO:HI")
    return out


def parse_constraint(text):
    """``COLUMN OP VALUE`` (OP one of >=, <=, ==, >, <) or a bare boolean column: ``(column, lo, hi, text)``.

    Strict inequalities are taken as non-strict (the optimum of a continuous
    problem lies on the boundary either way).  A bare name means ``== 1``
    (``hover_feasible``).  Values are numbers or arithmetic expressions;
    nothing is evaluated as code.

    Parameters
    ----------
    text : str

    Returns
    -------
    tuple

    >>> parse_constraint("controllability_rank>=12")
    ('controllability_rank', 12.0, inf, 'controllability_rank>=12')
    """
    bare = _NAME.match(str(text))
    if bare:
        return bare.group(1), 1.0, 1.0, str(text).strip()
    m = _CONSTRAINT.match(str(text))
    if not m:
        raise ParameterError(f"--constraint {text!r}: expected COLUMN OP VALUE with OP one of "
                             f"{', '.join(_OPERATORS)} (e.g. controllability_rank>=12), or a yes/no column such as "
                             "hover_feasible")
    column, op, value = m.groups()
    try:
        v = float(evaluate(value, {}))
    except ParameterError:
        raise ParameterError(f"--constraint {text!r}: {value!r} is not a number") from None
    lo, hi = {">=": (v, math.inf), ">": (v, math.inf), "<=": (-math.inf, v), "<": (-math.inf, v),
              "==": (v, v)}[op]
    return column, lo, hi, str(text).strip()


@dataclass
class DesignOptimum:
    """The best design found.

    Attributes
    ----------
    parameters : dict
        Varied parameter -> value at the optimum.
    objective : str
        The objective column; `sense` ``'max'`` or ``'min'``.
    value : float
        Its value at the optimum.
    metrics : dict
        Every computed column at the optimum.
    constraints : list of dict
        Each constraint: ``text``, ``value``, ``satisfied``.
    feasible : bool
        Every constraint holds at the optimum.
    evaluations : int
        Designs evaluated.
    history : list of float
        Best feasible objective after each generation (NaN before a feasible one).
    message : str
        The optimizer's.
    bounds : dict
    provenance : dict
    """

    __repr__ = compact_repr

    parameters: dict
    objective: str
    sense: str
    value: float
    metrics: dict
    constraints: list
    feasible: bool
    evaluations: int
    history: list
    message: str
    bounds: dict
    provenance: dict = field(default_factory=dict)

    def set_line(self):
        """The optimum as ``--set`` options to paste into other commands."""
        return " ".join(f"--set {k}={v:.10g}" for k, v in self.parameters.items())

    def to_dict(self):
        """JSON-ready."""
        return {"parameters": dict(self.parameters), "objective": self.objective, "sense": self.sense,
                "value": self.value, "metrics": dict(self.metrics), "constraints": list(self.constraints),
                "feasible": self.feasible, "evaluations": self.evaluations, "history": list(self.history),
                "message": self.message, "bounds": {k: list(v) for k, v in self.bounds.items()},
                "set": self.set_line(), "provenance": self.provenance}


@dataclass
class ParetoFront:
    """Non-dominated designs of two objectives (epsilon-constraint method).

    Attributes
    ----------
    objectives : list of (str, str)
        (column, sense) of the first and second objective.
    points : list of DesignOptimum
        Ordered by the second objective.
    provenance : dict
    """

    __repr__ = compact_repr

    objectives: list
    points: list
    provenance: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready."""
        return {"objectives": [list(o) for o in self.objectives],
                "points": [{**p.parameters, **{c: p.metrics.get(c) for c, _ in self.objectives},
                            "set": p.set_line()} for p in self.points], "provenance": self.provenance}


class DesignProblem:
    """The vehicle, varied parameters and metric columns of one optimization, evaluated in batches.

    Parameters
    ----------
    vehicle : Vehicle
    bounds : dict
        Name -> (lo, hi).
    columns : sequence of str
        Metric columns needed (objective and constraints).
    model : str
    evaluator : callable, optional
        ``evaluator(names, values, metrics) -> (columns, ok)`` for a batch
        of designs, such as an :class:`ionocraft.sweep.evaluations.EngineEvaluator`
        (the sweep engine, a resumable file of evaluations); default
        :func:`~ionocraft.sweep.metrics.evaluate_designs` in this process.
    """

    def __init__(self, vehicle, bounds, columns, model, evaluator=None):
        self.vehicle = vehicle
        self.evaluator = evaluator
        self.names = list(bounds)
        self.bounds = bounds
        self.model = model
        every = {c: m for m in (get_metric(name) for name in metric_names()) for c in m.column_names}
        for c in columns:
            if c not in every:
                raise ParameterError(f"unknown metric column {c!r}; columns are: {', '.join(sorted(every))}")
        self.metrics = resolve_metrics(columns)
        self.evaluations = 0

    def run(self, names, values, metrics):
        """Columns and ok of distinct designs `values` (rows) of parameters `names`, by the evaluator."""
        if self.evaluator is not None:
            return self.evaluator(names, values, metrics)
        return evaluate_designs(self.vehicle, names, values, metrics, self.model)

    def evaluate(self, x):
        """Columns (dict of (S,)) and ok (S,) for designs x (S, D).

        Parameters
        ----------
        x : array_like, shape (S, D)
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[0] == 0:
            return {c: np.zeros(0) for m in self.metrics for c in m.column_names}, np.zeros(0, dtype=bool)
        self.evaluations += x.shape[0]
        first, inverse = distinct_rows(x)
        cols, ok = self.run(self.names, x[first], self.metrics)
        return {c: v[inverse] for c, v in cols.items()}, ok[inverse]


class RobustProblem(DesignProblem):
    """A DesignProblem whose objective column is a quantile over common spread perturbations of each design.

    For a maximized objective the `quantile` level itself (5 %: 95 % of the perturbed vehicles do at least as
    well), for a minimized one 1 - `quantile`; a perturbed vehicle whose metric fails counts at the bad end.
    The constraints stay on the nominal designs.

    Parameters
    ----------
    vehicle, bounds, columns, model
        As for :class:`DesignProblem`.
    objective : str
    sense : {'max', 'min'}
    spreads : sequence of Spread
    draws : numpy.ndarray, shape (N, len(spreads))
    quantile : float
    evaluator : callable, optional
        As for :class:`DesignProblem` (it evaluates the perturbed vehicles too).
    """

    def __init__(self, vehicle, bounds, columns, model, objective, sense, spreads, draws, quantile, evaluator=None):
        super().__init__(vehicle, bounds, columns, model, evaluator)
        self.objective, self.sense = objective, sense
        self.spreads, self.draws, self.quantile = list(spreads), draws, float(quantile)
        self.objective_metrics = resolve_metrics([objective])

    def evaluate(self, x):
        """Nominal columns, the objective replaced by its quantile over the perturbations; ok (S,).

        Parameters
        ----------
        x : array_like, shape (S, D)
        """
        cols, ok = super().evaluate(x)
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[0] == 0:
            return cols, ok
        names, xp = perturbed_values(self.names, x, self.spreads, self.draws, self.vehicle)
        self.evaluations += xp.shape[0]
        pert, good = self.run(names, xp, self.objective_metrics)
        y = pert[self.objective]
        bad_value = -np.inf if self.sense == "max" else np.inf
        y = np.where(good & np.isfinite(y), y, bad_value).reshape(x.shape[0], self.draws.shape[0])
        level = self.quantile if self.sense == "max" else 1.0 - self.quantile
        robust = np.quantile(y, level, axis=1)
        cols = dict(cols)
        cols[self.objective] = np.where(np.isfinite(robust), robust, np.nan)
        return cols, ok


def constraint_values(cols, ok, constraints, objective):
    """Constraint values (M + 1, S): NaN or a failed design -> a value that violates its bounds.

    The last row is 1 where the objective could be computed (its bounds [1, inf]).

    Parameters
    ----------
    cols : dict of str to numpy.ndarray
        Metric columns, shape (S,) each.
    ok : numpy.ndarray of bool, shape (S,)
        Designs whose metrics all succeeded.
    constraints : sequence of tuple
        ``(column, lo, hi, text)`` (:func:`parse_constraint`).
    objective : str

    Returns
    -------
    numpy.ndarray
    """
    rows = []
    for column, lo, hi, _ in constraints:
        v = cols[column].copy()
        bad = ~np.isfinite(v) | ~ok
        v[bad] = -1e300 if math.isfinite(lo) else 1e300
        rows.append(v)
    obj = cols[objective]
    rows.append(np.where(ok & np.isfinite(obj), 1.0, 0.0))       # the objective itself is computable
    return np.array(rows)


def _solve(problem, objective, sense, constraints, seed, popsize, maxiter, tol, polish):
    from scipy.optimize import NonlinearConstraint, differential_evolution, minimize, minimize_scalar

    seed = check_seed(seed)
    names = problem.names
    lo = np.array([problem.bounds[n][0] for n in names])
    hi = np.array([problem.bounds[n][1] for n in names])
    sign = -1.0 if sense == "max" else 1.0
    lows = np.array([c[1] for c in constraints] + [1.0])
    highs = np.array([c[2] for c in constraints] + [np.inf])
    history = []
    cache = {}

    def evaluated(x):              # x (D, S) as SciPy passes it when vectorized
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cols, ok = problem.evaluate(x.T)
            cache[key] = (cols, ok)
        return cache[key]

    def energy(x):
        cols, ok = evaluated(x)
        v = cols[objective]
        return np.where(ok & np.isfinite(v), sign * v, 0.0)

    def constraint(x):
        cols, ok = evaluated(x)
        return constraint_values(cols, ok, constraints, objective)

    def feasible_value(x):
        """The objective of one design (D,), +inf where a constraint fails (the polish's penalty)."""
        cols, ok = problem.evaluate(x[None])
        g = constraint_values(cols, ok, constraints, objective)[:, 0]
        if np.all(g >= lows - 1e-12 * np.abs(lows)) and np.all(g <= highs + 1e-12 * np.abs(highs)):
            return float(sign * cols[objective][0])
        return math.inf

    def track(intermediate_result):
        e = intermediate_result.fun
        history.append(float(-e if sense == "max" else e) if intermediate_result.get("constr_violation", 0) == 0
                       else math.nan)

    result = differential_evolution(
        energy, list(zip(lo, hi)), constraints=NonlinearConstraint(constraint, lows, highs),
        seed=seed, popsize=popsize, maxiter=maxiter, tol=tol, polish=False, vectorized=True,
        updating="deferred", callback=track, init="sobol")
    x = np.clip(result.x, lo, hi)
    best = feasible_value(x)
    if polish and math.isfinite(best):
        with warnings.catch_warnings():        # the penalty (inf) of a design beyond a constraint
            warnings.simplefilter("ignore", RuntimeWarning)
            x, best = _polish(feasible_value, x, best, lo, hi, popsize, minimize, minimize_scalar,
                              (problem, objective, sign, constraints, lows, highs))
    cols, ok = problem.evaluate(x[None])
    g = constraint_values(cols, ok, constraints, objective)[:, 0]
    checks = [{"text": c[3], "value": float(cols[c[0]][0]) if np.isfinite(cols[c[0]][0]) else None,
               "satisfied": bool(lows[i] - 1e-12 * abs(lows[i]) <= g[i] <= highs[i] + 1e-12 * abs(highs[i]))}
              for i, c in enumerate(constraints)]
    feasible = bool(ok[0]) and np.isfinite(cols[objective][0]) and all(c["satisfied"] for c in checks)
    return DesignOptimum(
        parameters={n: float(v) for n, v in zip(names, x)}, objective=objective, sense=sense,
        value=float(cols[objective][0]), metrics={c: float(v[0]) for c, v in cols.items()}, constraints=checks,
        feasible=feasible, evaluations=problem.evaluations, history=history, message=str(result.message),
        bounds=dict(problem.bounds))


def _polish(feasible_value, x, best, lo, hi, popsize, minimize, minimize_scalar, problem_data):
    """Refine the best design (bounded Brent for one parameter; COBYQA, derivative-free with the constraints
    as constraints, for more, or bounded Nelder-Mead where SciPy has no COBYQA)."""
    scale = hi - lo
    if x.size == 1:
        # one parameter: bounded Brent on a bracket of two population spacings around the best
        width = 2.0 / max(popsize, 1)
        a, b = max(0.0, (x[0] - lo[0]) / scale[0] - width), min(1.0, (x[0] - lo[0]) / scale[0] + width)
        res = minimize_scalar(lambda z: feasible_value(lo + np.array([z]) * scale), bounds=(a, b),
                              method="bounded", options={"xatol": POLISH_XTOL})
        z, fz = lo + np.array([res.x]) * scale, float(res.fun)
    else:
        z, fz = _polish_constrained(feasible_value, x, best, lo, hi, popsize, minimize, problem_data)
    if fz < best:
        return z, fz
    return x, best


def _polish_constrained(feasible_value, x, best, lo, hi, popsize, minimize, problem_data):
    """COBYQA (SciPy >= 1.14) on the scaled box with the constraints as constraints; Nelder-Mead without it.

    A penalty wall (Nelder-Mead's) stalls on an active constraint; COBYQA models the constraints, so it
    slides along them (an epsilon-constraint level of a Pareto front is always active).
    """
    from scipy.optimize import NonlinearConstraint

    problem, objective, sign, constraints, lows, highs = problem_data
    scale = hi - lo
    memo = {}

    def values(z):
        key = np.asarray(z, dtype=float).tobytes()
        if key not in memo:
            memo.clear()
            cols, ok = problem.evaluate((lo + np.clip(z, 0.0, 1.0) * scale)[None])
            g = constraint_values(cols, ok, constraints, objective)[:, 0]
            v = cols[objective][0]
            f = sign * v if ok[0] and np.isfinite(v) else abs(best) * 1e3 + 1.0
            memo[key] = (float(f), np.clip(g, -1e30, 1e30))
        return memo[key]

    z0 = (x - lo) / scale
    try:
        res = minimize(lambda z: values(z)[0], z0, method="COBYQA", bounds=[(0.0, 1.0)] * x.size,
                       constraints=NonlinearConstraint(lambda z: values(z)[1], lows, highs),
                       options={"initial_tr_radius": 1.0 / max(popsize, 1), "final_tr_radius": POLISH_XTOL,
                                "maxfev": 300 * x.size})
        z = lo + np.clip(res.x, 0.0, 1.0) * scale
    except ValueError:                   # pragma: no cover - SciPy without COBYQA
        res = minimize(lambda z: feasible_value(lo + z * scale), z0, method="Nelder-Mead",
                       bounds=[(0.0, 1.0)] * x.size,
                       options={"xatol": POLISH_XTOL, "fatol": POLISH_FTOL * abs(best), "maxiter": 200 * x.size})
        z = lo + np.clip(res.x, 0.0, 1.0) * scale
    return z, feasible_value(z)


def _check(sense, popsize, maxiter):
    if sense not in ("max", "min"):
        raise ParameterError(f"sense must be 'max' or 'min', got {sense!r}")
    for name, value in (("popsize", popsize), ("maxiter", maxiter)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ParameterError(f"{name} must be a whole number >= 1, got {value!r}")


def optimize_design(vehicle, bounds, objective, sense="max", constraints=(), model="paper", seed=0, popsize=15,
                    maxiter=200, tol=1e-10, polish=True, spread=None, quantile=None, spread_samples=256,
                    evaluator=None):
    """The design within `bounds` that maximizes (or minimizes) a metric column subject to constraints.

    Parameters
    ----------
    vehicle : Vehicle
        The base design (parameters not varied keep its values, ``--set`` included).
    bounds : dict or sequence of str
        Name -> (lo, hi), or ``NAME=LO:HI`` strings (:func:`parse_bounds`).
    objective : str
        A metric column (``acai``, ``hover_power``, ...).
    sense : {'max', 'min'}, optional
    constraints : sequence of str or tuple, optional
        ``COLUMN OP VALUE`` strings (:func:`parse_constraint`).
    model : {'paper', 'rigid_body'}, optional
        Model of the linearization-based metrics.
    seed : int, optional
        Seed of the optimizer (default 0: reproducible).
    popsize : int, optional
        Population per varied parameter (SciPy's, default 15).
    maxiter : int, optional
        Generations at most (default 200).
    tol : float, optional
        SciPy's relative convergence tolerance (default 1e-10).
    polish : bool, optional
        Refine the best design (default True).
    spread : sequence of str, optional
        Manufacturing spread (``alpha+=normal(0, 0.02)``, ``mass*=normal(1, 0.03)``:
        :func:`ionocraft.sweep.robust.parse_spread`); with `quantile`, the
        objective is its quantile over `spread_samples` common perturbations
        of each design instead of its nominal value.
    quantile : float, optional
        In (0, 0.5]: 0.05 maximizes what 95 % of the perturbed vehicles reach
        (minimizes what 95 % stay below).
    spread_samples : int, optional
        Perturbations per design, a power of 2 (default 256).
    evaluator : EngineEvaluator, optional
        Evaluate each generation through the sweep engine (local worker
        processes or a Dask cluster) and keep the evaluated designs in a
        resumable file (:class:`ionocraft.sweep.evaluations.EngineEvaluator`);
        default: in this process.  The same numbers either way.

    Returns
    -------
    DesignOptimum

    Raises
    ------
    ParameterError
        Unknown metric or parameter, bad bounds or constraints, or no design
        that satisfies the constraints.
    """
    _check(sense, popsize, maxiter)
    if not isinstance(bounds, dict):
        bounds = parse_bounds(vehicle, bounds)
    else:
        bounds = parse_bounds(vehicle, [f"{k}={float(lo)!r}:{float(hi)!r}" for k, (lo, hi) in bounds.items()])
    parsed = [parse_constraint(c) if isinstance(c, str) else tuple(c) for c in constraints]
    columns = [objective] + [c[0] for c in parsed]
    if (spread is None) != (quantile is None):
        raise ParameterError("a robust objective needs both --quantile Q and at least one --spread")
    if quantile is not None:
        q = float(quantile)
        if not 0 < q <= 0.5:
            raise ParameterError(f"--quantile must lie in (0, 0.5] (0.05: what 95 % of the vehicles reach), got "
                                 f"{quantile!r}")
        spreads = [parse_spread(t) for t in spread]
        if not spreads:
            raise ParameterError("a robust objective needs at least one --spread")
        for sp in spreads:
            if sp.name not in vehicle.parameters:
                raise ParameterError(f"--spread {sp.describe()}: unknown parameter {sp.name!r}")
        problem = RobustProblem(vehicle, bounds, columns, model, objective, sense, spreads,
                                perturbations(spreads, spread_samples, seed), q, evaluator=evaluator)
    else:
        problem = DesignProblem(vehicle, bounds, columns, model, evaluator=evaluator)
    best = _solve(problem, objective, sense, parsed, seed, popsize, maxiter, tol, polish)
    if not best.feasible:
        failed = [c["text"] for c in best.constraints if not c["satisfied"]] or [f"{objective} computable"]
        raise ParameterError(f"no design within the bounds satisfies {', '.join(failed)} (best found: "
                             f"{best.set_line()}); widen the bounds or relax the constraints")
    best.provenance = _provenance(vehicle, bounds, [(objective, sense)], parsed, model, seed, popsize, maxiter, tol)
    _record_evaluator(best.provenance, evaluator)
    if quantile is not None:
        best.provenance["settings"]["robust"] = {"quantile": float(quantile), "spread_samples": int(spread_samples),
                                                 "spreads": [sp.describe() for sp in problem.spreads]}
    return best


def pareto_front(vehicle, bounds, objectives, constraints=(), model="paper", seed=0, n_points=12, popsize=15,
                 maxiter=200, tol=1e-10, evaluator=None):
    """Pareto-optimal designs of two objectives by the epsilon-constraint method (see the module).

    Parameters
    ----------
    vehicle : Vehicle
    bounds : dict or sequence of str
    objectives : sequence of two (column, sense)
        For example ``[("acai", "max"), ("hover_power", "min")]``.
    constraints : sequence of str, optional
    model : str, optional
    seed : int, optional
    n_points : int, optional
        Levels of the second objective (default 12; the front has at most as many points).
    popsize, maxiter, tol, evaluator : optional
        As in :func:`optimize_design`.

    Returns
    -------
    ParetoFront
    """
    objectives = [tuple(o) for o in objectives]
    if len(objectives) != 2:
        raise ParameterError("a Pareto front needs exactly two objectives (one --maximize or --minimize each)")
    (f1, s1), (f2, s2) = objectives
    for s in (s1, s2):
        _check(s, popsize, maxiter)
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise ParameterError(f"n_points must be a whole number >= 2, got {n_points!r}")
    if not isinstance(bounds, dict):
        bounds = parse_bounds(vehicle, bounds)
    parsed = [parse_constraint(c) if isinstance(c, str) else tuple(c) for c in constraints]
    problem = DesignProblem(vehicle, bounds, [f1, f2] + [c[0] for c in parsed], model, evaluator=evaluator)
    ends = []
    for objective, sense in ((f2, s2), (f1, s1)):       # the second objective's best, then the first's
        best = _solve(problem, objective, sense, parsed, seed, popsize, maxiter, tol, True)
        if not best.feasible:
            raise ParameterError("no design within the bounds satisfies the constraints; widen the bounds or "
                                 "relax the constraints")
        ends.append(best)
    a, b = ends[0].metrics[f2], ends[1].metrics[f2]        # f2 at its own optimum and at f1's optimum
    points = []
    for level in np.linspace(a, b, n_points):
        # the second objective no worse than the level (a little slack for the level at its own optimum)
        slack = 1e-9 * max(abs(a), abs(b), 1e-300)
        bound = (f2, -math.inf, level + slack, f"{f2}<={level:.6g}") if s2 == "min" else \
            (f2, level - slack, math.inf, f"{f2}>={level:.6g}")
        best = _solve(problem, f1, s1, parsed + [bound], seed, popsize, maxiter, tol, True)
        if best.feasible:
            best.constraints = best.constraints[:-1]
            points.append(best)
    kept = []
    for p in points:
        dominated = any(_dominates(q, p, objectives) for q in points if q is not p)
        if not dominated and not any(_same(q, p, objectives) for q in kept):
            kept.append(p)
    kept.sort(key=lambda p: p.metrics[f2])
    record = _provenance(vehicle, bounds, objectives, parsed, model, seed, popsize, maxiter, tol)
    record["settings"]["n_points"] = int(n_points)
    record["settings"]["method"] = "epsilon-constraint over differential evolution"
    _record_evaluator(record, evaluator)
    return ParetoFront(objectives=[list(o) for o in objectives], points=kept, provenance=record)


def _better(x, y, sense):
    return x > y if sense == "max" else x < y


def _dominates(q, p, objectives):
    """q is at least as good as p in both objectives and better in one (relative 1e-9 ties)."""
    ge, gt = True, False
    for c, s in objectives:
        a, b = q.metrics[c], p.metrics[c]
        tie = abs(a - b) <= 1e-9 * max(abs(a), abs(b), 1e-300)
        if not tie and not _better(a, b, s):
            ge = False
        if not tie and _better(a, b, s):
            gt = True
    return ge and gt


def _same(q, p, objectives):
    return all(abs(q.metrics[c] - p.metrics[c]) <= 1e-9 * max(abs(q.metrics[c]), abs(p.metrics[c]), 1e-300)
               for c, _ in objectives)


def engine_text(record, evaluations=None):
    """One line on where an optimization's designs were evaluated (empty without the sweep engine).

    Parameters
    ----------
    record : dict
        The result's provenance record.
    evaluations : int, optional
        The optimizer's count of designs asked for (``Optimum.evaluations``):
        those beyond the engine's counts repeated a design of their own
        batch, which was evaluated once (said, so that the counts add up).

    Returns
    -------
    str
    """
    ev = record.get("settings", {}).get("evaluations")
    if not ev:
        return ""
    text = f"sweep engine: {ev['computed']} designs computed"
    if ev["file"]:
        text += (f", {ev['answered_from_file']} evaluations answered from {ev['file']} ({ev['designs_in_file']} "
                 "designs in it before this run)")
    text += f", {ev['repeats_of_earlier_batches']} repeats of designs of earlier batches"
    within = (0 if evaluations is None else
              int(evaluations) - ev["computed"] - ev["answered_from_file"] - ev["repeats_of_earlier_batches"])
    return text + (f", {within} repeats within a batch" if within > 0 else "")


def _record_evaluator(record, evaluator):
    """Say in the record where the designs were evaluated (the file of evaluations, what was reused)."""
    if evaluator is None or not hasattr(evaluator, "n_computed"):
        return
    store = getattr(evaluator, "store", None)
    record["settings"]["evaluations"] = {
        "engine": "ionocraft.sweep.engine.run_sweep", "file": store.path if store is not None else None,
        "computed": int(evaluator.n_computed), "designs_in_file": int(evaluator.n_read),
        "answered_from_file": int(evaluator.n_from_file), "repeats_of_earlier_batches": int(evaluator.n_repeats),
        "backends": sorted(getattr(evaluator, "backends", ()))}


def _provenance(vehicle, bounds, objectives, constraints, model, seed, popsize, maxiter, tol):
    return provenance("design optimization", vehicle=vehicle, model=model, seed=seed, settings={
        "bounds": {k: list(v) for k, v in bounds.items()}, "objectives": [list(o) for o in objectives],
        "constraints": [c[3] for c in constraints], "optimizer": "scipy.optimize.differential_evolution "
        "(vectorized, Sobol initialization, deferred updating) + bounded Nelder-Mead polish",
        "popsize": int(popsize), "maxiter": int(maxiter), "tol": float(tol)})
