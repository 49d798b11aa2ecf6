"""Planning the cycling yaw turn: the highest unsaturated frequency, the amplitude for a turn.

The loop and its schedule are :mod:`ionocraft.control.schedule`'s.  A turn of
``target_yaw`` in ``n`` cycles needs ``n * geometric_phase(a) = target_yaw``;
torques grow with the square of the frequency, so the fastest plan flies at
a margin below the frequency where some thrust first leaves its limits.
:func:`bracket_yaw_schedule` is the open-loop schedule of the ``bracket-yaw``
simulation scenario.

>>> from ionocraft.model.vehicle import load_vehicle
>>> plan = plan_yaw_turn(load_vehicle("paper-ehdav", {"alpha": 0}), np.pi / 2, n_cycles=4)
>>> round(4 * geometric_phase(plan.amplitude), 12) == round(np.pi / 2, 12), plan.saturated
(True, False)
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from .schedule import MAX_AMPLITUDE, _check_amplitude, cycling_schedule, geometric_phase

__all__ = ["max_cycling_frequency", "plan_yaw_turn", "bracket_yaw_schedule"]


def max_cycling_frequency(vehicle, amplitude, margin=1.0):
    """Highest cycling frequency (Hz) whose thrusts stay within the limits, times `margin`.

    Torques grow with the square of the frequency; the collective thrust
    does not, so a large enough amplitude saturates at any frequency.

    Parameters
    ----------
    vehicle : Vehicle
    amplitude : float
        Loop amplitude a (rad).
    margin : float, optional
        Fraction of the limit frequency to return (default 1).

    Returns
    -------
    float
        Frequency (Hz); 0.0 when even a slow loop saturates.
    """
    a = _check_amplitude(amplitude)
    lo_f, hi_f = 1e-3, 1e4
    if cycling_schedule(vehicle, a, lo_f).saturated:
        return 0.0
    if not cycling_schedule(vehicle, a, hi_f).saturated:
        return hi_f * float(margin)
    for _ in range(60):
        mid = math.sqrt(lo_f * hi_f)
        if cycling_schedule(vehicle, a, mid).saturated:
            hi_f = mid
        else:
            lo_f = mid
        if hi_f / lo_f < 1 + 1e-6:
            break
    return lo_f * float(margin)


def plan_yaw_turn(vehicle, target_yaw=math.pi / 2, n_cycles=4, frequency=None, margin=0.9):
    """A cycling schedule that turns by `target_yaw` in `n_cycles` whole cycles, ending at rest.

    The amplitude solves ``n_cycles * geometric_phase(a) = |target_yaw|``; a
    negative target flies the loop backwards (pitch mirrored).

    Parameters
    ----------
    vehicle : Vehicle
    target_yaw : float, optional
        Yaw change (rad), default pi/2.
    n_cycles : int, optional
        Number of cycles (default 4).
    frequency : float, optional
        Cycles per second (Hz); default `margin` times the highest
        unsaturated frequency (:func:`max_cycling_frequency`).
    margin : float, optional
        Fraction of the saturation frequency used by default (0.9).

    Returns
    -------
    CyclingSchedule

    Raises
    ------
    ParameterError
        If the turn needs an amplitude above :data:`MAX_AMPLITUDE` or every
        frequency saturates.
    """
    from scipy.optimize import brentq

    target = abs(float(target_yaw))
    if target_yaw < 0:
        raise ParameterError("plan_yaw_turn turns counter-clockwise (target_yaw > 0); "
                             "mirror the vehicle for the other sense")
    n = int(n_cycles)
    if n < 1:
        raise ParameterError(f"n_cycles must be >= 1, got {n_cycles!r}")
    per_cycle = target / n
    top = geometric_phase(MAX_AMPLITUDE)
    if per_cycle > top:
        raise ParameterError(f"{math.degrees(per_cycle):.3g} deg per cycle needs an amplitude above "
                             f"{MAX_AMPLITUDE} rad (at most {math.degrees(top):.3g} deg per cycle); use more cycles")
    a = brentq(lambda x: geometric_phase(x) - per_cycle, 1e-6, MAX_AMPLITUDE, xtol=1e-13)
    if frequency is None:
        frequency = max_cycling_frequency(vehicle, a, margin)
        if frequency <= 0:
            raise ParameterError(f"the loop of amplitude {a:.3g} rad saturates the thrusters at every "
                                 "frequency (collective thrust for the tilt); use more cycles")
    return cycling_schedule(vehicle, a, frequency, n)


@lru_cache(maxsize=1024)
def _planned(vehicle, target_yaw, n_cycles, margin):
    return plan_yaw_turn(vehicle, target_yaw, n_cycles, margin=margin)


def bracket_yaw_schedule(vehicle, times_s, target_yaw=math.pi / 2, n_cycles=4, margin=0.9):
    """Open-loop thrusts of the ``bracket-yaw`` scenario, ``schedule(vehicle, times) -> (len(times), N)``.

    The plan of :func:`plan_yaw_turn` (cached per vehicle): `n_cycles`
    loops that turn by `target_yaw` and end at level rest, at `margin` times
    the highest unsaturated frequency; hover thrust after the last cycle
    (its end is ``plan_yaw_turn(vehicle, target_yaw, n_cycles).duration``).

    Parameters
    ----------
    vehicle : Vehicle
        A flat vehicle (alpha = 0) to show the effect; simulate it with the
        ``rigid_body`` model.
    times_s : array_like, shape (K,)
        Times (s).
    target_yaw : float, optional
        Turn (rad), default pi/2.
    n_cycles : int, optional
        Number of loops (default 4).
    margin : float, optional
        Fraction of the saturation frequency (default 0.9).

    Returns
    -------
    numpy.ndarray, shape (K, N)
        Thrust per thruster (N), within the limits.

    Examples
    --------
    >>> from ionocraft.model.vehicle import load_vehicle
    >>> flat = load_vehicle("paper-ehdav", {"alpha": 0})
    >>> bracket_yaw_schedule(flat, [0.0, 0.01, 10.0]).shape
    (3, 4)
    """
    plan = _planned(vehicle, float(target_yaw), int(n_cycles), float(margin))
    return plan(np.atleast_1d(np.asarray(times_s, dtype=float)))
