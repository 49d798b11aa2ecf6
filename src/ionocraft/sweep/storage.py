"""Sweep output on disk: CSV and Parquet, written chunk by chunk, read back, resumed.

:class:`SweepStore` streams the chunks of :func:`ionocraft.sweep.engine.run_sweep`
to its output with the sweep's provenance (:mod:`ionocraft.io.outputs`):

* ``.csv``: rows are appended to the output file and flushed to disk; the
  file starts with a ``# ionocraft provenance: {...}`` comment line (read it
  with ``pandas.read_csv(path, comment="#")``);
* ``.parquet``: each chunk is a small Parquet file in ``OUT.parts/``,
  written atomically (a Parquet file is only readable once closed), plainly
  (no compression, dictionaries or statistics: it is rewritten at the end),
  the provenance in the schema metadata (key ``ionocraft_provenance``).

On resume it checks that an existing output belongs to the same sweep (same
columns, the same parameter values for every design id it holds, the same
provenance) and reports the design ids it holds; a torn last CSV line (a
process killed while writing) is dropped.  When every design is done
:meth:`SweepStore.finalize` rewrites the output sorted by ``design_id``
with each design exactly once (atomically) and removes the parts (the
parts written by this run are taken from memory, and parts that are
disjoint ranges of design ids are joined without a sort).

:func:`read_results` and :func:`read_provenance` read a finished output.

>>> output_format("designs.csv")
'csv'
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import uuid

import numpy as np

from ..errors import IonocraftError, ParameterError
from ..io.outputs import (
    PROVENANCE_KEY,
    atomic_write,
    check_output_path,
    csv_provenance_lines,
    provenance_difference,
    provenance_json,
    read_csv_provenance,
)

__all__ = ["SweepStore", "SweepError", "output_format", "read_results", "read_provenance"]


class SweepError(IonocraftError):
    """A sweep cannot start or continue (bad output path, a file from another sweep, ...)."""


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
    if record is None:
        return table
    meta = dict(table.schema.metadata or {})
    meta[PROVENANCE_KEY.encode()] = provenance_json(record).encode()
    return table.replace_schema_metadata(meta)


class SweepStore:
    """Streaming output with resume (CSV appended in place; Parquet as parts), with provenance.

    Nothing is created on disk before the first chunk is written, so a sweep
    that fails before computing anything leaves no file behind.

    Parameters
    ----------
    path : str or os.PathLike
        The output, ``.csv`` or ``.parquet``.
    schema : list of (name, dtype, source)
        The columns (see :func:`ionocraft.sweep.engine.run_sweep`).
    spec : SweepSpec
        The sweep, to check the parameter values of an existing output.
    resume, overwrite : bool
        Complete, or replace, an existing output (not both).
    record : dict, optional
        Provenance of this run; after a resume, :attr:`record` is the first
        run's with this one appended to ``resumed``.

    Attributes
    ----------
    done : numpy.ndarray of int64
        Design ids already in the output (resume).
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
        self._tables = {}           # Parquet parts written by this run: path -> (table, designs failed)

    # ----- provenance
    def _check_provenance(self, old, where):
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

            table = _arrow_table(chunk, self.schema)
            first = int(chunk["design_id"][0]) if len(chunk["design_id"]) else 0
            final = os.path.join(self.parts, f"part-{first:012d}-{uuid.uuid4().hex[:8]}.parquet")
            tmp = os.path.join(self.parts, "." + os.path.basename(final))
            # parts are rewritten into the output at the end: written plainly (no compression,
            # dictionaries or statistics), about half the time, and kept here for finalize
            pq.write_table(_with_provenance(table, self.record), tmp, compression="none", use_dictionary=False,
                           write_statistics=False)
            os.replace(tmp, final)
            self._tables[final] = (table, sum(1 for x in chunk["status"] if x != "ok"))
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

        atomic_write(self.path, write)
        return sum(1 for i in order if rows[i][status_at] != "ok")

    def _finalize_parquet(self):
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = self._parquet_files()
        tables, failed = [], []
        for f in files:
            table, n_failed = self._tables.get(f) or (pq.ParquetFile(f).read().replace_schema_metadata(None), None)
            tables.append(table)
            failed.append(n_failed)
        # Usually the parts are disjoint ranges of design ids: in the order of their first id they are
        # the sorted output as they stand.  Otherwise (a resumed sweep that computed a design again)
        # the first occurrence of each id, in file order, is kept.
        order = sorted((i for i, t in enumerate(tables) if t.num_rows),
                       key=lambda i: tables[i].column("design_id")[0].as_py())
        table = (pa.concat_tables([tables[i] for i in order]) if order
                 else _arrow_table(_empty_chunk(self.schema), self.schema))
        ids = table.column("design_id").to_numpy()
        if ids.size > 1 and not np.all(ids[1:] > ids[:-1]):
            table = pa.concat_tables(tables)
            _, first = np.unique(table.column("design_id").to_numpy(), return_index=True)
            table = table.take(pa.array(first))
            failed = [None]
        table = _with_provenance(table, self.record)
        atomic_write(self.path, lambda tmp: pq.write_table(table, tmp))
        shutil.rmtree(self.parts, ignore_errors=True)
        self._tables.clear()
        if all(n is not None for n in failed):
            return int(sum(failed))
        status = table.column("status").to_pylist()
        return sum(1 for s in status if s != "ok")

    def count_failed(self):
        """Designs whose status is not ``ok`` in what is on disk (an incomplete sweep); -1 if unreadable."""
        try:
            if self.format == "csv":
                data = read_results(self.path)
                return int(sum(1 for s in data["status"] if s != "ok"))
            import pyarrow.parquet as pq

            return int(sum(sum(1 for s in pq.read_table(f, columns=["status"]).column("status").to_pylist()
                               if s != "ok") for f in self._parquet_files()))
        except (OSError, ValueError, KeyError):
            return -1


def _parquet_provenance(schema):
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
