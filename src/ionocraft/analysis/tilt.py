"""Best tilt: sweep a vehicle's tilt parameter and compare control authority.

Tilting the EHDAV's thrusters by alpha buys yaw authority (``l sin alpha``
per newton) with roll, pitch and lift (``cos alpha``) and with hover power
(total thrust ``m g / cos alpha``).  :func:`tilt_sweep` evaluates, for each
alpha of a grid, on any vehicle with a tilt parameter (``paper-ehdav`` or a
vehicle file with a parameter named ``alpha``):

- the ACAI in SI units and normalized (:mod:`ionocraft.analysis.authority`);
- hover feasibility, Kalman rank and Brammer's positive controllability;
- the finite-horizon Gramian's smallest eigenvalue, trace and log-determinant;
- the yaw-torque authority: the largest yaw torque attainable in both
  directions while the rest of the hover wrench is held;
- the hover power factor: total hover thrust over weight (``1 / cos alpha``
  for the EHDAV; hover power of ion thrusters is proportional to thrust);

and the optimum (argmax of the ACAI, refined between grid points by bounded
Brent search, :func:`scipy.optimize.minimize_scalar`).  The numbers of a sweep
are kept in the results cache (:mod:`ionocraft.io.cache`; ``cache=False``
computes them anyway): a repeated sweep of the same vehicle and grid reads
them without SciPy.  The optimum depends
on the thrust-to-weight ratio: with little thrust margin the lift
(cos alpha) limits the ACAI and the best tilt is small; with more, yaw
authority pays for a larger tilt.

>>> from ionocraft.model.vehicle import load_vehicle
>>> sweep = tilt_sweep(load_vehicle("paper-ehdav"), np.radians([0, 20, 40]), horizon=None)
>>> [round(float(a), 1) for a in np.degrees(sweep.alpha)], bool(sweep.acai[0] == 0)
([0.0, 20.0, 40.0], True)
"""

from __future__ import annotations

import math
import os
import platform
import sys
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..io.cache import cached_json, package_sources, vehicle_key
from ..io.outputs import check_output_path, figure_formats, provenance, save_figure
from ..io.progress import check_work, progress_bar
from ..io.reprs import short_repr
from ..model.expressions import evaluate
from ..model.linearization import jacobians
from ..model.vehicle import batch_vehicles
from ..units import axis_label as _label
from ..units import display_unit as _display_unit
from ..units import scale_axis as _scale_axis
from .authority import RTOL, _hover_thrust, acai, acai_from_allocation, positive_controllability, yaw_torque_authority
from .authority import reference_length as default_length
from .gramian import gramian
from .linear_controllability import controllability
from .wrench_set import cleaned_allocation

__all__ = ["TiltSweep", "tilt_sweep", "plot_tilt_sweep", "parse_range", "check_tilt_parameter", "DEFAULT_RANGE"]

#: Default sweep: 0 to 80 degrees in 1-degree steps.
DEFAULT_RANGE = (0.0, math.radians(80.0), 81)


def parse_range(text):
    """Parse ``START:STOP:COUNT`` (radians; START and STOP may be expressions like ``10*deg``).

    Parameters
    ----------
    text : str

    Returns
    -------
    numpy.ndarray
        ``numpy.linspace(START, STOP, COUNT)``.

    Raises
    ------
    ParameterError
        Not three fields, a field that is not a number, COUNT < 2 or not an
        integer, or STOP <= START.

    >>> parse_range("0:90*deg:3").round(4).tolist()
    [0.0, 0.7854, 1.5708]
    """
    parts = str(text).split(":")
    if len(parts) != 3:
        raise ParameterError(f"--range expects START:STOP:COUNT (radians, e.g. 0:80*deg:81), got {text!r}")
    try:
        start = evaluate(parts[0].strip(), {})
        stop = evaluate(parts[1].strip(), {})
    except ParameterError as exc:
        raise ParameterError(f"--range {text!r}: {exc}") from None
    try:
        count = int(parts[2].strip())
    except ValueError:
        raise ParameterError(f"--range {text!r}: COUNT must be an integer >= 2") from None
    if count < 2:
        raise ParameterError(f"--range {text!r}: COUNT must be an integer >= 2")
    if count > 100000:
        raise ParameterError(f"--range {text!r}: COUNT must be at most 100000")
    if not stop > start:
        raise ParameterError(f"--range {text!r}: STOP must be greater than START")
    return np.linspace(start, stop, count)


@dataclass(frozen=True, eq=False)
class TiltSweep:
    """Result of :func:`tilt_sweep` (arrays over the grid; NaN where hover is infeasible).

    Attributes
    ----------
    vehicle_name : str
    parameter : str
        The swept parameter (rad).
    model : str
    alpha : numpy.ndarray
        Grid (rad).
    acai, acai_normalized : numpy.ndarray
        ACAI in SI (N, N m) and with torques divided by `reference_length` (N).
    acai_positive : numpy.ndarray of bool
    hover_feasible : numpy.ndarray of bool
    positively_controllable : numpy.ndarray of bool
    controllability_rank : numpy.ndarray of int
    gramian_min_eigenvalue, gramian_trace, gramian_log_det : numpy.ndarray
        Of W(horizon) of the hover linearization (NaN where infeasible or not computed).
    yaw_torque_min, yaw_torque_max : numpy.ndarray
        Extreme yaw torques (N m) holding the rest of the hover wrench.
    yaw_torque_authority : numpy.ndarray
        ``min(yaw_torque_max, -yaw_torque_min)``: attainable both ways.
    hover_power_factor : numpy.ndarray
        Total hover thrust / weight.
    best_alpha : float or None
        Tilt of largest SI ACAI, refined between grid points (None if no
        tilt of the grid has a positive ACAI).
    best_acai : float or None
    best_alpha_grid : float or None
        The grid point of largest ACAI.
    best_alpha_normalized : float or None
        Same for the normalized ACAI.
    horizon : float or None
        Gramian horizon (s).
    reference_length : float
        L (m) of the normalized ACAI.
    thrust_to_weight : float
        Sum of max_thrust over weight (at the first grid point).
    provenance : dict
        What produced the sweep (:func:`ionocraft.io.outputs.provenance`); the
        figure embeds it.
    """

    def __repr__(self):
        """One line: vehicle, the tilts swept, the best tilt."""
        a = np.asarray(self.alpha)
        span = f"{a.size} values of {self.parameter} {a.min():.3g} to {a.max():.3g}" if a.size else ""
        best = "" if self.best_alpha is None else f"best {self.parameter} {self.best_alpha:.4g} (ACAI {self.best_acai:.4g})"
        return short_repr(self, repr(self.vehicle_name), span, best)

    vehicle_name: str
    parameter: str
    model: str
    alpha: np.ndarray
    acai: np.ndarray
    acai_normalized: np.ndarray
    acai_positive: np.ndarray
    hover_feasible: np.ndarray
    positively_controllable: np.ndarray
    controllability_rank: np.ndarray
    gramian_min_eigenvalue: np.ndarray
    gramian_trace: np.ndarray
    gramian_log_det: np.ndarray
    yaw_torque_min: np.ndarray
    yaw_torque_max: np.ndarray
    yaw_torque_authority: np.ndarray
    hover_power_factor: np.ndarray
    best_alpha: float | None
    best_acai: float | None
    best_alpha_grid: float | None
    best_alpha_normalized: float | None
    horizon: float | None
    reference_length: float
    thrust_to_weight: float
    provenance: dict = None

    def to_dict(self):
        """JSON-ready dictionary (NaN becomes null through :func:`ionocraft.io.outputs.jsonable`)."""
        deg = (lambda x: None if x is None else float(np.degrees(x)))
        return {
            "vehicle": self.vehicle_name, "parameter": self.parameter, "model": self.model,
            "alpha": self.alpha.tolist(), "alpha_deg": np.degrees(self.alpha).tolist(),
            "acai": self.acai.tolist(), "acai_units": "N (force_z) and N m (torques), SI",
            "acai_normalized": self.acai_normalized.tolist(),
            "acai_normalized_units": f"N (torques divided by {self.reference_length:.6g} m)",
            "acai_positive": self.acai_positive.tolist(), "hover_feasible": self.hover_feasible.tolist(),
            "positively_controllable": self.positively_controllable.tolist(),
            "controllability_rank": self.controllability_rank.tolist(),
            "gramian_horizon_s": self.horizon,
            "gramian_min_eigenvalue": self.gramian_min_eigenvalue.tolist(),
            "gramian_trace": self.gramian_trace.tolist(), "gramian_log_det": self.gramian_log_det.tolist(),
            "yaw_torque_min": self.yaw_torque_min.tolist(), "yaw_torque_max": self.yaw_torque_max.tolist(),
            "yaw_torque_authority": self.yaw_torque_authority.tolist(),
            "hover_power_factor": self.hover_power_factor.tolist(),
            "best_alpha": self.best_alpha, "best_alpha_deg": deg(self.best_alpha), "best_acai": self.best_acai,
            "best_alpha_grid": self.best_alpha_grid,
            "best_alpha_normalized": self.best_alpha_normalized,
            "best_alpha_normalized_deg": deg(self.best_alpha_normalized),
            "thrust_to_weight": self.thrust_to_weight, "reference_length_m": self.reference_length,
        }

    def text(self, rows=12):
        """Readable table (about `rows` rows) and the optimum.

        Parameters
        ----------
        rows : int, optional
            Approximate number of table rows.
        """
        n = self.alpha.size
        step = max(1, int(math.ceil(n / max(rows, 1))))
        idx = sorted(set(list(range(0, n, step)) + [n - 1]
                         + ([int(np.argmax(np.where(np.isfinite(self.acai), self.acai, -np.inf)))] if n else [])))
        lines = [f"{self.vehicle_name}: sweep of {self.parameter} ({self.model} model), thrust-to-weight "
                 f"{self.thrust_to_weight:.3g}"]
        head = (f"{'alpha':>8} {'ACAI (SI)':>11} {'ACAI norm':>11} {'yaw auth':>10} {'power':>7} "
                f"{'rank':>4} {'pos.ctrl':>8} {'Gram min eig':>12}")
        lines.append(head)
        lines.append(f"{'deg':>8} {'N, N m':>11} {'N':>11} {'N m':>10} {'x m g':>7}")
        for i in idx:
            fmt = (lambda x, w: f"{x:>{w}.4g}" if np.isfinite(x) else f"{'-':>{w}}")
            lines.append(f"{np.degrees(self.alpha[i]):>8.2f} {fmt(self.acai[i], 11)} {fmt(self.acai_normalized[i], 11)} "
                         f"{fmt(self.yaw_torque_authority[i], 10)} {fmt(self.hover_power_factor[i], 7)} "
                         f"{self.controllability_rank[i]:>4d} {('yes' if self.positively_controllable[i] else 'no'):>8} "
                         f"{fmt(self.gramian_min_eigenvalue[i], 12)}")
        if self.best_alpha is None:
            lines.append("no tilt of the grid gives a positive ACAI")
        else:
            lines.append(f"best {self.parameter} (max ACAI, SI) = {self.best_alpha:.5f} rad = "
                         f"{np.degrees(self.best_alpha):.2f} deg, ACAI {self.best_acai:.4g}")
            if self.best_alpha_normalized is not None:
                lines.append(f"best {self.parameter} (max ACAI, normalized) = {self.best_alpha_normalized:.5f} rad = "
                             f"{np.degrees(self.best_alpha_normalized):.2f} deg")
        infeasible = self.alpha[~self.hover_feasible]
        if infeasible.size:
            lines.append(f"hover infeasible for {self.parameter} >= {np.degrees(infeasible.min()):.2f} deg "
                         f"(in this grid)" if np.all(infeasible >= self.alpha[self.hover_feasible].max(initial=-np.inf))
                         else f"hover infeasible at {infeasible.size} grid points")
        return "\n".join(lines)


#: Units a tilt parameter may carry (an angle in radians; no unit is accepted for hand-written files).
TILT_UNITS = ("rad", "radian", "radians", "")


def check_tilt_parameter(vehicle, parameter):
    """Check that `parameter` is a tilt angle of `vehicle` (a parameter in rad); return it.

    Parameters
    ----------
    vehicle : Vehicle
    parameter : str

    Raises
    ------
    ParameterError
        No such parameter, or one whose unit is not an angle in rad.

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> check_tilt_parameter(load_vehicle("paper-ehdav"), "mass")
    Traceback (most recent call last):
    ...
    ionocraft.errors.ParameterError: parameter 'mass' of paper-ehdav is in kg, not a tilt angle: the tilt parameter must be an angle in rad (this vehicle's angles: alpha)
    """
    params = vehicle.parameters
    angles = [n for n, p in params.items() if p.unit.strip().lower() in TILT_UNITS[:3]]
    shown = ", ".join(angles) or "none"
    if parameter not in params:
        raise ParameterError(f"vehicle {vehicle.name} has no parameter {parameter!r} (its angles in rad: {shown}; "
                             f"all parameters: {', '.join(params) or 'none'}); a tilt sweep needs a tilt "
                             "parameter such as alpha")
    unit = params[parameter].unit.strip()
    if unit.lower() not in TILT_UNITS:
        raise ParameterError(f"parameter {parameter!r} of {vehicle.name} is in {unit}, not a tilt angle: the "
                             f"tilt parameter must be an angle in rad (this vehicle's angles: {shown})")
    return parameter


#: Rough cost of one tilt-grid point (s) on a 2-core machine: LPs, Jacobians, Brammer's test.
_SECONDS_PER_POINT = 6e-3


def _acai_of(vehicle, parameter, value, normalized, length):
    v = vehicle.with_parameters({parameter: float(value)})
    return acai(v, normalized=normalized, reference_length=length).value


def _bounded_max(f, lo, hi, xatol=5e-8):
    """Maximize a unimodal f on [lo, hi] (:func:`scipy.optimize.minimize_scalar`, bounded Brent); (x, f(x))."""
    from scipy.optimize import minimize_scalar

    res = minimize_scalar(lambda t: -f(t), bounds=(lo, hi), method="bounded", options={"xatol": xatol})
    return float(res.x), -float(res.fun)


def _grid_identity(grid):
    """A tilt grid for a provenance record: start, stop and count when evenly spaced, else every value."""
    uniform = grid.size >= 2 and np.allclose(grid, np.linspace(grid[0], grid[-1], grid.size), rtol=0, atol=1e-12)
    if uniform:
        return {"start": float(grid[0]), "stop": float(grid[-1]), "count": int(grid.size)}
    return grid.tolist()


def tilt_sweep(vehicle, alphas=None, parameter="alpha", model="paper", horizon=1.0, reference_length=None,
               refine=True, progress=False, allow_long=False, cache=True):
    """Control authority against the tilt angle; see the module docstring.

    Parameters
    ----------
    vehicle : Vehicle
        A vehicle with a tilt parameter; its other parameters (``--set``)
        stay fixed.
    alphas : array_like, optional
        Tilt grid (rad); default 0 to 80 deg in 1 deg steps.
    parameter : str, optional
        Name of the tilt parameter (default ``'alpha'``).
    model : {'paper', 'rigid_body'}, optional
        Model of the hover linearization.
    horizon : float or None, optional
        Gramian horizon (s), default 1; None skips the Gramian.
    reference_length : float, optional
        L (m) of the normalized ACAI (default: the largest thruster distance).
    refine : bool, optional
        Refine the optimum between grid points (default True).
    progress : bool or None, optional
        Show progress on stderr: True, False (default), or None for grids
        expected to take more than a few seconds.
    allow_long : bool, optional
        Run a grid estimated to take longer than
        :data:`ionocraft.io.progress.LONG_SECONDS` (about 6 ms per point).
    cache : bool, optional
        Keep the numbers in the results cache (:mod:`ionocraft.io.cache`) and
        read them from it when an earlier run computed the same sweep
        (default True): keyed by the vehicle's file and every parameter value,
        the grid and the options, the sources of ``model/`` and ``analysis/``,
        the versions of the libraries (NumPy, SciPy, SymPy, mpmath, Python) and
        the platform, so the numbers are the ones this code computes here.

    Returns
    -------
    TiltSweep

    Raises
    ------
    ParameterError
        No such parameter, a parameter that is not an angle in rad, a grid
        value outside the parameter's range, or a grid too long without
        `allow_long` (:class:`~ionocraft.errors.WorkTooLargeError`).
    """
    check_tilt_parameter(vehicle, parameter)
    grid = np.linspace(*DEFAULT_RANGE) if alphas is None else np.asarray(alphas, dtype=float).reshape(-1)
    if grid.size == 0:
        raise ParameterError("the tilt grid is empty")
    spec = vehicle.parameters[parameter]
    for a in grid:
        try:
            spec.check(float(a))
        except ParameterError as exc:
            raise ParameterError(f"tilt grid value {a:.6g} rad: {exc}") from None
    expected = _SECONDS_PER_POINT * grid.size
    check_work(f"a tilt sweep of {grid.size:,} points", seconds=expected, allow_long=allow_long,
               hint="use a coarser --range")

    def compute():
        return _sweep_numbers(vehicle, grid, parameter, model, horizon, reference_length, refine,
                              progress, expected)

    if cache and grid.size <= _CACHE_MAX_POINTS:
        key = (vehicle_key(vehicle), grid.tolist(), parameter, model, None if horizon is None else float(horizon),
               None if reference_length is None else float(reference_length), bool(refine), sys.platform,
               platform.machine())
        numbers = cached_json("tilt", key, package_sources("model", "analysis"), compute, packages=_PACKAGES,
                              valid=lambda r: _valid_numbers(r, grid.size))
    else:
        numbers = compute()
    arrays = {k: np.array(numbers[k], dtype=dtype) for k, dtype in _ARRAYS.items()}
    return TiltSweep(
        vehicle_name=vehicle.name, parameter=parameter, model=model, alpha=grid, **arrays,
        **{k: numbers[k] for k in _SCALARS}, horizon=horizon,
        provenance=provenance("tilt", vehicle=vehicle, model=model, call="ionocraft.analysis.tilt.tilt_sweep",
                              settings={"parameter": parameter, "grid": _grid_identity(grid), "horizon": horizon,
                                        "reference_length": reference_length, "refine": bool(refine)}),
    )


#: The arrays of a :class:`TiltSweep` that :func:`_sweep_numbers` computes, and their types.
_ARRAYS = {"acai": float, "acai_normalized": float, "acai_positive": bool, "hover_feasible": bool,
           "positively_controllable": bool, "controllability_rank": int, "gramian_min_eigenvalue": float,
           "gramian_trace": float, "gramian_log_det": float, "yaw_torque_min": float, "yaw_torque_max": float,
           "yaw_torque_authority": float, "hover_power_factor": float}
#: Its numbers (float or None).
_SCALARS = ("best_alpha", "best_acai", "best_alpha_grid", "best_alpha_normalized", "reference_length",
            "thrust_to_weight")
#: Libraries whose versions a kept sweep depends on (besides ionocraft's and Python's): SymPy and mpmath
#: generate the code of the Jacobians.
_PACKAGES = ("numpy", "scipy", "sympy", "mpmath")
#: Longest grid whose results are kept in the results cache (about 400 bytes a point).
_CACHE_MAX_POINTS = 5000


def _valid_numbers(record, n):
    """Whether a kept record has every array (n values of its type) and every scalar (a float or None)."""
    return (all(isinstance(record[k], list) and len(record[k]) == n and all(type(x) is dtype for x in record[k])
                for k, dtype in _ARRAYS.items())
            and all(record[k] is None or type(record[k]) is float for k in _SCALARS))


def _build(vehicle, parameter, grid, bar):
    """The vehicle at each tilt of the grid: one batched evaluation of its file (:func:`batch_vehicles`).

    A design that is not valid is built alone, so that it raises the error
    :meth:`~ionocraft.model.vehicle.Vehicle.with_parameters` raises for it.
    """
    designs = batch_vehicles(vehicle, {parameter: grid})
    vehicles = [designs.vehicle(i) if designs.valid[i] else vehicle.with_parameters({parameter: float(a)})
                for i, a in enumerate(grid)]
    bar.update(0.05 * grid.size)
    return vehicles


def _sweep_numbers(vehicle, grid, parameter, model, horizon, reference_length, refine, progress, expected):
    """The numbers of :func:`tilt_sweep`: the arrays of :data:`_ARRAYS` and the scalars of :data:`_SCALARS`.

    Returns
    -------
    dict
        JSON-ready (lists and floats).
    """
    # one unit per grid point: building its vehicle costs about 5 % of analysing it
    bar = progress_bar(round(1.05 * grid.size, 2), f"tilt sweep ({parameter})", unit="point", show=progress,
                       expected_seconds=expected)
    vehicles = _build(vehicle, parameter, grid, bar)
    length = default_length(vehicles[0]) if reference_length is None else float(reference_length)
    if not (np.isfinite(length) and length > 0):
        raise ParameterError(f"reference length must be > 0 m, got {length}")
    alloc = np.stack([cleaned_allocation(v) for v in vehicles])
    limits = np.stack([v.thrust_limits for v in vehicles])
    if not np.all(np.isfinite(limits)):
        raise ParameterError(f"{vehicle.name}: the ACAI needs finite thrust limits on every thruster")
    mg = np.array([v.weight for v in vehicles])
    acai_si, margin = acai_from_allocation(alloc, limits[..., 0], limits[..., 1], mg)
    acai_n, _ = acai_from_allocation(alloc, limits[..., 0], limits[..., 1], mg, normalized=True,
                                     reference_length=np.full(grid.size, length))
    n = grid.size
    feasible = np.zeros(n, dtype=bool)
    pos = np.zeros(n, dtype=bool)
    rank = np.zeros(n, dtype=int)
    power = np.full(n, np.nan)
    yaw_lo = np.full(n, np.nan)
    yaw_hi = np.full(n, np.nan)
    a_stack, b_stack, idx = [], [], []
    for i, v in enumerate(vehicles):
        bar.update(1)
        ok, thrust, _ = _hover_thrust(v)
        a, b = jacobians(v, thrust=thrust, model=model)
        if not ok:
            rank[i] = controllability(a, b, pbh=False).rank
            continue
        feasible[i] = True
        power[i] = float(np.sum(thrust)) / v.weight
        res = positive_controllability(a, b, np.minimum(limits[i, :, 0] - thrust, 0.0),
                                       np.maximum(limits[i, :, 1] - thrust, 0.0))
        pos[i] = res.controllable
        rank[i] = res.rank
        yaw_lo[i], yaw_hi[i] = yaw_torque_authority(v)
        a_stack.append(a)
        b_stack.append(b)
        idx.append(i)
    bar.close()
    g_min = np.full(n, np.nan)
    g_tr = np.full(n, np.nan)
    g_ld = np.full(n, np.nan)
    if horizon is not None and idx:
        g = gramian(np.stack(a_stack), np.stack(b_stack), horizon)
        g_min[idx], g_tr[idx], g_ld[idx] = g.min_eigenvalue, g.trace, g.log_det
    authority_yaw = np.minimum(yaw_hi, -yaw_lo) + 0.0

    def best_of(values, normalized):
        if not np.any(values > 0):
            return None, None, None
        k = int(np.argmax(values))
        x_grid = float(grid[k])
        if not refine or n < 3:
            return x_grid, float(values[k]), x_grid
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, n - 1)])
        x, fx = _bounded_max(lambda t: _acai_of(vehicle, parameter, t, normalized, length), lo, hi)
        if fx < values[k]:
            return x_grid, float(values[k]), x_grid
        return float(x), float(fx), x_grid

    best, best_val, best_grid = best_of(acai_si, False)
    best_n, _, _ = best_of(acai_n, True)
    arrays = {"acai": acai_si, "acai_normalized": acai_n, "acai_positive": np.asarray(margin) > RTOL,
              "hover_feasible": feasible, "positively_controllable": pos, "controllability_rank": rank,
              "gramian_min_eigenvalue": g_min, "gramian_trace": g_tr, "gramian_log_det": g_ld,
              "yaw_torque_min": yaw_lo, "yaw_torque_max": yaw_hi, "yaw_torque_authority": authority_yaw,
              "hover_power_factor": power}
    out = {k: np.asarray(arrays[k], dtype=dtype).tolist() for k, dtype in _ARRAYS.items()}
    out.update(best_alpha=best, best_acai=best_val, best_alpha_grid=best_grid, best_alpha_normalized=best_n,
               reference_length=float(length), thrust_to_weight=float(limits[0, :, 1].sum() / mg[0]))
    return out


def tilt_sweep_figure(sweep):
    """The four-panel figure of a :class:`TiltSweep` (see :func:`plot_tilt_sweep`).

    Parameters
    ----------
    sweep : TiltSweep

    Returns
    -------
    matplotlib.figure.Figure
        Lines hold SI values (N, N m); tick labels are SI-prefixed.
    """
    from matplotlib.figure import Figure


    deg = np.degrees(sweep.alpha)
    fig = Figure(figsize=(11, 7.6), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    bad = ~np.asarray(sweep.hover_feasible, dtype=bool)
    ax = axes[0, 0]
    f_si, u_si = _display_unit("N, N m", sweep.acai[sweep.acai > 0] if np.any(sweep.acai > 0) else sweep.acai)
    f_n, u_n = _display_unit("N", sweep.acai_normalized[sweep.acai_normalized > 0]
                             if np.any(sweep.acai_normalized > 0) else sweep.acai_normalized)
    f_l, u_l = _display_unit("m", [sweep.reference_length])
    ax.plot(deg, sweep.acai, color="C0", label=f"ACAI, SI ({u_si})")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax2 = ax.twinx()
    ax2.plot(deg, sweep.acai_normalized, color="C1", ls="--",
             label=f"ACAI normalized ({u_n}; torques / {sweep.reference_length * f_l:.3g} {u_l})")
    ax.set_ylabel(_label("ACAI, SI", u_si))
    ax2.set_ylabel(_label("ACAI normalized", u_n))
    _scale_axis(ax.yaxis, f_si)
    _scale_axis(ax2.yaxis, f_n)
    for axis, values in ((ax, sweep.acai), (ax2, sweep.acai_normalized)):
        top = float(np.nanmax(values)) if np.any(np.isfinite(values)) else 0.0
        if top > 0:                 # keep the useful (positive) part in view; negatives run off-chart
            axis.set_ylim(-0.12 * top, 1.12 * top)
    if sweep.best_alpha is not None:
        ax.axvline(np.degrees(sweep.best_alpha), color="C3", lw=1.0,
                   label=f"best {np.degrees(sweep.best_alpha):.1f} deg, ACAI {sweep.best_acai * f_si:.3g} {u_si}")
    for a in axes.flat:
        if np.any(bad):
            a.fill_between(deg, 0, 1, where=bad, color="0.85", transform=a.get_xaxis_transform(),
                           label="hover infeasible" if a is ax else None)
        a.grid(True, alpha=0.3)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=9, loc="lower center", framealpha=0.9)
    ax.set_title("available control authority index")
    ax = axes[0, 1]
    f_y, u_y = _display_unit("N m", sweep.yaw_torque_authority)
    ax.plot(deg, sweep.yaw_torque_authority, color="C2")
    ax.set_ylabel(_label("yaw torque authority", u_y))
    _scale_axis(ax.yaxis, f_y)
    ax.set_title("yaw torque attainable both ways at hover")
    ax = axes[1, 0]
    ok = np.isfinite(sweep.gramian_min_eigenvalue) & (sweep.gramian_min_eigenvalue > 0)
    gram_unit = "state² s/N², mixed SI"
    if np.any(ok):
        ax.semilogy(deg[ok], sweep.gramian_min_eigenvalue[ok], color="C4", label="smallest eigenvalue (left)")
        ax3 = ax.twinx()
        fin = np.isfinite(sweep.gramian_log_det)
        ax3.plot(deg[fin], sweep.gramian_log_det[fin], color="C5", ls="--", label="log det W (right)")
        ax3.set_ylabel("log det W (ln of mixed SI)")
        h1, l1 = ax.get_legend_handles_labels()
        h3, l3 = ax3.get_legend_handles_labels()
        ax.legend(h1 + h3, l1 + l3, fontsize=9, loc="lower left", framealpha=0.9)
    ax.set_ylabel(f"lambda_min W(T) ({gram_unit})")
    ax.set_title(f"controllability Gramian, T = {sweep.horizon:g} s" if sweep.horizon else "Gramian (not computed)")
    ax.set_xlabel(f"{sweep.parameter} (deg)")
    ax = axes[1, 1]
    ax.plot(deg, sweep.hover_power_factor, color="C6", label="total hover thrust / m g")
    ax.plot(deg, 1 / np.cos(sweep.alpha), color="0.4", ls=":", label="1 / cos alpha")
    feasible = sweep.hover_power_factor[np.isfinite(sweep.hover_power_factor)]
    if feasible.size:               # the region that can hover, not 1/cos up to 80 deg
        ax.set_ylim(min(0.95, float(feasible.min()) - 0.05), 1.25 * float(feasible.max()))
    ax.set_ylabel("hover power factor (x m g, dimensionless)")
    ax.set_xlabel(f"{sweep.parameter} (deg)")
    ax.legend(fontsize=9, loc="upper left")
    ax.set_title("hover power (ion thrust ~ power)")
    fig.suptitle(f"{sweep.vehicle_name}: tilt sweep of {sweep.parameter} ({sweep.model} model, thrust-to-weight "
                 f"{sweep.thrust_to_weight:.3g}); grey: hover infeasible")
    return fig


def plot_tilt_sweep(sweep, path, provenance=None, dpi=110):
    """Save the four-panel figure of a :class:`TiltSweep`, in the format of the extension.

    Panels: ACAI (SI and normalized) with the optimum and the infeasible
    region; yaw-torque authority; Gramian smallest eigenvalue and
    log-determinant; hover power factor.  Every axis has its unit.

    Parameters
    ----------
    sweep : TiltSweep
    path : str or os.PathLike
        Output file: any extension matplotlib writes (``.png``, ``.pdf``,
        ``.svg``, ...); checked before drawing (an unknown one raises
        :class:`~ionocraft.errors.OutputPathError`), written atomically.
    provenance : dict, optional
        Record embedded in the file; default the sweep's ``provenance`` when
        it has one, else one of kind ``"tilt"`` with the sweep's settings
        (and its vehicle when the sweep carries one).
    dpi : float, optional
        Resolution of raster formats (default 110).

    Returns
    -------
    str
        The path written.
    """
    path = check_output_path(os.fspath(path), "--plot", figure_formats())
    fig = tilt_sweep_figure(sweep)
    record = provenance if provenance is not None else sweep.provenance
    return save_figure(fig, path, record, dpi=dpi)
