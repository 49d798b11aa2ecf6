"""A hover reference that moves: waypoints held from their times (``simulate(waypoints=...)``, ``--waypoints``).

Each waypoint is a hover reference (x, y, z in m, yaw in rad; at hover
every velocity, rate, pitch and roll is 0) that the feedback controller
holds from its time until the next waypoint's: a sequence of steps, the way
a ground station sends setpoints.  The run lasts until the last waypoint's
time unless a duration is given, and its target (settling, "target
reached") is the last waypoint.

A waypoint file is CSV: ``time_s`` (from 0, increasing) and any of
``x_m``, ``y_m``, ``z_m``, ``yaw_rad`` (a missing column is 0); lines
starting with ``#`` are comments.

>>> wp = Waypoints.from_table([0.0, 1.0], [{"x": 0.1}, {"x": 0.1, "yaw": 1.0}])
>>> wp.reference_at(0.5)[[0, 10]].tolist(), wp.duration
([0.1, 0.0], 1.0)
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model.states import N_STATES, STATE_NAMES, state_index
from .thrust_input import read_timed_csv

__all__ = ["WAYPOINT_COLUMNS", "Waypoints", "read_waypoint_file"]

#: Columns of a waypoint file and the states they set.
WAYPOINT_COLUMNS = {"x_m": "x", "y_m": "y", "z_m": "z", "yaw_rad": "yaw"}
_REFERENCE_STATES = tuple(WAYPOINT_COLUMNS.values())


class Waypoints:
    """Hover references held from their times (see the module docstring).

    Attributes
    ----------
    times : numpy.ndarray, shape (K,)
        Seconds, from 0, increasing.
    states : numpy.ndarray, shape (K, 12)
        The references (paper order; only x, y, z, yaw nonzero).
    source : str
    """

    def __init__(self, times, states, source="waypoints"):
        self.times = times
        self.states = states
        self.source = source

    @classmethod
    def from_table(cls, times, references, source="waypoints"):
        """Waypoints from times and references.

        Parameters
        ----------
        times : array_like, shape (K,)
            Seconds, from 0, strictly increasing.
        references : sequence of dict or array_like, shape (K, 12)
            Each a dict {state: value} of x, y, z, yaw, or 12 states (the
            others must be 0).
        source : str, optional

        Returns
        -------
        Waypoints
        """
        try:
            t = np.array(times, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError("waypoint times must be numbers (s)") from None
        if t.size == 0 or not np.all(np.isfinite(t)):
            raise ParameterError("waypoints need at least one finite time (s)")
        if t[0] != 0.0:
            raise ParameterError(f"waypoint times must start at 0 s, the start of the run (got {t[0]:g} s)")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ParameterError(f"waypoint times must increase: waypoint {k} at {t[k]:g} s follows {t[k - 1]:g} s")
        refs = list(references)
        if len(refs) != t.size:
            raise ParameterError(f"{t.size} waypoint times for {len(refs)} references")
        states = np.zeros((t.size, N_STATES))
        for k, ref in enumerate(refs):
            if isinstance(ref, dict):
                for name, value in ref.items():
                    if name not in _REFERENCE_STATES:
                        raise ParameterError(f"waypoint {k}: a hover reference sets only x, y, z (m) and yaw (rad), "
                                             f"not {name!r}")
                    states[k, state_index(name)] = float(value)
            else:
                try:
                    row = np.asarray(ref, dtype=float).reshape(-1)
                except (TypeError, ValueError):
                    raise ParameterError(f"waypoint {k} must be numbers") from None
                if row.size != N_STATES:
                    raise ParameterError(f"waypoint {k} has {row.size} values, not {N_STATES} states")
                fixed = [STATE_NAMES[i] for i in range(N_STATES) if STATE_NAMES[i] not in _REFERENCE_STATES
                         and row[i] != 0]
                if fixed:
                    raise ParameterError(f"waypoint {k}: a hover reference sets only x, y, z and yaw; "
                                         f"{', '.join(fixed)} must be 0")
                states[k] = row
        if not np.all(np.isfinite(states)):
            raise ParameterError("waypoints must be finite numbers")
        return cls(t, states, source)

    @property
    def duration(self):
        """The last waypoint's time (s): the run's default duration (None for a single waypoint at 0)."""
        return float(self.times[-1]) if self.times.size > 1 else None

    def reference_at(self, t):
        """The reference held at time t (s), shape (12,)."""
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.states[max(k, 0)]

    def steps(self, dt, total):
        """The global steps (ints in (0, total)) where the reference changes, for a step dt (s)."""
        out = []
        for t in self.times[1:]:
            k = int(round(t / dt))
            if abs(k * dt - t) > 1e-9 * max(t, dt):
                raise ParameterError(f"waypoint time {t:g} s is not a whole number of steps of {dt:g} s")
            if 0 < k < total:
                out.append(k)
        return out

    def provenance(self):
        """JSON-ready description."""
        names = list(_REFERENCE_STATES)
        return {"source": self.source, "waypoints": [
            {"time_s": float(t), **{n: float(x[state_index(n)]) for n in names}}
            for t, x in zip(self.times, self.states)]}


def read_waypoint_file(path):
    """Waypoints from CSV: ``time_s`` and any of ``x_m``, ``y_m``, ``z_m``, ``yaw_rad``.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Waypoints

    Raises
    ------
    ParameterError
        A missing file, no reference column, a cell that is not a number,
        times that do not start at 0 or do not increase (naming the line).
    """
    def columns(name, header):
        given = [h for h in header if h in WAYPOINT_COLUMNS]
        unknown = [h for h in header if h != "time_s" and h not in WAYPOINT_COLUMNS]
        if unknown:
            raise ParameterError(f"waypoint file {name!r}: unknown column {unknown[0]!r}; columns are time_s and "
                                 f"{', '.join(WAYPOINT_COLUMNS)}")
        if not given:
            raise ParameterError(f"waypoint file {name!r} has no reference column ({', '.join(WAYPOINT_COLUMNS)})")
        return given

    times, values, names = read_timed_csv(path, "waypoint file", columns, "time_s, x_m, y_m, z_m, yaw_rad")
    refs = [{WAYPOINT_COLUMNS[n]: v for n, v in zip(names, row)} for row in values]
    return Waypoints.from_table(times, refs, source=str(path))
