"""Global sensitivity of a metric to uncertain vehicle parameters: Sobol' first- and total-order indices.

The parameters are independent random variables (the distributions of
:mod:`ionocraft.sweep.spec`: ``uniform``, ``normal``, ``truncnormal``,
``lognormal``), the metric a column of :mod:`ionocraft.sweep.metrics`.  The
indices come from SciPy's estimator (:func:`scipy.stats.sobol_indices`:
Saltelli 2010 for the first order, Jansen 1999 for the total, on scrambled
Sobol' matrices A, B and the A_B^(i)), with bootstrap confidence intervals;
the ``n (d + 2)`` designs go through the batched metric cores in one batch.
The first-order index ``S_i = Var(E[Y | X_i]) / Var(Y)`` is the share of
the metric's variance parameter i explains alone; the total index ``S_Ti``
adds its interactions (``S_Ti - S_i`` large: it matters through the others).

>>> from ionocraft.model.vehicle import load_vehicle
>>> res = sobol_sensitivity(load_vehicle("paper-ehdav"), ["alpha=uniform(0.1, 0.7)", "mass=uniform(60e-6, 70e-6)"],
...                         "acai", n=256)
>>> [name for name, _ in sorted(zip(res.names, res.first_order), key=lambda t: -t[1])]
['alpha', 'mass']
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, check_seed
from ..io.outputs import provenance
from ..io.reprs import compact_repr
from .engine import run_sweep
from .optimize import DesignProblem
from .spec import SampleAxis, SweepSpec, parse_sample

__all__ = ["SensitivityResult", "sobol_sensitivity", "BOOTSTRAP_RESAMPLES"]

#: Bootstrap resamples of the confidence intervals.
BOOTSTRAP_RESAMPLES = 200


@dataclass
class SensitivityResult:
    """Sobol' indices of one metric.

    Attributes
    ----------
    metric : str
    names : list of str
        The uncertain parameters.
    distributions : list of str
        Each one's distribution, as given.
    first_order, total_order : numpy.ndarray, shape (d,)
    first_order_interval, total_order_interval : numpy.ndarray, shape (d, 2)
        95 % bootstrap confidence intervals.
    n : int
        Base sample size (``n (d + 2)`` designs evaluated).
    mean, std : float
        The metric's mean and standard deviation over every design evaluated.
    provenance : dict
    """

    __repr__ = compact_repr

    metric: str
    names: list
    distributions: list
    first_order: np.ndarray
    total_order: np.ndarray
    first_order_interval: np.ndarray
    total_order_interval: np.ndarray
    n: int
    mean: float
    std: float
    provenance: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready."""
        return {"metric": self.metric, "n": self.n, "designs": self.n * (len(self.names) + 2),
                "mean": self.mean, "std": self.std,
                "parameters": [{"name": n, "distribution": d, "first_order": float(s), "total_order": float(t),
                                "first_order_95": self.first_order_interval[i].tolist(),
                                "total_order_95": self.total_order_interval[i].tolist()}
                               for i, (n, d, s, t) in enumerate(zip(self.names, self.distributions,
                                                                     self.first_order, self.total_order))],
                "provenance": self.provenance}

    def text(self):
        """A table of the indices."""
        lines = [f"Sobol' indices of {self.metric} ({self.n * (len(self.names) + 2)} designs; mean {self.mean:.4g}, "
                 f"std {self.std:.4g})", f"  {'parameter':<14} {'first order':>22} {'total order':>22}  distribution"]
        for i, name in enumerate(self.names):
            lo, hi = self.first_order_interval[i]
            tlo, thi = self.total_order_interval[i]
            lines.append(f"  {name:<14} {self.first_order[i]:>7.3f} [{lo:>6.3f}, {hi:>6.3f}] "
                         f"{self.total_order[i]:>7.3f} [{tlo:>6.3f}, {thi:>6.3f}]  {self.distributions[i]}")
        return "\n".join(lines)


def sobol_sensitivity(vehicle, uncertain, metric, n=1024, seed=0, model="paper", out=None, resume=False,
                      overwrite=False, workers=None, scheduler=None, progress=None):
    """First- and total-order Sobol' indices of a metric column to uncertain parameters (see the module).

    Parameters
    ----------
    vehicle : Vehicle
        The nominal design (parameters not listed keep its values).
    uncertain : sequence of str or SampleAxis
        ``NAME=DIST(...)`` (:func:`ionocraft.sweep.spec.parse_sample`), at least two.
    metric : str
        A metric column (``acai``, ``hover_power``, ...).
    n : int, optional
        Base sample size, a power of 2 (default 1024).
    seed : int, optional
        Seed of the Sobol' matrices and the bootstrap.
    model : str, optional
    out : str or os.PathLike, optional
        Evaluate the designs through the sweep engine into this file (CSV or
        Parquet, with provenance; the spec's sampling is ``saltelli``).
    resume, overwrite : bool, optional
        As for :func:`~ionocraft.sweep.engine.run_sweep`.
    workers : int, optional
        Local worker processes of the sweep engine.
    scheduler : str, optional
        A Dask scheduler address.
    progress : bool or None, optional

    Returns
    -------
    SensitivityResult

    Raises
    ------
    ParameterError
        Fewer than two parameters, a parameter twice or unknown, n not a
        power of 2, or designs of the sample without a value of the metric.
    """
    from scipy.stats import sobol_indices

    axes = [u if isinstance(u, SampleAxis) else parse_sample(u, "--uncertain") for u in uncertain]
    names = [a.name for a in axes]
    if len(axes) < 2:
        raise ParameterError("sensitivity indices need at least two uncertain parameters (--uncertain, repeatable)")
    if len(set(names)) < len(names):
        raise ParameterError("an uncertain parameter is given twice")
    unknown = [nm for nm in names if nm not in vehicle.parameters]
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; this vehicle's parameters are: "
                             f"{', '.join(vehicle.parameters)}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 16 or n & (n - 1):
        raise ParameterError(f"the sample size must be a power of 2 >= 16, got {n!r}")
    d = len(axes)
    seed = check_seed(seed)
    spec = SweepSpec.build(samples=axes, n_samples=int(n), seed=int(seed), sampling="saltelli")
    x = spec.draws
    if out is None and scheduler is None and workers is None:
        cols, ok = DesignProblem(vehicle, {nm: None for nm in names}, [metric], model).evaluate(x)
        y = cols[metric]
        bad = ~ok | ~np.isfinite(y)
        where = None
    else:
        # through the sweep engine: local processes or a Dask cluster, a provenance-stamped file, resume
        run = run_sweep(vehicle, spec, [metric], out, resume=resume, overwrite=overwrite, workers=workers,
                        scheduler=scheduler, model=model, progress=progress)
        data = run.data()
        order = np.argsort(data["design_id"])
        y = np.asarray(data[metric], dtype=float)[order]
        bad = ~np.isfinite(y) | (np.asarray(data["status"])[order] != "ok")
        where = run.path
    if bad.any():
        example = ", ".join(f"{k}={v:.6g}" for k, v in zip(names, x[np.flatnonzero(bad)[0]]))
        raise ParameterError(f"{int(bad.sum())} designs of the sample have no value of {metric} (e.g. {example}): "
                             "narrow the distributions (truncnormal keeps a parameter within bounds)")
    f_A, f_B = y[:n][None], y[n:2 * n][None]
    f_AB = y[2 * n:].reshape(d, 1, int(n))
    res = sobol_indices(func={"f_A": f_A, "f_B": f_B, "f_AB": f_AB}, n=int(n))
    # percentile bootstrap over the base samples, seeded (SciPy's own bootstrap draws from fresh entropy)
    rng = np.random.default_rng(int(seed))
    boot_first, boot_total = [], []
    for _ in range(BOOTSTRAP_RESAMPLES):
        idx = rng.integers(0, int(n), int(n))
        r = sobol_indices(func={"f_A": f_A[:, idx], "f_B": f_B[:, idx], "f_AB": f_AB[..., idx]}, n=int(n))
        boot_first.append(np.ravel(r.first_order))
        boot_total.append(np.ravel(r.total_order))
    first_ci = np.percentile(np.array(boot_first), [2.5, 97.5], axis=0).T
    total_ci = np.percentile(np.array(boot_total), [2.5, 97.5], axis=0).T
    ys = y
    record = provenance("sensitivity", vehicle=vehicle, model=model, seed=int(seed), settings={
        "metric": metric, "n": int(n), "uncertain": [a.describe() for a in axes],
        "estimator": "scipy.stats.sobol_indices (Saltelli 2010 first order, Jansen 1999 total)",
        "bootstrap": {"confidence_level": 0.95, "n_resamples": BOOTSTRAP_RESAMPLES, "kind": "percentile"},
        "designs_file": None if where is None else str(where)})
    return SensitivityResult(
        metric=metric, names=names, distributions=[a.describe().split(" ~ ", 1)[1] for a in axes],
        first_order=np.asarray(res.first_order, dtype=float).reshape(-1),
        total_order=np.asarray(res.total_order, dtype=float).reshape(-1),
        first_order_interval=first_ci, total_order_interval=total_ci,
        n=int(n), mean=float(np.mean(ys)), std=float(np.std(ys)), provenance=record)
