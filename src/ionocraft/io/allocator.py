"""The C allocator's settings for batched NumPy work (glibc's malloc).

glibc gives every block larger than its mmap threshold (128 kB at start,
raised as such blocks are freed, up to 32 MB) pages of its own and returns
them to the system when the block is freed, and it gives the heap's free
top back whenever it exceeds the trim threshold.  The batched analysis
makes and frees many arrays of 0.1-10 MB per chunk of designs, so every
chunk faulted in fresh zeroed pages for them again: a sweep chunk of
6,240 designs (rank, ACAI, Gramian) took 64 ms, and 47 ms once freed memory
is kept for reuse (one process evaluating chunks in turn, fresh processes
alternating with and without); ``benchmarks/bench_sweep.py``'s engine rate
with its worker server running went from 104,000 to 170,000 designs/s.
:func:`tune_allocator` sets the thresholds once per process: blocks up to
:data:`MMAP_THRESHOLD_BYTES` come from the heap, and up to
:data:`TRIM_THRESHOLD_BYTES` of its free top stay with the process.

It is called where the process is ours and the work is of that kind: the
sweep engine's worker processes, and the ``ionocraft sweep`` and
``ionocraft design`` commands (their ``TUNE_ALLOCATOR``).  Not for
``simulate``: kept memory would add to the peak of a large Monte Carlo
(1.98 GB for 100,000 vehicles x 10 s, records every 100 steps), for no
speed measured.  A library call in someone else's process leaves their
allocator alone.  Elsewhere than glibc (macOS, musl) it does nothing.
"""

from __future__ import annotations

import ctypes

__all__ = ["tune_allocator", "MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES", "TOP_PAD_BYTES"]

#: Blocks up to this size (bytes) come from the heap (glibc's largest allowed value on 64-bit systems).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Free memory (bytes) at the heap's top that the process keeps instead of returning it to the system.
TRIM_THRESHOLD_BYTES = 256 << 20
#: Extra memory (bytes) the heap asks the system for when it grows (fewer, larger growths).
TOP_PAD_BYTES = 16 << 20

# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

_TUNED = {"done": None}


def tune_allocator():
    """Keep freed memory for reuse in this process (glibc); once per process.

    Returns
    -------
    bool
        Whether the settings are in effect (False where the C library has
        no ``mallopt``, or refused a value).

    Examples
    --------
    >>> tune_allocator() in (True, False)
    True
    """
    if _TUNED["done"] is None:
        _TUNED["done"] = _apply()
    return _TUNED["done"]


def _apply():
    try:
        mallopt = ctypes.CDLL(None).mallopt        # the symbols of the process: its C library's
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = True
    for param, value in ((_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
                         (_M_TOP_PAD, TOP_PAD_BYTES)):
        ok = bool(mallopt(param, value)) and ok
    return ok
