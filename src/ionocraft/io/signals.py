"""SIGTERM and SIGHUP stop a command as Ctrl-C does: the same line, nothing half-written, exit 128 + signal.

``timeout``, ``kill``, SLURM and systemd stop a process with SIGTERM, a closed
terminal sends SIGHUP.  While :func:`handling` is active (the ``ionocraft``
command line wraps every command in it) both raise :class:`Interrupted`, a
:class:`KeyboardInterrupt` that carries the signal number, so every
``except KeyboardInterrupt`` that saves what was done and says how to resume
runs for them too; :func:`exit_status` is then ``128 + signum`` (130 for
Ctrl-C, 143 for SIGTERM, 129 for SIGHUP).  A signal that is ignored when the
command starts (``nohup`` ignores SIGHUP; a background job of a script
ignores SIGINT) stays ignored.

Two guards keep the promise "stop within a second, nothing half-written":

* :func:`critical` defers the stop to the end of a short block that must
  not be cut (a sweep's chunk appended to its file, a line of evaluations);
* Python runs a signal handler only between two bytecodes of the main
  thread, and compiled code (a simulation kernel, a batched linear algebra
  call) may hold it for much longer, or the main thread, having taken it,
  may wait for threads that finish their compiled work first.  In the
  console script (``handling(hard=True)``) a watchdog thread learns of the
  signal at once (:func:`signal.set_wakeup_fd`); if the main thread has not
  taken it within :data:`GRACE` seconds, or the process has not ended
  within :data:`DEADLINE` seconds, and no critical block is open, the
  watchdog prints the command's line itself unless :func:`report` already
  did (:func:`reporter`, with the exception :func:`on_hard_stop` makes, or
  the plain ``interrupted``), removes the temporary files registered with
  :func:`temporary`, and ends the process with the same exit status.  The
  files written so far are complete (appends are critical blocks, whole
  files are written to a temporary file and renamed).

Worker processes of a sweep never outlive this process
(:mod:`ionocraft.sweep.executors`).

>>> exit_status(Interrupted(15)), exit_status(Interrupted(1)), exit_status(Interrupted(2))
(143, 129, 130)
>>> import pickle; pickle.loads(pickle.dumps(Interrupted(1))).signum
1
>>> with critical():
...     pass
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

__all__ = ["Interrupted", "handling", "critical", "exit_status", "on_hard_stop", "reporter", "report", "temporary",
           "STOP_SIGNALS", "GRACE", "DEADLINE"]

#: The signals handled as Ctrl-C (those that exist on this platform).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
#: Seconds the main thread has to take a signal before the watchdog stops the process itself.
GRACE = 0.5
#: Seconds after a stop signal by which the process has ended: else the watchdog ends it.
DEADLINE = 0.8
#: Signals after the first one, within this many seconds, are taken as the same request to stop.
REPEAT_SECONDS = 2.0


class Interrupted(KeyboardInterrupt):
    """A stop request by signal (SIGINT, SIGTERM, SIGHUP): a :class:`KeyboardInterrupt` with its number.

    Attributes
    ----------
    signum : int
    """

    def __init__(self, signum=signal.SIGINT):
        self.signum = int(signum)
        super().__init__(f"interrupted by {_name(self.signum)}")

    def __reduce__(self):
        return (type(self), (self.signum,))


def _name(signum):
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_status(exc=None):
    """The exit status of a command stopped by `exc` (or by the last signal taken): 128 + its signal number.

    Parameters
    ----------
    exc : BaseException, optional
        The :class:`KeyboardInterrupt` (an :class:`Interrupted`, a
        :class:`~ionocraft.sweep.engine.SweepInterrupted`: anything with a
        ``signum``); without one, the last signal received while
        :func:`handling`; plain Ctrl-C otherwise.

    Returns
    -------
    int
        130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP.
    """
    signum = getattr(exc, "signum", None) or _STATE.received or signal.SIGINT
    return 128 + int(signum)


class _State:
    def __init__(self):
        self.lock = threading.RLock()
        self.active = 0
        self.received = None          # the signal of the stop being handled
        self.first_at = 0.0
        self.taken_at = -1.0          # when the main thread last took a signal (time.monotonic)
        self.depth = 0                # critical blocks open
        self.pending = None           # a signal deferred by a critical block
        self.hard_stop = []           # callables -> the exception the main thread would report
        self.reporters = []           # callables exc -> the line
        self.temporary = set()        # files removed at a hard stop
        self.watchdog = None
        self.wakeup = None            # (read fd, write fd)
        self.unraisable_hook = None   # sys.unraisablehook before handling
        self.installed = set()        # the signals whose handler is ours
        self.reported = False         # the command printed its interrupted line (report)


_STATE = _State()


def _handler(signum, frame):
    s = _STATE
    now = s.taken_at = time.monotonic()
    if s.received is not None and now - s.first_at < REPEAT_SECONDS:
        return                          # the same request again (a terminal's group, an impatient user)
    s.received, s.first_at = signum, now
    if s.depth:
        s.pending = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def critical():
    """A block a signal must not cut: a stop requested meanwhile is raised when it ends.

    Nesting is allowed.  Keep the block short (it delays the stop): an
    append and a flush, a rename.
    """
    s = _STATE
    with s.lock:
        s.depth += 1
    try:
        yield
    finally:
        with s.lock:
            s.depth -= 1
            pending = s.pending if s.depth == 0 else None
            if pending is not None:
                s.pending = None
        if pending is not None and sys.exc_info()[0] is None:
            raise Interrupted(pending)


@contextlib.contextmanager
def _pushed(stack, item):
    with _STATE.lock:
        stack.append(item)
    try:
        yield item
    finally:
        with _STATE.lock:
            if item in stack:
                stack.remove(item)


def on_hard_stop(make):
    """Context manager: while it is open, a hard stop reports ``make()`` (an exception) instead of :class:`Interrupted`.

    Parameters
    ----------
    make : callable
        ``make()`` returns the exception the main thread would have raised
        (for a sweep, its :class:`~ionocraft.sweep.engine.SweepInterrupted`:
        what is saved, where).  It is called from the watchdog thread while
        the main thread is busy, so it should only read counters.
    """
    return _pushed(_STATE.hard_stop, make)


def reporter(line):
    """Context manager: while it is open, a hard stop prints ``line(exc)`` (the command's one line).

    Parameters
    ----------
    line : callable
        ``line(exc)`` -> str, `exc` being the exception of :func:`on_hard_stop`
        (or an :class:`Interrupted`).
    """
    return _pushed(_STATE.reporters, line)


@contextlib.contextmanager
def temporary(path):
    """Context manager: `path` (a temporary file being written) is removed if the process is stopped hard.

    Parameters
    ----------
    path : str or os.PathLike
    """
    path = os.fspath(path)
    with _STATE.lock:
        _STATE.temporary.add(path)
    try:
        yield path
    finally:
        with _STATE.lock:
            _STATE.temporary.discard(path)


def _signal_again(signum):
    time.sleep(0.02)
    os.kill(os.getpid(), signum)


def _unraisable(unraisable):
    """:data:`sys.unraisablehook` while handling: a stop raised where Python can only ignore it is asked again.

    A signal handler runs in whatever Python code the main thread is in: a
    ctypes callback (numba loading a compiled kernel from its cache), a
    ``__del__``, a weakref callback.  The exception raised there is only
    printed ("Exception ignored ..."), and the stop would be lost: the signal
    is raised again instead, to be taken at the next line of ordinary code.
    """
    exc = unraisable.exc_value
    s = _STATE
    if isinstance(exc, KeyboardInterrupt) and s.active:
        signum = getattr(exc, "signum", None) or signal.SIGINT
        with s.lock:
            s.received = None               # not a repeat: the same request, not taken yet
        # from another thread, a moment later: raised here, the signal would be taken at once, inside this
        # hook, and lost again
        threading.Thread(target=_signal_again, args=(signum,), name="ionocraft-signal-again", daemon=True).start()
        return
    (s.unraisable_hook or sys.__unraisablehook__)(unraisable)


def _watch(read_fd):
    s = _STATE
    mark = time.monotonic()
    while True:
        try:
            data = os.read(read_fd, 64)
        except InterruptedError:        # pragma: no cover
            continue
        except OSError:
            return
        if not data:
            return
        now = time.monotonic()
        signums = [b for b in data if b in s.installed]
        # A signal read now arrived after `mark` (the previous read): the main thread took it if its handler
        # ran since then.
        since, mark = mark, now
        if not signums or s.active == 0:
            continue
        signum = signums[0]
        while True:
            elapsed = time.monotonic() - now
            taken = s.taken_at >= since
            if (not taken and elapsed >= GRACE) or elapsed >= DEADLINE:
                # Not taken: the main thread is in compiled code.  Taken, and the process still runs: it waits
                # for threads that finish their compiled work first.  Either way stop here, unless a write is
                # going on (then its end raises the stop, and this waits for it).
                with s.lock:
                    if s.depth == 0:
                        _stop_hard(s.received or signum)
            time.sleep(0.01)


def _stop_hard(signum):
    """From the watchdog, the lock held: the command's line, temporary files removed, exit 128 + signum."""
    s = _STATE
    exc = Interrupted(signum)
    if s.hard_stop:
        try:
            exc = s.hard_stop[-1]()
            exc.signum = signum
        except Exception:               # pragma: no cover - the plain line then
            exc = Interrupted(signum)
    line = "ionocraft: interrupted"
    if s.reporters:
        try:
            line = s.reporters[-1](exc)
        except Exception:               # pragma: no cover
            pass
    for path in list(s.temporary):
        with contextlib.suppress(OSError):
            os.unlink(path)
    if not s.reported:
        with contextlib.suppress(OSError):
            prefix = "\n" if _is_tty(2) else ""
            os.write(2, (prefix + line + "\n").encode(errors="replace"))
    os._exit(128 + int(signum))


def report(line):
    """Print the one line of an interrupted command on stderr (once: a hard stop after it prints nothing).

    Parameters
    ----------
    line : str
    """
    with _STATE.lock:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
        _STATE.reported = True


def _is_tty(fd):
    try:
        return os.isatty(fd)
    except OSError:          # pragma: no cover
        return False


@contextlib.contextmanager
def handling(line=None, hard=False):
    """Handle SIGINT, SIGTERM and SIGHUP as Ctrl-C while the block runs (main thread only; else a no-op).

    Parameters
    ----------
    line : callable, optional
        ``line(exc)``: the one line a hard stop prints (see :func:`reporter`).
    hard : bool, optional
        Let the watchdog end the process (only for a process that is one
        command: the console script): if the main thread has not taken a
        stop signal within :data:`GRACE` seconds, or the process has not
        ended within :data:`DEADLINE` seconds of it, it prints the line
        (unless :func:`report` did) and exits with 128 + the signal.

    Signals ignored when the block starts stay ignored; the previous
    handlers are restored when it ends.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    s = _STATE
    previous = {}
    for signum in STOP_SIGNALS:
        try:
            old = signal.getsignal(signum)
        except (ValueError, OSError):       # pragma: no cover
            continue
        if old == signal.SIG_IGN or old is None:
            continue
        if signum == signal.SIGINT and old not in (signal.default_int_handler, signal.SIG_DFL):
            continue                        # someone else's Ctrl-C handler (a notebook kernel): left as is
        previous[signum] = old
        signal.signal(signum, _handler)
        s.installed.add(signum)
    old_wakeup = None
    started_wakeup = False
    if hard and s.active == 0 and previous:
        if s.wakeup is None:
            r, w = os.pipe()
            os.set_blocking(w, False)
            s.wakeup = (r, w)
            s.watchdog = threading.Thread(target=_watch, args=(r,), name="ionocraft-signals", daemon=True)
            s.watchdog.start()
        try:
            old_wakeup = signal.set_wakeup_fd(s.wakeup[1], warn_on_full_buffer=False)
            started_wakeup = True
            if old_wakeup != -1:          # someone else's (an asyncio loop in this thread): theirs, no watchdog
                signal.set_wakeup_fd(old_wakeup)
                started_wakeup = False
        except (ValueError, OSError):     # pragma: no cover
            pass
    with s.lock:
        s.active += 1
        if s.active == 1:
            s.received, s.pending, s.reported = None, None, False
            if previous:
                s.unraisable_hook, sys.unraisablehook = sys.unraisablehook, _unraisable
    try:
        if line is not None:
            with reporter(line):
                yield
        else:
            yield
    finally:
        with s.lock:
            s.active -= 1
            if s.active == 0 and sys.unraisablehook is _unraisable:
                sys.unraisablehook, s.unraisable_hook = s.unraisable_hook or sys.__unraisablehook__, None
        if started_wakeup:
            with contextlib.suppress(ValueError, OSError):
                signal.set_wakeup_fd(-1)
        for signum, old in previous.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(signum, old)
            if s.active == 0:
                s.installed.discard(signum)
