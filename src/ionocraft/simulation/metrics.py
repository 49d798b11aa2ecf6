"""The per-vehicle metrics of a simulation run and their Monte Carlo statistics: names, definitions, columns."""

from __future__ import annotations

import numpy as np

__all__ = ["VEHICLE_METRICS"]

#: Per-vehicle metrics (:meth:`SimulationResult.vehicle_metrics`), name -> definition (units in the name).
VEHICLE_METRICS = {
    "final_position_error_m": "distance (m) from the reference position at the last recorded sample",
    "max_abs_yaw_error_rad": "largest |yaw - reference yaw| (rad, wrapped to [0, pi]) over the recorded samples",
    "final_abs_yaw_error_rad": "|yaw - reference yaw| (rad, wrapped) at the last recorded sample",
    "max_abs_attitude_rad": "largest |pitch| or |roll| (rad) over the recorded samples",
    "settling_time_s": "first time (s) after which every settling band of the scenario holds to the end "
                       "(NaN: not settled or stopped)",
    "saturated_fraction": "fraction of the simulated steps with at least one thruster command limited",
}
_STAT_COLUMNS = ("median", "p5", "p95", "max")


def _statistics(values):
    """Median, 5th and 95th percentiles, maximum and count of the finite values (None where there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": None, "p5": None, "p95": None, "max": None, "n": 0}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "max": float(v.max()), "n": int(v.size)}
