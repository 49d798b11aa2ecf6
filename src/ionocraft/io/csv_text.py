"""CSV text of numeric blocks, written by a compiled formatter: the bytes of ``numpy.savetxt``, faster.

:func:`numpy.savetxt` formats every row with Python's ``%`` (about 150 ns
a value: a 1,000-vehicle ``simulate --csv`` of 105 M values wrote 826 MB
in 16 s).  :func:`format_block` writes the same text from a compiled loop
(numba, releasing the GIL, so blocks are formatted on every core):

* ``%.10g`` of each float: the ten significant digits are the float
  times a power of ten (exact for powers up to 1e22; two roundings beyond),
  rounded to the nearest integer; a value whose scaled fraction lies
  within :data:`TIE_BAND` of one half (where that product's rounding error
  could decide the digit) is marked and formatted afterwards by Python's
  ``'%.10g' %`` itself, as are values beyond 1e-280 .. 1e+300.  The text is
  then Python's to the byte (``tests/test_csv_text.py`` checks random,
  tie, boundary and special values against it): ``nan``, ``inf``,
  ``-inf``, ``-0``, fixed notation for exponents -4 .. 9, else
  ``d.ddde+XX``, trailing zeros and a bare point dropped.
* an optional first integer column (``%d``), e.g. the vehicle index of a
  long-format file.

This module imports numba at its top: import it where a large file is
written (:func:`ionocraft.simulation.outputs.to_csv`), not at a package's
import.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

__all__ = ["format_block", "TIE_BAND", "MAX_WIDTH"]

#: A scaled value whose fraction is within this of 0.5 is formatted by Python instead (the scaled value's
#: rounding error is below 3e-6 for values of ten digits before the point: 2.5 ulp of 1e10)
TIE_BAND = 1.0e-5
#: Bytes of the longest ``%.10g`` text (``-1.234567891e-100``) and its delimiter
MAX_WIDTH = 18

_POW10 = np.array([10.0 ** k for k in range(23)])     # exact doubles (the literals round correctly)


@numba.njit(cache=True, nogil=True, inline="always")
def _digits_of(a, e, pow10):
    """(scaled value a x 10^(9 - e), ok): ok False where it cannot be computed to 2.5 ulp."""
    k = 9 - e
    if 0 <= k <= 22:
        return a * pow10[k], True
    if -22 <= k < 0:
        return a / pow10[-k], True
    if 22 < k <= 44:
        return (a * pow10[22]) * pow10[k - 22], True
    if -44 <= k < -22:
        return (a / pow10[22]) / pow10[-k - 22], True
    return 0.0, False


@numba.njit(cache=True, nogil=True, inline="always")
def _put_g10(x, buf, pos, pow10, digits):
    """Write ``'%.10g' % x`` at buf[pos:] (`digits`: 10 bytes of scratch); the new position, or -1 - pos
    where Python must format it."""
    if x != x:
        buf[pos] = 110                                  # nan
        buf[pos + 1] = 97
        buf[pos + 2] = 110
        return pos + 3
    if x == 0.0:
        if math.copysign(1.0, x) < 0:
            buf[pos] = 45
            pos += 1
        buf[pos] = 48
        return pos + 1
    neg = x < 0
    a = -x if neg else x
    if a == math.inf:
        if neg:
            buf[pos] = 45
            pos += 1
        buf[pos] = 105                                  # inf
        buf[pos + 1] = 110
        buf[pos + 2] = 102
        return pos + 3
    if a < 1e-280 or a > 1e300:
        return -1 - pos
    e = int(math.floor(math.log10(a)))
    s, ok = _digits_of(a, e, pow10)
    if ok and s >= 1e10:
        e += 1
        s, ok = _digits_of(a, e, pow10)
    elif ok and s < 1e9:
        e -= 1
        s, ok = _digits_of(a, e, pow10)
    if not ok:
        return -1 - pos
    f = math.floor(s)
    frac = s - f
    if abs(frac - 0.5) < TIE_BAND:
        return -1 - pos
    d = int(f) + (1 if frac > 0.5 else 0)
    if d >= 10_000_000_000:
        d = d // 10
        e += 1
    hi = d // 100_000                                   # two halves of five digits; n // 10 of each as
    lo = d - hi * 100_000                               # (n * 0xCCCCCCCD) >> 35 (exact below 2**32)
    for i in range(4, -1, -1):
        q = (hi * 3435973837) >> 35
        digits[i] = 48 + hi - 10 * q
        hi = q
        q = (lo * 3435973837) >> 35
        digits[i + 5] = 48 + lo - 10 * q
        lo = q
    last = 9                                            # the last nonzero digit
    while last > 0 and digits[last] == 48:
        last -= 1
    if neg:
        buf[pos] = 45
        pos += 1
    if -4 <= e < 10:                                    # fixed notation
        if e >= 0:
            for i in range(e + 1):
                buf[pos] = digits[i]
                pos += 1
            if last > e:
                buf[pos] = 46
                pos += 1
                for i in range(e + 1, last + 1):
                    buf[pos] = digits[i]
                    pos += 1
        else:
            buf[pos] = 48
            buf[pos + 1] = 46
            pos += 2
            for _ in range(-e - 1):
                buf[pos] = 48
                pos += 1
            for i in range(last + 1):
                buf[pos] = digits[i]
                pos += 1
        return pos
    buf[pos] = digits[0]                                # exponential notation
    pos += 1
    if last > 0:
        buf[pos] = 46
        pos += 1
        for i in range(1, last + 1):
            buf[pos] = digits[i]
            pos += 1
    buf[pos] = 101
    buf[pos + 1] = 45 if e < 0 else 43
    pos += 2
    ae = -e if e < 0 else e
    if ae >= 100:
        buf[pos] = 48 + ae // 100
        pos += 1
    buf[pos] = 48 + (ae // 10) % 10
    buf[pos + 1] = 48 + ae % 10
    return pos + 2


@numba.njit(cache=True, nogil=True)
def _format_rows(index, data, buf, pow10, marks):
    """Rows of `data` (with the integer column `index` first when it has a row each) into `buf`.

    Returns (bytes written, values left to Python); `marks` receives their
    (row, column, position in buf) triples, a placeholder of MAX_WIDTH spaces
    written at each.
    """
    rows, cols = data.shape
    with_index = index.shape[0] == rows
    digits = np.empty(10, dtype=np.uint8)
    pos = 0
    n_marks = 0
    for r in range(rows):
        if with_index:
            v = index[r]
            if v < 0:
                buf[pos] = 45
                pos += 1
                v = -v
            start = pos
            while True:
                buf[pos] = 48 + v % 10
                pos += 1
                v //= 10
                if v == 0:
                    break
            i, j = start, pos - 1
            while i < j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
            buf[pos] = 44
            pos += 1
        for c in range(cols):
            new = _put_g10(data[r, c], buf, pos, pow10, digits)
            if new < 0:
                marks[n_marks, 0] = r
                marks[n_marks, 1] = c
                marks[n_marks, 2] = pos
                n_marks += 1
                for i in range(MAX_WIDTH - 1):
                    buf[pos + i] = 32
                new = pos + MAX_WIDTH - 1
            pos = new
            buf[pos] = 44 if c < cols - 1 else 10
            pos += 1
    return pos, n_marks


def _text(index, data, buf, marks):
    """The CSV text of one block as parts (views into `buf`, and the marked values by Python's ``%.10g``).

    `buf` and `marks` are the piece's scratch (reused: the parts are valid until the next piece in them).
    """
    end, n_marks = _format_rows(index, data, buf, _POW10, marks)
    if not n_marks:
        return [buf[:end]]
    parts, prev = [], 0
    for r, c, at in marks[:n_marks].tolist():
        parts.append(buf[prev:at])
        parts.append(("%.10g" % float(data[r, c])).encode())
        prev = at + MAX_WIDTH - 1
    parts.append(buf[prev:end])
    return parts


def format_block(data, index=None, out=None, threads=None, rows_per_piece=20_000):
    """The CSV text of `data`'s rows as ``numpy.savetxt(fh, data, delimiter=",", fmt=...)`` writes it.

    Parameters
    ----------
    data : array_like, shape (rows, columns)
        Floats, each written as ``'%.10g' % value``.
    index : array_like of int, shape (rows,), optional
        A first column written as ``'%d'`` (savetxt's ``fmt=["%d", "%.10g", ...]``).
    out : binary file, optional
        Write the text there, piece by piece in order, instead of returning
        it (each thread formats into one buffer of its own, reused from
        piece to piece: no fresh pages to fault in, a few MB of memory).
    threads : int, optional
        Pieces formatted at once (the compiled loop releases the GIL); default
        the processors this process may use, at most 4.
    rows_per_piece : int, optional
        Rows of one piece.

    Returns
    -------
    bytes or int
        The rows, each ending in ``"\\n"``; with `out`, the bytes written.
    """
    data = np.ascontiguousarray(data, dtype=np.float64)
    if data.ndim != 2:
        raise ValueError("format_block expects a 2-D array")
    rows, cols = data.shape
    idx = (np.zeros(0, dtype=np.int64) if index is None
           else np.ascontiguousarray(index, dtype=np.int64).reshape(-1))
    if index is not None and idx.shape[0] != rows:
        raise ValueError("index needs one value per row")
    step = max(1, min(int(rows_per_piece), rows))
    starts = list(range(0, rows, step))
    threads = max(1, min(threads or min(4, _cores()), len(starts) or 1))
    scratch = [(np.empty(step * (cols * MAX_WIDTH + 21) + 1, dtype=np.uint8),
                np.empty((step * cols, 3), dtype=np.int64)) for _ in range(threads)]

    def piece(k, a):
        b = min(rows, a + step)
        return _text(idx[a:b] if index is not None else idx, data[a:b], *scratch[k])

    texts, written = [], 0
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    try:
        for w in range(0, len(starts), threads):     # a wave: one piece per thread, then written in order
            wave = starts[w:w + threads]
            done = list(pool.map(piece, range(len(wave)), wave)) if pool else [piece(0, wave[0])]
            for parts in done:
                for part in parts:
                    if out is None:
                        texts.append(bytes(part))
                    else:
                        out.write(part)
                        written += len(part)
    finally:
        if pool is not None:
            pool.shutdown()
    return b"".join(texts) if out is None else written


def _cores():
    """Processors this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):       # pragma: no cover - not Linux
        return os.cpu_count() or 1
