"""Progress of long work, and estimates that refuse work too large to start.

:func:`progress_bar` is the one progress display of the package (tqdm): on
a terminal a bar redrawn in place; when stderr is a file or a pipe (a log,
CI) one plain line every :data:`LOG_INTERVAL` seconds and a final line, so
the progress stays readable afterwards.  Whether to show it is the caller's
choice: ``show=True``/``False``, or ``None`` to show it when the work is
expected to take more than :data:`AUTO_SECONDS`.

:func:`check_work` is called before long work starts: it refuses (with the
estimate, in one line) a run that needs more memory than the machine has
available, and one estimated to take longer than :data:`LONG_SECONDS` unless
the caller consents (``allow_long=True``, ``--yes`` on the command line).

>>> with progress_bar(3, "demo", show=False) as bar:
...     bar.update(3)
>>> check_work("a small run", seconds=1.0, nbytes=1e3) is None
True
"""

from __future__ import annotations

import math
import os
import sys

from ..errors import WorkTooLargeError

__all__ = ["progress_bar", "check_work", "available_memory", "format_duration", "format_bytes",
           "AUTO_SECONDS", "LONG_SECONDS", "LOG_INTERVAL"]

#: With ``show=None``, work expected to take longer than this (s) shows its progress.
AUTO_SECONDS = 3.0
#: Work estimated to take longer than this (s) needs consent (``--yes``).
LONG_SECONDS = 15 * 60.0
#: Seconds between progress lines when stderr is not a terminal.
LOG_INTERVAL = 10.0
#: Fraction of the available memory a run may plan to use.
MEMORY_FRACTION = 0.8


class _NoBar:
    n = 0

    def update(self, n=1):
        self.n += n

    def set_postfix_str(self, *args, **kwargs):
        pass

    def write(self, s, file=None, end="\n"):
        """Print a message (what :meth:`tqdm.tqdm.write` does without a bar to keep clear)."""
        print(s, file=file if file is not None else sys.stdout, end=end)

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class _LineStream:
    """A file for tqdm that turns its in-place redraws into one line each (for logs)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text):
        text = text.replace("\r", "").strip()
        if text:
            self.stream.write(text + "\n")

    def flush(self):
        self.stream.flush()


def _is_tty(stream):
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def progress_bar(total, desc, unit="it", show=None, expected_seconds=None, stream=None, initial=0,
                 interval=LOG_INTERVAL):
    """A progress display for `total` units of work (use as a context manager or call ``close``).

    Parameters
    ----------
    total : int
        Units of work.
    desc : str
        What is being done (``"simulating"``, ``"sweep"``).
    unit : str, optional
        Name of a unit (``"step"``, ``"design"``).
    show : bool or None, optional
        True / False: always / never.  None: when `expected_seconds` exceeds
        :data:`AUTO_SECONDS`.
    expected_seconds : float, optional
        Estimated duration, for ``show=None``.
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    initial : int, optional
        Units already done (a resumed run).
    interval : float, optional
        Seconds between lines when `stream` is not a terminal (default
        :data:`LOG_INTERVAL`; 0: a line at every update and postfix change,
        never cut to 100 columns, for a few long steps that each say what
        they are).

    Returns
    -------
    object
        With ``update(n)``, ``set_postfix_str(text)``, ``write(text, file)``
        and ``close()`` (a tqdm bar, or a silent stand-in that still writes).
    """
    if show is None:
        show = expected_seconds is not None and expected_seconds > AUTO_SECONDS
    if not show:
        return _NoBar()
    from tqdm import tqdm

    stream = stream if stream is not None else sys.stderr
    if _is_tty(stream):
        return tqdm(total=total, desc=desc, unit=unit, unit_scale=total >= 100_000, leave=True, file=stream,
                    dynamic_ncols=True, initial=initial)
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=total >= 100_000, leave=True, file=_LineStream(stream),
                mininterval=interval, maxinterval=max(interval, LOG_INTERVAL) * 6, miniters=1 if interval == 0 else None,
                ncols=100 if interval else None, ascii=True, initial=initial)


def available_memory():
    """Memory (bytes) this process can still use: MemAvailable on Linux, else physical memory; None if unknown.

    >>> m = available_memory()
    >>> m is None or m > 0
    True
    """
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def format_duration(seconds):
    """A duration for people: ``'45 s'``, ``'12 min'``, ``'3.2 h'``, ``'4.1 days'``.

    Parameters
    ----------
    seconds : float

    Returns
    -------
    str

    >>> format_duration(45), format_duration(720), format_duration(11520), format_duration(4e5)
    ('45 s', '12 min', '3.2 h', '4.6 days')
    """
    s = float(seconds)
    if not math.isfinite(s):
        return "forever"
    if s < 90:
        return f"{s:.2g} s" if s < 10 else f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.1f} h"
    if s < 2 * 365 * 86400:
        return f"{s / 86400:.1f} days"
    return f"{s / (365 * 86400):.2g} years"


def format_bytes(nbytes):
    """A size for people: ``'512 B'``, ``'3.1 MB'``, ``'7.8 GB'``, ``'7 TB'`` (powers of 1000).

    Parameters
    ----------
    nbytes : float

    Returns
    -------
    str

    >>> format_bytes(512), format_bytes(3.1e6), format_bytes(7.8e9)
    ('512 B', '3.1 MB', '7.8 GB')
    """
    b = float(nbytes)
    for unit, scale in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.2g} {unit}" if b / scale < 10 else f"{b / scale:.0f} {unit}"
    return f"{b:.0f} B"


def check_work(what, seconds=None, nbytes=None, allow_long=False, hint=""):
    """Refuse, before it starts, work that would exhaust memory or take very long without consent.

    Parameters
    ----------
    what : str
        The work, for the message (``"simulating 1e9 vehicles x 5000 steps"``).
    seconds : float, optional
        Estimated run time (s).
    nbytes : float, optional
        Estimated peak memory (bytes).
    allow_long : bool, optional
        Consent to run longer than :data:`LONG_SECONDS` (``--yes``).
    hint : str, optional
        How to make the work smaller, appended to the message.

    Raises
    ------
    WorkTooLargeError
        (a :class:`~ionocraft.errors.ParameterError`) with the estimate.
    """
    tail = f"; {hint}" if hint else ""
    if nbytes is not None:
        avail = available_memory()
        if avail is not None and nbytes > MEMORY_FRACTION * avail:
            raise WorkTooLargeError(f"{what} needs about {format_bytes(nbytes)} of memory and "
                                    f"{format_bytes(avail)} is available{tail}", seconds=seconds, nbytes=nbytes)
    if seconds is not None and seconds > LONG_SECONDS and not allow_long:
        raise WorkTooLargeError(f"{what} is estimated to take {format_duration(seconds)}; pass --yes "
                                f"(allow_long=True in Python) to run it anyway{tail}", seconds=seconds,
                                nbytes=nbytes)
    return None
