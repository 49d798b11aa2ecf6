"""Run a sweep: chunks of designs, local processes or a Dask cluster, streaming output, resume.

:func:`run_sweep` splits the designs of a :class:`~ionocraft.sweep.spec.SweepSpec`
that are not yet in the output into chunks and evaluates each chunk with
:func:`evaluate_chunk` (batched metrics over the whole chunk at once):

* in this process (``workers=1``, or when there is only one chunk);
* in a local process pool using every core (default, no setup);
* on a Dask cluster (``client=`` a ``dask.distributed.Client``, or
  ``scheduler=`` its address).  The workers need ``ionocraft`` installed;
  the metrics travel with the task (cloudpickle), so metrics registered in
  the caller's script work there too.

Each chunk is written as soon as it finishes, with the parameters of every
design, its stable ``design_id`` and its ``status`` (``ok`` or
``failed: reason``):

* ``.csv``: rows are appended to the output file and flushed to disk;
* ``.parquet``: each chunk is a small Parquet file in ``OUT.parts/``,
  written atomically (a Parquet file is only readable once closed).

Every output carries its provenance (:mod:`ionocraft.io.outputs`): the CSV
starts with a ``# ionocraft provenance: {...}`` comment line (read it with
``pandas.read_csv(path, comment="#")``), Parquet files hold it in their
schema metadata (key ``ionocraft_provenance``); :func:`read_provenance`
returns it.  It names the version, command, vehicle (file hash, every
parameter value, overrides), model, seed, grid and samples, metrics and
column units.

When every design is done the output is rewritten sorted by
``design_id`` with each design exactly once (atomically) and the parts are
removed.  An interrupted sweep (Ctrl-C, a killed process or worker) leaves
what was done on disk; ``resume=True`` checks that the file belongs to the
same sweep -- same columns, the same parameter values for every design id
it holds, and the same provenance (vehicle file, every parameter value,
model, seed, spec, metrics, ionocraft version) -- and computes only the
missing designs; a file of another run is refused with the first
difference.  A torn last CSV line (a process killed while writing) is
dropped and recomputed.

Worker processes are started with the ``forkserver`` method (``spawn``
where it is unavailable), never by forking this process: after the first
chunks have run here, this process holds OpenMP threads (numba's parallel
kernels), and forking a process that uses OpenMP is unsafe.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import time
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import IonocraftError, ParameterError

__all__ = ["run_sweep", "sweep_provenance", "SweepResult", "SweepError", "SweepInterrupted", "evaluate_chunk", "read_results",
           "read_provenance", "output_format", "default_chunk_size", "DEFAULT_METRICS", "RESERVED_COLUMNS"]

#: Metrics computed when none are named.
DEFAULT_METRICS = ("hover_feasible", "controllability_rank", "hover_power_factor")

#: Columns every output has besides the parameters and metrics.
RESERVED_COLUMNS = ("design_id", "status")


class SweepError(IonocraftError):
    """A sweep cannot start or continue (bad output path, a file from another sweep, ...)."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep, raised after the finished chunks are saved.

    Attributes
    ----------
    n_saved : int
        Designs in the output (from this and earlier runs).
    n_designs : int
        Designs in the sweep.
    path : str or None
        Where the saved designs are: the output file (CSV), or its
        ``FILE.parquet.parts/`` folder (Parquet) until the sweep completes.
    """

    def __init__(self, n_saved, n_designs, path):
        super().__init__(f"interrupted: {n_saved} of {n_designs} designs saved")
        self.n_saved, self.n_designs, self.path = n_saved, n_designs, path


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Summary of :func:`run_sweep`.

    Attributes
    ----------
    path : str or None
        The output file (None for an in-memory sweep).
    n_designs : int
        Designs in the sweep.
    n_computed : int
        Designs computed in this run.
    n_resumed : int
        Designs already in the output when the run started.
    n_failed : int
        Designs whose status is not ``ok`` (in the whole output).
    n_missing : int
        Designs still missing (a worker was lost); 0 when complete.
    elapsed : float
        Wall time of this run (s).
    columns : list of str
        Output columns, in order.
    backend : str
        ``'serial'``, ``'processes (N)'`` or ``'dask (ADDRESS)'``.
    errors : list of str
        Why chunks were lost (empty when complete).
    provenance : dict
        What produced the output (see :mod:`ionocraft.io.outputs`).
    """

    path: str | None
    n_designs: int
    n_computed: int
    n_resumed: int
    n_failed: int
    n_missing: int
    elapsed: float
    columns: list
    backend: str
    errors: list = field(default_factory=list)
    provenance: dict = field(default_factory=dict, repr=False)
    _data: dict | None = field(default=None, repr=False)

    @property
    def complete(self):
        """True when every design is in the output."""
        return self.n_missing == 0

    @property
    def rate(self):
        """Designs computed per second in this run."""
        return self.n_computed / self.elapsed if self.elapsed > 0 else float("nan")

    def data(self):
        """The results as a dict of column name to NumPy array (see :func:`read_results`)."""
        if self._data is not None:
            return self._data
        return read_results(self.path)

    def to_dict(self):
        """JSON-ready summary."""
        return {"path": self.path, "n_designs": self.n_designs, "n_computed": self.n_computed,
                "n_resumed": self.n_resumed, "n_failed": self.n_failed, "n_missing": self.n_missing,
                "complete": self.complete, "elapsed_s": self.elapsed, "designs_per_s": self.rate,
                "columns": list(self.columns), "backend": self.backend, "errors": list(self.errors),
                "provenance": self.provenance}


# --------------------------------------------------------------------------- evaluation (worker side)

_WORKER_CACHE = {}


def _pack(vehicle, spec, metrics, model):
    import cloudpickle

    token = uuid.uuid4().hex
    blob = cloudpickle.dumps({"spec_file": _plain(vehicle.spec), "values": vehicle.defining_values,
                              "source": vehicle.source, "sweep": spec, "metrics": list(metrics),
                              "model": model})
    return (token, blob)


def _plain(obj):
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    return obj


def _unpack(payload):
    token, blob = payload
    if token not in _WORKER_CACHE:
        import pickle

        from ..model.vehicle import vehicle_from_spec

        data = pickle.loads(blob)
        vehicle = vehicle_from_spec(data["spec_file"], data["values"], source=data["source"])
        if len(_WORKER_CACHE) > 8:
            _WORKER_CACHE.clear()
        _WORKER_CACHE[token] = (vehicle, data["sweep"], data["metrics"], data["model"])
    return _WORKER_CACHE[token]


def evaluate_chunk(payload, ids):
    """Evaluate the designs `ids` of a packed sweep (the task each worker runs).

    Parameters
    ----------
    payload : tuple
        ``(token, bytes)`` as made by the engine: the vehicle file, base
        parameter values, spec, metrics and model (cloudpickle).
    ids : array_like of int
        Design ids to evaluate.

    Returns
    -------
    dict
        ``design_id`` (int array), ``values`` (n x parameters), ``columns``
        (metric column arrays) and ``status`` (list of str).
    """
    from .metrics import DesignBatch, compute_metrics

    vehicle, spec, metrics, model = _unpack(payload)
    ids = np.asarray(ids, dtype=np.int64)
    values = spec.design_values(ids)
    batch = DesignBatch(vehicle, spec.parameter_names, values, ids, model)
    columns, status = compute_metrics(batch, metrics)
    return {"design_id": ids, "values": values, "columns": columns, "status": status}


def _init_worker(payload, threads=1, environ=None):
    global _POOL_PAYLOAD
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)    # Ctrl-C is the parent's to handle
    if environ is not None:
        # The forkserver was started once, with the environment of that moment: give the worker
        # the parent's environment of now, as a forked worker would have.
        os.environ.clear()
        os.environ.update(environ)
    # The pool already uses the cores: each worker's compiled (numba) loops get
    # their share of threads instead of oversubscribing the machine.
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    if "numba" in sys.modules:
        try:
            sys.modules["numba"].set_num_threads(min(threads, sys.modules["numba"].config.NUMBA_NUM_THREADS))
        except (ValueError, AttributeError):
            pass
    _WORKER_CACHE.clear()
    _unpack(payload)
    _POOL_PAYLOAD = payload


_POOL_PAYLOAD = None


def _pool_task(ids):
    return evaluate_chunk(_POOL_PAYLOAD, ids)


# --------------------------------------------------------------------------- output

def output_format(path):
    """``'csv'`` or ``'parquet'`` from a path's extension.

    Parameters
    ----------
    path : str or os.PathLike

    Raises
    ------
    SweepError
        For any other extension.

    >>> output_format("designs.parquet")
    'parquet'
    """
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".csv":
        return "csv"
    if ext in (".parquet", ".pq"):
        return "parquet"
    raise SweepError(f"--out {os.fspath(path)!r}: unsupported extension {ext or '(none)'!r}; "
                     "use .csv or .parquet")


def _format_cell(value, dtype):
    if dtype == "str":
        return "" if value is None else str(value)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if dtype == "bool":
        return "True" if value else "False"
    if dtype == "int":
        return str(int(value))
    return repr(float(value))


def _chunk_rows(chunk, schema):
    """Rows (lists of str) of a chunk, in schema order."""
    n = len(chunk["design_id"])
    cols = []
    for name, dtype, source in schema:
        if source == "id":
            cols.append([str(int(v)) for v in chunk["design_id"]])
        elif source == "param":
            cols.append([repr(float(v)) for v in chunk["values"][:, _param_index(schema, name)]])
        elif source == "status":
            cols.append(list(chunk["status"]))
        else:
            arr = chunk["columns"][name]
            cols.append([_format_cell(v if dtype == "str" else float(v), dtype) for v in arr])
    return [[c[i] for c in cols] for i in range(n)]


def _param_index(schema, name):
    params = [s[0] for s in schema if s[2] == "param"]
    return params.index(name)


def _arrow_table(chunk, schema):
    import pyarrow as pa

    arrays, names = [], []
    params = [s[0] for s in schema if s[2] == "param"]
    for name, dtype, source in schema:
        if source == "id":
            arr = pa.array(np.asarray(chunk["design_id"], dtype=np.int64))
        elif source == "param":
            arr = pa.array(chunk["values"][:, params.index(name)].astype(float))
        elif source == "status":
            arr = pa.array(list(chunk["status"]), type=pa.string())
        else:
            values = chunk["columns"][name]
            if dtype == "str":
                arr = pa.array(list(values), type=pa.string())
            else:
                v = np.asarray(values, dtype=float)
                mask = np.isnan(v)
                if dtype == "int":
                    arr = pa.array(np.where(mask, 0, v).astype(np.int64), mask=mask, type=pa.int64())
                elif dtype == "bool":
                    arr = pa.array(np.where(mask, 0, v).astype(bool), mask=mask, type=pa.bool_())
                else:
                    arr = pa.array(v, mask=mask, type=pa.float64())
        arrays.append(arr)
        names.append(name)
    return pa.Table.from_arrays(arrays, names=names)


def _with_provenance(table, record):
    from ..io.outputs import PROVENANCE_KEY, provenance_json

    if record is None:
        return table
    meta = dict(table.schema.metadata or {})
    meta[PROVENANCE_KEY.encode()] = provenance_json(record).encode()
    return table.replace_schema_metadata(meta)


def _atomic(path, write):
    from ..io.outputs import atomic_write

    atomic_write(path, write)


class _Store:
    """Streaming output with resume (CSV appended in place; Parquet as parts), with provenance.

    Nothing is created on disk before the first chunk is written, so a sweep
    that fails before computing anything leaves no file behind.
    """

    def __init__(self, path, schema, spec, resume, overwrite, record=None):
        self.path = os.fspath(path)
        self.format = output_format(self.path)
        self.schema = schema
        self.names = [s[0] for s in schema]
        self.spec = spec
        self.record = record
        self.parts = self.path + ".parts"
        if resume and overwrite:
            raise SweepError("resume and overwrite exclude each other: resume completes the existing output, "
                             "overwrite replaces it")
        from ..io.outputs import check_output_path

        try:
            check_output_path(self.path, "--out")
        except ParameterError as exc:
            raise SweepError(str(exc)) from None
        exists = os.path.exists(self.path) or os.path.isdir(self.parts)
        if exists and not resume and not overwrite:
            raise SweepError(f"{self.path} already exists; resume it to compute only the missing designs "
                             "(--resume, resume=True in Python) or replace it (--overwrite, overwrite=True)")
        self._replace = bool(exists and overwrite)
        self.done = self._existing() if (resume and exists) else np.zeros(0, dtype=np.int64)
        self.resumed = bool(resume and exists)
        self._fh = None
        self.n_written = 0

    # ----- provenance
    def _check_provenance(self, old, where):
        from ..io.outputs import provenance_difference

        if self.record is None:
            return
        diff = provenance_difference(old, self.record)
        if diff is not None:
            raise SweepError(f"{where} was written by a different run: {diff}; use another --out, or "
                             "--overwrite to replace it")

    def _resumed_record(self, old):
        """The record to keep in the file: the first run's, with this run appended to ``resumed``."""
        if old is None:
            return self.record
        rec = dict(old)
        rec["resumed"] = list(old.get("resumed", [])) + [
            {k: self.record.get(k) for k in ("command", "created_utc")}]
        return rec

    # ----- reading what is there
    def _check_header(self, names, where):
        if list(names) != self.names:
            raise SweepError(f"{where} has columns {', '.join(names)}; this sweep writes "
                             f"{', '.join(self.names)}: it is not the same sweep (use the same metrics "
                             "and parameters, or another --out)")

    def _check_values(self, ids, values, where):
        if ids.size == 0:
            return
        if ids.min() < 0 or ids.max() >= self.spec.n_designs:
            raise SweepError(f"{where} has design ids outside 0..{self.spec.n_designs - 1}: "
                             "it is not the same sweep")
        expected = self.spec.design_values(ids)
        same = np.isclose(values, expected, rtol=1e-12, atol=0.0) | (np.isnan(values) & np.isnan(expected))
        if not same.all():
            i, j = np.argwhere(~same)[0]
            name = self.spec.parameter_names[j]
            raise SweepError(f"{where} was written by a different sweep: design {ids[i]} has {name} = "
                             f"{values[i, j]:.12g} there but {expected[i, j]:.12g} in this sweep "
                             "(use the same --grid/--sample/--samples/--seed, or another --out)")

    def _existing(self):
        params = self.spec.parameter_names
        if self.format == "csv":
            return self._existing_csv(params)
        return self._existing_parquet(params)

    def _existing_csv(self, params):
        from ..io.outputs import read_csv_provenance

        with open(self.path, "rb") as fh:
            data = fh.read()
        if not data.endswith(b"\n"):          # a torn last line: drop it
            cut = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        text = data.decode("utf-8")
        lines = text.splitlines(keepends=True)
        comments = 0
        while comments < len(lines) and lines[comments].startswith("#"):
            comments += 1
        reader = csv.reader(io.StringIO("".join(lines[comments:])))
        try:
            header = next(reader)
        except StopIteration:
            raise SweepError(f"{self.path} is empty or has no header: it is not a sweep output; use "
                             "--overwrite to replace it") from None
        self._check_header(header, self.path)
        ids, values = [], []
        k = len(params)
        for row in reader:
            if len(row) != len(self.names):
                raise SweepError(f"{self.path}: a row has {len(row)} fields, expected {len(self.names)}")
            try:
                ids.append(int(row[0]))
                values.append([float(x) for x in row[1:1 + k]])
            except ValueError:
                raise SweepError(f"{self.path}: row {row[:1]} is not a sweep result row") from None
        ids = np.asarray(ids, dtype=np.int64)
        self._check_values(ids, np.asarray(values, dtype=float).reshape(len(ids), k), self.path)
        old = read_csv_provenance(self.path)
        self._check_provenance(old, self.path)
        self.record = self._resumed_record(old)
        return np.unique(ids)

    def _parquet_files(self):
        files = []
        if os.path.exists(self.path):
            files.append(self.path)
        if os.path.isdir(self.parts):
            files += sorted(os.path.join(self.parts, f) for f in os.listdir(self.parts)
                            if f.endswith(".parquet") and not f.startswith("."))
        return files

    def _existing_parquet(self, params):
        import pyarrow.parquet as pq

        ids_all = []
        old = None
        for f in self._parquet_files():
            try:
                schema = pq.read_schema(f)
            except (OSError, ValueError) as exc:
                if f == self.path:
                    raise SweepError(f"{f} is not a readable Parquet file: {exc}") from None
                os.unlink(f)                 # a part that never got complete: recompute it
                continue
            self._check_header(schema.names, f)
            try:
                table = pq.read_table(f, columns=["design_id", *params])
            except (OSError, ValueError) as exc:
                if f == self.path:
                    raise SweepError(f"{f} is not a readable Parquet file: {exc}") from None
                os.unlink(f)                 # a part that never got complete: recompute it
                continue
            ids = table.column("design_id").to_numpy()
            values = np.stack([table.column(p).to_numpy() for p in params], axis=1) if params \
                else np.zeros((ids.size, 0))
            self._check_values(ids, values, f)
            rec = _parquet_provenance(schema)
            self._check_provenance(rec, f)
            old = old or rec
            ids_all.append(ids)
        self.record = self._resumed_record(old)
        return np.unique(np.concatenate(ids_all)) if ids_all else np.zeros(0, dtype=np.int64)

    # ----- writing
    def _open(self):
        """Create the output on the first write (replacing an old one with overwrite)."""
        from ..io.outputs import csv_provenance_lines

        if self._replace:
            if os.path.exists(self.path):
                os.unlink(self.path)
            shutil.rmtree(self.parts, ignore_errors=True)
            self._replace = False
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if self.format == "csv":
            if not os.path.exists(self.path):
                with open(self.path, "w", newline="") as fh:
                    if self.record is not None:
                        fh.write(csv_provenance_lines(self.record))
                    csv.writer(fh, lineterminator="\n").writerow(self.names)
                    fh.flush()
                    os.fsync(fh.fileno())
            self._fh = open(self.path, "a", newline="")
        else:
            os.makedirs(self.parts, exist_ok=True)

    def write(self, chunk):
        if self._fh is None and (self.format == "csv" or not os.path.isdir(self.parts) or self._replace):
            self._open()
        if self.format == "csv":
            buf = io.StringIO()
            csv.writer(buf, lineterminator="\n").writerows(_chunk_rows(chunk, self.schema))
            self._fh.write(buf.getvalue())
            self._fh.flush()
            os.fsync(self._fh.fileno())
        else:
            import pyarrow.parquet as pq

            table = _with_provenance(_arrow_table(chunk, self.schema), self.record)
            first = int(chunk["design_id"][0]) if len(chunk["design_id"]) else 0
            final = os.path.join(self.parts, f"part-{first:012d}-{uuid.uuid4().hex[:8]}.parquet")
            tmp = os.path.join(self.parts, "." + os.path.basename(final))
            pq.write_table(table, tmp)
            os.replace(tmp, final)
        self.n_written += len(chunk["design_id"])

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finalize(self):
        """Rewrite the output sorted by design id, each design once; return the number failed."""
        self.close()
        if self._replace or not (os.path.exists(self.path) or os.path.isdir(self.parts)):
            self.write(_empty_chunk(self.schema))        # a sweep of zero designs still gets its file
            self.close()
        if self.format == "csv":
            return self._finalize_csv()
        return self._finalize_parquet()

    def _finalize_csv(self):
        from ..io.outputs import csv_provenance_lines

        with open(self.path, newline="") as fh:
            lines = fh.readlines()
        body = [line for line in lines if not line.startswith("#")]
        reader = csv.reader(io.StringIO("".join(body)))
        header = next(reader)
        rows = {}
        for row in reader:
            rows.setdefault(int(row[0]), row)
        order = sorted(rows)
        status_at = header.index("status")

        def write(tmp):
            with open(tmp, "w", newline="") as fh:
                if self.record is not None:
                    fh.write(csv_provenance_lines(self.record))
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(header)
                w.writerows(rows[i] for i in order)

        _atomic(self.path, write)
        return sum(1 for i in order if rows[i][status_at] != "ok")

    def _finalize_parquet(self):
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = self._parquet_files()
        tables = [pq.read_table(f) for f in files]
        table = pa.concat_tables(tables) if tables else _arrow_table(_empty_chunk(self.schema), self.schema)
        ids = table.column("design_id").to_numpy()
        _, first = np.unique(ids, return_index=True)     # sorted ids, first occurrence of each
        table = _with_provenance(table.take(pa.array(first)).replace_schema_metadata(None), self.record)
        _atomic(self.path, lambda tmp: pq.write_table(table, tmp))
        shutil.rmtree(self.parts, ignore_errors=True)
        status = table.column("status").to_pylist()
        return sum(1 for s in status if s != "ok")


def _parquet_provenance(schema):
    from ..io.outputs import PROVENANCE_KEY

    raw = (schema.metadata or {}).get(PROVENANCE_KEY.encode())
    if raw is None:
        return None
    try:
        return json.loads(raw.decode())
    except ValueError:
        return None


def read_provenance(path):
    """The provenance record of a sweep output (CSV or Parquet), or None if it has none.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict or None
        See :func:`ionocraft.io.outputs.provenance`.
    """
    path = os.fspath(path)
    if output_format(path) == "parquet":
        import pyarrow.parquet as pq

        return _parquet_provenance(pq.read_schema(path))
    from ..io.outputs import read_csv_provenance

    return read_csv_provenance(path)


def _empty_chunk(schema):
    params = [s for s in schema if s[2] == "param"]
    return {"design_id": np.zeros(0, dtype=np.int64), "values": np.zeros((0, len(params))),
            "columns": {s[0]: np.zeros(0) for s in schema if s[2] == "metric"}, "status": []}


def read_results(path):
    """Read a sweep output (CSV or Parquet) into NumPy arrays.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict of str to numpy.ndarray
        ``design_id`` as int64; numeric columns (parameters, metrics;
        booleans as 0/1) as float64 with NaN where missing; text columns
        (``status``) as object arrays.
    """
    path = os.fspath(path)
    if output_format(path) == "parquet":
        import pyarrow.parquet as pq
        import pyarrow.types as pt

        table = pq.read_table(path)
        out = {}
        for name in table.column_names:
            col = table.column(name)
            if name == "design_id":
                out[name] = col.to_numpy().astype(np.int64)
            elif pt.is_string(col.type) or pt.is_large_string(col.type):
                out[name] = np.array(col.to_pylist(), dtype=object)
            else:
                vals = col.to_pylist()
                out[name] = np.array([np.nan if v is None else float(v) for v in vals], dtype=float)
        return out
    with open(path, newline="") as fh:
        reader = csv.reader(line for line in fh if not line.startswith("#"))
        header = next(reader)
        rows = list(reader)
    out = {}
    for j, name in enumerate(header):
        cells = [r[j] for r in rows]
        if name == "design_id":
            out[name] = np.array([int(c) for c in cells], dtype=np.int64)
            continue
        try:
            out[name] = np.array([_csv_number(c) for c in cells], dtype=float)
        except ValueError:
            out[name] = np.array(cells, dtype=object)
    return out


def _csv_number(cell):
    if cell == "":
        return np.nan
    if cell == "True":
        return 1.0
    if cell == "False":
        return 0.0
    return float(cell)


# --------------------------------------------------------------------------- driver

#: With the default workers, a sweep whose rest would take less than this (s) in one process stays there.
_SERIAL_SECONDS = 3.0


def default_chunk_size(n_designs, n_workers):
    """Chunk size: about eight chunks per worker (to balance the load), between 1 and 10,000 designs.

    Parameters
    ----------
    n_designs : int
        Designs to compute.
    n_workers : int
        Workers that share them.

    >>> default_chunk_size(100_000, 2)
    6250
    >>> default_chunk_size(50, 2)
    4
    """
    return int(max(1, min(10_000, math.ceil(n_designs / (8 * max(1, n_workers))))))


def _schema(spec, metrics):
    schema = [("design_id", "int", "id")]
    schema += [(p, "float", "param") for p in spec.parameter_names]
    seen = set(RESERVED_COLUMNS) | set(spec.parameter_names)
    for m in metrics:
        for col, dtype in m.columns:
            if col in seen:
                what = "a parameter" if col in spec.parameter_names else "another column"
                raise SweepError(f"metric {m.name!r} writes column {col!r}, which is {what}'s name")
            seen.add(col)
            schema.append((col, dtype, "metric"))
    schema.append(("status", "str", "status"))
    return schema


def _check_spec(vehicle, spec):
    params = vehicle.parameters
    for name in spec.parameter_names:
        if name not in params:
            raise ParameterError(f"unknown parameter {name!r}; this vehicle's parameters are: "
                                 f"{', '.join(params) or '(none)'}")


def _chunks(missing, size):
    return [missing[i:i + size] for i in range(0, missing.size, size)]


def sweep_provenance(vehicle, spec, metrics, model, call=None):
    """The provenance record of a sweep (see :mod:`ionocraft.io.outputs`).

    Parameters
    ----------
    vehicle : Vehicle
    spec : SweepSpec
    metrics : sequence of Metric
    model : str
    call : str, optional

    Returns
    -------
    dict
    """
    from ..io.outputs import provenance
    from .metrics import column_units

    every = column_units(vehicle, metrics)
    columns = set(spec.parameter_names) | {c for m in metrics for c in m.column_names}
    units = {name: unit for name, unit in every.items() if name in columns}
    spec_dict = spec.identity()
    return provenance("sweep", vehicle=vehicle, model=model, seed=spec.seed, call=call,
                      settings={"spec": spec_dict, "metrics": [m.name for m in metrics], "units": units})


#: Designs in each of the two probe chunks that time a sweep before it is committed to.
_PROBE = 16


def run_sweep(vehicle, spec, metrics=DEFAULT_METRICS, out=None, *, resume=False, overwrite=False,
              workers=None, client=None, scheduler=None, chunk_size=None, model="paper", progress=False,
              allow_long=False):
    """Evaluate metrics over every design of a sweep.

    Parameters
    ----------
    vehicle : Vehicle or str
        The base vehicle (a preset name or file path is loaded).
    spec : SweepSpec
        The designs (see :mod:`ionocraft.sweep.spec`).
    metrics : str or sequence, optional
        Metric names (comma-separated string or list; names or column
        names, see :mod:`ionocraft.sweep.metrics`) or :class:`Metric`
        objects.  Default :data:`DEFAULT_METRICS`.
    out : str or os.PathLike, optional
        Output file, ``.csv`` or ``.parquet`` (missing folders are created).
        Without it the results are kept in memory (``result.data()``).
    resume : bool, optional
        Complete an existing output of the same sweep: only missing designs
        are computed.  A file of another run (other vehicle file, parameter
        values, model, seed, spec, metrics or version) is refused.
    overwrite : bool, optional
        Replace an existing output.  Without `resume` or `overwrite` an
        existing output is an error (nothing is lost by accident); both
        together are an error.
    workers : int, optional
        Local worker processes; default every core.  1 runs in this process.
    client : dask.distributed.Client, optional
        Run the chunks on this Dask cluster.
    scheduler : str, optional
        Address of a Dask scheduler to connect to (instead of `client`).
    chunk_size : int, optional
        Designs per chunk (default :func:`default_chunk_size`).
    model : {'paper', 'rigid_body'}, optional
        Dynamic model of the linearization-based metrics.
    progress : bool or None, optional
        Show a progress bar on stderr: True, False (default), or None to
        show it when the sweep is expected to take more than a few seconds.
    allow_long : bool, optional
        Run a sweep estimated (from two small timed probe chunks) to take
        longer than :data:`ionocraft.io.progress.LONG_SECONDS`; without it such
        a sweep stops after the probes (which are saved) with the estimate.

    Returns
    -------
    SweepResult

    Raises
    ------
    IonocraftError
        Bad metrics, parameters, output path, an output from another run,
        or a sweep too large (:class:`~ionocraft.errors.WorkTooLargeError`).
    KeyboardInterrupt
        On Ctrl-C, after what was computed has been saved.
    """
    from ..model.dynamics import check_model
    from ..io.progress import check_work, progress_bar
    from ..model.vehicle import Vehicle, load_vehicle
    from .metrics import resolve_metrics

    check_model(model)
    if not isinstance(vehicle, Vehicle):
        vehicle = load_vehicle(vehicle)
    metric_list = resolve_metrics(metrics)
    _check_spec(vehicle, spec)
    schema = _schema(spec, metric_list)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise SweepError(f"--workers must be a whole number >= 1, got {workers!r}")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer))
                                   or chunk_size < 1):
        raise SweepError(f"--chunk-size must be a whole number >= 1, got {chunk_size!r}")
    if (client is not None or scheduler is not None) and workers is not None:
        raise SweepError("--workers is for the local process pool; a Dask cluster brings its own workers")
    if client is not None and scheduler is not None:
        raise SweepError("give a Dask client or a scheduler address, not both")
    record = sweep_provenance(vehicle, spec, metric_list, model, call="ionocraft.sweep.run_sweep")
    if out is None:     # everything stays in memory: about three copies of every value
        check_work(f"a sweep of {spec.n_designs:,} designs kept in memory",
                   nbytes=3 * 8.0 * spec.n_designs * len(schema), hint="give an output file (out=...)")
    start = time.perf_counter()
    own_client = None
    store = _Store(out, schema, spec, resume, overwrite, record) if out is not None else None
    if store is not None:
        record = store.record
    if client is None and scheduler is not None:     # connect after the output is checked
        from distributed import Client

        try:
            own_client = client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot connect to the Dask scheduler at {scheduler!r}: {exc}") from None
    done = store.done if store is not None else np.zeros(0, dtype=np.int64)
    all_ids = np.arange(spec.n_designs, dtype=np.int64)
    missing = np.setdiff1d(all_ids, done, assume_unique=True) if done.size else all_ids
    n_workers = (workers or os.cpu_count() or 1) if client is None else None
    memory = []
    state = {"bar": None, "done": int(done.size)}

    def handle(chunk):
        if store is not None:
            store.write(chunk)
        else:
            memory.append(chunk)
        state["done"] += len(chunk["design_id"])
        if state["bar"] is not None:
            state["bar"].update(len(chunk["design_id"]))

    def open_bar(expected_seconds):
        if state["bar"] is None and missing.size:
            state["bar"] = progress_bar(spec.n_designs, "sweep", unit="design", show=progress,
                                        expected_seconds=expected_seconds, initial=state["done"])

    payload = _pack(vehicle, spec, metric_list, model)
    lost, errors = [], []
    backend = "serial"
    try:
        queue = missing
        # Probes, here and before anything is written: a warm-up chunk, then two chunks of different
        # sizes that give the cost per chunk and per design.  A sweep estimated far too long is refused
        # with nothing written, and the bar appears only for sweeps that take a while.
        probes, timings = [], []
        if chunk_size is None or chunk_size > _PROBE:
            for n in (_PROBE, _PROBE, 8 * _PROBE):
                if queue.size <= n:
                    break
                t0 = time.perf_counter()
                probes.append(evaluate_chunk(payload, queue[:n]))
                timings.append((n, time.perf_counter() - t0))
                queue = queue[n:]
        per_design = None
        if timings:
            n_last, t_last = timings[-1]
            per_design, per_chunk = t_last / n_last, 0.0
            if len(timings) == 3:
                (n1, t1), (n2, t2) = timings[1], timings[2]
                per_design = max((t2 - t1) / (n2 - n1), t2 / n2 / 10)
                per_chunk = max(t1 - per_design * n1, 0.0)
            if client is not None:
                parallel = max(1, len(client.scheduler_info().get("workers", {})))
            else:
                parallel = max(1, min(n_workers, os.cpu_count() or 1))
            size = chunk_size or default_chunk_size(queue.size, parallel)
            estimate = (per_design * queue.size + per_chunk * math.ceil(queue.size / size)) / parallel
            check_work(f"this sweep ({queue.size:,} designs at about {1e3 * per_design:.2g} ms each on "
                       f"{parallel} worker{'s' if parallel > 1 else ''})", seconds=estimate,
                       allow_long=allow_long, hint="use fewer designs or a Dask cluster; nothing was written")
            open_bar(estimate)
        else:
            open_bar(None)
        for chunk in probes:
            handle(chunk)
        if queue.size:
            if client is not None:
                nw = max(1, len(client.scheduler_info().get("workers", {})))
                size = chunk_size or default_chunk_size(queue.size, nw)
                backend = f"dask ({client.scheduler.address})"
                lost, errors = _run_dask(client, payload, _chunks(queue, size), handle, nw)
            else:
                size = chunk_size or default_chunk_size(queue.size, n_workers)
                chunks = _chunks(queue, size)
                if workers is None and n_workers > 1 and len(chunks) > 1:
                    # Automatic: chunks run here while the rest would take less time than starting
                    # worker processes.
                    rate = per_design
                    while chunks:
                        if rate is not None and rate * sum(len(c) for c in chunks) <= _SERIAL_SECONDS:
                            n_workers = 1
                            break
                        if rate is not None:
                            break
                        t0 = time.perf_counter()
                        handle(evaluate_chunk(payload, chunks[0]))
                        rate = (time.perf_counter() - t0) / len(chunks[0])
                        chunks = chunks[1:]
                    if len(chunks) <= 1:
                        n_workers = 1
                if n_workers == 1 or len(chunks) <= 1:
                    for ids in chunks:
                        handle(evaluate_chunk(payload, ids))
                else:
                    nproc = min(n_workers, len(chunks))
                    backend = f"processes ({nproc})"
                    lost, errors = _run_pool(payload, chunks, handle, nproc)
    except KeyboardInterrupt:
        if store is not None:
            store.close()
        if state["bar"] is not None:
            state["bar"].close()
        where = None
        if store is not None:
            where = store.parts + os.sep if store.format == "parquet" and os.path.isdir(store.parts) else store.path
        raise SweepInterrupted(state["done"], spec.n_designs, where) from None
    finally:
        if own_client is not None:
            own_client.close()
        if store is not None:
            store.close()
    if state["bar"] is not None:
        state["bar"].close()
    n_lost = int(sum(len(c) for c in lost))
    n_computed = int(missing.size) - n_lost
    if store is not None:
        n_failed = store.finalize() if n_lost == 0 else _count_failed_partial(store)
        path = store.path
        data = None
    else:
        path = None
        data = _assemble(memory, schema)
        n_failed = int(sum(1 for s in data["status"] if s != "ok"))
    return SweepResult(path=path, n_designs=spec.n_designs, n_computed=n_computed, n_resumed=int(done.size),
                       n_failed=n_failed, n_missing=n_lost, elapsed=time.perf_counter() - start,
                       columns=[s[0] for s in schema], backend=backend, errors=errors, provenance=record,
                       _data=data)


def _count_failed_partial(store):
    try:
        if store.format == "csv":
            data = read_results(store.path)
            return int(sum(1 for s in data["status"] if s != "ok"))
        import pyarrow.parquet as pq

        return int(sum(sum(1 for s in pq.read_table(f, columns=["status"]).column("status").to_pylist()
                           if s != "ok") for f in store._parquet_files()))
    except (OSError, ValueError, KeyError):
        return -1


def _assemble(chunks, schema):
    params = [s[0] for s in schema if s[2] == "param"]
    if chunks:
        ids = np.concatenate([c["design_id"] for c in chunks])
        order = np.argsort(ids, kind="stable")
    else:
        ids, order = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=int)
    out = {"design_id": ids[order]}
    for j, p in enumerate(params):
        out[p] = np.concatenate([c["values"][:, j] for c in chunks])[order] if chunks else np.zeros(0)
    for name, dtype, source in schema:
        if source == "metric":
            out[name] = (np.concatenate([np.asarray(c["columns"][name]) for c in chunks])[order]
                         if chunks else np.zeros(0))
    out["status"] = (np.array([s for c in chunks for s in c["status"]], dtype=object)[order]
                     if chunks else np.zeros(0, dtype=object))
    return out


def _pool_context():
    """A multiprocessing context that never forks this process (it may hold OpenMP threads).

    ``forkserver`` starts one clean server process (by exec) and forks the
    workers from it; it imports only this module in advance.  ``spawn``
    where forkserver is not available.
    """
    import multiprocessing as mp

    try:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
    except ValueError:          # pragma: no cover - platforms without forkserver
        ctx = mp.get_context("spawn")
    return ctx


def _run_pool(payload, chunks, handle, nproc, retries=2):
    """Run chunks on a process pool; a lost pool is restarted for the unfinished chunks."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = list(chunks)
    errors = []
    for _attempt in range(retries + 1):
        if not pending:
            break
        failed = []
        queue = list(pending)
        threads = max(1, (os.cpu_count() or 1) // nproc)
        pool = ProcessPoolExecutor(max_workers=nproc, mp_context=_pool_context(), initializer=_init_worker,
                                   initargs=(payload, threads, dict(os.environ)))
        futures = {}
        broken = False
        try:
            while futures or (queue and not broken):
                while queue and not broken and len(futures) < 2 * nproc:
                    try:
                        fut = pool.submit(_pool_task, queue[0])
                    except BrokenProcessPool:
                        broken = True
                        break
                    futures[fut] = queue.pop(0)
                if not futures:
                    break
                finished, _ = wait(list(futures), return_when=FIRST_COMPLETED)
                for fut in finished:
                    ids = futures.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool as exc:
                        broken = True
                        failed.append(ids)
                        errors.append(f"worker process lost ({exc})")
                        continue
                    handle(result)
            failed.extend(queue)           # not started on a broken pool: retry on a new one
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        pending = failed
    return pending, errors[:5]


def _run_dask(client, payload, chunks, handle, n_workers):
    from distributed import as_completed

    (data,) = client.scatter([payload], broadcast=True, hash=False)
    queue = list(chunks)
    limit = 2 * n_workers + 2
    futures = {}

    def submit():
        ids = queue.pop(0)
        fut = client.submit(evaluate_chunk, data, ids, pure=False)
        futures[fut] = ids
        return fut

    ac = as_completed([submit() for _ in range(min(limit, len(queue)))])
    lost, errors = [], []
    try:
        for fut in ac:
            ids = futures.pop(fut)
            try:
                result = fut.result()
            except (KeyboardInterrupt, IonocraftError):
                raise
            except Exception as exc:      # a lost worker (KilledWorker) or a failed task
                lost.append(ids)
                errors.append(f"Dask task failed: {type(exc).__name__}: {exc}"[:300])
                result = None
            if result is not None:
                handle(result)
            fut.release()
            if queue:
                ac.add(submit())
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        raise
    return lost, errors[:5]
