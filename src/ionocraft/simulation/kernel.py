"""Compiled closed-loop simulation kernel (numba).

One kernel simulates N vehicles (N = 1 is the ordinary case) with a
fixed-step RK4.  Vehicles are processed in blocks of up to :data:`BLOCK`
vehicles, shared by threads (the compiled loop releases the GIL; one
thread per core, ``NUMBA_NUM_THREADS``); inside a block every
quantity is an array over the block's vehicles (vehicle index last, the
structure-of-arrays layout), so the per-step arithmetic runs as short
loops over vehicles that the compiler vectorizes.

The loop is compiled per *variant*: block size (one vehicle, or blocks),
model, actuation and whether sensor noise is drawn are compile-time
constants, so a run compiles only the code it executes (the first
``ionocraft simulate`` after install would compile one variant in about 5 s; one
function with every branch took 7.5 s, and the Monte Carlo path's numba
``prange`` loop another 10 s).  Variants are made on first use
(:func:`_runner`) and cached by numba like the rest.  One vehicle with any
option beyond the plain LQR's (allocation, integral action, lag, noise, a
voltage or current actuation, a wrench law) flies its model's *general*
variant, which reads them at run time (:func:`_single_variant`): one
compilation per model instead of one per option set.  A short run of many
vehicles whose batched variant is not compiled yet flies them one by one
through the one-vehicle variant (:data:`BATCH_COMPILE_WORK`,
:data:`BATCH_COMPILE_SECONDS`, :func:`prefer_batched`): the same bits,
sooner than compiling first; a short run of one vehicle whose variant is not
compiled is run by CPython from the same source (:func:`_interpret_instead`:
the same bits again, 1.1 s for the first ``ionocraft simulate`` instead of
5 s of compilation) until such runs have cost a compilation.  The one-vehicle
variant's helpers are inlined by LLVM, the blocks' by numba (whose inlining
lets their loops vectorize, see :data:`LLVM_MEMORY_CHECKS`).  The dynamics are the
package's single model source (:func:`ionocraft.model.dynamics._make_models`,
the ``*_trig`` cores) compiled here: there is no second implementation of
the physics.

Per step and vehicle the control law of :mod:`ionocraft.control.law`
(measured state, state error, ``u = u_ff - K e (+ schedule)``, limits or EHD
supply, thrust mismatch gain), compiled here from its one source
(:func:`~ionocraft.control.law.make_law`), gives the applied thrust; the
body wrench is the allocation times the applied thrust; RK4 advances the
state with the control held over the step (``hold = 0``) or re-evaluated at
every stage (``hold = 1``, continuous feedback).  The controller's arrays
travel as one :class:`~ionocraft.control.law.Controller`, the plant's as one
:class:`Plant`, the outputs as one :class:`Records`.  Their fields are read
once per block or per control call, never inside a loop: reading an array
out of a tuple counts a reference (atomically), and a count shared by the
parallel blocks stalls them; for the same reason the schedule table, shared
by all blocks, is an argument of its own.

An open-loop schedule is a table of thrusts per row, computed by the caller
for the chunk of steps being simulated: with ``hold = 0`` one row per step
(row ``k - step0``, held over the step), with ``hold = 1`` three rows per
step, so that every RK4 stage sees the schedule at its own time
(``t, t + dt/2, t + dt/2, t + dt``: rows ``3 (k - step0) + 0, 1, 1, 2``; the
caller evaluates the first and last just inside the step, so a schedule that
jumps at a step boundary is seen from the correct side) and RK4 keeps its
fourth order on the open-loop maneuver.

The cosines and sines of the Euler angles are evaluated with ``math`` at
global steps that are multiples of :data:`EXACT_TRIG_EVERY` and carried in
between (and into the RK4 stages) by the angle-addition formula with a
9th-order Taylor series of the increment, exact to rounding for increments
up to :data:`SMALL_ANGLE`; larger increments fall back to ``math``.

No fast-math: the vectorized and scalar paths round identically, so a
vehicle simulated alone or in a batch gives the same numbers.

The kernel is five modules: :mod:`~ionocraft.simulation.loop` (the block
loop and its variants), :mod:`~ionocraft.simulation.phases` (each step's
phases: trigonometry, the models' derivatives, the quaternion's
observation, the metrics, the control), :mod:`~ionocraft.simulation.adaptive`
(the adaptive path's right-hand side), :mod:`~ionocraft.simulation.jit`
(how they are compiled) and this one (the entry, :func:`simulate_kernel`, and
the policy of what to compile when: one by one, batched, interpreted).
Numba is imported by these (``phases`` through ``jit``) and by
:mod:`ionocraft.io.csv_text` (the compiled CSV formatter) only.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numba
import numpy as np
from numba.core.compiler_lock import global_compiler_lock

from ..control.law import (
    FEATURE_ALLOCATE,
    FEATURE_INTEGRATE,
    FEATURE_LAG,
    FEATURE_WRENCH,
    PER_VEHICLE_FIELDS,
)
from ..io.cache import cache_path, package_sources, read_cached, write_cached
from .adaptive import adaptive_functions

# (_compiled_sources_tag, _CompiledCallersOnly, _scalar, _FORCEINLINE_MEMO: reached through this module, the
# kernel's entry, by the tests and the tools)
from .jit import _TAG, _compile_options, _compiled_sources_tag, _CompiledCallersOnly, _rebuilt, _scalar  # noqa: F401
from .loop import (
    _ACTUATION_NAMES,
    _FORCEINLINE_MEMO,  # noqa: F401
    BLOCK,
    EXACT_TRIG_EVERY,
    METRIC_ACC_INITIAL,
    METRIC_ACC_ROWS,
    MODEL_CODES,
    STATE_ROWS,
    STOP_ATTITUDE,
    STOP_COMPLETED,
    STOP_NONFINITE,
    Plant,
    Records,
    _runner,
)

__all__ = ["simulate_kernel", "prefer_batched", "adaptive_functions", "Plant", "Records", "MODEL_CODES",
           "METRIC_ACC_ROWS", "METRIC_ACC_INITIAL",
           "STATE_ROWS", "BLOCK", "EXACT_TRIG_EVERY", "STOP_COMPLETED", "STOP_NONFINITE", "STOP_ATTITUDE"]

def simulate_kernel(state, ctrl, schedule, plant, out, step0, n_steps, total_steps, dt, hold, record_every,
                    pitch_limit, roll_limit, stepped=False):
    """Advance N vehicles by `n_steps` RK4 steps of `dt` from global step `step0`.

    Parameters
    ----------
    state : numpy.ndarray, shape (12, N) or (13, N)
        States (SI), vehicle index last, advanced in place: paper order, or
        for the ``quaternion`` model (``plant.model`` 2) position, velocity,
        quaternion (w, x, y, z) and body rates (:data:`STATE_ROWS`).
    ctrl : ionocraft.control.law.Controller
        The controller arrays (vehicle index last).
    schedule : numpy.ndarray, shape (S, M, 1 or N)
        The open-loop thrust table (N) of this chunk: S = n_steps + 1 rows
        (one per step from `step0`) with hold = 0 and 3 n_steps + 1 (start,
        middle and end of each step, then the final step) with hold = 1, or
        S = 0 for feedback only.
    plant : Plant
        Model code, parameters (11, N) and allocation (6, M, N).
    out : Records
        Outputs, vehicle index first, updated in place.
    step0, n_steps, total_steps : int
        First global step of this chunk, steps to take, steps of the whole run.
    dt : float
        Step (s).
    hold : int
        0: control held over each step; 1: evaluated at every RK4 stage.
    record_every : int
        Records are written at global steps that are multiples of it (index
        step // record_every), including the final step `total_steps`
        (state and control there, no step taken).
    stepped : bool, optional
        The call is one of a run made step by step from step 0 to
        `total_steps` (a controller evaluated outside the kernel between the
        calls): a one-vehicle run then decides once, at step 0, whether the
        whole run is interpreted instead of compiled (:func:`_interpret_instead`),
        and a run of many flies them one by one while the batched variant is
        not compiled and the whole run is short (:data:`BATCH_COMPILE_WORK`).
    pitch_limit, roll_limit : float
        A vehicle whose ``|pitch|`` or ``|roll|`` exceeds its limit (rad; ``math.inf``
        for none), or whose state becomes
        non-finite, stops (stop code 2 or 1); its later records stay NaN and
        `state` keeps its last finite state.

    Notes
    -----
    Chunk boundaries (`step0`) should be multiples of EXACT_TRIG_EVERY for
    results independent of chunking.
    """
    args = (state, ctrl, schedule, plant, out, step0, n_steps, total_steps, dt, hold, record_every, float(pitch_limit),
            float(roll_limit))
    n = state.shape[1]
    features = int(ctrl.features)
    variant = (int(plant.model), _ACTUATION_NAMES[int(ctrl.actuation)], bool(ctrl.has_noise),
               bool(features & FEATURE_ALLOCATE), bool(features & FEATURE_INTEGRATE), bool(features & FEATURE_LAG),
               bool(features & FEATURE_WRENCH))
    single_variant = _single_variant(variant)
    single = _runner(1, *single_variant)
    if n == 1:
        whole = step0 == 0 and n_steps >= total_steps
        if (whole or stepped) and _interpret_instead(single_variant, single, (0, 1, 0) + args,
                                                     total_steps * (2 if hold == 1 else 1), first=step0 == 0,
                                                     last=step0 >= total_steps if stepped else True):
            return
        with _compile_options():
            _in_pieces(single, 1, 1, 1, args)
        return
    threads = max(1, min(-(-n // BLOCK), int(numba.config.NUMBA_NUM_THREADS)))
    batched = _runner(0, *variant)
    first = (0, threads, 0) + args
    with _compile_options():
        # a run in one call (no progress chunks) that is too short to pay for compiling the batched
        # variant flies its vehicles one by one, unless the batched variant is compiled already
        # (a run made step by step under a feedback outside the kernel counts as one run: its whole work)
        whole = (step0 == 0 and n_steps >= total_steps) or stepped
        if (whole and not _PREFER_BATCHED and n * total_steps < BATCH_COMPILE_WORK
                and _ONE_BY_ONE["seconds"] < BATCH_COMPILE_SECONDS and not _ready(batched, first)):
            _one_by_one(single, n, max(1, min(n, int(numba.config.NUMBA_NUM_THREADS))), args)
            return
        if not (stepped and step0 > 0):
            batched.compile(tuple(batched.typeof_pyval(a) for a in first))   # once, before the threads
    # A run made step by step keeps its threads from its first step to its last (a pool per step cost more than
    # its step: 2,000 vehicles of the geometric controller, 1.1 s of 5.6 s waiting on thread starts)
    pool = _stepped_pool(threads) if stepped and threads > 1 else None
    try:
        _in_pieces(batched, min(n, BLOCK), -(-n // BLOCK), threads, args, pool=pool)
    finally:
        if stepped and step0 >= total_steps and _STEPPED_POOL:
            _STEPPED_POOL["pool"].shutdown(wait=True)
            _STEPPED_POOL.clear()


def _single_variant(variant):
    """The one-vehicle variant that flies `variant` (model, actuation, noise, allocate, integrate, lag, wrench).

    The plain LQR with the thrust actuation (the default, and the one-vehicle benchmark) has a variant of its
    own; every other option set flies the model's *general* variant, which reads the options from the
    controller at run time (:func:`ionocraft.simulation.loop._runner` with actuation None): one compilation
    per model serves them all (the test suite compiled 22 one-vehicle variants of 12-17 s of CPU each), for
    a one-vehicle rate a little below a variant of its own.
    """
    model, actuation, noise, allocate, integrate, lag, wrench = variant
    if actuation == "thrust" and not (noise or allocate or integrate or lag or wrench):
        return variant
    return (model, None, None, None, None, None, None)


#: the thread pool of the run being made step by step (:func:`_stepped_pool`)
_STEPPED_POOL = {}


def _stepped_pool(threads):
    """The thread pool of a run made step by step, made at its first call (shut down at its last)."""
    if _STEPPED_POOL.get("threads") != threads:
        if "pool" in _STEPPED_POOL:
            _STEPPED_POOL["pool"].shutdown(wait=True)
        _STEPPED_POOL.update(pool=ThreadPoolExecutor(threads), threads=threads)
    return _STEPPED_POOL["pool"]


#: Seconds of compiled work in one call of the compiled loop (a *piece* of a kernel call: a group of
#: blocks over a span of steps).  Python takes a pending Ctrl-C or stop signal only between two calls (the
#: main thread runs the handler when its call returns, or at once while it waits for the threads, which
#: then end their piece): a run of any size stops within about this time (issue 28: a 200,000-vehicle
#: Monte Carlo went on for 13-37 s after Ctrl-C).  The pieces cost about 40 us of dispatch each.
PIECE_SECONDS = 0.1
#: Vehicle-steps per second of one thread assumed for the pieces of a variant's first call (a slow
#: variant on a slow machine: the quaternion model, the control at every stage); then those measured.
PIECE_RATE = 2.0e6
#: vehicle-steps per second per thread measured by the last call of each (compiled loop, hold)
_RATES = {}


def _pieces(block, n_blocks, threads, step0, n_steps, total_steps, rate):
    """How a kernel call is cut: the step spans [(a, b), ...] and the jobs (block groups) of each span.

    A span is the whole call when one block's share of it (`block` vehicles) fits in
    :data:`PIECE_SECONDS`; else spans end at global multiples of
    :data:`EXACT_TRIG_EVERY` (where one call re-evaluates the cos/sin
    exactly too: the same bits).  Job j of a span runs blocks j, j + jobs,
    j + 2 jobs, ... (the compiled loop's `first` and `stride`): at least one
    job per thread, each about :data:`PIECE_SECONDS` of work.
    """
    end = min(step0 + n_steps, total_steps)
    budget = max(1.0, PIECE_SECONDS * rate)                 # vehicle-steps of a piece
    steps = max(1, end - step0)
    if block * steps > budget:
        span = max(1, int(budget // (block * EXACT_TRIG_EVERY))) * EXACT_TRIG_EVERY
        cuts = list(range((step0 // span + 1) * span, end, span))
    else:
        span, cuts = steps, []
    edges = [step0, *cuts, end]
    blocks_per_job = max(1, int(budget // (block * min(span, steps))))
    jobs = min(n_blocks, max(threads, -(-n_blocks // blocks_per_job)))
    return list(zip(edges, edges[1:])), jobs


def _in_pieces(fn, block, n_blocks, threads, args, pool=None):
    """Run the compiled loop `fn` on `args` (:func:`simulate_kernel`'s) in pieces of about PIECE_SECONDS.

    `n_blocks` blocks of up to `block` vehicles.
    The spans of steps follow each other; the jobs of a span are shared by
    `threads` threads (the compiled loop releases the GIL).  An exception in
    the main thread (a Ctrl-C taken while it waits) cancels the jobs not
    started; those running end their piece.  `pool`: the threads to use (a run
    made step by step keeps one); else a pool of this call's own.
    """
    state, ctrl, schedule, plant, out, step0, n_steps, total_steps, dt, hold = args[:10]
    key = (fn, int(hold))
    spans, jobs = _pieces(block, n_blocks, threads, step0, n_steps, total_steps, _RATES.get(key, PIECE_RATE))
    rows = 3 if hold == 1 else 1                            # schedule rows per step (see simulate_kernel)
    # a call that compiles (or loads) the loop measures that, not the loop: its time is not a rate
    compiled = bool(getattr(fn, "overloads", None))
    start = time.perf_counter()
    own = pool is None and threads > 1 and jobs > 1
    pool = ThreadPoolExecutor(threads) if own else (pool if jobs > 1 else None)
    try:
        for a, b in spans:
            table = schedule if schedule.shape[0] == 0 or len(spans) == 1 else \
                schedule[rows * (a - step0):rows * (b - step0) + 1]
            part = (state, ctrl, table, plant, out, a, b - a) + args[7:]
            if pool is None:
                for j in range(jobs):
                    fn(j, jobs, 0, *part)
                continue
            running = [pool.submit(fn, j, jobs, 0, *part) for j in range(jobs)]
            try:
                for job in running:
                    job.result()
            except BaseException:
                for job in running:
                    job.cancel()
                raise
    finally:
        if own:
            pool.shutdown(wait=True)
    seconds = time.perf_counter() - start
    work = state.shape[1] * (min(step0 + n_steps, total_steps) - step0)
    if compiled and seconds > 0.05 and work > 0:
        # (vehicles that stop early make a call look faster than it is: at most 4 times the first guess; a
        # loaded machine slower, but not below a quarter of it: pieces of 10 ms cost their dispatch, 0.4 %)
        _RATES[key] = min(4.0 * PIECE_RATE, max(0.25 * PIECE_RATE, work / (seconds * min(threads, jobs))))


#: Vehicle-steps of a run from which the batched variant is compiled when numba has not cached it yet
#: (about 7 s here): below, a run made in one kernel call (no progress bar) flies its vehicles one
#: after another through the one-vehicle variant (compiled in about 4 s, the one a first simulation
#: compiles) at about half the batched rate per core, which is sooner in total.  Both round
#: identically: the results are the same bits either way.
BATCH_COMPILE_WORK = 40_000_000
#: Seconds of one-by-one runs after which a process compiles the batched variant anyway (about its
#: compile time: many short runs, e.g. a long sweep's chunks, then pay for it; a short sweep does not).
BATCH_COMPILE_SECONDS = 6.0
#: Time this process has spent in one-by-one runs of many vehicles.
_ONE_BY_ONE = {"seconds": 0.0}


_PREFER_BATCHED = False


@contextmanager
def prefer_batched():
    """Within it, runs of many vehicles use the batched variant even when it must be compiled first.

    For work known to be made of many short runs (each too short to pay for
    the compilation, all of them together not); without it a process
    compiles the batched variant once its one-by-one runs have taken
    :data:`BATCH_COMPILE_SECONDS`.  The numbers are the same either way.
    """
    global _PREFER_BATCHED
    old, _PREFER_BATCHED = _PREFER_BATCHED, True
    try:
        yield
    finally:
        _PREFER_BATCHED = old


#: Steps per second of the one-vehicle loop run by CPython (:func:`_interpret_instead`; 5,400 here)
#: with the control evaluated once per step (hold = 0; with hold = 1, at every stage, about half).
INTERPRETED_STEPS_PER_SECOND = 5000.0
#: Seconds of interpreted runs of a variant, summed over the runs of this machine, after which the
#: variant is compiled (about its compilation time, 5 s here): a ski-rental rule.
INTERPRET_SECONDS = 5.0


def _interpreted_log(variant):
    """The file that sums a variant's interpreted seconds for the numba cache in use (None: no cache)."""
    # numba's cache folder: NUMBA_CACHE_DIR, else the __pycache__ beside this file (each checkout its own)
    key = ("one-vehicle kernel", variant, _TAG, str(numba.config.CACHE_DIR), str(Path(__file__).resolve().parent))
    path = cache_path("kernel-interpreted", key, package_sources("simulation/loop.py"), packages=("numba",))
    if path is None or not os.access(path.parent if path.parent.exists() else path.parent.parent, os.W_OK):
        return None
    return path


def _interpret_instead(variant, dispatcher, args, work, first=True, last=True):
    """Run a one-vehicle simulation by CPython instead of compiling for it, if that is sooner.

    The kernel is plain Python: the same functions run interpreted
    (:func:`_rebuilt` without a compiler) give the same bits as compiled, at
    about :data:`INTERPRETED_STEPS_PER_SECOND`.  The first simulation after
    install (6,000 steps: 1.1 s interpreted, against 5 s to compile) is run
    so while the variant is not compiled and the interpreted seconds of this
    variant on this machine (kept in the results cache, per numba cache
    folder) stay within :data:`INTERPRET_SECONDS`; after that the variant is
    compiled, once.  `work` is the run's steps (twice as many with the
    control at every stage).  A run made in several calls (`first`: its
    call at step 0, `last`: its final one) is decided at its first call and
    its seconds counted at its last.  Returns whether the call was made.
    """
    if first:
        _RUNNING.pop(variant, None)
        expected = work / INTERPRETED_STEPS_PER_SECOND
        if expected > INTERPRET_SECONDS or _ready(dispatcher, args):
            return False
        path = _interpreted_log(variant)
        if path is None:
            return False                    # nowhere to count: compile, as without this rule
        record = read_cached(path, valid=lambda r: float(r["seconds"]) >= 0.0)
        spent = float(record["seconds"]) if record else 0.0
        if spent + expected > INTERPRET_SECONDS:
            return False
        _RUNNING[variant] = [path, spent]
    elif variant not in _RUNNING:
        return False                        # this run compiled at its first call
    if variant not in _INTERPRETED:
        _INTERPRETED[variant] = _rebuilt(dispatcher, None, {})
    start = time.perf_counter()
    # NumPy scalars warn where the compiled code is silent: the noise hash's intended uint64
    # wrap-around, and inf/nan of a diverging vehicle (stopped by the kernel's own check)
    with np.errstate(all="ignore"):
        _INTERPRETED[variant](*args)
    entry = _RUNNING[variant]
    entry[1] += time.perf_counter() - start
    if last:
        write_cached(entry[0], {"seconds": entry[1]})
        del _RUNNING[variant]
    return True


#: the interpreted one-vehicle loops (:func:`_interpret_instead`), by variant
_INTERPRETED = {}
#: the runs made in several calls that are being interpreted: variant -> [log path, seconds so far]
_RUNNING = {}


def _ready(dispatcher, args):
    """Whether `dispatcher` runs `args` without compiling: compiled in this process, or in numba's cache.

    A cached version is loaded (as the call would).  Any failure of this
    look-up (numba internals) answers False: the caller then decides by the
    size of the work, with the same results.
    """
    try:
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        if sig in dispatcher.overloads:
            return True
        with global_compiler_lock:
            cres = dispatcher._cache.load_overload(sig, dispatcher.targetctx)
            if cres is None:
                return False
            dispatcher.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            dispatcher.add_overload(cres)
        return True
    except Exception:                   # noqa: BLE001 - a hint only
        return False


def _vehicle(ctrl, plant, out, state, i):
    """Vehicle i alone: the controller, plant and records of :func:`simulate_kernel` for (12, 1) layouts."""
    def one(a):
        return np.ascontiguousarray(a[..., i:i + 1])

    c = ctrl._replace(**{f: one(getattr(ctrl, f)) for f in PER_VEHICLE_FIELDS})
    p = plant._replace(params=one(plant.params), alloc=one(plant.alloc), wind=one(plant.wind),
                       gust=one(plant.gust), fault=one(plant.fault))
    o = Records(*(a[i:i + 1] for a in out))
    return c, p, o, np.ascontiguousarray(state[:, i:i + 1])


def _one_by_one(single, n, threads, args):
    """The vehicles one at a time through the one-vehicle variant, shared by `threads` threads.

    Each keeps its global index (``vehicle_offset``: noise stream, schedule
    column), so the numbers equal the batched variant's.
    """
    state, ctrl, schedule, plant, out = args[:5]
    rest = args[5:]

    stop = threading.Event()

    def fly(first):
        for i in range(first, n, threads):
            if stop.is_set():               # the main thread was interrupted: the vehicle in flight is the last
                return
            c, p, o, x = _vehicle(ctrl, plant, out, state, i)
            single(0, 1, i, x, c, schedule, p, o, *rest)
            state[:, i] = x[:, 0]

    c, p, o, x = _vehicle(ctrl, plant, out, state, 0)
    single.compile(tuple(single.typeof_pyval(a) for a in (0, 1, 0, x, c, schedule, p, o) + rest))
    start = time.perf_counter()                     # the flying only, not the compilation
    if threads == 1:
        fly(0)
    else:
        with ThreadPoolExecutor(threads) as pool:
            try:
                for job in [pool.submit(fly, t) for t in range(threads)]:
                    job.result()
            finally:
                stop.set()
    _ONE_BY_ONE["seconds"] += time.perf_counter() - start


