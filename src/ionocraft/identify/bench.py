"""Thrust-stand data as an entry of identification: force against current (and voltage) of one thruster.

``ionocraft identify VEHICLE --bench DATA.csv`` reads the ``fit-iv`` form
(:func:`ionocraft.analysis.fitting.read_iv_csv`: voltage, current and thrust
columns) and gives, with standard errors: the thrust per current
``k = beta d / mu`` (a weighted line through the origin, F = k I), ``beta``
with the vehicle's gap, and Townsend's law ``I = C V (V - V0)`` from the I-V
points (:func:`ionocraft.analysis.fitting.fit_townsend`, the ``fit-iv`` fit).
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.fitting import fit_townsend, read_iv_csv
from ..errors import ParameterError
from ..model.thruster import DEFAULT_MOBILITY

__all__ = ["fit_thrust_stand"]


def fit_thrust_stand(path, gap=None, mobility=DEFAULT_MOBILITY):
    """Fit thrust-stand data: F = k I (k = beta d / mu), and Townsend's law of the same points.

    Parameters
    ----------
    path : str or os.PathLike
        CSV of voltage (V), current (A) and thrust (N) (the ``fit-iv`` header).
    gap : float, optional
        Electrode gap d (m): gives beta = k mu / d.
    mobility : float, optional
        Ion mobility mu (m^2/(V s)).

    Returns
    -------
    dict
        ``k_N_per_A``, ``k_std_error``, ``beta`` and ``beta_std_error`` (with a gap), ``townsend`` (the
        fit-iv fit's dict), ``text``.
    """
    data = read_iv_csv(path)
    if data.thrust is None:
        raise ParameterError(f"{data.source}: thrust-stand data needs a thrust column (N)")
    i, f = np.asarray(data.current, dtype=float), np.asarray(data.thrust, dtype=float)
    on = i > 0
    if np.count_nonzero(on) < 2:
        raise ParameterError(f"{data.source}: fewer than two points with current above zero")
    k = float(np.sum(i[on] * f[on]) / np.sum(i[on] ** 2))
    res = f[on] - k * i[on]
    dof = max(1, int(np.count_nonzero(on)) - 1)
    se = math.sqrt(float(np.sum(res ** 2)) / dof / float(np.sum(i[on] ** 2)))
    out = {"data": data.source, "k_N_per_A": k, "k_std_error": se, "points": int(np.count_nonzero(on))}
    lines = [f"thrust stand: {data.source} ({out['points']} points with current)",
             f"k = beta d / mu = {k:.6g} +- {se:.2g} N/A (F = k I, 1 sigma)"]
    if gap is not None:
        out["beta"] = k * mobility / gap
        out["beta_std_error"] = se * mobility / gap
        lines.append(f"beta = k mu / d = {out['beta']:.5g} +- {out['beta_std_error']:.2g} (d = {gap:g} m, "
                     f"mu = {mobility:g} m^2/(V s))")
    fit = fit_townsend(data.voltage, data.current, thrust=data.thrust, gap=gap, mobility=mobility,
                       source=data.source)
    out["townsend"] = fit.to_dict()
    lines.append(fit.text())
    out["text"] = "\n".join(lines)
    return out
