"""Flight logs for identification: time, measured outputs and thrust commands, in SI.

A log is CSV (``#`` lines are comments) with a ``time_s`` column, any
measured states by the names and units ``ionocraft simulate --csv`` writes
(``x_m``, ``x_dot_m_per_s``, ``pitch_rad``, ``pitch_dot_rad_per_s``, ...; also
in other units of the same quantity: ``pitch_deg``, ``yaw_dot_deg_per_s``,
``z_mm``, ``z_cm``), gyro body rates (``roll_rate_body_rad_per_s``, ...) and
the thrust commands by the ``--thrust-file`` convention (``thrust_1_N`` ...,
or ``thrust_1_commanded_N`` ... as ``simulate --csv`` writes; ``_mN`` too),
or the supply's commands of an EHD thruster instead of its thrust:
``voltage_1_V`` (``_kV``), the thrust then the vehicle's Townsend law
``k C V (V - V0)``, or ``current_1_A`` (``_mA``, ``_uA``), the thrust
``k I`` (``k = beta d / mu``; both from the vehicle's ``[electrical]``
data, taken as known: ``identify --bench`` fits them on a thrust stand).
Other columns are ignored; a column that names an output or a thrust with a
unit that is not known is refused.

A mapping file (TOML) reads other names and units::

    [columns.gyro_x]            # the log's column name
    output = "roll_rate_body"   # an output name (OUTPUT_NAMES) or "thrust_1" ...
    unit = "deg/s"              # one of UNITS
    scale = 1.0                 # optional factor, applied before the unit

Every problem is one line (:class:`~ionocraft.errors.ParameterError`): no
``time_s``, time that does not increase, a row with a missing or non-finite
value, a column whose unit cannot be known, no thrust columns.
"""

from __future__ import annotations

import csv
import math
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..model.states import STATE_NAMES
from ..model.thruster import corona_thrust
from ..simulation.thrust_input import data_lines

__all__ = ["FlightLog", "read_log", "OUTPUT_NAMES", "UNITS", "outputs_of", "log_from_arrays"]

#: What a log may measure: the 12 paper states and the body rates a gyro gives (rad/s, body x, y, z).
OUTPUT_NAMES = STATE_NAMES + ("roll_rate_body", "pitch_rate_body", "yaw_rate_body")
_KIND = {n: ("length" if n in ("x", "y", "z") else "speed" if n in ("x_dot", "y_dot", "z_dot")
             else "angle" if n in ("pitch", "roll", "yaw") else "rate") for n in OUTPUT_NAMES}
#: Units by quantity, each with its factor to SI (the column suffix form with ``_per_`` for ``/``).
UNITS = {
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "speed": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180, "mrad": 1e-3},
    "rate": {"rad/s": 1.0, "deg/s": math.pi / 180, "mrad/s": 1e-3},
    "thrust": {"N": 1.0, "mN": 1e-3, "uN": 1e-6},
    "voltage": {"V": 1.0, "kV": 1e3},
    "current": {"A": 1.0, "mA": 1e-3, "uA": 1e-6},
}
_SI = {"length": "m", "speed": "m/s", "angle": "rad", "rate": "rad/s", "thrust": "N", "voltage": "V", "current": "A"}
#: The command columns a thruster's command may come in (its thrust, or its supply's voltage or current).
_COMMANDS = ("thrust", "voltage", "current")


@dataclass
class FlightLog:
    """A flight log in SI: what :func:`read_log` gives and :func:`ionocraft.identify.identify` fits.

    Attributes
    ----------
    time : numpy.ndarray, shape (K,)
        s, from 0 (the log's first time subtracted), increasing.
    outputs : numpy.ndarray, shape (K, P)
        The measured outputs, SI, columns :attr:`names`.
    names : tuple of str
        Output names (:data:`OUTPUT_NAMES`).
    thrust : numpy.ndarray, shape (K, M)
        Thrust commands (N), held from each row's time to the next (zero-order hold).
    source : str
        The file (or ``"arrays"``).
    columns : dict
        Log column -> (output, unit) read, for the provenance.
    """

    time: np.ndarray
    outputs: np.ndarray
    names: tuple
    thrust: np.ndarray
    source: str = "arrays"
    columns: dict = field(default_factory=dict)

    @property
    def n_samples(self):
        """Rows K."""
        return int(self.time.size)

    @property
    def dt(self):
        """The median sample period (s)."""
        return float(np.median(np.diff(self.time)))

    @property
    def duration(self):
        """Last time (s)."""
        return float(self.time[-1])

    def provenance(self):
        """JSON-ready description of the log."""
        return {"source": self.source, "samples": self.n_samples, "duration_s": self.duration,
                "outputs": list(self.names), "thrusters": int(self.thrust.shape[1]), "columns": self.columns}


def log_from_arrays(time, outputs, names, thrust, source="arrays"):
    """A :class:`FlightLog` of arrays (SI), checked as a file is.

    Parameters
    ----------
    time : array_like, shape (K,)
        s, increasing.
    outputs : array_like, shape (K, P)
        Measured outputs in SI.
    names : sequence of str
        Their names (:data:`OUTPUT_NAMES`).
    thrust : array_like, shape (K, M)
        Thrust commands (N).
    source : str, optional
        A name for the provenance.

    Returns
    -------
    FlightLog
    """
    names = tuple(names)
    for n in names:
        if n not in OUTPUT_NAMES:
            raise ParameterError(f"unknown output {n!r}; outputs are: {', '.join(OUTPUT_NAMES)}")
    t = np.asarray(time, dtype=float).reshape(-1)
    y = np.asarray(outputs, dtype=float).reshape(t.size, len(names))
    u = np.asarray(thrust, dtype=float).reshape(t.size, -1)
    _check_rows(t, np.column_stack([y, u]), source, lambda i: f"row {i}")
    return FlightLog(time=t - t[0], outputs=y, names=names, thrust=u, source=source)


def _check_rows(t, data, source, where):
    if t.size < 2:
        raise ParameterError(f"log {source!r} has {t.size} rows: it needs at least two")
    bad = np.flatnonzero(~np.all(np.isfinite(np.column_stack([t, data])), axis=1))
    if bad.size:
        raise ParameterError(f"log {source!r} {where(int(bad[0]))}: a missing or non-finite value (NaN rows "
                             f"cannot be fitted; drop them or fill them)")
    step = np.diff(t)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0]) + 1
        raise ParameterError(f"log {source!r} {where(i)}: time_s {t[i]:g} s does not come after "
                             f"{t[i - 1]:g} s (time must increase)")


def _unit_factor(kind, unit, column, source):
    table = UNITS[kind]
    if unit not in table:
        raise ParameterError(f"log {source!r} column {column!r}: the unit {unit!r} of a {kind} cannot be known; "
                             f"use one of {', '.join(table)} (or a mapping file, --mapping)")
    return table[unit]


def _by_suffix(column, n_thrusters, source):
    """(output or 'thrust_k', SI factor) of a column named by the simulate --csv convention, or None."""
    for name in sorted(OUTPUT_NAMES, key=len, reverse=True):
        if column == name:
            raise ParameterError(f"log {source!r} column {column!r}: no unit; name it {name}_"
                                 f"{_SI[_KIND[name]].replace('/', '_per_')} (or give a mapping file, --mapping)")
        if column.startswith(name + "_"):
            rest = column[len(name) + 1:]
            if name in ("x", "y", "z", "pitch", "roll", "yaw") and rest.startswith(("dot", "rate")):
                continue                       # x_dot_..., roll_rate_body_...: a longer name
            return name, _unit_factor(_KIND[name], rest.replace("_per_", "/"), column, source)
    kind = column.split("_")[0]
    if kind in _COMMANDS:
        parts = column.split("_")
        if len(parts) >= 3 and parts[1].isdigit():
            k = int(parts[1])
            rest = parts[2:]
            if rest[0] == "applied":
                return None
            if rest[0] == "commanded":
                rest = rest[1:]
            if not rest:
                raise ParameterError(f"log {source!r} column {column!r}: no unit; name it {kind}_{k}_{_SI[kind]}")
            if not 1 <= k <= n_thrusters:
                raise ParameterError(f"log {source!r} column {column!r}: the vehicle has {n_thrusters} thrusters")
            return f"{kind}_{k}", _unit_factor(kind, "_".join(rest), column, source)
    return None


def _read_mapping(path, n_thrusters):
    name = os.fspath(path)
    try:
        with open(name, "rb") as fh:
            spec = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"mapping file {name!r} does not exist") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read mapping file {name!r}: {exc}") from None
    cols = spec.get("columns")
    if not isinstance(cols, dict) or not cols:
        raise ParameterError(f"mapping file {name!r} needs a [columns.NAME] table per log column "
                             "(output = ..., unit = ...)")
    out = {}
    thrusts = [f"thrust_{k}" for k in range(1, n_thrusters + 1)]
    for column, entry in cols.items():
        if not isinstance(entry, dict) or "output" not in entry or "unit" not in entry:
            raise ParameterError(f"mapping file {name!r} column {column!r}: give output = ... and unit = ...")
        output = str(entry["output"])
        if output not in OUTPUT_NAMES and output not in thrusts:
            raise ParameterError(f"mapping file {name!r} column {column!r}: unknown output {output!r}; outputs "
                                 f"are: {', '.join(OUTPUT_NAMES + tuple(thrusts))}")
        kind = "thrust" if output in thrusts else _KIND[output]
        factor = _unit_factor(kind, str(entry["unit"]), column, name)
        scale = entry.get("scale", 1.0)
        if not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale == 0:
            raise ParameterError(f"mapping file {name!r} column {column!r}: scale must be a nonzero number")
        out[column] = (output, factor * float(scale), str(entry["unit"]))
    return out


def read_log(path, n_thrusters, mapping=None, electrics=None):
    """Read a flight log (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV log.
    n_thrusters : int
        Thrusters of the vehicle (M): the log needs a command column for each.
    mapping : str or os.PathLike, optional
        A TOML mapping file for columns of other names or units.
    electrics : ElectricsArrays, optional
        The vehicle's thruster electrics (:func:`ionocraft.model.thruster.electrics_arrays`), which turn
        supply commands (``voltage_k_V``, ``current_k_A``) into thrust; needed only for those.

    Returns
    -------
    FlightLog

    Raises
    ------
    ParameterError
        Missing file, no ``time_s``, time that does not increase, a missing
        or non-finite value, a column of unknown unit, missing thrust columns.
    """
    name = os.fspath(path)
    numbered = data_lines(name, "log")
    if not numbered:
        raise ParameterError(f"log {name!r} is empty: it needs a header (time_s, outputs, thrust_1_N ...) and rows")
    rows = list(csv.reader(line for _, line in numbered))
    header = [h.strip() for h in rows[0]]
    if "time_s" not in header:
        raise ParameterError(f"log {name!r} has no 'time_s' column (the time of each row, s)")
    if "vehicle" in header:
        raise ParameterError(f"log {name!r} holds several vehicles (a 'vehicle' column): write one vehicle")
    mapped = _read_mapping(mapping, n_thrusters) if mapping is not None else {}
    picked = {}                     # column index -> (output, factor)
    for j, column in enumerate(header):
        if column == "time_s":
            continue
        if column in mapped:
            picked[j] = mapped[column][:2]
            continue
        found = _by_suffix(column, n_thrusters, name)
        if found is not None:
            picked[j] = found
    missing = [c for c in mapped if c not in header]
    if missing:
        raise ParameterError(f"log {name!r} has no column {missing[0]!r} (named in the mapping file)")
    targets = [o for o, _ in picked.values()]
    dup = sorted({o for o in targets if targets.count(o) > 1})
    if dup:
        raise ParameterError(f"log {name!r}: more than one column gives {dup[0]}")
    thrusts = [f"thrust_{k}" for k in range(1, n_thrusters + 1)]
    # each thruster's command: its thrust, else its supply's voltage or current (one of them)
    command = {}
    for k in range(1, n_thrusters + 1):
        given = [f"{c}_{k}" for c in _COMMANDS if f"{c}_{k}" in targets]
        if len(given) > 1:
            raise ParameterError(f"log {name!r} gives thruster {k}'s command twice ({', '.join(given)}): keep one")
        if given:
            command[k] = given[0]
    lacking = [t for k, t in enumerate(thrusts, 1) if k not in command]
    if lacking:
        raise ParameterError(f"log {name!r} needs a thrust command column per thruster (thrust_k_N, the "
                             f"--thrust-file convention, or the supply's voltage_k_V or current_k_A); it lacks "
                             f"{', '.join(t + '_N' for t in lacking)}")
    supplied = [k for k, c in command.items() if not c.startswith("thrust")]
    if supplied:
        defined = None if electrics is None else np.asarray(electrics.defined, dtype=bool)
        if defined is None or not all(defined[k - 1] for k in supplied):
            k = next(k for k in supplied if defined is None or not defined[k - 1])
            raise ParameterError(f"log {name!r} commands thruster {k} by its supply ({command[k]}), and the "
                                 "vehicle has no [electrical] data for it (gap, onset_voltage, townsend_C) to "
                                 "turn that into thrust: add it, or log the thrust commands")
    outs = [o for o in OUTPUT_NAMES if o in targets]
    if not outs:
        raise ParameterError(f"log {name!r} measures no output (columns such as pitch_rad, x_m, "
                             f"roll_rate_body_rad_per_s)")
    data = np.full((len(rows) - 1, len(header)), np.nan)
    ti = header.index("time_s")
    for i, row in enumerate(rows[1:]):
        line = numbered[i + 1][0]
        if len(row) != len(header):
            raise ParameterError(f"log {name!r} line {line}: {len(row)} values for {len(header)} columns")
        for j in [ti, *picked]:
            text = row[j].strip()
            if text == "":
                continue                     # NaN: refused below with the line
            try:
                data[i, j] = float(text)
            except ValueError:
                raise ParameterError(f"log {name!r} line {line}, column {header[j]}: {text!r} is not a "
                                     f"number") from None
    line_of = [numbered[i + 1][0] for i in range(data.shape[0])]
    where = {o: j for j, (o, _) in picked.items()}
    factor = dict(picked.values())
    t = data[:, ti]
    y = np.column_stack([data[:, where[o]] * factor[o] for o in outs])
    u = np.column_stack([_thrust_of(data[:, where[command[k]]] * factor[command[k]], command[k], k, electrics)
                         for k in range(1, n_thrusters + 1)])
    _check_rows(t, np.column_stack([y, u]), name, lambda i: f"line {line_of[i]}" if i < len(line_of) else "")
    columns = {header[j]: o for j, (o, _) in picked.items()}
    return FlightLog(time=t - t[0], outputs=y, names=tuple(outs), thrust=u, source=name, columns=columns)


def _thrust_of(values, command, k, electrics):
    """Thruster k's thrust (N) of its command column in SI: thrust as is, a voltage by Townsend's law, a current."""
    if command.startswith("thrust"):
        return values
    j = k - 1
    per_current = float(electrics.thrust_per_current[j])
    if command.startswith("current"):
        return per_current * np.maximum(values, 0.0)
    return corona_thrust(np.abs(values), float(electrics.townsend_C[j]), float(electrics.onset_voltage[j]),
                         per_current)


def outputs_of(states, names):
    """The outputs `names` of paper states: the states themselves, and body rates from the Euler rates.

    Parameters
    ----------
    states : array_like, shape (..., 12)
    names : sequence of str
        :data:`OUTPUT_NAMES`.

    Returns
    -------
    numpy.ndarray, shape (..., len(names))
    """
    x = np.asarray(states, dtype=float)
    cols = []
    for n in names:
        if n in STATE_NAMES:
            cols.append(x[..., STATE_NAMES.index(n)])
            continue
        pitch, roll = x[..., 6], x[..., 8]
        dp, dr, dy = x[..., 7], x[..., 9], x[..., 11]
        if n == "roll_rate_body":
            cols.append(dr - np.sin(pitch) * dy)
        elif n == "pitch_rate_body":
            cols.append(np.cos(roll) * dp + np.sin(roll) * np.cos(pitch) * dy)
        else:
            cols.append(-np.sin(roll) * dp + np.cos(roll) * np.cos(pitch) * dy)
    return np.stack(cols, axis=-1)
