"""Open-loop thrust given by the user: a table (time x thrusters), a file, or a function.

``simulate(vehicle, thrust=...)`` flies a vehicle with no feedback: the
thrust commands come from a :class:`ThrustInput`, and the actuation (thrust
limits, EHD supply, thrust mismatch) acts on them as it does on the LQR's.
Three forms:

- a table: rows of thrust (N) per thruster, each held from its time until
  the next row's (``interpolation="previous"``, a zero-order hold, what a
  digital controller sends) or interpolated linearly (``"linear"``).
  Without times, row k holds over step k (``[k dt, (k + 1) dt)``);
- a file (:func:`read_thrust_file`): CSV with a ``time_s`` column and one
  column per thruster, ``thrust_1_N ... thrust_M_N`` (or the
  ``thrust_k_commanded_N`` columns of ``ionocraft simulate --csv``, so a run's
  commands can be flown again open loop);
- a function ``f(t)`` of time (s), or ``f(t, state)`` of time and the
  vehicle's state (12 values, paper order: see
  :data:`ionocraft.model.states.STATE_NAMES`), returning the M thrusts (N).
  A function of the state is evaluated once per step, with the step's
  starting state, and held over the step.

>>> import numpy as np
>>> u = ThrustInput.from_table([[1.0, 2.0], [3.0, 4.0]], times=[0.0, 0.5])
>>> u.thrust_at([0.0, 0.49, 0.5, 2.0]).tolist()
[[1.0, 2.0], [1.0, 2.0], [3.0, 4.0], [3.0, 4.0]]
>>> u.duration, u.breaks
(0.5, [0.5])
"""

from __future__ import annotations

import csv
import inspect
import math
import os
from hashlib import sha256

import numpy as np

from ..errors import ParameterError

__all__ = ["INTERPOLATIONS", "ThrustInput", "read_thrust_file", "data_lines"]

#: How a table is read between its rows.
INTERPOLATIONS = ("previous", "linear")


def _takes_state(fn):
    """True for ``f(t, state)``, False for ``f(t)`` (by the number of required positional parameters)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):      # a builtin without a signature: a function of time
        return False
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    required = [p for p in positional if p.default is p.empty]
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return len(required) >= 2 or len(positional) >= 2
    if len(positional) == 0:
        raise ParameterError("a thrust function takes the time (s), or the time and the state: f(t) or f(t, state)")
    return len(required) >= 2


class ThrustInput:
    """Open-loop thrust commands (N) for :func:`~ionocraft.simulation.core.simulate` (``thrust=``).

    Make one with :meth:`from_table`, :meth:`from_function` or
    :func:`read_thrust_file`; ``simulate`` also accepts the array or the
    function itself.

    Attributes
    ----------
    n_thrusters : int or None
        Columns of a table (None for a function: checked on its first value).
    times : numpy.ndarray or None
        Row times (s) of a table (None: one row per step, known once dt is).
    values : numpy.ndarray or None
        The table, shape (rows, thrusters), N.
    function : callable or None
    state_dependent : bool
        True for ``f(t, state)``: evaluated once per step by the simulator.
    interpolation : {'previous', 'linear'}
    source : str
        What it came from, for the run's provenance (the file's path, ``"array"``,
        the function's name).
    """

    def __init__(self, *, times=None, values=None, function=None, interpolation="previous", source="array",
                 functions=None):
        if interpolation not in INTERPOLATIONS:
            raise ParameterError(f"unknown thrust interpolation {interpolation!r}; allowed: "
                                 f"{', '.join(INTERPOLATIONS)}")
        self.times = times
        self.values = values
        self.function = function
        self.interpolation = interpolation
        self.source = source
        #: one function f(t, state) per simulated vehicle (a controller with its own memory each, e.g. an MPC)
        self.functions = None if functions is None else list(functions)
        if self.functions is not None:
            self.function = self.functions[0]
        self.state_dependent = self.function is not None and (self.functions is not None or _takes_state(function))
        self.n_thrusters = None if values is None else int(values.shape[1])

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_table(cls, values, times=None, interpolation="previous", source="array"):
        """Thrust table, one row per time (or per step when `times` is None).

        Parameters
        ----------
        values : array_like, shape (rows, thrusters)
            Thrust commands (N).
        times : array_like, shape (rows,), optional
            Time (s) of each row, strictly increasing from 0.  Default: row k
            at ``k dt`` (one row per simulation step).
        interpolation : {'previous', 'linear'}, optional
            Between rows: hold the previous row (default) or interpolate.
        source : str, optional
            Where the table came from (provenance).

        Returns
        -------
        ThrustInput
        """
        try:
            arr = np.array(values, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError("thrust must be numbers (N): an array of rows (time x thrusters)") from None
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ParameterError(f"thrust must be a 2-D array (time x thrusters), got shape {np.shape(values)}")
        if not np.all(np.isfinite(arr)):
            row = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
            raise ParameterError(f"thrust row {row} is not finite: every thrust must be a finite number (N)")
        t = None
        if times is not None:
            try:
                t = np.array(times, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ParameterError("thrust times must be numbers (s)") from None
            if t.size != arr.shape[0]:
                raise ParameterError(f"thrust times have {t.size} values for {arr.shape[0]} rows of thrust")
            if not np.all(np.isfinite(t)):
                raise ParameterError("thrust times must be finite (s)")
            if t[0] != 0.0:
                raise ParameterError(f"thrust times must start at 0 s, the start of the run (got {t[0]:g} s)")
            step = np.diff(t)
            if np.any(step <= 0):
                k = int(np.flatnonzero(step <= 0)[0]) + 1
                raise ParameterError(f"thrust times must increase strictly: row {k} at {t[k]:g} s follows "
                                     f"{t[k - 1]:g} s")
        return cls(times=t, values=arr, interpolation=interpolation, source=source)

    @classmethod
    def from_function(cls, function, source=None):
        """Thrust from ``f(t)`` or ``f(t, state)`` (see the module docstring).

        Parameters
        ----------
        function : callable
            Returns the M thrusts (N) at time `t` (s) (and state, 12 values).
        source : str, optional
            Its name in the provenance (default the function's ``__name__``).

        Returns
        -------
        ThrustInput
        """
        if not callable(function):
            raise ParameterError("thrust must be an array (time x thrusters) or a function f(t) or f(t, state)")
        return cls(function=function, source=source or f"function {getattr(function, '__name__', 'thrust')}")

    @classmethod
    def of(cls, thrust, times=None, interpolation="previous"):
        """`thrust` as a ThrustInput: one already, a function, or an array (with `times`).

        Parameters
        ----------
        thrust : ThrustInput, callable or array_like
        times : array_like, optional
            Row times (s) of an array.
        interpolation : {'previous', 'linear'}, optional

        Returns
        -------
        ThrustInput
        """
        if isinstance(thrust, ThrustInput):
            if times is not None:
                raise ParameterError("thrust_times goes with an array of thrust, not with a ThrustInput")
            return thrust
        if callable(thrust):
            if times is not None:
                raise ParameterError("thrust_times goes with an array of thrust, not with a function")
            return cls.from_function(thrust)
        return cls.from_table(thrust, times, interpolation)

    # ------------------------------------------------------------------ properties
    @property
    def duration(self):
        """Default duration (s): the last row's time (None: a function, or rows per step)."""
        if self.times is None:
            return None
        return float(self.times[-1]) if self.times.size > 1 else None

    @property
    def breaks(self):
        """Times (s) where a held table jumps (for the adaptive integrator)."""
        if self.values is None or self.times is None or self.interpolation != "previous":
            return []
        return [float(t) for t in self.times[1:]]

    def describe(self):
        """One line for the run's description."""
        if self.values is not None:
            rows = f"{self.values.shape[0]} rows x {self.values.shape[1]} thrusters"
            when = "one row per step" if self.times is None else f"{self.interpolation} between rows"
            return f"open-loop thrust from {self.source} ({rows}, {when})"
        kind = "of time and state, once per step" if self.state_dependent else "of time"
        return f"open-loop thrust from {self.source} ({kind})"

    def check(self, n_thrusters, dt=None, duration=None):
        """Refuse a table whose columns are not the vehicle's thrusters (or too short without times).

        Parameters
        ----------
        n_thrusters : int
        dt : float, optional
            The run's step (s), for a table without times.
        duration : float, optional
            The run's duration (s).
        """
        if self.values is not None and self.values.shape[1] != n_thrusters:
            raise ParameterError(f"thrust has {self.values.shape[1]} columns but the vehicle has {n_thrusters} "
                                 f"thrusters (one column per thruster, N)")
        if self.values is not None and self.times is None and dt is not None and duration is not None:
            steps = int(round(duration / dt))
            if self.values.shape[0] < steps:
                raise ParameterError(f"thrust has {self.values.shape[0]} rows (one per step) but the run has "
                                     f"{steps} steps of {dt:g} s: give one row per step, or thrust_times")

    # ------------------------------------------------------------------ evaluation
    @classmethod
    def per_vehicle(cls, functions, source):
        """One feedback ``f(t, state)`` per simulated vehicle (vehicle i flies ``functions[i]``).

        Parameters
        ----------
        functions : sequence of callable
        source : str
            Its name in the provenance.

        Returns
        -------
        ThrustInput
        """
        if not functions or not all(callable(f) for f in functions):
            raise ParameterError("per_vehicle needs one callable f(t, state) per vehicle")
        return cls(functions=functions, source=source)

    def thrust_at(self, times, dt=None, state=None, vehicle=0):
        """Thrust commands (N) at `times` (s), shape (len(times), M).

        Parameters
        ----------
        times : array_like
        dt : float, optional
            Step (s): needed by a table without times (row k at ``k dt``).
        state : array_like, shape (12,), optional
            The vehicle's state, for ``f(t, state)``.
        vehicle : int, optional
            The simulated vehicle (its own function, with :meth:`per_vehicle`).

        Returns
        -------
        numpy.ndarray
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if self.values is not None:
            t = self.times
            if t is None:
                if dt is None:
                    raise ParameterError("a thrust table without times needs the step dt")
                rows = np.clip(np.floor(times / dt + 1e-6).astype(np.int64), 0, self.values.shape[0] - 1)
                return self.values[rows]
            if self.interpolation == "linear" and t.size > 1:
                return np.column_stack([np.interp(times, t, self.values[:, j]) for j in range(self.values.shape[1])])
            rows = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1)
            return self.values[rows]
        out = []
        fn = self.function if self.functions is None else self.functions[vehicle]
        for ti in times.tolist():
            try:
                value = fn(ti, np.array(state, dtype=float)) if self.state_dependent else fn(ti)
            except ParameterError:
                raise
            except Exception as exc:
                raise ParameterError(f"the thrust function failed at t = {ti:g} s: "
                                     f"{type(exc).__name__}: {exc}") from None
            try:
                row = np.asarray(value, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ParameterError(f"the thrust function returned {value!r} at t = {ti:g} s; it must return "
                                     f"one thrust (N) per thruster") from None
            if self.n_thrusters is not None and row.size != self.n_thrusters:
                raise ParameterError(f"the thrust function returned {row.size} values at t = {ti:g} s but the "
                                     f"vehicle has {self.n_thrusters} thrusters")
            if not np.all(np.isfinite(row)):
                raise ParameterError(f"the thrust function returned a non-finite thrust at t = {ti:g} s")
            out.append(row)
        return np.array(out).reshape(len(out), -1)

    def schedule(self, vehicle, times, dt=None):
        """The open-loop schedule of `vehicle` at `times` (the scenario interface), shape (T, M)."""
        if self.function is not None and self.n_thrusters is None:
            self.n_thrusters = vehicle.n_thrusters
        self.check(vehicle.n_thrusters)
        return self.thrust_at(times, dt=dt)

    def provenance(self):
        """JSON-ready description (with a digest of a table)."""
        out = {"source": self.source, "interpolation": self.interpolation,
               "state_dependent": self.state_dependent}
        if self.values is not None:
            out["rows"] = int(self.values.shape[0])
            out["sha256"] = sha256(np.ascontiguousarray(self.values).tobytes()
                                   + (b"" if self.times is None else np.ascontiguousarray(self.times).tobytes())
                                   ).hexdigest()
        return out


def read_thrust_file(path, n_thrusters, interpolation="previous"):
    """A thrust table from CSV: ``time_s`` and one column per thruster.

    Lines starting with ``#`` are comments.  The first other line names the
    columns: ``time_s`` (s, from 0, strictly increasing) and
    ``thrust_1_N ... thrust_M_N`` (N); the ``thrust_k_commanded_N`` columns
    of ``ionocraft simulate --csv`` (one vehicle) are read when those are
    absent.  Other columns are ignored.

    Parameters
    ----------
    path : str or os.PathLike
    n_thrusters : int
        Thrusters of the vehicle (M).
    interpolation : {'previous', 'linear'}, optional

    Returns
    -------
    ThrustInput

    Raises
    ------
    ParameterError
        Missing or unreadable file, missing columns, a cell that is not a
        number, times that do not start at 0 or do not increase.
    """
    def columns(name, header):
        if "vehicle" in header:
            raise ParameterError(f"thrust file {name!r} holds several vehicles (a 'vehicle' column): write one "
                                 f"vehicle (ionocraft simulate --csv of a single run)")
        names = [f"thrust_{k}_N" for k in range(1, n_thrusters + 1)]
        if not all(n in header for n in names):
            commanded = [f"thrust_{k}_commanded_N" for k in range(1, n_thrusters + 1)]
            if all(n in header for n in commanded):
                names = commanded
            else:
                given = [h for h in header if h.startswith("thrust_") and h.endswith("_N")
                         and not h.endswith(("_commanded_N", "_applied_N"))]
                raise ParameterError(f"thrust file {name!r} needs columns {', '.join(names)} (the vehicle has "
                                     f"{n_thrusters} thrusters); it has "
                                     f"{', '.join(given) if given else 'no thrust columns'}")
        extra = [h for h in header if h.startswith("thrust_") and h.endswith("_N") and h not in names
                 and not h.endswith(("_commanded_N", "_applied_N"))]
        if extra:
            raise ParameterError(f"thrust file {name!r} has columns for more thrusters ({', '.join(extra)}) than "
                                 f"the vehicle's {n_thrusters}")
        return names

    name = os.fspath(path)
    times, data, _ = read_timed_csv(path, "thrust file", columns,
                                    "time_s, " + ", ".join(f"thrust_{k}_N" for k in range(1, n_thrusters + 1)))
    data = np.column_stack([times, data])
    try:
        return ThrustInput.from_table(data[:, 1:], data[:, 0], interpolation, source=name)
    except ParameterError as exc:
        raise ParameterError(f"thrust file {name!r}: {exc}") from None



def data_lines(path, what):
    """The numbered lines of a text data file that are neither blank nor comments (``#``), read as UTF-8.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file is, for the messages ("thrust file", "log").

    Returns
    -------
    list of (int, str)
        Line number (from 1) and line.

    Raises
    ------
    ParameterError
        No such file, or one that cannot be read as text.
    """
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise ParameterError(f"{what} {name!r} does not exist")
    try:
        with open(name, encoding="utf-8", newline="") as fh:
            return [(k, line) for k, line in enumerate(fh, 1) if line.strip() and not line.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read {what} {name!r}: {exc}") from None


def read_timed_csv(path, what, columns, expected_header):
    """The rows of a CSV with a ``time_s`` column (from 0, strictly increasing) and the columns `columns` picks.

    Lines starting with ``#`` are comments; every error names the file, the line and the column.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file is, for the messages ("thrust file", "waypoint file").
    columns : callable
        ``columns(name, header) -> list of column names`` to read (raising
        ParameterError for a header that lacks them).
    expected_header : str
        The header to suggest for an empty file or one without ``time_s``.

    Returns
    -------
    times : numpy.ndarray, shape (K,)
    values : numpy.ndarray, shape (K, C)
        The chosen columns, in the order `columns` gave them.
    names : list of str
    """
    name = os.fspath(path)
    numbered = data_lines(name, what)
    lines = [line for _, line in numbered]
    if not lines:
        raise ParameterError(f"{what} {name!r} is empty: it needs a header ({expected_header}) and rows")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    if "time_s" not in header:
        raise ParameterError(f"{what} {name!r} has no 'time_s' column; its header must be {expected_header}")
    names = columns(name, header)
    cols = [header.index("time_s")] + [header.index(n) for n in names]
    if len(rows) != len(numbered):
        raise ParameterError(f"{what} {name!r}: a quoted value spans lines; write one row per line")
    data = np.empty((len(rows) - 1, len(cols)))
    for i, row in enumerate(rows[1:]):
        line = numbered[i + 1][0]
        if len(row) != len(header):
            raise ParameterError(f"{what} {name!r} line {line}: {len(row)} values for {len(header)} columns")
        for j, c in enumerate(cols):
            text = row[c].strip()
            try:
                value = float(text)
            except ValueError:
                raise ParameterError(f"{what} {name!r} line {line}, column {header[c]}: {text!r} is not a "
                                     f"number") from None
            if not math.isfinite(value):
                raise ParameterError(f"{what} {name!r} line {line}, column {header[c]}: {text} is not finite")
            data[i, j] = value
    if data.shape[0] == 0:
        raise ParameterError(f"{what} {name!r} has a header but no rows")
    lines_of_rows = [numbered[i + 1][0] for i in range(data.shape[0])]
    if data[0, 0] != 0.0:
        raise ParameterError(f"{what} {name!r} line {lines_of_rows[0]}: the first time_s must be 0 (the start "
                             f"of the run), got {data[0, 0]:g} s")
    for i in np.flatnonzero(np.diff(data[:, 0]) <= 0):
        raise ParameterError(f"{what} {name!r} line {lines_of_rows[i + 1]}: time_s {data[i + 1, 0]:g} s does "
                             f"not come after the line before's {data[i, 0]:g} s (times must increase)")
    return data[:, 0], data[:, 1:], names
