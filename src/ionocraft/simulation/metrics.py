"""The per-vehicle metrics of a simulation run and their Monte Carlo statistics: names, definitions, columns."""

from __future__ import annotations

import numpy as np

from ..model.states import state_index

__all__ = ["VEHICLE_METRICS", "METRIC_ACC_ROWS", "accumulate_metrics", "metric_spec", "step_metrics", "wrap_angle"]

#: Per-vehicle metrics (:meth:`SimulationResult.vehicle_metrics`), name -> definition (units in the name).
VEHICLE_METRICS = {
    "final_position_error_m": "distance (m) from the reference position at the last step",
    "max_abs_yaw_error_rad": "largest |yaw - reference yaw| (rad, wrapped to [0, pi]) over the steps",
    "final_abs_yaw_error_rad": "|yaw - reference yaw| (rad, wrapped) at the last step",
    "max_abs_attitude_rad": "largest |pitch| or |roll| (rad) over the steps",
    "settling_time_s": "first time (s) after which every settling band of the scenario holds to the end "
                       "(NaN: not settled or stopped)",
    "saturated_fraction": "fraction of the simulated steps with at least one thruster command limited",
}
#: Rows of ``Records.metric_acc`` (per vehicle, over the steps it flew, state at the start of each step):
#: the largest absolute pitch or roll (rad; -1: no step), the largest absolute yaw error (rad, wrapped; -1),
#: the last step at which a settling band did not hold (-1: none), at the last step: the squared position
#: error (m^2), the absolute yaw error (rad) and whether every band held (1 or 0); the smallest cosine of
#: the tilt (body z against up; quaternion model only, 2: none), and the last step (-1: none).
METRIC_ACC_ROWS = ("max_abs_attitude_rad", "max_abs_yaw_error_rad", "last_step_outside", "final_position_error_sq",
                   "final_abs_yaw_error_rad", "final_inside", "min_cos_tilt", "last_step")
METRIC_ACC_INITIAL = (-1.0, -1.0, -1.0, np.nan, np.nan, 0.0, 2.0, -1.0)
_STAT_COLUMNS = ("median", "p5", "p95", "max")


def wrap_angle(angle):
    """Angles (rad) wrapped to [-pi, pi): the yaw errors of the metrics (the kernel's ``_wrapped`` gives the same).

    Parameters
    ----------
    angle : float or numpy.ndarray
        Angles (rad).

    Returns
    -------
    float or numpy.ndarray

    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _statistics(values):
    """Median, 5th and 95th percentiles, maximum and count of the finite values (None where there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": None, "p5": None, "p95": None, "max": None, "n": 0}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "max": float(v.max()), "n": int(v.size)}


def metric_spec(settling, reference, initial_state):
    """What the kernel measures at every step (``Records.metric_spec``): reference, bands, per vehicle.

    The settling bands of :class:`~ionocraft.simulation.scenarios.SettlingBand`
    (``max(relative |e0|, floor)``, e0 the initial error, yaw wrapped), laid
    out per vehicle as the reference state (12), each state's band of the
    ``'each'`` bands (12; the smallest where several name a state, inf where
    none does), then per ``'norm'`` band its states (12 entries, 1 or 0) and
    its band (1).

    Parameters
    ----------
    settling : tuple of SettlingBand
    reference, initial_state : numpy.ndarray, shape (N, 12)

    Returns
    -------
    numpy.ndarray, shape (N, 24 + 13 G), G the number of ``'norm'`` bands
    """
    ref = np.asarray(reference, dtype=float)
    e0 = np.asarray(initial_state, dtype=float) - ref
    e0[:, 10] = wrap_angle(e0[:, 10])
    each = np.full(ref.shape, np.inf)
    norms = []
    for band in settling:
        idx = [state_index(name) for name in band.states]
        if band.combine == "norm":
            member = np.zeros(ref.shape)
            member[:, idx] = 1.0
            limit = np.maximum(band.relative * np.linalg.norm(e0[:, idx], axis=-1), band.floor)
            norms.append(np.column_stack([member, limit]))
        else:
            each[:, idx] = np.minimum(each[:, idx], np.maximum(band.relative * np.abs(e0[:, idx]), band.floor))
    return np.ascontiguousarray(np.column_stack([ref, each, *norms]))


def step_metrics(acc, completed, dt, every=1):
    """The per-vehicle metrics of :data:`VEHICLE_METRICS` from the kernel's accumulators (every step).

    Parameters
    ----------
    acc : numpy.ndarray, shape (N, 8)
        ``Records.metric_acc`` (rows :data:`METRIC_ACC_ROWS`).
    completed : numpy.ndarray of bool, shape (N,)
        Which vehicles flew the whole run.
    dt : float
        Step (s).
    every : int, optional
        Steps of dt between the steps the metrics were taken at (1: every step).

    Returns
    -------
    dict
        ``max_abs_attitude_rad``, ``max_abs_yaw_error_rad``,
        ``final_position_error_m``, ``final_abs_yaw_error_rad``,
        ``settling_time_s`` (NaN: stopped or not settled), ``target_reached``
        (bool) and ``max_tilt_rad`` (NaN unless the quaternion model), arrays
        of shape (N,).
    """
    acc = np.asarray(acc, dtype=float)
    flew = acc[:, 7] >= 0
    inside = flew & (acc[:, 5] == 1.0) & np.asarray(completed, dtype=bool)
    last_out = acc[:, 2]
    # as on records of every step: the time of the step after the last one outside a band (0: never outside)
    settle = np.where(last_out < 0, 0.0, (last_out + every) * dt)
    cos_tilt = acc[:, 6]
    return {
        "max_abs_attitude_rad": np.where(flew, acc[:, 0], np.nan),
        "max_abs_yaw_error_rad": np.where(flew, acc[:, 1], np.nan),
        "final_position_error_m": np.where(flew, np.sqrt(acc[:, 3]), np.nan),
        "final_abs_yaw_error_rad": np.where(flew, acc[:, 4], np.nan),
        "settling_time_s": np.where(inside, settle, np.nan),
        "target_reached": inside,
        "max_tilt_rad": np.where(cos_tilt <= 1.0, np.arccos(np.clip(cos_tilt, -1.0, 1.0)), np.nan),
    }


def accumulate_metrics(acc, states, steps, spec, quaternion=None):
    """Update the accumulators of :data:`METRIC_ACC_ROWS` with samples at steps (NumPy; the kernel's own).

    What the kernel does at every step, for a path outside it (the adaptive
    method's samples at every step of dt).

    Parameters
    ----------
    acc : numpy.ndarray, shape (n, 8)
        Updated in place.
    states : numpy.ndarray, shape (T, n, 12)
        Paper states at the steps (finite: the vehicles flew them).
    steps : numpy.ndarray of int, shape (T,)
        Their global steps, increasing.
    spec : numpy.ndarray, shape (n, S)
        :func:`metric_spec` of the vehicles.
    quaternion : numpy.ndarray, shape (T, n, 4), optional
        The quaternion model's attitude (the tilt).
    """
    if not len(steps):
        return
    ref = spec[:, :12]
    err = states - ref
    err[..., 10] = wrap_angle(err[..., 10])
    yaw = np.abs(err[..., 10])
    outside = np.any(np.abs(err) > spec[:, 12:24], axis=-1)
    for g in range((spec.shape[1] - 24) // 13):
        row = 24 + 13 * g
        total = np.zeros(err.shape[:-1])
        for j in range(12):
            total = total + spec[:, row + j] * err[..., j] * err[..., j]
        outside |= np.sqrt(total) > spec[:, row + 12]
    acc[:, 0] = np.maximum(acc[:, 0], np.abs(states[..., [6, 8]]).max(axis=(0, 2)))
    acc[:, 1] = np.maximum(acc[:, 1], yaw.max(axis=0))
    steps = np.asarray(steps)
    any_out = outside.any(axis=0)
    last_out = steps[outside.shape[0] - 1 - np.argmax(outside[::-1], axis=0)]
    acc[:, 2] = np.where(any_out, last_out, acc[:, 2])
    acc[:, 3] = err[-1, :, 0] ** 2 + err[-1, :, 2] ** 2 + err[-1, :, 4] ** 2
    acc[:, 4] = yaw[-1]
    acc[:, 5] = np.where(outside[-1], 0.0, 1.0)
    if quaternion is not None:
        q = quaternion / np.linalg.norm(quaternion, axis=-1, keepdims=True)
        acc[:, 6] = np.minimum(acc[:, 6], (1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)).min(axis=0))
    acc[:, 7] = steps[-1]
