"""Fit Townsend's corona law (and the thrust loss factor) to measured data, and judge the fit.

Model (the physics, not a polynomial), for a thruster at voltage ``V``::

    I(V) = C V max(0, V - V0)                  (A; C in A/V^2, onset V0 in V)
    F    = beta I d / mu                        (N; only when thrust is measured)
    var(I_i) = sigma_abs^2 + (sigma_rel mu_i)^2 (A^2; mu_i = the fitted current at V_i)

:func:`fit_townsend` fits ``C`` and ``V0`` on *every* point, those below
onset included: the ``max(0, .)`` model predicts zero current there, so they
pin the onset from below honestly instead of being dropped by a threshold.
The start comes from a profile scan (for a fixed ``V0`` the best ``C`` is
linear least squares), then :func:`scipy.optimize.least_squares` polishes
both.

Noise model.  Corona-current noise is partly absolute (the ammeter, pickup)
and partly relative (a fluctuating discharge): the points at high current
scatter more.  Equal-variance least squares then gives too much weight to
the noisy top points and standard errors that are too small (a 2-sigma
interval of C covering the truth only about two thirds of the time under 1 %
relative noise).  So the fit is generalized least squares with the variance
model above, whose two parameters are estimated from the data, by
iteratively reweighted least squares (Carroll & Ruppert, *Transformation and
Weighting in Regression*, 1988, ch. 2-3): weights ``1 / var(I_i)`` from the
current fit, the variance parameters by restricted (leverage-corrected)
pseudo-likelihood of the residuals, refit (a new profile scan and a full
polish with the first weights, then one Gauss-Newton step per
reweighting), repeat to convergence.  The
variance follows the *fitted* current (not the measured one, which would
bias the weights), and the leverage correction ``E[r_i^2] = (1 - h_i)
var(I_i)`` removes the downward bias of the estimated noise that
plain maximum likelihood has with two parameters and ~20 points.  The
covariance of (C, V0) is the inverse weighted Fisher information
``(J^T W J)^-1``.  This was chosen over a heteroscedasticity-consistent
(sandwich) covariance because the sandwich keeps the unweighted estimate,
which is inefficient when the noise grows with the current, and its
standard errors are themselves noisy and too small with ~20 points; the
variance model is what the physics suggests and its two numbers are worth
reporting.  ``noise="absolute"`` fixes ``sigma_rel = 0`` (ordinary least
squares with ``s^2 = RSS / (n - 2)``, the fit before the noise model);
``noise="relative"`` fixes ``sigma_abs`` at a rounding floor
(:data:`NOISE_FLOOR` of the largest current), which asserts that the points
below onset read zero.

Goodness of fit (:attr:`TownsendFit.fit_quality`): ``"good"``, or
``"poor: <reasons>"`` when one of four checks has a p-value below
:data:`POOR_FIT_P` (about 2-3 % of data sets that do follow the law are
called poor by chance):

* lack of fit: a weighted F-test of Townsend's law (on the points above the
  fitted onset it is ``a V^2 + b V``) against a cubic ``1, V, V^2, V^3``,
  which contains it (needs 5 points at 4 distinct voltages above onset);
* offset: the weighted mean current below the fitted onset, where the law
  predicts zero, against zero (Student t): an ammeter offset or a leakage
  current;
* residual runs: a one-sided Wald-Wolfowitz runs test on the signs of the
  residuals in voltage order (too few runs = a systematic misfit);
* an outlier: the largest externally studentized residual ``r_i / sqrt((1
  - h_i) var_(i)(I_i))``, the noise model estimated without the point (so
  that relative noise cannot swallow an outlier at high current), with a
  Bonferroni p-value (Student t).

A reduced chi-square under the estimated noise model is 1 by construction
(the estimating equations of the two variance parameters force
``sum (r_i^2 / var_i) = sum (1 - h_i)``), so it cannot judge the fit; the
checks above use the noise model for weights and scales instead.

Standard errors estimated from few residuals are themselves uncertain: each
is multiplied by ``sqrt(nu / (nu - 2))``, the standard deviation of
Student's t with the effective degrees of freedom ``nu`` of the noise
estimate (Satterthwaite; JCGM 101:2008, 6.4.9), so that +- 2 standard
errors cover about 95 % (without it, 92 % with the 8 degrees of freedom of
pure relative noise on 10 points above onset).

With a thrust column, ``k = beta d / mu`` is the least-squares slope of
thrust on the measured current through the origin (``k = sum F I / sum
I^2``, standard error ``sqrt(s_F^2 / sum I^2)`` times the t factor of
``n - 1`` degrees of freedom, equal-variance thrust noise assumed), and
``beta = k mu / d`` when the gap is known.  The current is the
regressor, so its noise must be small against its range (errors-in-variables
bias ``~ sigma_I^2 / mean(I^2)``).

:func:`read_iv_csv` reads the data (the :mod:`csv` module): a header naming
``voltage`` (V) and ``current`` (A), optionally ``thrust`` (N), a unit in
parentheses or brackets allowed (``voltage (V)``); other columns are ignored,
lines starting with ``#`` are comments.  A file with a missing column, a row
with more or fewer cells than the header, a non-numeric or non-finite cell,
a negative voltage, a current or thrust more negative than the noise allows
(see :func:`negative_tolerance`) or fewer than :data:`MIN_POINTS` rows
raises :class:`IVDataError` with one line saying where and what is allowed.

>>> import numpy as np
>>> v = np.linspace(0.0, 3000.0, 16)
>>> fit = fit_townsend(v, 1e-10 * v * np.maximum(v - 1500.0, 0.0))
>>> round(fit.onset_voltage, 6), round(fit.townsend_C * 1e10, 9), fit.fit_quality
(1500.0, 1.0, 'good')
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from ..errors import IonocraftError, ParameterError
from ..io.outputs import jsonable, save_figure
from ..io.outputs import provenance as provenance_record
from ..io.reprs import compact_repr
from ..model.thruster import DEFAULT_MOBILITY

__all__ = ["IVDataError", "IVData", "TownsendFit", "read_iv_csv", "fit_townsend", "plot_fit",
           "negative_tolerance", "MIN_POINTS", "MIN_ABOVE_ONSET", "NOISE_MODELS", "POOR_FIT_P",
           "NEGATIVE_NOISE_SIGMAS", "NOISE_FLOOR"]

#: Fewest data rows a file must have.
MIN_POINTS = 4
#: Fewest points above the fitted onset (two parameters plus one degree of freedom).
MIN_ABOVE_ONSET = 3
#: Noise models of :func:`fit_townsend`: both variance parameters estimated, or one of them fixed at zero.
NOISE_MODELS = ("auto", "absolute", "relative")
#: A goodness-of-fit check with a p-value below this calls the fit poor (three checks: at most ~3 %
#: of good data sets are called poor by chance).
POOR_FIT_P = 0.01
#: A negative current or thrust is accepted as noise around zero down to this many noise levels.
NEGATIVE_NOISE_SIGMAS = 8.0
#: Smallest absolute current noise, as a fraction of the largest ``|current|`` (a rounding floor that
#: keeps the weights finite when the points below onset read exactly zero).
NOISE_FLOOR = 1e-9

_COLUMNS = {"voltage": "V", "current": "A", "thrust": "N"}
_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z_ ]*?)\s*(?:[\(\[]\s*([^\)\]]*?)\s*[\)\]])?\s*$")
_CUBIC_PARAMETERS = 4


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

    __repr__ = compact_repr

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


def _cell_value(cells, position, name, label, lineno):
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


def _scatter(voltage, values):
    """Robust noise level of `values` (same unit) from the scatter between neighbouring voltages.

    Pseudo-residuals of Gasser, Sroka & Jennen-Steinmetz (Biometrika 73, 625,
    1986): each point (in voltage order) minus the straight line through its
    two neighbours, normalized to unit variance for independent noise; the
    level is 1.4826 times their median absolute value, so one wild point does
    not move it.  A smooth curve contributes only its (small) curvature.
    """
    order = np.argsort(voltage, kind="stable")
    x, y = voltage[order], values[order]
    if x.size < 3:
        return 0.0
    span = x[2:] - x[:-2]
    a = np.where(span > 0, (x[2:] - x[1:-1]) / np.where(span > 0, span, 1.0), 0.5)
    b = 1.0 - a
    pseudo = (a * y[:-2] + b * y[2:] - y[1:-1]) / np.sqrt(a * a + b * b + 1.0)
    return float(1.4826 * np.median(np.abs(pseudo)))


def negative_tolerance(voltage, values):
    """How far below zero a current or thrust reading may go and still count as noise.

    The true corona current and thrust are >= 0; a measured value scatters
    around its true value, so near and below onset it may read slightly
    negative.  Allowed down to ``-NEGATIVE_NOISE_SIGMAS`` times the noise
    level estimated from the scatter between neighbouring voltages (see
    :data:`NEGATIVE_NOISE_SIGMAS`), at least ``NOISE_FLOOR`` of the largest
    magnitude (rounding).

    Parameters
    ----------
    voltage : array_like
        Voltages (V) of the readings.
    values : array_like
        The readings (A or N), same length.

    Returns
    -------
    tolerance : float
        Readings below ``-tolerance`` (same unit as `values`) are refused.
    noise : float
        The estimated noise level (same unit).

    >>> tolerance, noise = negative_tolerance([1000, 1100, 1200, 1300, 1400, 1500, 1600],
    ...                                       [0.0, 2e-6, -1e-6, 1e-6, 0.0, -2e-6, 1e-6])
    >>> f"noise {noise:.2g} A: readings below {-tolerance:.2g} A are refused"
    'noise 3e-06 A: readings below -2.4e-05 A are refused'
    """
    v = np.asarray(voltage, dtype=float).ravel()
    y = np.asarray(values, dtype=float).ravel()
    noise = _scatter(v, y)
    largest = float(np.max(np.abs(y))) if y.size else 0.0
    return max(NEGATIVE_NOISE_SIGMAS * noise, NOISE_FLOOR * largest), noise


def _first_too_negative(voltage, values):
    """Index of the first reading below the negative tolerance (or None), the tolerance, the noise."""
    tolerance, noise = negative_tolerance(voltage, values)
    bad = np.flatnonzero(values < -tolerance)
    return (int(bad[0]) if bad.size else None), tolerance, noise


def _negative_message(name, value, tolerance, noise):
    unit = _COLUMNS[name]
    what = "current" if name == "current" else "thrust"
    return (f"{name} {value:g} {unit} is negative; an ion thruster's {what} is >= 0 {unit}, and a negative "
            f"reading is accepted only as noise around zero, down to {-tolerance:.2g} {unit} "
            f"({NEGATIVE_NOISE_SIGMAS:g} times the scatter {noise:.2g} {unit} between neighbouring rows)")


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
        the header, a row with more or fewer cells than the header, a
        non-numeric or non-finite cell, a negative voltage, a current or
        thrust below ``-negative_tolerance`` (more negative than noise
        explains), or fewer than :data:`MIN_POINTS` rows.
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
    width = len(parsed[0])
    values = {name: [] for name in columns}
    row_lines = []
    for (lineno, _), cells in zip(lines[1:], parsed[1:]):
        if len(cells) != width:
            raise IVDataError(f"{label} line {lineno}: {len(cells)} cell{'s' if len(cells) != 1 else ''}, "
                              f"but the header (line {header_no}) has {width} columns; every row needs "
                              f"exactly {width} cells, one per header column")
        for name, position in columns.items():
            values[name].append(_cell_value(cells, position, name, label, lineno))
        if values["voltage"][-1] < 0:
            raise IVDataError(f"{label} line {lineno}: voltage {values['voltage'][-1]:g} V is negative; "
                              "give the magnitude of the applied voltage (>= 0 V)")
        row_lines.append(lineno)
    n = len(values["voltage"])
    if n < MIN_POINTS:
        raise IVDataError(f"{label}: only {n} data row{'s' if n != 1 else ''}; fitting C and V0 with "
                          f"uncertainties needs at least {MIN_POINTS} (and {MIN_ABOVE_ONSET} above onset)")
    arrays = {name: np.array(column) for name, column in values.items()}
    for name in ("current", "thrust"):
        if name not in arrays:
            continue
        index, tolerance, noise = _first_too_negative(arrays["voltage"], arrays[name])
        if index is not None:
            raise IVDataError(f"{label} line {row_lines[index]}: "
                              + _negative_message(name, arrays[name][index], tolerance, noise))
    return IVData(voltage=arrays["voltage"], current=arrays["current"], thrust=arrays.get("thrust"),
                  source=label)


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
        Covariance of (C, V0) (A^2/V^4, A/V, V^2): the inverse weighted Fisher information,
        each standard error multiplied by the t factor of `uncertainty_dof`.
    uncertainty_dof : tuple of float
        Effective degrees of freedom of the standard errors of C and V0 (Satterthwaite,
        from the estimated noise: ``n - 2`` for equal-variance noise); the standard errors
        include the factor ``sqrt(nu / (nu - 2))`` (JCGM 101) so that +- 2 of them cover
        about 95 %.  ``inf`` when no noise parameter is free.
    residual_rms : float
        Root mean square of the current residuals (A), unweighted.
    n_points, n_above_onset : int
        Points fitted, and those above the fitted onset.
    noise_model : str
        ``"auto"``, ``"absolute"`` or ``"relative"`` (see :data:`NOISE_MODELS`).
    noise_absolute : float
        Estimated absolute current noise sigma_abs (A); the rounding floor
        (``NOISE_FLOOR`` times the largest current) when fixed or negligible.
    noise_relative : float
        Estimated relative current noise sigma_rel (dimensionless, 0.01 = 1 %).
    current_std : numpy.ndarray
        Noise standard deviation of each current under the noise model (A).
    fit_quality : str
        ``"good"``, or ``"poor: "`` followed by the reasons in words.
    lack_of_fit_F, lack_of_fit_p : float or None
        F statistic and p-value of the lack-of-fit test against a cubic
        (None with fewer than 5 points at 4 distinct voltages above onset).
    lack_of_fit_dof : tuple of int or None
        Its degrees of freedom (2, points above onset - 4).
    runs, runs_expected : int or None, float or None
        Runs of one residual sign in voltage order, and the number expected
        for random signs (None when the residuals do not have both signs).
    runs_p : float or None
        One-sided p-value of that many runs or fewer (exact runs distribution).
    offset, offset_std : float or None
        Weighted mean of the currents below the fitted onset, where the law
        predicts zero, and its standard error (A); None with fewer than 2
        points below onset that do not read exactly zero.
    offset_p : float or None
        Two-sided p-value of that mean against zero (Student t).
    max_standardized_residual : float
        Largest externally studentized residual (in noise standard
        deviations; the noise estimated without the point).
    max_residual_voltage : float
        Voltage of that point (V).
    outlier_p : float
        Bonferroni p-value of the largest studentized residual (Student t).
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
    provenance : dict
        What produced the fit (:func:`ionocraft.io.outputs.provenance`, kind
        ``"fit-iv"``): settings gap, mobility and noise, the data file and
        its SHA-256 when known.
    """

    __repr__ = compact_repr

    townsend_C: float
    onset_voltage: float
    townsend_C_std: float
    onset_voltage_std: float
    correlation: float
    covariance: np.ndarray
    uncertainty_dof: tuple
    residual_rms: float
    n_points: int
    n_above_onset: int
    noise_model: str
    noise_absolute: float
    noise_relative: float
    current_std: np.ndarray
    fit_quality: str
    lack_of_fit_F: float | None
    lack_of_fit_p: float | None
    lack_of_fit_dof: tuple | None
    runs: int | None
    runs_expected: float | None
    runs_p: float | None
    offset: float | None
    offset_std: float | None
    offset_p: float | None
    max_standardized_residual: float
    max_residual_voltage: float
    outlier_p: float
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
    provenance: dict | None = None

    @property
    def good(self):
        """True when :attr:`fit_quality` is ``"good"``."""
        return self.fit_quality == "good"

    def predict_current(self, voltage):
        """Fitted current (A) at `voltage` (V): ``C V max(0, V - V0)``."""
        v = np.asarray(voltage, dtype=float)
        return self.townsend_C * v * np.maximum(v - self.onset_voltage, 0.0)

    def to_dict(self):
        """JSON-ready dictionary (the ``fit-iv --json`` output)."""
        return jsonable({
            "townsend_C": self.townsend_C, "townsend_C_std": self.townsend_C_std,
            "onset_voltage": self.onset_voltage, "onset_voltage_std": self.onset_voltage_std,
            "correlation": self.correlation, "covariance": self.covariance.tolist(),
            "uncertainty_dof": list(self.uncertainty_dof),
            "residual_rms": self.residual_rms,
            "n_points": self.n_points, "n_above_onset": self.n_above_onset,
            "noise_model": self.noise_model, "noise_absolute": self.noise_absolute,
            "noise_relative": self.noise_relative,
            "fit_quality": self.fit_quality,
            "lack_of_fit_F": self.lack_of_fit_F, "lack_of_fit_p": self.lack_of_fit_p,
            "lack_of_fit_dof": None if self.lack_of_fit_dof is None else list(self.lack_of_fit_dof),
            "offset": self.offset, "offset_std": self.offset_std, "offset_p": self.offset_p,
            "runs": self.runs, "runs_expected": self.runs_expected, "runs_p": self.runs_p,
            "max_standardized_residual": self.max_standardized_residual,
            "max_residual_voltage": self.max_residual_voltage, "outlier_p": self.outlier_p,
            "thrust_per_current": self.thrust_per_current,
            "thrust_per_current_std": self.thrust_per_current_std,
            "thrust_residual_rms": self.thrust_residual_rms,
            "beta": self.beta, "beta_std": self.beta_std, "gap": self.gap, "mobility": self.mobility,
            "model": "I = C V max(0, V - V0); var(I) = noise_absolute^2 + (noise_relative I)^2; "
                     "F = beta I d / mu",
            "units": {"townsend_C": "A/V^2", "onset_voltage": "V", "residual_rms": "A",
                      "noise_absolute": "A", "noise_relative": "-", "offset": "A", "offset_std": "A", "max_standardized_residual": "-",
                      "max_residual_voltage": "V",
                      "thrust_per_current": "N/A", "thrust_residual_rms": "N", "beta": "-", "gap": "m",
                      "mobility": "m^2/(V s)"},
            "provenance": self.provenance,
        })

    def _checks_text(self):
        if self.lack_of_fit_p is None:
            lof = "lack of fit not tested (needs 5 points at 4 distinct voltages above onset)"
        else:
            lof = (f"lack of fit against a cubic F = {self.lack_of_fit_F:.3g} "
                   f"(dof {self.lack_of_fit_dof[0]}, {self.lack_of_fit_dof[1]}), p = {self.lack_of_fit_p:.2g}")
        runs = ("runs test not possible (residuals of one sign)" if self.runs_p is None else
                f"{self.runs} residual sign runs ({self.runs_expected:.1f} expected), p = {self.runs_p:.2g}")
        offset = ("offset below onset not tested (fewer than 2 points)" if self.offset_p is None else
                  f"current below onset {self.offset:.3g} +- {self.offset_std:.2g} A, p = {self.offset_p:.2g}")
        outlier = (f"largest residual {self.max_standardized_residual:.2f} sigma at "
                   f"{self.max_residual_voltage:g} V, p = {self.outlier_p:.2g}")
        return lof, offset, runs, outlier

    def text(self):
        """Readable multi-line summary (the ``fit-iv`` output)."""
        if self.noise_model == "absolute":
            noise = f"sigma_abs = {self.noise_absolute:.3g} A (sigma_rel fixed at 0)"
        elif self.noise_model == "relative":
            noise = f"sigma_rel = {self.noise_relative:.3g} (sigma_abs fixed at ~0, {self.noise_absolute:.2g} A)"
        else:
            noise = f"sigma_abs = {self.noise_absolute:.3g} A, sigma_rel = {self.noise_relative:.3g}"
        lof, offset, runs, outlier = self._checks_text()
        lines = [f"Townsend fit I = C V (V - V0) above onset, 0 below ({self.n_points} points, "
                 f"{self.n_above_onset} above onset):",
                 f"  C  = {self.townsend_C:.6g} +- {self.townsend_C_std:.3g} A/V^2",
                 f"  V0 = {self.onset_voltage:.6g} +- {self.onset_voltage_std:.3g} V",
                 f"  correlation(C, V0) = {self.correlation:+.3f}; standard errors with "
                 f"{self.uncertainty_dof[0]:.3g} and {self.uncertainty_dof[1]:.3g} degrees of freedom "
                 "(t-corrected: +- 2 covers ~95 %)",
                 f"  residual RMS {self.residual_rms:.4g} A",
                 f"  noise model ({self.noise_model}): var(I) = sigma_abs^2 + (sigma_rel I)^2, {noise}",
                 f"fit quality: {self.fit_quality}",
                 f"  {lof}",
                 f"  {offset}; {runs}; {outlier}"]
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
    for name, values in (("current", i), ("thrust", f)):
        if values is None:
            continue
        index, tolerance, noise = _first_too_negative(v, values)
        if index is not None:
            raise IVDataError(f"point {index + 1} (voltage {v[index]:g} V): "
                              + _negative_message(name, values[index], tolerance, noise))
    return v, i, f


def _scan(v, y, w, g_scale, top, distinct):
    """Weighted profile scan over onsets: for each V0 the best C is linear least squares.

    Returns (c, v0) in units of ``g_scale`` (currents scaled), or None when no C > 0 fits.
    """
    grid = np.unique(np.concatenate([np.linspace(0.0, top, 400, endpoint=False), distinct[distinct < top]]))
    g = g_scale * v[None, :] * np.maximum(v[None, :] - grid[:, None], 0.0)      # (grid, points)
    gw = g * w
    gg = np.sum(gw * g, axis=1)
    gy = gw @ y
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(gg > 0, gy / np.where(gg > 0, gg, 1.0), 0.0)
    rss = float(np.sum(w * y * y)) - c * gy
    rss = np.where(c > 0, rss, np.inf)
    if not np.any(np.isfinite(rss)):
        return None
    best = int(np.argmin(rss))
    return float(c[best]), float(grid[best])


def _leverage(jac, w):
    """Diagonal of the weighted hat matrix ``W^1/2 J (J^T W J)^-1 J^T W^1/2``."""
    j0, j1 = jac[:, 0], jac[:, 1]
    s00, s01, s11 = float(np.sum(w * j0 * j0)), float(np.sum(w * j0 * j1)), float(np.sum(w * j1 * j1))
    det = s00 * s11 - s01 * s01
    if not det > 1e-300 * max(s00 * s11, 1e-300):
        return np.zeros(len(w))
    h = w * (s11 * j0 * j0 - 2.0 * s01 * j0 * j1 + s00 * j1 * j1) / det
    return np.clip(h, 0.0, 1.0 - 1e-12)


def _estimate_noise(r, mu, jac, a, b, mode, floor2):
    """Variance parameters (a, b) of ``var = a + b mu^2`` (scaled currents) from the residuals `r`.

    Restricted pseudo-likelihood: minimizes ``Q = sum (1 - h_i) log v_i + r_i^2 / v_i``
    (Gaussian likelihood with the leverage correction ``E[r_i^2] = (1 - h_i) v_i``) by a
    projected Newton method on the box ``a >= floor2``, ``b >= 0`` (Fisher scoring where the
    Hessian is not positive definite, step halving to keep ``Q`` decreasing); `mode` fixes
    ``b = 0`` (absolute) or ``a = floor2`` (relative).
    """
    x = np.stack([np.ones_like(mu), mu * mu], axis=1)
    r2 = r * r
    lower = np.array([floor2, 0.0])
    theta = np.maximum(np.array([a, b], dtype=float), lower)
    fixed = np.array([mode == "relative", mode == "absolute"])
    theta[fixed] = lower[fixed]

    def objective(t, keep):
        var = x @ t
        return float(np.sum(keep * np.log(var) + r2 / var))

    for _ in range(100):
        var = x @ theta
        w = 1.0 / var
        keep = 1.0 - _leverage(jac, w)
        grad = x.T @ (keep * w - r2 * w * w)
        hess = (x * (2.0 * r2 * w ** 3 - keep * w * w)[:, None]).T @ x
        fisher = (x * (keep * w * w)[:, None]).T @ x
        # active set: fixed by the mode, or at the lower bound with the gradient pushing outwards
        free = ~fixed & ~((theta <= lower) & (grad > 0))
        if not np.any(free):
            break
        step_dir = np.zeros(2)
        sub = np.ix_(free, free)
        for matrix in (hess, fisher):
            block = matrix[sub]
            if block[0, 0] > 0 and np.linalg.det(block) > 0:         # positive definite (1x1 or 2x2)
                step_dir[free] = -np.linalg.solve(block, grad[free])
                break
        q_old = objective(theta, keep)
        step = 1.0
        while True:
            new = np.maximum(theta + step * step_dir, lower)
            if objective(new, keep) <= q_old or step < 1e-8:
                break
            step *= 0.5
        done = np.all(np.abs(new - theta) <= 1e-10 * np.abs(theta) + 1e-14 * lower + 1e-300)
        theta = new
        if done:
            break
    return float(theta[0]), float(theta[1])


def _noise_dof(jac, w, h, mu, cov_x, free):
    """Effective degrees of freedom of the variances of (C, V0), from those of the noise estimate.

    Satterthwaite: ``nu_j = 2 s_j^4 / var(s_j^2)``, with ``s_j^2`` the diagonal of
    ``(J^T W J)^-1``, its variance from the delta method over the free noise parameters and
    their restricted Fisher information ``1/2 sum (1 - h_i) x_ik x_il / v_i^2``
    (``x_i = (1, mu_i^2)``).  Equal-variance noise gives ``n - 2``; pure relative noise
    ``(points above onset) - 2``.
    """
    x = np.stack([np.ones_like(mu), mu * mu], axis=1)[:, free]
    if x.shape[1] == 0:
        return np.full(2, np.inf)
    grads = []
    for k in range(x.shape[1]):
        d_info = (jac * (w * w * x[:, k])[:, None]).T @ jac         # -d(J^T W J)/d(theta_k)
        grads.append(np.diag(cov_x @ d_info @ cov_x))             # d(s_j^2)/d(theta_k)
    grads = np.array(grads)                                        # (free parameters, 2)
    info = 0.5 * (x * ((1.0 - h) * w * w)[:, None]).T @ x
    try:
        var_s2 = np.einsum("kj,kl,lj->j", grads, np.linalg.inv(info), grads)
    except np.linalg.LinAlgError:
        return np.full(2, np.inf)
    s2 = np.diag(cov_x)
    with np.errstate(divide="ignore"):
        return np.where(var_s2 > 0, 2.0 * s2 * s2 / np.where(var_s2 > 0, var_s2, 1.0), np.inf)


def _t_inflation(dof):
    """``sqrt(nu / (nu - 2))``: the standard deviation of Student's t with `dof` degrees of freedom.

    A standard error estimated with few degrees of freedom is itself uncertain; the
    standard uncertainty is then that of the t distribution (JCGM 101:2008, 6.4.9), so that
    +- 2 of it covers about 95 % (nu = 8: 0.950; nu = 20: 0.952; nu -> inf: 0.954).  Below
    3 degrees of freedom (t has no finite variance at 2) the factor of nu = 3 is used.
    """
    nu = np.maximum(np.asarray(dof, dtype=float), 3.0)
    finite = np.isfinite(nu)
    return np.where(finite, np.sqrt(np.where(finite, nu, 3.0) / (np.where(finite, nu, 3.0) - 2.0)), 1.0)


def _offset_test(r, w, below, dof):
    """Weighted mean of the residuals below onset (where the law predicts zero), its error, p-value."""
    from scipy.stats import t as t_dist

    if np.count_nonzero(below) < 2:
        return None, None, None
    total = float(np.sum(w[below]))
    mean = float(np.sum(w[below] * r[below])) / total
    std = 1.0 / math.sqrt(total)
    return mean, std, float(2.0 * t_dist.sf(abs(mean) / std, dof))


def _outlier_test(r, mu, jac, h, a, b, mode, floor2, exact, dof):
    """Largest externally studentized residual and its Bonferroni p-value (Student t).

    Internally studentized residuals hide an outlier at high current: the relative noise
    parameter grows to explain it.  So for the three largest candidates the noise model is
    estimated again without the point (the fit itself is kept), and the residual is scaled
    by that noise.  Returns (index, |z|, p).
    """
    from scipy.stats import t as t_dist

    var = a + b * mu * mu
    z = np.where(exact, 0.0, np.abs(r) / np.sqrt(var * (1.0 - h)))
    best = (int(np.argmax(z)), 0.0)
    for index in np.argsort(-z)[:3]:
        if z[index] == 0.0:
            break
        keep = np.ones(r.size, dtype=bool)
        keep[index] = False
        a_i, b_i = _estimate_noise(r[keep], mu[keep], jac[keep], a, b, mode, floor2)
        z_out = float(abs(r[index]) / math.sqrt((a_i + b_i * mu[index] ** 2) * (1.0 - h[index])))
        if z_out > best[1]:
            best = (int(index), z_out)
    p = float(min(1.0, r.size * 2.0 * t_dist.sf(best[1], dof)))
    return best[0], best[1], p


def _runs_test(signs):
    """Runs of equal sign, the expected number, and P(runs <= observed) for random order (exact)."""
    n1 = int(np.count_nonzero(signs > 0))
    n2 = int(np.count_nonzero(signs < 0))
    if n1 == 0 or n2 == 0:
        return None, None, None
    runs = 1 + int(np.count_nonzero(signs[1:] != signs[:-1]))
    total = math.comb(n1 + n2, n1)

    def count(r):
        k = r // 2
        if r % 2 == 0:
            return 2 * math.comb(n1 - 1, k - 1) * math.comb(n2 - 1, k - 1)
        return math.comb(n1 - 1, k) * math.comb(n2 - 1, k - 1) + math.comb(n1 - 1, k - 1) * math.comb(n2 - 1, k)

    p = sum(count(r) for r in range(2, runs + 1)) / total
    return runs, 1.0 + 2.0 * n1 * n2 / (n1 + n2), float(min(p, 1.0))


def _lack_of_fit(v, y, mu, w, above):
    """Weighted F-test of the Townsend fit against a cubic in V on the points above onset."""
    from scipy.stats import f as f_dist

    n_above = int(np.count_nonzero(above))
    if n_above <= _CUBIC_PARAMETERS or np.unique(v[above]).size < _CUBIC_PARAMETERS:
        return None, None, None
    va, ya, wa = v[above], y[above], w[above]
    centre, half = 0.5 * (va.max() + va.min()), 0.5 * (va.max() - va.min())
    t = (va - centre) / half
    sw = np.sqrt(wa)
    design = np.stack([t ** k for k in range(_CUBIC_PARAMETERS)], axis=1) * sw[:, None]
    coef, *_ = np.linalg.lstsq(design, ya * sw, rcond=None)
    rss_cubic = float(np.sum((design @ coef - ya * sw) ** 2))
    rss_townsend = float(np.sum(wa * (ya - mu[above]) ** 2))
    dof = (2, n_above - _CUBIC_PARAMETERS)
    signal = float(np.sum(wa * ya * ya))
    if rss_townsend <= 1e-20 * signal:           # exact to rounding: nothing to test
        return 0.0, 1.0, dof
    f_stat = max(rss_townsend - rss_cubic, 0.0) / dof[0] / (max(rss_cubic, 1e-300 * signal) / dof[1])
    return float(f_stat), float(f_dist.sf(f_stat, *dof)), dof


def fit_townsend(voltage, current, thrust=None, gap=None, mobility=DEFAULT_MOBILITY, noise="auto",
                 source=None):
    """Weighted least-squares fit of ``I = C V max(0, V - V0)`` (and of beta with thrust data).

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
    noise : {"auto", "absolute", "relative"}, optional
        Current noise model ``var(I) = sigma_abs^2 + (sigma_rel I)^2``:
        both estimated (``"auto"``, default), ``sigma_rel = 0``
        (``"absolute"``: ordinary least squares) or ``sigma_abs`` ~ 0
        (``"relative"``: the points below onset must read zero).
    source : str or os.PathLike, optional
        The data file, recorded with its SHA-256 in :attr:`TownsendFit.provenance`.

    Returns
    -------
    TownsendFit
        Its :attr:`~TownsendFit.fit_quality` says whether Townsend's law
        describes the data (see the module documentation).

    Raises
    ------
    IVDataError
        Too few points, non-finite or negative values (a current or thrust
        below ``-negative_tolerance``), no current rising above onset (a fit
        worse than a constant current), fewer than :data:`MIN_ABOVE_ONSET`
        distinct voltages above the fitted onset, a singular fit, or a
        non-positive gap or mobility.
    ParameterError
        An unknown `noise` model.
    """
    from scipy.optimize import least_squares

    if noise not in NOISE_MODELS:
        raise ParameterError(f"noise model {noise!r} is not one of {', '.join(NOISE_MODELS)}")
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
    y = i / i_scale                              # currents in units of the largest one
    unit_weights = np.ones(n)
    found = _scan(v, y, unit_weights, 1.0, top, distinct)
    if found is None:
        raise IVDataError("the current does not grow with voltage: no C > 0 fits I = C V (V - V0)")
    c_scale = found[0]                           # C in units of A/V^2 per i_scale

    def model(x):
        return x[0] * c_scale * v * np.maximum(v - x[1] * v_scale, 0.0)

    def model_jacobian(x):
        jac = np.empty((n, 2))
        jac[:, 0] = c_scale * v * np.maximum(v - x[1] * v_scale, 0.0)
        jac[:, 1] = -x[0] * c_scale * v * (v > x[1] * v_scale) * v_scale
        return jac

    def polish(start, w):
        sw = np.sqrt(w)

        def residuals(x):
            return sw * (model(x) - y)

        def jacobian(x):
            return model_jacobian(x) * sw[:, None]

        res = least_squares(residuals, start, jac=jacobian, bounds=([0.0, 0.0], [np.inf, np.inf]),
                            method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
        start_cost = 0.5 * float(np.sum(residuals(start) ** 2))
        return res.x if res.success and res.cost <= start_cost * (1 + 1e-12) else np.asarray(start, float)

    def gauss_newton_step(x, w):
        r = y - model(x)
        jac = model_jacobian(x)
        jw = jac * w[:, None]
        try:
            delta = np.linalg.solve(jac.T @ jw, jw.T @ r)
        except np.linalg.LinAlgError:
            return x
        cost = float(np.sum(w * r * r))
        step = 1.0
        while step > 1e-6:
            trial = np.maximum(x + step * delta, 0.0)
            if float(np.sum(w * (y - model(trial)) ** 2)) <= cost:
                return trial
            step *= 0.5
        return x

    x = polish(np.array([1.0, found[1] / v_scale]), unit_weights)
    r = y - model(x)
    rss = float(r @ r)
    centred = y - np.mean(y)
    if rss >= float(centred @ centred):
        raise IVDataError("the current does not grow with voltage as I = C V (V - V0): the best fit "
                          "explains the data worse than a constant current")

    # Iteratively reweighted least squares with the variance model var = a + b mu^2 (scaled units).
    floor2 = NOISE_FLOOR ** 2
    mu = model(x)
    if noise == "relative":
        a, b = floor2, max(float(np.sum(r * r * mu * mu) / max(np.sum(mu ** 4), 1e-300)), 0.0)
    else:
        a, b = max(rss / (n - 2), floor2), 0.0
    for iteration in range(200):
        mu = model(x)
        a, b = _estimate_noise(y - mu, mu, model_jacobian(x), a, b, noise, floor2)
        w = 1.0 / (a + b * mu * mu)
        if iteration == 0:         # with the first weights: a new profile scan, then a full polish
            start = x
            scanned = _scan(v, y, w, c_scale, top, distinct)
            if scanned is not None:
                alternative = np.array([scanned[0], scanned[1] / v_scale])
                if np.sum(w * (model(alternative) - y) ** 2) < np.sum(w * (model(x) - y) ** 2):
                    start = alternative
            x_new = polish(start, w)
        else:                      # then one Gauss-Newton step per reweighting
            x_new = gauss_newton_step(x, w)
        moved = float(np.max(np.abs(x_new - x)))
        x = x_new
        if iteration > 0 and moved < 1e-11:
            break
    mu = model(x)
    a, b = _estimate_noise(y - mu, mu, model_jacobian(x), a, b, noise, floor2)
    var = a + b * mu * mu
    w = 1.0 / var

    c_fit, v0_fit = float(x[0] * c_scale * i_scale), float(x[1] * v_scale)
    r = y - mu
    resid = r * i_scale
    above = v > v0_fit
    n_above = int(np.count_nonzero(above))
    if np.unique(v[above]).size < MIN_ABOVE_ONSET:
        raise IVDataError(f"only {np.unique(v[above]).size} distinct voltages above the fitted onset "
                          f"V0 = {v0_fit:.6g} V; fitting C and V0 needs at least {MIN_ABOVE_ONSET}")
    jac = model_jacobian(x)
    jw = jac * np.sqrt(w)[:, None]
    info = jw.T @ jw
    diag = np.sqrt(np.diag(info))
    if not np.all(diag > 0) or np.linalg.cond(info / np.outer(diag, diag)) > 1e14:
        raise IVDataError("the data do not determine C and V0 separately (singular fit); "
                          "measure more voltages above onset")
    cov_x = np.linalg.inv(info)
    h = _leverage(jac, w)
    dof = _noise_dof(jac, w, h, mu, cov_x, np.array([a > floor2 * (1 + 1e-9) and noise != "relative",
                                                      b > 0 and noise != "absolute"]))
    inflation = _t_inflation(dof)
    scale = np.array([c_scale * i_scale, v_scale]) * inflation
    cov = cov_x * np.outer(scale, scale)
    c_std, v0_std = (float(math.sqrt(max(d, 0.0))) for d in np.diag(cov))
    corr = float(cov[0, 1] / (c_std * v0_std)) if c_std > 0 and v0_std > 0 else 0.0

    # Goodness of fit.
    lof_f, lof_p, lof_dof = _lack_of_fit(v, y, mu, w, above)
    order = np.argsort(v, kind="stable")
    exact = np.abs(r) <= 1e-10                                   # rounding-level residuals: no sign
    signs = np.sign(r[order])[~exact[order]]
    runs, runs_expected, runs_p = _runs_test(signs)
    finite_dof = [d for d in dof if np.isfinite(d)]
    resid_dof = max(min(finite_dof) if finite_dof else n - 2.0, 1.0)
    offset, offset_std, offset_p = _offset_test(r, w, ~above & ~exact, resid_dof)
    worst, z_max, outlier_p = _outlier_test(r, mu, jac, h, a, b, noise, floor2, exact, resid_dof)
    reasons = []
    if lof_p is not None and lof_p < POOR_FIT_P:
        reasons.append(f"the points above onset do not follow I = C V (V - V0): a cubic in V fits them "
                       f"significantly better (lack-of-fit F-test p = {lof_p:.2g})")
    if offset_p is not None and offset_p < POOR_FIT_P:
        reasons.append(f"the current below onset averages {offset * i_scale:.3g} A, not zero (+- "
                       f"{offset_std * i_scale:.2g} A, p = {offset_p:.2g}): an offset or leakage current to "
                       "subtract, or an onset the law does not describe")
    if runs_p is not None and runs_p < POOR_FIT_P:
        reasons.append(f"the residuals run in long stretches of one sign along the voltage, a systematic "
                       f"misfit ({runs} runs where {runs_expected:.1f} are expected, runs test p = {runs_p:.2g})")
    if outlier_p < POOR_FIT_P:
        reasons.append(f"the point at {v[worst]:g} V is {z_max:.3g} noise standard deviations from the fit "
                       f"under the {noise} noise model (outlier test p = {outlier_p:.2g})")
    quality = "good" if not reasons else "poor: " + "; ".join(reasons)

    k = k_std = f_rms = beta = beta_std = None
    if f is not None:
        ii = float(i @ i)
        k = float(f @ i) / ii
        f_resid = f - k * i
        k_std = math.sqrt(float(f_resid @ f_resid) / (n - 1) / ii) * float(_t_inflation(n - 1))
        f_rms = math.sqrt(float(f_resid @ f_resid) / n)
        if gap is not None:
            beta, beta_std = k * mobility / gap, k_std * mobility / gap
    record = provenance_record(
        "fit-iv", call="ionocraft.analysis.fitting.fit_townsend",
        settings={"gap": None if gap is None else float(gap), "mobility": float(mobility), "noise": noise},
        inputs={"data": source} if source is not None else None)
    return TownsendFit(
        townsend_C=c_fit, onset_voltage=v0_fit, townsend_C_std=c_std, onset_voltage_std=v0_std,
        correlation=corr, covariance=cov, uncertainty_dof=tuple(float(d) for d in dof), residual_rms=math.sqrt(float(resid @ resid) / n), n_points=n,
        n_above_onset=n_above, noise_model=noise, noise_absolute=float(math.sqrt(a) * i_scale),
        noise_relative=float(math.sqrt(b)), current_std=np.sqrt(var) * i_scale, fit_quality=quality,
        lack_of_fit_F=lof_f, lack_of_fit_p=lof_p, lack_of_fit_dof=lof_dof,
        offset=None if offset is None else offset * i_scale,
        offset_std=None if offset_std is None else offset_std * i_scale, offset_p=offset_p,
        runs=runs, runs_expected=runs_expected, runs_p=runs_p,
        max_standardized_residual=z_max, max_residual_voltage=float(v[worst]), outlier_p=outlier_p,
        thrust_per_current=k, thrust_per_current_std=k_std,
        thrust_residual_rms=f_rms, beta=beta, beta_std=beta_std,
        gap=None if gap is None else float(gap), mobility=float(mobility),
        voltage=v, current=i, thrust=f, provenance=record,
    )


def plot_fit(fit, path, title="", record=None):
    """Plot data and fit (current against voltage; thrust against current) to an image file.

    Saved with :func:`ionocraft.io.outputs.save_figure`: the path is checked,
    the file written atomically in the format of its extension (any of
    :func:`ionocraft.io.outputs.figure_formats`), with the provenance record in
    its metadata.

    Parameters
    ----------
    fit : TownsendFit
    path : str or os.PathLike
        Output image (``.png``, ``.pdf``, ``.svg``, ...).
    title : str, optional
        Figure title (for example the data file name).
    record : dict, optional
        Provenance record to embed; default ``fit.provenance``.

    Returns
    -------
    str
        The path written.

    Raises
    ------
    OutputPathError
        For an extension matplotlib cannot write, or a folder that cannot be
        created or written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ncols = 2 if fit.thrust is not None else 1
    fig = Figure(figsize=(5.5 * ncols, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, ncols, 1)
    v_line = np.linspace(0.0, float(np.max(fit.voltage)) * 1.02, 400)
    ax.errorbar(fit.voltage / 1e3, fit.current * 1e6, yerr=fit.current_std * 1e6, fmt="o", ms=4,
                elinewidth=0.8, label=f"data (+- 1 sigma, {fit.noise_model} noise model)")
    ax.plot(v_line / 1e3, fit.predict_current(v_line) * 1e6, "-",
            label=f"C V (V - V0): C = {fit.townsend_C:.3g} A/V$^2$")
    ax.axvline(fit.onset_voltage / 1e3, ls="--", lw=1, color="gray",
               label=f"V0 = {fit.onset_voltage:.0f} $\\pm$ {fit.onset_voltage_std:.0f} V")
    ax.set_xlabel("voltage (kV)")
    ax.set_ylabel("current (uA)")
    ax.set_title("fit quality: " + ("good" if fit.good else "poor"), fontsize=9)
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
    return save_figure(fig, path, fit.provenance if record is None else record, dpi=120)
