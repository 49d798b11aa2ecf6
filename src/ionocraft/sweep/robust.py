"""Robust choice: a design under manufacturing spread, and optimization of a quantile instead of the nominal value.

A spread perturbs a design's parameters: ``alpha+=normal(0, 0.02)`` adds a
tilt error (rad), ``mass*=normal(1, 0.03)`` multiplies the mass by a 3 %
factor (the distributions of :mod:`ionocraft.sweep.spec`).  The same N
perturbations (common random numbers, drawn once from the seed) are applied
to every design, so a robust objective is a deterministic function of the
design that an optimizer can compare.  :func:`robustness` gives, from a
Monte Carlo through the batched metric cores, the probability that the
perturbed vehicle hovers within its limits, that it stays positively
controllable (hover, full Kalman rank, ACAI > 0: Brammer's condition, the
paper's criterion) and quantiles of a metric; :func:`robust_objective`
is the quantile used by ``optimize_design(..., quantile=, spread=)``.

>>> from ionocraft.model.vehicle import load_vehicle
>>> r = robustness(load_vehicle("paper-ehdav"), ["alpha+=normal(0, 0.01)", "mass*=normal(1, 0.03)"], n=256)
>>> r.probability_controllable > 0.99
True
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, check_seed
from ..io.outputs import provenance
from ..io.reprs import compact_repr
from .metrics import evaluate_designs, resolve_metrics
from .spec import parse_sample

__all__ = ["Spread", "parse_spread", "perturbations", "robustness", "RobustnessResult", "POSITIVE_ACAI"]

#: Relative ACAI above which a design counts as positively controllable (the sweep metric's threshold).
POSITIVE_ACAI = 1e-9
_SPREAD = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*([+*])=\s*(.+)$")


@dataclass(frozen=True)
class Spread:
    """One parameter's manufacturing spread: ``value + X`` (op ``+``) or ``value * X`` (op ``*``), X ~ axis.

    Attributes
    ----------
    name : str
    op : {'+', '*'}
    axis : SampleAxis
        The distribution of X (its name is the parameter's).
    """

    name: str
    op: str
    axis: object

    def describe(self):
        """``alpha += normal(0, 0.02)``."""
        return f"{self.name} {self.op}= {self.axis.describe().split(' ~ ', 1)[1]}"


def parse_spread(text):
    """``NAME+=DIST(...)`` (an additive error) or ``NAME*=DIST(...)`` (a factor).

    Parameters
    ----------
    text : str

    Returns
    -------
    Spread

    Examples
    --------
    >>> parse_spread("mass*=normal(1, 0.03)").describe()
    'mass *= normal(1, 0.03)'
    """
    if isinstance(text, Spread):
        return text
    m = _SPREAD.match(str(text))
    if not m:
        raise ParameterError(f"--spread {text!r}: expected NAME+=DIST(...) (an error added to the value) or "
                             "NAME*=DIST(...) (a factor), e.g. alpha+=normal(0, 0.02) or mass*=normal(1, 0.03)")
    name, op, dist = m.groups()
    return Spread(name=name, op=op, axis=parse_sample(f"{name}={dist}", f"--spread {text!r}:"))


def perturbations(spreads, n, seed=0):
    """The N common random draws of the spreads, shape (N, len(spreads)) (a scrambled Sobol' sequence).

    Parameters
    ----------
    spreads : sequence of Spread
    n : int
        A power of 2.
    seed : int, optional
    """
    from scipy.stats import qmc

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 or n & (n - 1):
        raise ParameterError(f"the number of spread samples must be a power of 2 >= 2, got {n!r}")
    u = qmc.Sobol(d=len(spreads), scramble=True, seed=check_seed(seed)).random(int(n))
    return np.stack([s.axis.ppf(u[:, j]) for j, s in enumerate(spreads)], axis=1)


def perturbed_values(names, values, spreads, draws, vehicle):
    """Designs (S, D) x draws (N, k) -> the perturbed designs (S N, D') over `names` plus the spread parameters.

    Parameters
    ----------
    names : list of str
        The designs' parameters.
    values : numpy.ndarray, shape (S, D)
    spreads : sequence of Spread
    draws : numpy.ndarray, shape (N, k)
    vehicle : Vehicle
        Nominal values of spread parameters that are not in `names`.

    Returns
    -------
    all_names : list of str
    out : numpy.ndarray, shape (S N, D')
    """
    all_names = list(names) + [s.name for s in spreads if s.name not in names]
    s_count, n = values.shape[0], draws.shape[0]
    out = np.empty((s_count, n, len(all_names)))
    for j, name in enumerate(all_names):
        base = values[:, names.index(name)] if name in names else np.full(s_count, float(
            vehicle.parameters[name].value))
        out[:, :, j] = base[:, None]
    for k, s in enumerate(spreads):
        j = all_names.index(s.name)
        out[:, :, j] = out[:, :, j] + draws[None, :, k] if s.op == "+" else out[:, :, j] * draws[None, :, k]
    return all_names, out.reshape(s_count * n, len(all_names))


@dataclass
class RobustnessResult:
    """A design under spread.

    Attributes
    ----------
    n : int
    probability_hover : float
        Share of the perturbed vehicles that hover within every thruster's limits.
    probability_controllable : float
        Share that hover, have full rank and positive ACAI (positively controllable).
    metric : str or None
    quantiles : dict
        Quantile level -> the metric's value (failed designs at the bad end).
    spreads : list of str
    provenance : dict
    """

    __repr__ = compact_repr

    n: int
    probability_hover: float
    probability_controllable: float
    metric: str | None
    quantiles: dict
    spreads: list
    provenance: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready."""
        return {"n": self.n, "probability_hover": self.probability_hover,
                "probability_controllable": self.probability_controllable, "metric": self.metric,
                "quantiles": {str(k): v for k, v in self.quantiles.items()}, "spreads": list(self.spreads),
                "provenance": self.provenance}

    def text(self):
        """Lines for a terminal."""
        lines = [f"under {', '.join(self.spreads)} ({self.n} perturbed vehicles):",
                 f"  hovers within the limits: {100 * self.probability_hover:.2f} %",
                 f"  positively controllable (hover, rank 12, ACAI > 0): {100 * self.probability_controllable:.2f} %"]
        if self.metric:
            lines.append(f"  {self.metric} quantiles: " + ", ".join(f"{100 * q:g} % {v:.4g}"
                                                                   for q, v in self.quantiles.items()))
        return "\n".join(lines)


def robustness(vehicle, spreads, n=1024, seed=0, metric=None, quantiles=(0.05, 0.5), model="paper", n_states=12):
    """Probability of hovering and of staying positively controllable under spread, and a metric's quantiles.

    Parameters
    ----------
    vehicle : Vehicle
        The nominal design (``--set`` included).
    spreads : sequence of str or Spread
        ``NAME+=DIST(...)`` or ``NAME*=DIST(...)`` (:func:`parse_spread`).
    n : int, optional
        Perturbed vehicles, a power of 2 (default 1024).
    seed : int, optional
    metric : str, optional
        A metric column whose quantiles to report.
    quantiles : sequence of float, optional
        Levels in (0, 1) (default 5 % and 50 %).
    model : str, optional
    n_states : int, optional
        Full Kalman rank (12).

    Returns
    -------
    RobustnessResult
    """
    spreads = [parse_spread(s) for s in spreads]
    if not spreads:
        raise ParameterError("robustness needs at least one --spread NAME+=DIST(...) or NAME*=DIST(...)")
    for s in spreads:
        if s.name not in vehicle.parameters:
            raise ParameterError(f"--spread {s.describe()}: unknown parameter {s.name!r}; this vehicle's "
                                 f"parameters are: {', '.join(vehicle.parameters)}")
    qs = [float(q) for q in quantiles]
    if not all(0 < q < 1 for q in qs):
        raise ParameterError(f"quantiles must lie in (0, 1), got {quantiles!r}")
    draws = perturbations(spreads, n, seed)
    names, x = perturbed_values([], np.zeros((1, 0)), spreads, draws, vehicle)
    columns = ["hover_feasible", "controllability_rank", "acai"] + ([metric] if metric else [])
    cols, ok = evaluate_designs(vehicle, names, x, resolve_metrics(columns), model)
    hover = np.nan_to_num(cols["hover_feasible"]) == 1
    controllable = hover & (np.nan_to_num(cols["controllability_rank"]) >= n_states) & \
        (np.nan_to_num(cols["acai_relative"], nan=-1.0) > POSITIVE_ACAI)
    values = {}
    if metric:
        y = cols[metric]
        if not np.isfinite(y).any():
            raise ParameterError(f"no perturbed design has a value of {metric}")
        y = np.where(np.isfinite(y), y, -np.inf)
        values = {q: float(np.quantile(y, q)) for q in qs}
    record = provenance("robustness", vehicle=vehicle, model=model, seed=int(seed), settings={
        "spreads": [s.describe() for s in spreads], "n": int(n), "metric": metric, "quantiles": qs,
        "sampling": "scrambled Sobol' (common random numbers)"})
    return RobustnessResult(n=int(n), probability_hover=float(hover.mean()),
                            probability_controllable=float(controllable.mean()), metric=metric, quantiles=values,
                            spreads=[s.describe() for s in spreads], provenance=record)
