"""A simulation result's files: the CSV of the time series, the summary CSV, the NPZ archive.

Each function takes a :class:`~ionocraft.simulation.result.SimulationResult` (whose ``to_csv``,
``to_summary_csv``, ``npz_members`` and ``to_npz`` methods call them) and writes atomically, with
the run's provenance.
"""

from __future__ import annotations

import csv
import json
import time
import zipfile
import zlib

import numpy as np

from ..errors import ParameterError
from ..io.outputs import (
    atomic_write,
    csv_provenance_lines,
    jsonable,
    provenance_json,
)
from ..io.progress import (
    progress_bar,
)
from ..model.states import (
    DAMPING_NAMES,
    QUATERNION_STATE_NAMES,
    QUATERNION_STATE_UNITS,
    STATE_NAMES,
    STATE_UNITS,
)
from ..model.thruster import current_drive, voltage_drive
from .metrics import _STAT_COLUMNS, VEHICLE_METRICS

__all__ = ["to_csv", "to_summary_csv", "npz_members", "to_npz", "supply_command"]


def to_csv(result, path, vehicle=None, progress=None):
    """Write the time series (time, states, commanded and applied thrusts) as CSV.

    A run driven through the thrusters' supplies (``actuation='voltage'`` or
    ``'current'``) adds the supply each command asked for,
    ``supply_1_voltage_V ...`` or ``supply_1_current_A ...``
    (:meth:`~ionocraft.simulation.result.SimulationResult.supply_command`:
    computed from the recorded thrust commands with the thrusters' electrics,
    as the control law converts them).

    The first line is the provenance comment (``# ionocraft provenance:
    {...}``; ``numpy.loadtxt`` skips it, pandas reads the file with
    ``read_csv(path, comment="#")``), the second the column names.

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike
    vehicle : int, optional
        Write only this vehicle (0-based).  Default: every vehicle; with
        more than one, in long format with a first column ``vehicle``
        (0-based index), one block of rows per vehicle.
    progress : bool, optional
        Show progress (default: for files that take more than a few seconds).
    """
    names = result.input_names
    header = ["time_s"] + [f"{n}_{u.replace('/', '_per_')}" for n, u in zip(STATE_NAMES, STATE_UNITS)] \
        + [f"{n}_commanded_N" for n in names] + [f"{n}_applied_N" for n in names]
    if result.attitude is not None:       # the quaternion model's own attitude states
        header += [n if not u else f"{n}_{u.replace('/', '_per_')}"
                   for n, u in zip(QUATERNION_STATE_NAMES[6:], QUATERNION_STATE_UNITS[6:])]
    supply = result.supply_command(0) if result.n_vehicles else None
    if supply is not None:
        kind, unit = supply[0], supply[1]
        header += [f"supply_{k + 1}_{kind}_{unit}" for k in range(len(names))]
    if vehicle is not None:
        if not 0 <= int(vehicle) < result.n_vehicles:
            raise ParameterError(f"vehicle index {vehicle} out of range (0..{result.n_vehicles - 1})")
        which = [int(vehicle)]
    else:
        which = list(range(result.n_vehicles))
    long = len(which) > 1
    if long:
        header = ["vehicle"] + header
    rows = len(which) * result.time.size
    fast = rows * len(header) >= COMPILED_CSV_VALUES
    expected = rows * len(header) * (SECONDS_PER_VALUE_COMPILED if fast else SECONDS_PER_VALUE_SAVETXT)

    def block(i):
        cols = [result.time, result.states[i], result.thrust_commanded[i], result.thrust_applied[i]]
        if result.attitude is not None:
            cols.append(result.attitude[i])
        if supply is not None:
            cols.append(result.supply_command(i)[2])
        return np.column_stack(cols)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(csv_provenance_lines(result._record() or {}))
            fh.write(",".join(header) + "\n")
            with progress_bar(len(which), "writing CSV", unit="vehicle", show=progress,
                              expected_seconds=expected) as bar:
                if fast:
                    _write_compiled(fh, which, block, long, result.time.size, bar)
                    return
                for i in which:
                    data = block(i)
                    if long:
                        fmt = ["%d"] + ["%.10g"] * data.shape[1]
                        data = np.column_stack([np.full(result.time.size, i), data])
                    else:
                        fmt = "%.10g"
                    np.savetxt(fh, data, delimiter=",", fmt=fmt)
                    bar.update(1)

    atomic_write(path, write)


#: Values of a CSV from which :func:`to_csv` formats with the compiled writer
#: (:func:`ionocraft.io.csv_text.format_block`: the same bytes, about 6 times numpy.savetxt's rate per core,
#: on every core; below, savetxt: no compiled code to load or, the first time, to compile)
COMPILED_CSV_VALUES = 2_000_000
#: Seconds per value written, for the progress estimate: numpy.savetxt; the compiled writer
SECONDS_PER_VALUE_SAVETXT = 1.5e-7
SECONDS_PER_VALUE_COMPILED = 2.5e-8
#: Rows formatted and written at once by the compiled writer (about 20 MB of text)
_CSV_ROWS = 100_000


def _write_compiled(fh, which, block, long, n_rows, bar):
    """The vehicles' rows by the compiled formatter, some vehicles at a time (`block(i)`: vehicle i's columns)."""
    from ..io.csv_text import format_block

    group = max(1, _CSV_ROWS // max(1, n_rows))
    fh.flush()                          # the text written so far, then bytes
    for g in range(0, len(which), group):
        part = which[g:g + group]
        data = np.concatenate([block(i) for i in part]) if len(part) > 1 else block(part[0])
        index = np.repeat(np.asarray(part, dtype=np.int64), n_rows) if long else None
        format_block(data, index=index, out=fh.buffer)
        bar.update(len(part))


def to_summary_csv(result, path):
    """Write one row per vehicle (sampled plant parameters and metrics) as CSV, provenance first.

    Columns: ``vehicle`` (0-based), ``vehicle_name``, ``mass_kg``,
    ``inertia_x_kg_m2`` ... , ``thrust_1_gain`` ..., ``damping_*``,
    ``sensor_noise_std_*``, the metrics of :data:`VEHICLE_METRICS`,
    ``target_reached`` (0/1) and ``stop_reason``.  Load it with
    ``pandas.read_csv(path, comment="#")``.

    Parameters
    ----------
    result : SimulationResult
    path : str or pathlib.Path
    """
    cols = result.summary_table()
    names = list(cols)

    def cell(v):
        if isinstance(v, (bool, np.bool_)):
            return "1" if v else "0"
        if isinstance(v, (float, np.floating)):
            return "" if not np.isfinite(v) else f"{float(v):.10g}"
        return str(v)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(csv_provenance_lines(result._record() or {}))
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(names)
            for i in range(result.n_vehicles):
                w.writerow([cell(cols[c][i]) for c in names])

    atomic_write(path, write)

def npz_members(result):
    """The arrays :meth:`to_npz` writes, name -> array (see there).

    Parameters
    ----------
    result : SimulationResult
    """
    metrics = result.vehicle_metrics()
    mc = result.monte_carlo_summary(metrics)
    members = {
        "time": result.time, "states": result.states, "thrust_commanded": result.thrust_commanded,
        "thrust_applied": result.thrust_applied, "reference": result.reference,
        "initial_state": result.initial_state if result.initial_state is not None else result.states[:, 0],
        "thrust_limits": result.thrust_limits, "saturated_time": result.saturated_time,
        "saturated_any_time": result.saturated_any_time, "run_time": result.run_time,
        "stop_reason": np.array(result.stop_reason), "vehicle_names": np.array(result.vehicle_names),
        "state_names": np.array(STATE_NAMES), "input_names": np.array(result.input_names),
        "damping_names": np.array(DAMPING_NAMES), "scenario": np.array(result.scenario),
        "model": np.array(result.model), "method": np.array(result.method), "hold": np.array(result.hold),
        "dt": np.array(result.dt), "record_every": np.array(result.record_every),
    }
    if result.attitude is not None:
        members["attitude"] = result.attitude
        members["attitude_names"] = np.array(QUATERNION_STATE_NAMES[6:])
    for name, arr in result.plant.items():
        members[f"plant_{name}"] = arr
    for name in VEHICLE_METRICS:
        members[f"metric_{name}"] = metrics[name]
    members["metric_target_reached"] = metrics["target_reached"]
    members["statistics"] = np.array([[mc[name][c] if mc[name][c] is not None else np.nan
                                       for c in _STAT_COLUMNS] for name in VEHICLE_METRICS], dtype=float)
    members["statistics_metrics"] = np.array(list(VEHICLE_METRICS))
    members["statistics_columns"] = np.array(_STAT_COLUMNS)
    members["monte_carlo"] = np.array(json.dumps(jsonable(mc), sort_keys=True))
    members["settling_definition"] = np.array(result.settling_definition(0))

    members["provenance"] = np.array(provenance_json(result._record() or {}))
    return members

def to_npz(result, path, compresslevel=1):
    """Write every array of every vehicle, the plant parameters, metrics, statistics and provenance.

    Members: ``time``, ``states`` (N, R, 12), ``thrust_commanded``,
    ``thrust_applied`` (N, R, M), ``reference``, ``initial_state``,
    ``thrust_limits``, ``saturated_time``, ``saturated_any_time``,
    ``run_time``, ``stop_reason``, names (``state_names``,
    ``input_names``, ``damping_names``, ``vehicle_names``), settings
    (``scenario``, ``model``, ``method``, ``hold``, ``dt``,
    ``record_every``); the plant of each vehicle (``plant_mass``,
    ``plant_inertia``, ``plant_thrust_gain``, ``plant_damping``,
    ``plant_sensor_noise_std``); the per-vehicle metrics
    (``metric_<name>`` for :data:`VEHICLE_METRICS`,
    ``metric_target_reached``); ``statistics`` (metrics x [median, p5,
    p95, max], rows ``statistics_metrics``, columns
    ``statistics_columns``), ``monte_carlo`` (the JSON of
    :meth:`monte_carlo_summary`), ``settling_definition`` and
    ``provenance`` (JSON strings); the quaternion model adds
    ``attitude`` (N, R, 7: quaternion w, x, y, z and body rates) and
    ``attitude_names``.  Loadable with ``numpy.load`` (no pickles).

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike
    compresslevel : int, optional
        zlib level 0-9 (default 1: nearly the size of level 6 at a
        fraction of the time; noisy float data hardly compresses).
    """
    members = result.npz_members()
    atomic_write(path, lambda tmp: _write_npz(tmp, members, compresslevel))


#: Members larger than this (bytes) are compressed only when a sample of them shrinks by 10 % or more.
_NPZ_SAMPLE_BYTES = 1 << 20


def _compressible(arr, compresslevel):
    """Whether deflating a large array is worth its time: noisy float64 data hardly shrinks."""
    if arr.nbytes <= _NPZ_SAMPLE_BYTES or compresslevel == 0:
        return compresslevel > 0
    flat = arr.reshape(-1)
    step = max(1, flat.size // 8)
    chunk = _NPZ_SAMPLE_BYTES // (8 * arr.itemsize)
    sample = b"".join(np.ascontiguousarray(flat[i:i + chunk]).tobytes() for i in range(0, flat.size, step))
    return len(zlib.compress(sample, max(1, int(compresslevel)))) < 0.9 * len(sample)


def _write_npz(path, members, compresslevel=1):
    """An NPZ (a zip of .npy members, read by ``numpy.load``) with a chosen zlib level, member by member.

    Large members whose samples do not shrink by 10 % at that level are
    stored uncompressed (deflating noisy float64 data costs seconds per 100 MB
    and saves a few per cent).
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=max(1, int(compresslevel)),
                         allowZip64=True) as zf:
        for name, value in members.items():
            arr = np.asanyarray(value)
            if _compressible(arr, compresslevel):
                target = name + ".npy"          # the archive's compression and level
            else:
                target = zipfile.ZipInfo(name + ".npy", date_time=time.localtime(time.time())[:6])
                target.compress_type = zipfile.ZIP_STORED
            with zf.open(target, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)


# --------------------------------------------------------------------------- setup


def supply_command(actuation, electrics, thrust_commanded, vehicle=None):
    """The supply voltage (V) or current (A) of recorded thrust commands (:meth:`SimulationResult.supply_command`).

    Parameters
    ----------
    actuation : str
        The run's actuation (``thrust``, ``voltage``, ``current``).
    electrics : array_like, shape (N or 1, 4, M), or None
        The thrusters' electrics of the law (:attr:`SimulationResult.electrics`).
    thrust_commanded : numpy.ndarray, shape (N, R, M)
        The recorded commands (N).
    vehicle : int or sequence of int, optional
        One vehicle, some, or every vehicle (default).

    Returns
    -------
    tuple of (str, str, numpy.ndarray) or None
    """
    if actuation not in ("voltage", "current") or electrics is None:
        return None
    one = vehicle is not None and np.ndim(vehicle) == 0
    which = slice(None) if vehicle is None else (int(vehicle) if one else np.asarray(vehicle, dtype=int))
    el = np.asarray(electrics)
    el = el[which] if el.shape[0] > 1 else (el[0] if one else el)   # (N or 1, 4, M) or (4, M)
    u = thrust_commanded[which]                          # (N, R, M) or (R, M)
    rows = [el[..., k, :][..., None, :] for k in range(4)]   # each broadcast over the records
    drive = voltage_drive if actuation == "voltage" else current_drive
    with np.errstate(invalid="ignore"):
        values = np.asarray(drive(u, *rows)[0], dtype=float)
    values = np.where(np.isfinite(u), values, np.nan)
    return (actuation, "V" if actuation == "voltage" else "A", values)
