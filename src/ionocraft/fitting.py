"""Fit Townsend's corona law (and the thrust loss factor) to measured data.

Model (the physics, not a polynomial), for a thruster at voltage ``V``::

    I(V) = C V max(0, V - V0)                  (A; C in A/V^2, onset V0 in V)
    F    = beta I d / mu                        (N; only when thrust is measured)

:func:`fit_townsend` fits ``C`` and ``V0`` by nonlinear least squares on
*every* point, those below onset included: the ``max(0, .)`` model predicts
zero current there, so they pin the onset from below honestly instead of
being dropped by a threshold.  The start comes from a profile scan (for a
fixed ``V0`` the best ``C`` is linear least squares), then
:func:`scipy.optimize.least_squares` polishes both.  Standard errors are
from the covariance ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (n - 2)``
(independent, equal-variance current errors assumed).  With a thrust
column, ``k = beta d / mu`` is the least-squares slope of thrust on the
measured current through the origin (``k = sum F I / sum I^2``, standard
error ``sqrt(s_F^2 / sum I^2)``), and ``beta = k mu / d`` when the gap is
known.  The current is the regressor, so its noise must be small against its
range (errors-in-variables bias ``~ sigma_I^2 / mean(I^2)``).

:func:`read_iv_csv` reads the data (the :mod:`csv` module): a header naming
``voltage`` (V) and ``current`` (A), optionally ``thrust`` (N), a unit in
parentheses or brackets allowed (``voltage (V)``); other columns are ignored,
lines starting with ``#`` are comments.  A file with a missing column, a
non-numeric or non-finite cell, a negative voltage or fewer than
:data:`MIN_POINTS` rows raises :class:`IVDataError` with one line saying
where and what is allowed.

>>> import numpy as np
>>> v = np.linspace(0.0, 3000.0, 16)
>>> fit = fit_townsend(v, 1e-10 * v * np.maximum(v - 1500.0, 0.0))
>>> round(fit.onset_voltage, 6), round(fit.townsend_C * 1e10, 9)
(1500.0, 1.0)
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from .errors import IonocraftError
from .thruster import DEFAULT_MOBILITY

__all__ = ["IVDataError", "IVData", "TownsendFit", "read_iv_csv", "fit_townsend", "plot_fit",
           "MIN_POINTS", "MIN_ABOVE_ONSET"]

#: Fewest data rows a file must have.
MIN_POINTS = 4
#: Fewest points above the fitted onset (two parameters plus one degree of freedom).
MIN_ABOVE_ONSET = 3

_COLUMNS = {"voltage": "V", "current": "A", "thrust": "N"}
_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z_ ]*?)\s*(?:[\(\[]\s*([^\)\]]*?)\s*[\)\]])?\s*$")


class IVDataError(IonocraftError):
    """A current-voltage data file or array is unusable (columns, cells, values, size)."""


@dataclass(frozen=True, eq=False)
class IVData:
    """Measured points of one thruster.

    Attributes
    ----------
    voltage : numpy.ndarray
        Applied voltage magnitude (V), >= 0.
    current : numpy.ndarray
        Corona current (A).
    thrust : numpy.ndarray or None
        Thrust (N), when the file has a thrust column.
    source : str
        File name, for messages.
    """

    voltage: np.ndarray
    current: np.ndarray
    thrust: np.ndarray | None = None
    source: str = ""


def _parse_header(cells, label, lineno):
    found = {}
    for position, cell in enumerate(cells):
        match = _HEADER.match(cell)
        if not match:
            continue
        name = match.group(1).strip().lower()
        if name not in _COLUMNS:
            continue
        unit = match.group(2)
        if unit is not None and unit.strip() != _COLUMNS[name]:
            raise IVDataError(f"{label} line {lineno}: column {cell.strip()!r} must be in "
                              f"{_COLUMNS[name]} (write '{name}' or '{name} ({_COLUMNS[name]})')")
        if name in found:
            raise IVDataError(f"{label} line {lineno}: column {name!r} appears twice")
        found[name] = position
    missing = [c for c in ("voltage", "current") if c not in found]
    if missing:
        shown = ", ".join(repr(c.strip()) for c in cells) or "(empty)"
        raise IVDataError(
            f"{label} line {lineno}: missing column{'s' if len(missing) > 1 else ''} "
            f"{' and '.join(missing)}; the header must name voltage (V) and current (A), "
            f"optionally thrust (N); found {shown}")
    return found


def _cell_value(cells, position, name, label, lineno, header_length):
    if position >= len(cells):
        raise IVDataError(f"{label} line {lineno}: {len(cells)} cell{'s' if len(cells) != 1 else ''}, "
                          f"but the header has {header_length} columns (no {name} value)")
    text = cells[position].strip()
    if not text:
        raise IVDataError(f"{label} line {lineno}: empty {name} cell; every row needs a number "
                          f"in {_COLUMNS[name]}")
    try:
        value = float(text)
    except ValueError:
        raise IVDataError(f"{label} line {lineno}: {name} {text!r} is not a number "
                          f"(give plain numbers in {_COLUMNS[name]}, for example 1500 or 2.5e-6)") from None
    if not math.isfinite(value):
        raise IVDataError(f"{label} line {lineno}: {name} {text!r} is not a finite number")
    return value


def read_iv_csv(path):
    """Read a current-voltage (and optionally thrust) CSV file.

    Parameters
    ----------
    path : str or os.PathLike
        CSV file with a header row naming ``voltage`` (V) and ``current``
        (A), optionally ``thrust`` (N); comma, semicolon or tab separated.

    Returns
    -------
    IVData

    Raises
    ------
    IVDataError
        Not UTF-8, no header, missing or duplicated columns, a wrong unit in
        the header, a non-numeric or non-finite cell, a negative voltage, or
        fewer than :data:`MIN_POINTS` rows.
    OSError
        The file cannot be opened.
    """
    label = os.fspath(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except UnicodeDecodeError:
        raise IVDataError(f"{label} is not UTF-8 text; expected a CSV file") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise IVDataError(f"{label} is empty; expected a header line naming voltage and current "
                          "(and optionally thrust), then one row per measurement")
    header_line = lines[0][1]
    delimiter = next((d for d in (",", ";", "\t") if d in header_line), ",")
    parsed = list(csv.reader([line for _, line in lines], delimiter=delimiter))
    header_no = lines[0][0]
    columns = _parse_header(parsed[0], label, header_no)
    values = {name: [] for name in columns}
    for (lineno, _), cells in zip(lines[1:], parsed[1:]):
        for name, position in columns.items():
            values[name].append(_cell_value(cells, position, name, label, lineno, len(parsed[0])))
        if values["voltage"][-1] < 0:
            raise IVDataError(f"{label} line {lineno}: voltage {values['voltage'][-1]:g} V is negative; "
                              "give the magnitude of the applied voltage (>= 0 V)")
    n = len(values["voltage"])
    if n < MIN_POINTS:
        raise IVDataError(f"{label}: only {n} data row{'s' if n != 1 else ''}; fitting C and V0 with "
                          f"uncertainties needs at least {MIN_POINTS} (and {MIN_ABOVE_ONSET} above onset)")
    thrust = np.array(values["thrust"]) if "thrust" in values else None
    return IVData(voltage=np.array(values["voltage"]), current=np.array(values["current"]),
                  thrust=thrust, source=label)


@dataclass(frozen=True, eq=False)
class TownsendFit:
    """Result of :func:`fit_townsend`.

    Attributes
    ----------
    townsend_C, townsend_C_std : float
        Townsend coefficient C and its standard error (A/V^2).
    onset_voltage, onset_voltage_std : float
        Onset voltage V0 and its standard error (V).
    correlation : float
        Correlation coefficient of the C and V0 estimates.
    covariance : numpy.ndarray, shape (2, 2)
        Covariance of (C, V0).
    residual_rms : float
        Root mean square of the current residuals (A).
    n_points, n_above_onset : int
        Points fitted, and those above the fitted onset.
    thrust_per_current, thrust_per_current_std : float or None
        ``k = beta d / mu`` (N/A) and its standard error, with thrust data.
    thrust_residual_rms : float or None
        RMS of the thrust residuals (N).
    beta, beta_std : float or None
        Loss factor ``k mu / d`` and its standard error, with thrust data and a gap.
    gap, mobility : float or None
        The gap (m) and mobility (m^2/(V s)) used for beta.
    voltage, current, thrust : numpy.ndarray
        The data (V, A, N or None).
    """

    townsend_C: float
    onset_voltage: float
    townsend_C_std: float
    onset_voltage_std: float
    correlation: float
    covariance: np.ndarray
    residual_rms: float
    n_points: int
    n_above_onset: int
    thrust_per_current: float | None
    thrust_per_current_std: float | None
    thrust_residual_rms: float | None
    beta: float | None
    beta_std: float | None
    gap: float | None
    mobility: float
    voltage: np.ndarray
    current: np.ndarray
    thrust: np.ndarray | None

    def predict_current(self, voltage):
        """Fitted current (A) at `voltage` (V): ``C V max(0, V - V0)``."""
        v = np.asarray(voltage, dtype=float)
        return self.townsend_C * v * np.maximum(v - self.onset_voltage, 0.0)

    def to_dict(self):
        """JSON-ready dictionary (the ``fit-iv --json`` output)."""
        from .analysis import jsonable

        return jsonable({
            "townsend_C": self.townsend_C, "townsend_C_std": self.townsend_C_std,
            "onset_voltage": self.onset_voltage, "onset_voltage_std": self.onset_voltage_std,
            "correlation": self.correlation, "covariance": self.covariance.tolist(),
            "residual_rms": self.residual_rms,
            "n_points": self.n_points, "n_above_onset": self.n_above_onset,
            "thrust_per_current": self.thrust_per_current,
            "thrust_per_current_std": self.thrust_per_current_std,
            "thrust_residual_rms": self.thrust_residual_rms,
            "beta": self.beta, "beta_std": self.beta_std, "gap": self.gap, "mobility": self.mobility,
            "model": "I = C V max(0, V - V0); F = beta I d / mu",
            "units": {"townsend_C": "A/V^2", "onset_voltage": "V", "residual_rms": "A",
                      "thrust_per_current": "N/A", "thrust_residual_rms": "N", "beta": "-", "gap": "m",
                      "mobility": "m^2/(V s)"},
        })

    def text(self):
        """Readable multi-line summary (the ``fit-iv`` output)."""
        lines = [f"Townsend fit I = C V (V - V0) above onset, 0 below ({self.n_points} points, "
                 f"{self.n_above_onset} above onset):",
                 f"  C  = {self.townsend_C:.6g} +- {self.townsend_C_std:.3g} A/V^2",
                 f"  V0 = {self.onset_voltage:.6g} +- {self.onset_voltage_std:.3g} V",
                 f"  correlation(C, V0) = {self.correlation:+.3f}",
                 f"  residual RMS {self.residual_rms:.4g} A"]
        if self.thrust_per_current is not None:
            lines.append(f"thrust F = k I through the origin: k = beta d / mu = "
                         f"{self.thrust_per_current:.6g} +- {self.thrust_per_current_std:.3g} N/A, "
                         f"residual RMS {self.thrust_residual_rms:.4g} N")
            if self.beta is not None:
                lines.append(f"  beta = k mu / d = {self.beta:.5g} +- {self.beta_std:.3g} "
                             f"(gap {self.gap:.6g} m, mobility {self.mobility:.4g} m^2/(V s))")
            else:
                lines.append("  beta needs the electrode gap: give --gap METRES")
        return "\n".join(lines)


def _profile(v0, voltage, current):
    """Best C and RSS for a fixed onset (linear least squares in C)."""
    g = voltage * np.maximum(voltage - v0, 0.0)
    gg = float(g @ g)
    if gg == 0.0:
        return 0.0, float(current @ current)
    c = float(g @ current) / gg
    r = current - c * g
    return c, float(r @ r)


def _check_arrays(voltage, current, thrust):
    v = np.asarray(voltage, dtype=float).ravel()
    i = np.asarray(current, dtype=float).ravel()
    if v.shape != i.shape:
        raise IVDataError(f"voltage and current differ in length ({v.size} and {i.size})")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(i))):
        raise IVDataError("voltage and current must be finite numbers")
    if np.any(v < 0):
        raise IVDataError(f"voltage {v[v < 0][0]:g} V is negative; give magnitudes (>= 0 V)")
    if v.size < MIN_POINTS:
        raise IVDataError(f"only {v.size} points; fitting C and V0 needs at least {MIN_POINTS}")
    f = None
    if thrust is not None:
        f = np.asarray(thrust, dtype=float).ravel()
        if f.shape != v.shape:
            raise IVDataError(f"thrust and voltage differ in length ({f.size} and {v.size})")
        if not np.all(np.isfinite(f)):
            raise IVDataError("thrust must be finite numbers")
    return v, i, f


def fit_townsend(voltage, current, thrust=None, gap=None, mobility=DEFAULT_MOBILITY):
    """Least-squares fit of ``I = C V max(0, V - V0)`` (and of beta with thrust data).

    Parameters
    ----------
    voltage : array_like
        Applied voltage magnitudes (V), >= 0.
    current : array_like
        Measured currents (A), same length.
    thrust : array_like, optional
        Measured thrusts (N), same length; fits ``k = beta d / mu``.
    gap : float, optional
        Electrode gap d (m), > 0; with `thrust`, gives ``beta = k mu / d``.
    mobility : float, optional
        Ion mobility (m^2/(V s)), default 2e-4.

    Returns
    -------
    TownsendFit

    Raises
    ------
    IVDataError
        Too few points, non-finite or negative values, no current rising
        above onset (a fit worse than a constant current), fewer than :data:`MIN_ABOVE_ONSET` distinct voltages
        above the fitted onset, or a non-positive gap.
    """
    from scipy.optimize import least_squares

    v, i, f = _check_arrays(voltage, current, thrust)
    if gap is not None and not gap > 0:
        raise IVDataError(f"gap must be > 0 m, got {gap:g}")
    if not mobility > 0:
        raise IVDataError(f"mobility must be > 0 m^2/(V s), got {mobility:g}")
    n = v.size
    v_scale = float(np.max(v))
    i_scale = float(np.max(np.abs(i)))
    if not v_scale > 0 or not np.max(i) > 0:
        raise IVDataError("no positive current at any voltage: the data show no corona discharge to fit")
    distinct = np.unique(v)
    # Profile scan over onsets that leave at least MIN_ABOVE_ONSET distinct voltages above.
    positive = distinct[distinct > 0]
    if positive.size < MIN_ABOVE_ONSET:
        raise IVDataError(f"only {positive.size} distinct positive voltages; fitting C and V0 needs at "
                          f"least {MIN_ABOVE_ONSET} above onset")
    top = distinct[-MIN_ABOVE_ONSET]
    grid = np.unique(np.concatenate([np.linspace(0.0, top, 400, endpoint=False), distinct[distinct < top]]))
    best = None
    for v0 in grid:
        c, rss = _profile(v0, v, i)
        if c > 0 and (best is None or rss < best[2]):
            best = (c, v0, rss)
    if best is None:
        raise IVDataError("the current does not grow with voltage: no C > 0 fits I = C V (V - V0)")
    c_scale = best[0]

    def residuals(x):
        c, v0 = x[0] * c_scale, x[1] * v_scale
        return (c * v * np.maximum(v - v0, 0.0) - i) / i_scale

    def jacobian(x):
        c, v0 = x[0] * c_scale, x[1] * v_scale
        above = v > v0
        jac = np.empty((n, 2))
        jac[:, 0] = v * np.maximum(v - v0, 0.0) * c_scale / i_scale
        jac[:, 1] = -c * v * above * v_scale / i_scale
        return jac

    start = np.array([1.0, best[1] / v_scale])
    res = least_squares(residuals, start, jac=jacobian, bounds=([0.0, 0.0], [np.inf, np.inf]),
                        method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    x = res.x if res.success and 2 * res.cost <= best[2] / i_scale**2 * (1 + 1e-12) else start
    c_fit, v0_fit = float(x[0] * c_scale), float(x[1] * v_scale)
    resid = c_fit * v * np.maximum(v - v0_fit, 0.0) - i
    rss = float(resid @ resid)
    centred = i - np.mean(i)
    if rss >= float(centred @ centred):
        raise IVDataError("the current does not grow with voltage as I = C V (V - V0): the best fit "
                          "explains the data worse than a constant current")
    above = v > v0_fit
    n_above = int(np.count_nonzero(above))
    if np.unique(v[above]).size < MIN_ABOVE_ONSET:
        raise IVDataError(f"only {np.unique(v[above]).size} distinct voltages above the fitted onset "
                          f"V0 = {v0_fit:.6g} V; fitting C and V0 needs at least {MIN_ABOVE_ONSET}")
    jac_s = jacobian(x)          # d(residual / i_scale) / d(x)
    jtj = jac_s.T @ jac_s
    if np.linalg.cond(jtj) > 1e14:
        raise IVDataError("the data do not determine C and V0 separately (singular fit); "
                          "measure more voltages above onset")
    dof = n - 2
    s2 = rss / dof
    cov_x = np.linalg.inv(jtj) * s2 / i_scale**2
    scale = np.array([c_scale, v_scale])
    cov = cov_x * np.outer(scale, scale)
    c_std, v0_std = (float(math.sqrt(max(d, 0.0))) for d in np.diag(cov))
    corr = float(cov[0, 1] / (c_std * v0_std)) if c_std > 0 and v0_std > 0 else 0.0

    k = k_std = f_rms = beta = beta_std = None
    if f is not None:
        ii = float(i @ i)
        k = float(f @ i) / ii
        f_resid = f - k * i
        k_std = math.sqrt(float(f_resid @ f_resid) / (n - 1) / ii)
        f_rms = math.sqrt(float(f_resid @ f_resid) / n)
        if gap is not None:
            beta, beta_std = k * mobility / gap, k_std * mobility / gap
    return TownsendFit(
        townsend_C=c_fit, onset_voltage=v0_fit, townsend_C_std=c_std, onset_voltage_std=v0_std,
        correlation=corr, covariance=cov, residual_rms=math.sqrt(rss / n), n_points=n,
        n_above_onset=n_above, thrust_per_current=k, thrust_per_current_std=k_std,
        thrust_residual_rms=f_rms, beta=beta, beta_std=beta_std,
        gap=None if gap is None else float(gap), mobility=float(mobility),
        voltage=v, current=i, thrust=f,
    )


def plot_fit(fit, path, title=""):
    """Plot data and fit (current against voltage; thrust against current) to an image file.

    Written atomically (temporary file, then rename) with matplotlib's Agg
    canvas; the format follows the file extension.

    Parameters
    ----------
    fit : TownsendFit
    path : str or os.PathLike
        Output image (``.png``, ``.pdf``, ``.svg``, ...).
    title : str, optional
        Figure title (for example the data file name).

    Raises
    ------
    IonocraftError
        For an extension matplotlib cannot write.
    OSError
        When the folder does not exist or is not writable.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .outputs import atomic_write

    ncols = 2 if fit.thrust is not None else 1
    fig = Figure(figsize=(5.5 * ncols, 4.2))
    canvas = FigureCanvasAgg(fig)
    ext = os.path.splitext(os.fspath(path))[1].lstrip(".").lower()
    supported = canvas.get_supported_filetypes()
    if ext not in supported:
        raise IonocraftError(f"cannot write a plot to {os.fspath(path)!r}: the extension must be one of "
                             + ", ".join(f".{e}" for e in sorted(supported)))
    ax = fig.add_subplot(1, ncols, 1)
    v_line = np.linspace(0.0, float(np.max(fit.voltage)) * 1.02, 400)
    ax.plot(fit.voltage / 1e3, fit.current * 1e6, "o", ms=4, label="data")
    ax.plot(v_line / 1e3, fit.predict_current(v_line) * 1e6, "-",
            label=f"C V (V - V0): C = {fit.townsend_C:.3g} A/V$^2$")
    ax.axvline(fit.onset_voltage / 1e3, ls="--", lw=1, color="gray",
               label=f"V0 = {fit.onset_voltage:.0f} $\\pm$ {fit.onset_voltage_std:.0f} V")
    ax.set_xlabel("voltage (kV)")
    ax.set_ylabel("current (uA)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if fit.thrust is not None:
        ax2 = fig.add_subplot(1, ncols, 2)
        i_line = np.linspace(min(0.0, float(np.min(fit.current))), float(np.max(fit.current)), 50)
        label = f"k I: k = {fit.thrust_per_current:.4g} N/A"
        if fit.beta is not None:
            label += f", beta = {fit.beta:.3g}"
        ax2.plot(fit.current * 1e6, fit.thrust * 1e6, "o", ms=4, label="data")
        ax2.plot(i_line * 1e6, fit.thrust_per_current * i_line * 1e6, "-", label=label)
        ax2.set_xlabel("current (uA)")
        ax2.set_ylabel("thrust (uN)")
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=ext, dpi=120))
