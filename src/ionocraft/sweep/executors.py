"""Where the chunks of a sweep run: this process, a local process pool, a Dask cluster.

:func:`pack_sweep` turns a sweep into one payload (cloudpickle: the
vehicle file and parameter values, spec, metrics and model) and
:func:`evaluate_chunk` evaluates design ids of it, batched: the task of
every backend.  :func:`run_pool` runs chunks on local worker processes
(restarting a lost pool for the unfinished chunks), :func:`run_dask` on a
Dask cluster (``dask.distributed``; the workers need ``ionocraft``
installed).

Worker processes are started with the ``forkserver`` method (``spawn``
where it is unavailable), never by forking this process: after the first
chunks have run here, this process may hold threads (the simulation
kernel's, BLAS's, OpenMP's), and forking a process with threads is unsafe.  The server
starts with single-threaded BLAS (the pool uses the cores already), and a
:class:`WorkerPool` asks for its workers from a background thread, so that
this process can compute chunks while a cold server boots (about 0.3 s).

Workers never outlive this process, however it ends (SIGKILL and the OOM
killer included): each :class:`WorkerPool` holds the write end of a pipe
whose read end every worker watches from a thread, and a worker whose pipe
closes (this process is gone, or closed the pool) exits at once.  On Linux
the workers also ask the kernel for SIGKILL when their own parent (the
server) dies (``prctl(PR_SET_PDEATHSIG)``).  With no worker left the server
exits by itself.  Workers ignore SIGINT, SIGTERM and SIGHUP: a stop is this
process's to handle (:mod:`ionocraft.io.signals`), for the whole process
group too (a closed terminal, systemd), and it saves the finished chunks
first.
"""

from __future__ import annotations

import concurrent.futures.process as _cf_process
import ctypes
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import time
import uuid
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import forkserver

import cloudpickle
import numpy as np

from ..errors import IonocraftError
from ..io.allocator import tune_allocator
from ..model.vehicle import vehicle_from_spec
from .metrics import DesignBatch, compute_metrics
from .storage import SweepError

__all__ = ["pack_sweep", "evaluate_chunk", "run_pool", "run_dask", "start_pool_server", "WorkerPool"]

_WORKER_CACHE = {}


def dask_client_class():
    """``distributed.Client``, or a one-line :class:`~ionocraft.sweep.storage.SweepError` saying how to install Dask.

    Dask is an optional extra (``pip install 'ionocraft[dask]'``): only runs
    on a cluster (``--scheduler``, ``client=``) need it.

    Returns
    -------
    type
    """
    try:
        from distributed import Client
    except ImportError:
        raise SweepError("--scheduler needs Dask, which is not installed: pip install 'ionocraft[dask]' "
                         "(without --scheduler the sweep runs on local worker processes)") from None
    return Client


def pack_sweep(vehicle, spec, metrics, model):
    """The sweep as one task payload for :func:`evaluate_chunk`: ``(token, cloudpickle bytes)``.

    Parameters
    ----------
    vehicle : Vehicle
        The base vehicle (its file and parameter values travel, not the object).
    spec : SweepSpec
        The designs.
    metrics : sequence of Metric
        The metrics (cloudpickle: metrics registered in a script travel too).
    model : str
        Dynamic model of the linearization-based metrics.

    Returns
    -------
    tuple
        ``(token, bytes)``; the token keys each worker's cache of the unpacked sweep.
    """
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
        ``(token, bytes)`` as made by :func:`pack_sweep`: the vehicle file, base
        parameter values, spec, metrics and model (cloudpickle).
    ids : array_like of int
        Design ids to evaluate.

    Returns
    -------
    dict
        ``design_id`` (int array), ``values`` (n x parameters), ``columns``
        (metric column arrays) and ``status`` (list of str).
    """
    vehicle, spec, metrics, model = _unpack(payload)
    ids = np.asarray(ids, dtype=np.int64)
    values = spec.design_values(ids)
    batch = DesignBatch(vehicle, spec.parameter_names, values, ids, model)
    columns, status = compute_metrics(batch, metrics)
    return {"design_id": ids, "values": values, "columns": columns, "status": status}


#: Signals a worker ignores: a stop is the parent's to handle (it saves the finished chunks first).
_PARENT_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
#: ``prctl`` option: the signal this process gets when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


def _parent_death_signal():
    """Linux: ask for SIGKILL when this process's parent dies; False where it cannot be asked."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):        # pragma: no cover
        return False


def _watch_lifeline(lifeline):
    """Block until the pipe from the process that owns the pool closes, then end this worker at once."""
    try:
        while True:
            lifeline.recv_bytes()
    except (EOFError, OSError):
        pass
    os._exit(1)


def _die_with_parent(lifeline, owner):
    """Make this worker exit when the process that owns its pool (`owner`, a pid) is gone, however it ended.

    Its parent is the forkserver (or `owner` itself where workers are
    spawned): the kernel's parent-death signal covers the server's death
    (asked only then: under ``spawn`` the parent is a thread of `owner`,
    which may end before `owner` does); the pipe `lifeline`, whose only
    write end `owner` holds, closes when `owner` dies or closes the pool.
    """
    parent = os.getppid()
    if owner is not None and parent != owner and _parent_death_signal() and os.getppid() != parent:
        os._exit(1)                    # the server died before the request took effect
    if lifeline is not None:
        threading.Thread(target=_watch_lifeline, args=(lifeline,), name="ionocraft-lifeline", daemon=True).start()


def _init_worker(payload, threads=1, environ=None, lifeline=None, owner=None):
    global _POOL_PAYLOAD
    for signum in _PARENT_SIGNALS:      # a stop is the parent's to handle (the process group's too)
        signal.signal(signum, signal.SIG_IGN)
    _die_with_parent(lifeline, owner)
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
    tune_allocator()                # freed arrays kept for the next chunk (ionocraft.io.allocator)
    _WORKER_CACHE.clear()
    _unpack(payload)
    _POOL_PAYLOAD = payload


_POOL_PAYLOAD = None


def _pool_task(ids):
    return evaluate_chunk(_POOL_PAYLOAD, ids)


def _pool_ready():
    """The first task of each worker: done as soon as the worker runs."""
    return True


#: Environment of the worker processes' server when it starts (unless already set): single-threaded
#: BLAS.  The pool already uses the cores, and the libraries' threads (OpenBLAS busy-waits) on top
#: of every worker made an analysis sweep on 2 workers and 2 cores twice as slow.
_SERVER_ENVIRONMENT = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _pool_context():
    """A multiprocessing context that never forks this process (it may hold OpenMP threads).

    ``forkserver`` starts one clean server process (by exec) and forks the
    workers from it; it imports only this module (and ``forkserver_preload``, which
    makes it ignore SIGTERM and SIGHUP) in advance.  ``spawn``
    where forkserver is not available.
    """
    try:
        ctx = mp.get_context("forkserver")
        # this module, and one that makes the server ignore the process group's SIGTERM and SIGHUP
        ctx.set_forkserver_preload([__name__, f"{__package__}.forkserver_preload"])
    except ValueError:          # pragma: no cover - platforms without forkserver
        ctx = mp.get_context("spawn")
    return ctx


def start_pool_server():
    """Start the server the local worker processes are forked from, if it is not running.

    It boots (a new interpreter importing ionocraft, about 0.3 s) while this
    process goes on, so calling this as soon as a sweep will use a process
    pool hides that time; :func:`run_pool` calls it in any case.  The server
    and so the workers start with single-threaded BLAS (the environment
    variables of ``_SERVER_ENVIRONMENT`` that are not already set); this
    process's environment is left as it was.  Nothing happens where the
    ``forkserver`` start method does not exist.
    """
    ctx = _pool_context()
    if ctx.get_start_method() != "forkserver":      # pragma: no cover
        return
    added = [k for k in _SERVER_ENVIRONMENT if k not in os.environ]
    # The server and the resource tracker it starts are exec'd with this thread's signal mask: SIGHUP blocked
    # there (a closed terminal signals the whole group) leaves the stop to this process, which saves the
    # finished chunks; the tracker ignores SIGINT and SIGTERM itself, the server all three (forkserver_preload).
    # Blocked here, a SIGHUP meanwhile is only delayed, not lost.
    hup = [signal.SIGHUP] if hasattr(signal, "SIGHUP") and hasattr(signal, "pthread_sigmask") else []
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, hup) if hup else None
    try:
        for k in added:
            os.environ[k] = _SERVER_ENVIRONMENT[k]
        forkserver.ensure_running()
    finally:
        for k in added:
            os.environ.pop(k, None)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)


class WorkerPool:
    """Local worker processes for one sweep, started in the background.

    Creating it returns at once: a thread asks the server (see
    :func:`start_pool_server`) for the `nproc` workers, which blocks while
    the server boots, so this process can compute meanwhile.
    :meth:`running` says when the first worker has started.  Give it to
    :func:`run_pool`, or :meth:`close` it when it is not used.

    Parameters
    ----------
    payload : tuple
        From :func:`pack_sweep`.
    nproc : int
        Worker processes.
    """

    def __init__(self, payload, nproc):
        self.nproc = int(nproc)
        threads = max(1, (os.cpu_count() or 1) // self.nproc)
        start_pool_server()
        ctx = _pool_context()
        # the workers watch the read end; only this process holds the write end (closed with the pool, or
        # by the kernel when this process dies): see _die_with_parent
        self._lifeline, self._lifeline_w = ctx.Pipe(duplex=False)
        self.executor = ProcessPoolExecutor(max_workers=self.nproc, mp_context=ctx, initializer=_init_worker,
                                            initargs=(payload, threads, dict(os.environ), self._lifeline,
                                                      os.getpid()))
        self._started = []
        self._thread = threading.Thread(target=self._start, name="ionocraft-pool-start", daemon=True)
        self._thread.start()

    def _start(self):
        try:
            for _ in range(self.nproc):
                self._started.append(self.executor.submit(_pool_ready))
        except (BrokenProcessPool, RuntimeError):      # broken, or closed meanwhile: run_pool sees it
            pass

    def running(self):
        """True once a worker process runs (or the pool failed to start one)."""
        started = list(self._started)
        return any(f.done() for f in started) or (not self._thread.is_alive() and len(started) < self.nproc)

    def wait_started(self):
        """Wait until every worker has been asked for (the server has booted)."""
        self._thread.join()

    def close(self, wait=True):
        """Stop the workers (cancelling what they have not started).

        With ``wait=False`` (an interrupted sweep, an unused pool) the
        workers end at once, in the middle of a chunk too; else once their
        chunks are done.
        """
        self.executor.shutdown(wait=wait, cancel_futures=True)
        if not wait:
            _forget_exit_wakeup(self.executor)
        for end in (self._lifeline_w, self._lifeline):       # the workers still running exit now
            try:
                end.close()
            except OSError:          # pragma: no cover
                pass


def _forget_exit_wakeup(executor):
    """Keep Python's exit from waking a process pool that is closing by itself (a CPython 3.11 race).

    At exit ``concurrent.futures.process._python_exit`` writes to each
    pool's wake-up pipe without the pool's lock, while the pool's manager
    thread, ending after ``shutdown(wait=False)``, may close that pipe: the
    write then fails with EBADF and Python prints a traceback after the
    interrupted sweep's one line (seen in 1 of 3 runs of the SIGHUP test).
    A pool shut down without waiting needs no wake-up: its entry is dropped.
    """
    thread = getattr(executor, "_executor_manager_thread", None)
    wakeups = getattr(_cf_process, "_threads_wakeups", None)
    if thread is not None and hasattr(wakeups, "pop"):
        wakeups.pop(thread, None)


def run_pool(payload, chunks, handle, nproc, retries=2, local=False, pool=None):
    """Run chunks on a local process pool; a lost pool is restarted for the unfinished chunks.

    Parameters
    ----------
    payload : tuple
        From :func:`pack_sweep`.
    chunks : list of numpy.ndarray
        Design ids of each chunk.
    handle : callable
        ``handle(result)`` for each finished chunk (in this process, in the
        order they finish).
    nproc : int
        Worker processes.
    retries : int, optional
        New pools started for the chunks of a lost one (default 2).
    local : bool, optional
        Compute chunks in this process too (the last ones, with
        :func:`evaluate_chunk`) until the first worker process runs, so
        that the workers' start (forked from a server that may still be
        booting) is not idle time.  Default False: every chunk runs in a
        worker.
    pool : WorkerPool, optional
        Workers started beforehand (with `nproc` processes) for the first
        attempt; closed here.

    Returns
    -------
    lost : list of numpy.ndarray
        Chunks still not computed.
    errors : list of str
        Why (at most five).
    """

    pending = list(chunks)
    errors = []
    for _attempt in range(retries + 1):
        if not pending:
            break
        failed = []
        queue = list(pending)
        if pool is None:
            pool = WorkerPool(payload, nproc)
        futures = {}
        broken = False
        try:
            while local and queue and not pool.running():
                handle(evaluate_chunk(payload, queue.pop()))      # from the end: the workers take the front
            pool.wait_started()
            executor = pool.executor
            while futures or (queue and not broken):
                while queue and not broken and len(futures) < 2 * nproc:
                    try:
                        fut = executor.submit(_pool_task, queue[0])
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
            pool.close(wait=False)
            raise
        pool.close()
        pool = None
        pending = failed
    return pending, errors[:5]


#: Designs a Dask task evaluates between two checks that its client still wants the result (each batch
#: is one batched evaluation: batches of 256 made a chunk of 6,250 designs 1.9 times as slow as one
#: evaluation of it; per design, batches of 8,192 cost 0.9-1.1 times those of 16,384 and 0.7 times
#: those of 2,048; a batch is about 0.15 s of a worker's time, the longest a stopped client's task goes on).
DASK_BATCH = 8192
#: Seconds of a worker's time a batch aims at, and the first batch's size (designs) that measures the rate:
#: a metric that costs a thousand times more per design (``closed_loop``: a simulation each) is cut into
#: batches of the same seconds, not of the same designs (a batch of 8,192 such designs went on 6 s after
#: its client was killed).
DASK_BATCH_SECONDS = 0.15
DASK_FIRST_BATCH = 256


class _Abandoned(Exception):
    """A Dask task whose client is gone (or cancelled it): it stops between two batches."""


def _dask_still_wanted():
    """On a Dask worker: a function telling whether the running task is still wanted; None elsewhere."""
    try:
        from distributed import get_worker

        worker = get_worker()
        key = worker.get_current_task()
    except (ImportError, ValueError, AttributeError, KeyError):
        return None

    def wanted():
        ts = worker.state.tasks.get(key)
        return ts is not None and ts.state not in ("cancelled", "released", "forgotten")

    return wanted


_DASK_WORKER = {"prepared": False}


def _prepare_dask_worker():
    """A Dask worker's process, at its first sweep chunk: the allocator kept for reuse, as the pool's workers.

    The batched analysis makes and frees many arrays of 0.1-10 MB per chunk
    (:mod:`ionocraft.io.allocator`); Dask's nanny even starts its workers with
    ``MALLOC_TRIM_THRESHOLD_=65536``, which returns freed memory at once.  A
    process that evaluates sweep chunks is one of the engine's workers, so its
    allocator is tuned as theirs are (the pool's in :func:`_init_worker`).
    """
    if not _DASK_WORKER["prepared"]:
        _DASK_WORKER["prepared"] = True
        tune_allocator()


def _dask_chunk(payload, ids):
    """:func:`evaluate_chunk` on a Dask worker, in batches of :data:`DASK_BATCH` designs.

    Between two batches the task checks that the scheduler still wants it:
    when its client dies (or cancels it), the scheduler releases the task,
    and it stops instead of computing the rest of its chunk for nobody.
    """
    _prepare_dask_worker()
    ids = np.asarray(ids, dtype=np.int64)
    wanted = _dask_still_wanted() if ids.size > DASK_FIRST_BATCH else None
    if wanted is None:
        return evaluate_chunk(payload, ids)
    parts = []
    a, size = 0, DASK_FIRST_BATCH
    while a < ids.size:
        if parts and not wanted():
            raise _Abandoned(f"designs {int(ids[a])}..: the client no longer wants this chunk")
        start = time.perf_counter()
        parts.append(evaluate_chunk(payload, ids[a:a + size]))
        seconds = time.perf_counter() - start
        a += size
        # the next batch: about DASK_BATCH_SECONDS at the rate this one measured, at most DASK_BATCH designs
        per_design = seconds / max(1, parts[-1]["design_id"].size)
        size = int(min(DASK_BATCH, max(64, DASK_BATCH_SECONDS / per_design if per_design > 0 else DASK_BATCH)))
    return join_chunks(parts)


def join_chunks(chunks):
    """Chunk results (:func:`evaluate_chunk`) as one, in the order given."""
    if len(chunks) == 1:
        return chunks[0]
    return {"design_id": np.concatenate([c["design_id"] for c in chunks]),
            "values": np.concatenate([c["values"] for c in chunks]),
            "columns": {k: np.concatenate([c["columns"][k] for c in chunks]) for k in chunks[0]["columns"]},
            "status": [x for c in chunks for x in c["status"]]}


def run_dask(client, payload, chunks, handle, n_workers):
    """Run chunks on a Dask cluster, at most ``2 n_workers + 2`` in flight; a lost task is reported, not retried.

    Nothing is left running on the cluster when this process stops: on
    Ctrl-C (SIGTERM, SIGHUP) the futures are cancelled; when it dies
    (SIGKILL), the scheduler releases the futures of the lost client, and a
    task already running stops at its next batch (:func:`_dask_chunk`).
    Another client's ``--resume`` then computes what is missing.

    Parameters
    ----------
    client : dask.distributed.Client
        The cluster.
    payload : tuple
        From :func:`pack_sweep` (scattered to every worker once).
    chunks : list of numpy.ndarray
        Design ids of each chunk.
    handle : callable
        ``handle(result)`` for each finished chunk.
    n_workers : int
        Workers of the cluster.

    Returns
    -------
    lost : list of numpy.ndarray
        Chunks not computed (a lost worker or a failed task).
    errors : list of str
        Why (at most five).
    """
    from distributed import as_completed

    (data,) = client.scatter([payload], broadcast=True, hash=False)
    queue = list(chunks)
    limit = 2 * n_workers + 2
    futures = {}

    def submit():
        ids = queue.pop(0)
        fut = client.submit(_dask_chunk, data, ids, pure=False)
        futures[fut] = ids
        return fut

    # (as_completed(with_results=True) gathers concurrently: distributed 2026.11 then failed an assertion in
    # its reads of a 100,000-design sweep and hung; each result is asked for as its task ends instead)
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
