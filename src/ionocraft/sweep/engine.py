"""Run a sweep: chunks of designs, local processes or a Dask cluster, streaming output, resume.

:func:`run_sweep` splits the designs of a :class:`~ionocraft.sweep.spec.SweepSpec`
that are not yet in the output into chunks and evaluates each chunk with
:func:`~ionocraft.sweep.executors.evaluate_chunk` (batched metrics over the
whole chunk at once):

* in this process (``workers=1``, or when there is only one chunk);
* in a local process pool using every core (default, no setup);
* on a Dask cluster (``client=`` a ``dask.distributed.Client``, or
  ``scheduler=`` its address).  The workers need ``ionocraft`` installed;
  the metrics travel with the task (cloudpickle), so metrics registered in
  the caller's script work there too.

(:mod:`ionocraft.sweep.executors`.)  With ``workers`` given, the worker
processes are asked for first: the probe chunks, and further chunks until
a worker runs, are computed here while they start.  Each chunk is written
as soon as it finishes (:mod:`ionocraft.sweep.storage`; the probes as one
part), with the parameters of every
design, its stable ``design_id`` and its ``status`` (``ok`` or
``failed: reason``):

* ``.csv``: rows are appended to the output file and flushed to disk;
* ``.parquet``: each chunk is a small Parquet file in ``OUT.parts/``,
  written atomically (a Parquet file is only readable once closed).

Every output carries its provenance (:mod:`ionocraft.io.outputs`): the CSV
starts with a ``# ionocraft provenance: {...}`` comment line (read it with
``pandas.read_csv(path, comment="#")``), Parquet files hold it in their
schema metadata (key ``ionocraft_provenance``);
:func:`~ionocraft.sweep.storage.read_provenance` returns it.  It names the
version, command, vehicle (file hash, every parameter value, overrides),
model, seed, grid and samples, metrics and column units.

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
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.display import RichDisplay
from ..io.outputs import provenance
from ..io.progress import check_work, progress_bar
from ..io.reprs import compact_repr
from ..io.signals import critical, on_hard_stop
from ..model.dynamics import check_model
from ..model.vehicle import Vehicle, load_vehicle
from .executors import (
    WorkerPool,
    dask_client_class,
    evaluate_chunk,
    join_chunks,
    pack_sweep,
    run_dask,
    run_pool,
)
from .metrics import column_units, resolve_metrics
from .spec import DEFAULT_METRICS
from .storage import SweepError, SweepStore, read_results

__all__ = ["run_sweep", "sweep_provenance", "SweepResult", "SweepInterrupted", "default_chunk_size", "dask_chunk_size",
           "RESERVED_COLUMNS", "probe_ids"]

#: Metrics computed when none are named.

#: Columns every output has besides the parameters and metrics.
RESERVED_COLUMNS = ("design_id", "status")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, SIGHUP: :mod:`ionocraft.io.signals`) during a sweep, raised after the finished chunks are saved.

    Attributes
    ----------
    n_saved : int
        Designs in the output (from this and earlier runs).
    n_designs : int
        Designs in the sweep.
    path : str or None
        Where the saved designs are: the output file (CSV), or its
        ``FILE.parquet.parts/`` folder (Parquet) until the sweep completes.
    signum : int
        The signal that stopped it (``signal.SIGINT`` for Ctrl-C).
    """

    def __init__(self, n_saved, n_designs, path, signum=signal.SIGINT):
        super().__init__(f"interrupted: {n_saved} of {n_designs} designs saved")
        self.n_saved, self.n_designs, self.path = n_saved, n_designs, path
        self.signum = int(signum)


@dataclass(frozen=True, eq=False)
class SweepResult(RichDisplay):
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

    __repr__ = compact_repr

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

    def _display_title(self):
        return f"sweep of {self.n_designs:,} designs ({self.backend})"

    def _display_rows(self):
        return [("designs computed", self.n_computed, ""), ("resumed from the file", self.n_resumed, ""),
                ("failed (status column says why)", self.n_failed, ""), ("missing", self.n_missing, ""),
                ("elapsed", self.elapsed, "s"), ("rate", self.rate, "designs/s"), ("columns", list(self.columns), ""),
                ("file", self.path, "")]

    @property
    def complete(self):
        """True when every design is in the output."""
        return self.n_missing == 0

    @property
    def rate(self):
        """Designs computed per second in this run."""
        return self.n_computed / self.elapsed if self.elapsed > 0 else float("nan")

    def data(self):
        """The results as a dict of column name to NumPy array (see :func:`~ionocraft.sweep.storage.read_results`)."""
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


#: Seconds of a worker's work that a Dask task aims at (:func:`dask_chunk_size`): the scheduler's cost per
#: task (about 50 ms of a worker's time on a loaded 2-core machine, docs/scale.md) stays a few percent of it.
DASK_TASK_SECONDS = 1.0
#: Largest Dask chunk (designs): a worker evaluates it in batches (executors.DASK_BATCH), and its result
#: (about 110 bytes a design for the analysis metrics) travels to the client in one message.
DASK_CHUNK_MAX = 100_000


def dask_chunk_size(n_designs, n_workers, per_design=None):
    """Chunk size on a Dask cluster: about :data:`DASK_TASK_SECONDS` of a worker's work, four chunks per worker at least.

    A Dask task costs the scheduler and the worker a round trip (about
    50 ms of a worker's time here under load, a few ms idle), where a local
    pool's task costs a pipe write: the chunks are larger than
    :func:`default_chunk_size`'s, as long as every worker still gets four
    (so the last chunks do not leave workers idle), and never smaller than
    it.

    Parameters
    ----------
    n_designs : int
        Designs to compute.
    n_workers : int
        Workers of the cluster.
    per_design : float, optional
        Seconds of one design (the engine's probe chunks); default: the
        size that gives every worker four chunks.

    Returns
    -------
    int

    >>> dask_chunk_size(100_000, 2, 1.5e-5)
    12500
    >>> dask_chunk_size(10**9, 100, 1.5e-5)
    66667
    """
    base = default_chunk_size(n_designs, n_workers)
    most = max(base, math.ceil(n_designs / (4 * max(1, n_workers))))
    want = most if not per_design or per_design <= 0 else math.ceil(DASK_TASK_SECONDS / per_design)
    return int(min(DASK_CHUNK_MAX, max(base, min(most, want))))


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
    every = column_units(vehicle, metrics)
    columns = set(spec.parameter_names) | {c for m in metrics for c in m.column_names}
    units = {name: unit for name, unit in every.items() if name in columns}
    spec_dict = spec.identity()
    return provenance("sweep", vehicle=vehicle, model=model, seed=spec.seed, call=call,
                      settings={"spec": spec_dict, "metrics": [m.name for m in metrics], "units": units})


#: Designs in each of the two probe chunks that time a sweep before it is committed to.
_PROBE = 16


def probe_ids(queue, sizes, shape=None, seed=0):
    """The design ids of the probe chunks that time a sweep: a spread over the whole grid.

    Each probe is a Latin hypercube sample of the design grid `shape`
    (seeded: the same every run): every axis is cut into as many equal
    stretches as the probe has designs, and each stretch holds one design of
    the probe.  So every probe samples each axis evenly, whatever the order
    of the axes, and the estimate does not depend on the order of the grids.
    Designs not in `queue` (done by an earlier run) or already probed are
    replaced by designs drawn at random from the rest of the queue.  Probes
    stop at the first one that would leave no design after it (as many as
    fit, in order).

    Parameters
    ----------
    queue : numpy.ndarray of int
        Design ids still to compute.
    sizes : sequence of int
        Designs in each probe.
    shape : tuple of int, optional
        The design grid (design ids are its C-order flat indices); default
        ``(max(queue) + 1,)``.
    seed : int, optional
        Seed of the draws.

    Returns
    -------
    list of numpy.ndarray
        Sorted design ids of each probe.

    >>> [p.tolist() for p in probe_ids(np.arange(100), (2, 2), shape=(10, 10))]
    [[10, 59], [39, 82]]
    >>> probe_ids(np.arange(2), (2, 2))
    []
    """
    queue = np.sort(np.asarray(queue, dtype=np.int64))
    if shape is None:
        shape = (int(queue[-1]) + 1 if queue.size else 0,)
    rng = np.random.default_rng(seed)
    used, left, out = set(), queue.size, []
    for n in sizes:
        if left <= n:
            break
        # one design in each of n equal stretches of every axis, the stretches matched at random
        coords = [np.minimum(((rng.permutation(n) + rng.random(n)) * length / n).astype(np.int64), length - 1)
                  for length in shape]
        flat = np.ravel_multi_index(coords, shape) if len(shape) > 1 else coords[0]
        at = np.minimum(np.searchsorted(queue, flat), queue.size - 1)
        ids = []
        for i in flat[queue[at] == flat].tolist():
            if i not in used:
                used.add(i)
                ids.append(i)
        while len(ids) < n:                 # fill from the rest of the queue
            i = int(queue[rng.integers(queue.size)])
            if i not in used:
                used.add(i)
                ids.append(i)
        out.append(np.sort(np.array(ids, dtype=np.int64)))
        left -= n
    return out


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
        names, see :mod:`ionocraft.sweep.metrics`) or :class:`~ionocraft.sweep.metrics.Metric`
        objects.  Default :data:`~ionocraft.sweep.spec.DEFAULT_METRICS`.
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
        Designs per chunk (default :func:`default_chunk_size`; on a Dask cluster :func:`dask_chunk_size`).
    model : {'paper', 'rigid_body'}, optional
        Dynamic model of the linearization-based metrics.
    progress : bool or None, optional
        Show a progress bar on stderr: True, False (default), or None to
        show it when the sweep is expected to take more than a few seconds.
    allow_long : bool, optional
        Run a sweep estimated (from small timed probe chunks spread over the
        whole grid, :func:`probe_ids`) to take longer than
        :data:`ionocraft.io.progress.LONG_SECONDS`; without it such a sweep
        stops after the probes with the estimate, nothing written.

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
    if scheduler is not None:
        dask_client_class()           # before anything is written: one line if Dask is not installed
    record = sweep_provenance(vehicle, spec, metric_list, model, call="ionocraft.sweep.run_sweep")
    if out is None:     # everything stays in memory: about three copies of every value
        check_work(f"a sweep of {spec.n_designs:,} designs kept in memory",
                   nbytes=3 * 8.0 * spec.n_designs * len(schema), hint="give an output file (out=...)")
    start = time.perf_counter()
    own_client = None
    store = SweepStore(out, schema, spec, resume, overwrite, record) if out is not None else None
    if store is not None:
        record = store.record
    if client is None and scheduler is not None:     # connect after the output is checked
        Client = dask_client_class()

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
            with critical():         # a stop requested meanwhile waits for the chunk's rows (ionocraft.io.signals)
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

    payload = pack_sweep(vehicle, spec, metric_list, model)
    # Worker processes asked for now boot (~0.3 s for a cold server) while the probes, and the
    # chunks after them until a worker runs, are computed here.
    early = None
    if client is None and workers is not None and workers > 1 and missing.size > 10 * _PROBE:
        early = WorkerPool(payload, workers)
    lost, errors = [], []
    backend = "serial"

    def interrupted(signum=signal.SIGINT):
        where = None
        if store is not None:
            where = store.parts + os.sep if store.format == "parquet" and os.path.isdir(store.parts) else store.path
        return SweepInterrupted(state["done"], spec.n_designs, where, signum)

    hard_stop = on_hard_stop(interrupted)
    hard_stop.__enter__()
    try:
        queue = missing
        # Probes, here and before anything is written: a warm-up chunk, then two chunks of different
        # sizes that give the cost per chunk and per design.  A sweep estimated far too long is refused
        # with nothing written, and the bar appears only for sweeps that take a while.
        # The probed designs are a spread over the whole grid (a Latin hypercube each: probe_ids), not
        # its first designs: a design's cost varies over the grid (an infeasible hover is not simulated),
        # and the first designs would make the estimate depend on the order of the grids.
        probes, timings = [], []
        if chunk_size is None or chunk_size > _PROBE:
            for ids in probe_ids(queue, (_PROBE, _PROBE, 8 * _PROBE), shape=(*spec.grid_shape, spec.n_samples)):
                t0 = time.perf_counter()
                probes.append(evaluate_chunk(payload, ids))
                timings.append((ids.size, time.perf_counter() - t0))
            if probes:
                queue = queue[~np.isin(queue, np.concatenate([p["design_id"] for p in probes]))]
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
            size = chunk_size or (dask_chunk_size(queue.size, parallel, per_design) if client is not None
                                  else default_chunk_size(queue.size, parallel))
            estimate = (per_design * queue.size + per_chunk * math.ceil(queue.size / size)) / parallel
            check_work(f"this sweep ({queue.size:,} designs at about {1e3 * per_design:.2g} ms each on "
                       f"{parallel} worker{'s' if parallel > 1 else ''})", seconds=estimate,
                       allow_long=allow_long, hint="use fewer designs or a Dask cluster; nothing was written")
            open_bar(estimate)
        else:
            open_bar(None)
        if probes:
            handle(_joined(probes))         # one part for the probes
        if queue.size:
            if client is not None:
                nw = max(1, len(client.scheduler_info().get("workers", {})))
                size = chunk_size or dask_chunk_size(queue.size, nw, per_design)
                backend = f"dask ({client.scheduler.address})"
                lost, errors = run_dask(client, payload, _chunks(queue, size), handle, nw)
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
                    pool, early = early, None
                    if pool is not None and pool.nproc != nproc:
                        pool.close(wait=False)
                        pool = None
                    # the probes ran here: so may the chunks done while the workers start
                    lost, errors = run_pool(payload, chunks, handle, nproc, local=bool(probes), pool=pool)
    except KeyboardInterrupt as exc:        # Ctrl-C, SIGTERM, SIGHUP
        if store is not None:
            store.close()
        if state["bar"] is not None:
            state["bar"].close()
        raise interrupted(getattr(exc, "signum", signal.SIGINT)) from None
    finally:
        hard_stop.__exit__(None, None, None)
        if early is not None:           # started, then not used (a short or refused sweep)
            early.close(wait=False)
        if own_client is not None:
            own_client.close()
        if store is not None:
            store.close()
    if state["bar"] is not None:
        state["bar"].close()
    n_lost = int(sum(len(c) for c in lost))
    n_computed = int(missing.size) - n_lost
    if store is not None:
        n_failed = store.finalize() if n_lost == 0 else store.count_failed()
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


def _joined(chunks):
    """Chunk results (:func:`~ionocraft.sweep.executors.evaluate_chunk`) as one."""
    return join_chunks(chunks)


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
