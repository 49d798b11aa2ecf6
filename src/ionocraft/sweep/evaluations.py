"""Where an optimization's designs are evaluated: this process, or the sweep engine with a file of evaluations.

:func:`~ionocraft.sweep.optimize.optimize_design` and
:func:`~ionocraft.sweep.optimize.pareto_front` evaluate each generation of
the differential evolution as one batch of designs.  By default the batch
runs in this process (:func:`~ionocraft.sweep.metrics.evaluate_designs`).
With an :class:`EngineEvaluator` each batch is a sweep of the sweep engine
(:func:`~ionocraft.sweep.engine.run_sweep`): its chunks run on the local
worker processes or a Dask cluster (``scheduler=``), which pays for
metrics that take long per design (the closed-loop columns simulate each
design), and every evaluated design is appended to a file
(:class:`EvaluationStore`, JSON lines: a provenance record, then one line
per design with its parameter values, metric columns and status).

A resumed run reads that file back: the optimizer is deterministic for a
seed, so it replays the generations already evaluated from the file (no
metric runs again) and goes on where the first run stopped (Ctrl-C, a lost
machine).  A file written for another vehicle, vehicle file, parameter
values, model, metric columns or ionocraft version is refused, as a sweep's
output is.  The numbers are the same bits as in this process: the metrics
are computed row by row by the same batched cores.

>>> import os, tempfile
>>> from ionocraft.model.vehicle import load_vehicle
>>> from ionocraft.sweep.optimize import optimize_design
>>> path = os.path.join(tempfile.mkdtemp(), "evaluations.jsonl")
>>> v = load_vehicle("paper-ehdav")
>>> first = optimize_design(v, {"alpha": (0.0, 1.2)}, "acai", seed=1,
...                         evaluator=EngineEvaluator(v, out=path, workers=1))
>>> again = EngineEvaluator(v, out=path, resume=True, workers=1)
>>> best = optimize_design(v, {"alpha": (0.0, 1.2)}, "acai", seed=1, evaluator=again)
>>> best.parameters == first.parameters, again.n_computed, again.n_read > 0
(True, 0, True)
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from ..errors import ParameterError
from ..io.outputs import check_output_path, provenance, provenance_difference
from ..io.signals import critical
from .engine import run_sweep
from .executors import dask_client_class
from .spec import SampleAxis, SweepSpec
from .storage import SweepError

__all__ = ["EngineEvaluator", "EvaluationStore", "evaluation_provenance"]

#: Smallest default chunk of a generation's sweep (a batch of fewer designs costs about as much as this many).
MIN_CHUNK = 32
#: First key of the file's first line (its provenance record).
RECORD_KEY = "ionocraft_evaluations"


def evaluation_provenance(vehicle, model, call=None):
    """The provenance record of a file of evaluated designs: the vehicle (file and values) and the model.

    The metric columns and varied parameters are on every line; an
    optimization's objective, constraints and seed are not part of it (one
    file serves several optimizations of the same vehicle, e.g. the points
    of a Pareto front).

    Parameters
    ----------
    vehicle : Vehicle
    model : str
    call : str, optional

    Returns
    -------
    dict
    """
    return provenance("design-evaluations", vehicle=vehicle, model=model, call=call,
                      settings={"format": "JSON lines: names, values, columns, status per design"})


class EvaluationStore:
    """A JSON-lines file of evaluated designs, appended to as they are computed, read back to resume.

    Parameters
    ----------
    path : str or os.PathLike
        The file (``.jsonl``); missing folders are created.
    record : dict
        This run's provenance record (:func:`evaluation_provenance`).
    resume : bool, optional
        Read an existing file of the same run first.  Without `resume` or
        `overwrite` an existing file is an error; both together are one.
    overwrite : bool, optional
        Replace an existing file.

    Raises
    ------
    SweepError
        An existing file without resume or overwrite, a file of another
        run, a malformed file.
    """

    def __init__(self, path, record, resume=False, overwrite=False):
        self.path = os.fspath(path)
        self.record = record
        if resume and overwrite:
            raise SweepError("resume and overwrite exclude each other: resume reads the existing evaluations, "
                             "overwrite replaces them")
        if not self.path.endswith(".jsonl"):
            raise SweepError(f"--out {self.path!r}: an optimization writes its evaluated designs as JSON lines: "
                             "give a file ending in .jsonl")
        try:
            check_output_path(self.path, "--out")
        except ParameterError as exc:
            raise SweepError(str(exc)) from None
        exists = os.path.exists(self.path)
        if exists and not resume and not overwrite:
            raise SweepError(f"{self.path} already exists; resume it to reuse its evaluated designs (--resume, "
                             "resume=True in Python) or replace it (--overwrite, overwrite=True)")
        self.rows = {}
        self._complete_bytes = 0        # where appends start in an existing file (after its last complete line)
        if resume and exists:
            self._read()
        self.n_read = len(self.rows)
        self._fh = None
        self._fresh = not (resume and exists)

    def _read(self):
        with open(self.path, "rb") as fh:
            data = fh.read()
        # a crash can leave the last line cut: only complete lines count, and appends start after them
        self._complete_bytes = data.rfind(b"\n") + 1
        lines = data[:self._complete_bytes].decode("utf-8", errors="replace").split("\n")
        if self._complete_bytes == 0:
            lines = [data.decode("utf-8", errors="replace"), ""]
        try:
            head = json.loads(lines[0])
            old = head[RECORD_KEY]
        except (ValueError, KeyError, TypeError, IndexError):
            raise SweepError(f"{self.path} is not a file of evaluated designs (its first line is not an "
                             "ionocraft provenance record); use another --out, or --overwrite") from None
        diff = provenance_difference(old, self.record)
        if diff is not None:
            raise SweepError(f"{self.path} was written by a different run: {diff}; use another --out, or "
                             "--overwrite to replace it")
        for number, line in enumerate(lines[1:-1], start=2):
            try:
                row = json.loads(line)
                if row["status"] not in ("ok", "failed") or not isinstance(row["columns"], dict):
                    raise ValueError("status")
                key = (tuple(row["names"]), np.asarray(row["values"], dtype=float).tobytes())
                self.rows[key] = ({c: (math.nan if v is None else float(v)) for c, v in row["columns"].items()},
                                  row["status"] == "ok")
            except (ValueError, KeyError, TypeError):
                raise SweepError(f"{self.path} line {number} is not an evaluated design; use another --out, or "
                                 "--overwrite") from None

    def lookup(self, names, values):
        """The stored (columns, ok) of a design, or None.

        Parameters
        ----------
        names : tuple of str
        values : numpy.ndarray, shape (len(names),)
        """
        return self.rows.get((tuple(names), np.ascontiguousarray(values, dtype=float).tobytes()))

    def append(self, names, values, columns, ok):
        """Add designs (rows of `values`) with their columns and success flags, and write them (flushed).

        Parameters
        ----------
        names : tuple of str
        values : numpy.ndarray, shape (S, len(names))
        columns : dict of str to numpy.ndarray, shape (S,)
        ok : numpy.ndarray of bool, shape (S,)
        """
        with critical():        # a stop requested meanwhile waits for the lines (ionocraft.io.signals)
            self._append(names, values, columns, ok)

    def _append(self, names, values, columns, ok):
        if self._fh is None:
            if self._fresh:
                os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)   # missing folders
                self._fh = open(self.path, "wb")
                self._fh.write((json.dumps({RECORD_KEY: self.record}, sort_keys=True, allow_nan=False) + "\n")
                               .encode())
            else:               # after the last complete line (a line cut by a crash is dropped)
                self._fh = open(self.path, "r+b")
                self._fh.seek(self._complete_bytes)
                self._fh.truncate()
        for i in range(values.shape[0]):
            row = {c: float(v[i]) for c, v in columns.items()}
            self.rows[(tuple(names), np.ascontiguousarray(values[i], dtype=float).tobytes())] = (row, bool(ok[i]))
            line = {"names": list(names), "values": [float(x) for x in values[i]],
                    "columns": {c: (v if math.isfinite(v) else None) for c, v in row.items()},
                    "status": "ok" if ok[i] else "failed"}
            self._fh.write((json.dumps(line, allow_nan=False) + "\n").encode())
        self._fh.flush()

    def close(self):
        """Close the file (a later append reopens it)."""
        if self._fh is not None:
            self._complete_bytes = self._fh.tell()
            self._fh.close()
            self._fh = None
            self._fresh = False


class EngineEvaluator:
    """Evaluate batches of designs through the sweep engine, optionally kept in a resumable file.

    Pass it as ``evaluator=`` to :func:`~ionocraft.sweep.optimize.optimize_design`
    or :func:`~ionocraft.sweep.optimize.pareto_front`.

    Parameters
    ----------
    vehicle : Vehicle
        The base vehicle of the optimization.
    model : {'paper', 'rigid_body'}, optional
    out : str or os.PathLike, optional
        File of evaluated designs (``.jsonl``, :class:`EvaluationStore`).
    resume, overwrite : bool, optional
        As for :func:`~ionocraft.sweep.engine.run_sweep`.
    workers : int, optional
        Local worker processes (default every core; 1: this process).
    client : dask.distributed.Client, optional
    scheduler : str, optional
        Address of a Dask scheduler.
    chunk_size : int, optional
        Designs per chunk of each generation's sweep; default two chunks per
        worker and at least :data:`MIN_CHUNK` (a generation is small: the
        engine's default for a sweep of its size would cut it into chunks of
        a few designs, each paying the fixed cost of a batch).

    Attributes
    ----------
    n_computed : int
        Designs evaluated by the engine in this run.
    n_read : int
        Designs read from `out` (resume).
    n_from_file : int
        Evaluations answered by designs read from `out`.
    n_repeats : int
        Evaluations answered by designs this run computed in an earlier batch.
    backends : set of str
        Where the engine ran the chunks (``serial``: this process; ``processes (2)``; a Dask cluster).
    """

    def __init__(self, vehicle, model="paper", out=None, resume=False, overwrite=False, workers=None, client=None,
                 scheduler=None, chunk_size=None):
        if client is not None and scheduler is not None:
            raise SweepError("give a Dask client or a scheduler address, not both")
        if (client is not None or scheduler is not None) and workers is not None:
            raise SweepError("--workers is for the local process pool; a Dask cluster brings its own workers")
        if scheduler is not None:
            dask_client_class()         # one line if Dask is not installed, before anything is written
        self.vehicle, self.model = vehicle, model
        self.workers, self.client, self.scheduler, self.chunk_size = workers, client, scheduler, chunk_size
        self.backends = set()
        self.record = evaluation_provenance(vehicle, model, call="ionocraft.sweep.evaluations.EngineEvaluator")
        self.store = EvaluationStore(out, self.record, resume, overwrite) if out is not None else None
        self._own_client = None
        if scheduler is not None:       # one connection for every generation (the engine would connect per sweep)
            try:
                self._own_client = self.client = dask_client_class()(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"cannot connect to the Dask scheduler at {scheduler!r}: {exc}") from None
            self.scheduler = None
        self._memory = {}
        self.n_computed = 0
        self.n_read = self.store.n_read if self.store is not None else 0
        self.n_from_file = self.n_repeats = 0

    def _lookup(self, names, row):
        """(columns, ok, where) of a design evaluated before: 'file' (read from `out`), 'run', or None."""
        key = (tuple(names), row.tobytes())
        if key in self._memory:
            return (*self._memory[key], "run")
        found = self.store.lookup(names, row) if self.store is not None else None
        return None if found is None else (*found, "file")

    def __call__(self, names, values, metrics):
        """Metric columns (dict of (S,)) and ok (S,) of designs (rows of `values`).

        Parameters
        ----------
        names : sequence of str
            The varied parameters (columns of `values`).
        values : array_like, shape (S, len(names))
        metrics : sequence of Metric
        """
        names = tuple(names)
        values = np.ascontiguousarray(np.atleast_2d(np.asarray(values, dtype=float)))
        columns = [c for m in metrics for c in m.column_names]
        found = [self._lookup(names, row) for row in values]
        missing = [i for i, f in enumerate(found) if f is None or any(c not in f[0] for c in columns)]
        todo = set(missing)
        answered = [f[2] for i, f in enumerate(found) if i not in todo]
        self.n_from_file += answered.count("file")
        self.n_repeats += answered.count("run")
        if missing:
            x = values[missing]
            # the batch as a sweep of explicit designs: one sampled axis per parameter, the draws given
            spec = SweepSpec(grids=(), samples=tuple(SampleAxis(n, "uniform", (float(x[:, j].min()),
                                                                               float(x[:, j].max())))
                                                     for j, n in enumerate(names)),
                             n_samples=x.shape[0], seed=0, draws=x)
            chunk = self.chunk_size
            if chunk is None:
                n_workers = self.workers or (8 if (self.client or self.scheduler) else (os.cpu_count() or 1))
                chunk = max(MIN_CHUNK, math.ceil(x.shape[0] / (2 * n_workers)))
            res = run_sweep(self.vehicle, spec, list(metrics), None, workers=self.workers, client=self.client,
                            scheduler=self.scheduler, chunk_size=chunk, model=self.model, allow_long=True)
            self.backends.add(res.backend)
            data = res.data()
            order = np.argsort(np.asarray(data["design_id"]))
            cols = {c: np.asarray(data[c], dtype=float)[order] for c in columns}
            ok = np.asarray([s == "ok" for s in np.asarray(data["status"], dtype=object)[order]], dtype=bool)
            self.n_computed += x.shape[0]
            if self.store is not None:
                self.store.append(names, x, cols, ok)
            for k, i in enumerate(missing):
                found[i] = ({c: float(cols[c][k]) for c in columns}, bool(ok[k]), "run")
                self._memory[(names, values[i].tobytes())] = found[i][:2]
        out = {c: np.array([f[0][c] for f in found], dtype=float) for c in columns}
        return out, np.array([f[1] for f in found], dtype=bool)

    def close(self):
        """Close the file of evaluations and the connection to a Dask scheduler this evaluator opened."""
        if self.store is not None:
            self.store.close()
        if self._own_client is not None:
            self._own_client.close()
            self._own_client = None
