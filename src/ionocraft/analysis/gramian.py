"""Finite-horizon controllability Gramian: a degree of controllability.

    W(T) = int_0^T exp(A t) B B^T exp(A^T t) dt

is the input-energy metric of reachability over a horizon T: reaching the
state x from 0 in time T costs at least ``x^T W(T)^-1 x``, so the smallest
eigenvalue of W(T) is the hardest direction, the trace an average and the
log-determinant the (log) volume of the states reachable with unit energy.
It exists for every A, including the marginally stable hover linearization
(a nilpotent A, where the infinite-horizon Gramian of
``control.gram`` does not exist and that function refuses).

It is computed with Van Loan's block matrix exponential (C. F. Van Loan,
"Computing integrals involving the matrix exponential", IEEE TAC 23(3),
1978)::

    expm([[-A, B B^T], [0, A^T]] T) = [[F11, F12], [0, F22]],   W(T) = F22^T F12

on a state-scaled system (diagonal powers of two chosen so that the scaled
Gramian has a unit diagonal), because the entries of W for a milligram
vehicle span many decades.  For a nilpotent A (every undamped hover:
chains of integrators, ``A^4 = 0``) ``exp(A t)`` is a polynomial in A and
the same block exponential terminates: W(T) is a finite sum, exact up to
rounding and scaled exactly (see :func:`_nilpotent_gramian`).  The
measures come from the Cholesky factor of the scaled Gramian and, for the
smallest eigenvalue, from a power method whose answer a second Cholesky
factorization certifies (:func:`_largest_eigenvalue`); eigenvalue
decompositions only where those do not decide.  All functions take stacks
of A and B with leading batch dimensions; each system is computed as it
would be alone, and repeated systems once.

>>> import numpy as np
>>> res = gramian([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], horizon=3.0)   # double integrator
>>> np.round(res.matrix, 12).tolist()        # [[T^3/3, T^2/2], [T^2/2, T]]
[[9.0, 4.5], [4.5, 3.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ParameterError
from ..io.reprs import compact_repr
from ..model.vehicle import distinct_rows
from .linear_controllability import batch_cholesky

__all__ = ["GramianResult", "gramian", "gramian_measures"]

_EPS = np.finfo(float).eps
_TERMS = 24


@dataclass(frozen=True, eq=False)
class GramianResult:
    """Result of :func:`gramian` (arrays carry the batch dimensions).

    Attributes
    ----------
    matrix : numpy.ndarray, shape (..., n, n)
        W(T), in the units of the states squared times seconds per input unit squared.
    horizon : float
        T (s).
    min_eigenvalue : numpy.ndarray, shape (...)
        Smallest eigenvalue (0 where W is singular: uncontrollable).
    max_eigenvalue : numpy.ndarray, shape (...)
        Largest eigenvalue (computed when first asked for).
    trace : numpy.ndarray, shape (...)
    log_det : numpy.ndarray, shape (...)
        Natural log of det W (-inf where singular).
    singular : numpy.ndarray of bool, shape (...)
        True where W(T) is singular to working precision (in the scaled coordinates).
    state_scale : numpy.ndarray, shape (..., n)
        The diagonal scaling S used (W_scaled = S W S).
    """

    __repr__ = compact_repr

    matrix: np.ndarray
    horizon: float
    min_eigenvalue: np.ndarray
    trace: np.ndarray
    log_det: np.ndarray
    singular: np.ndarray
    state_scale: np.ndarray

    @cached_property
    def max_eigenvalue(self):
        """Largest eigenvalue of W(T), shape (...)."""
        return np.linalg.eigvalsh(self.matrix)[..., -1]

    def to_dict(self):
        """JSON-ready dictionary of the scalar measures (single system)."""
        def scalar(x):
            x = np.asarray(x)
            return x.item() if x.ndim == 0 else x.tolist()
        return {"horizon_s": float(self.horizon), "min_eigenvalue": scalar(self.min_eigenvalue),
                "max_eigenvalue": scalar(self.max_eigenvalue), "trace": scalar(self.trace),
                "log_det": scalar(self.log_det), "singular": scalar(self.singular)}


def _van_loan(a, b, horizon):
    """W(T) straight from Van Loan's block exponential with SciPy's expm (reference route, batched).

    Accurate for moderate ``|A| T``; for a stable A over a long horizon
    ``exp(-A T)`` overflows, which :func:`_series_doubling` avoids.
    """
    from scipy.linalg import expm

    n = a.shape[-1]
    shape = a.shape[:-2]
    m = np.zeros(shape + (2 * n, 2 * n))
    m[..., :n, :n] = -a
    m[..., :n, n:] = b @ np.swapaxes(b, -1, -2)
    m[..., n:, n:] = np.swapaxes(a, -1, -2)
    f = expm(m * horizon)
    f12 = f[..., :n, n:]
    f22 = f[..., n:, n:]
    w = np.swapaxes(f22, -1, -2) @ f12
    return (w + np.swapaxes(w, -1, -2)) / 2


def _series_doubling(a, b, horizon):
    """W(T) by Van Loan's block exponential in scaling-and-squaring form (batched NumPy).

    On a short step h = T / 2^s with ``|A|_1 h <= 1/2`` the blocks of the
    Van Loan exponential are the convergent series
    ``W(h) = sum_k h^(k+1) / (k+1)! L^k(B B^T)`` with ``L(X) = A X + X A^T``
    and ``E = exp(A h) = sum_k (A h)^k / k!``; squaring the block-triangular
    exponential is ``W(2h) = W(h) + E W(h) E^T``, ``E <- E E``.  This never
    forms ``exp(-A T)``.  For a nilpotent A (the undamped hover) the series
    terminate: the result is exact up to rounding.
    """
    index = _nilpotency_index(a)
    if index is not None:
        return _nilpotent_gramian(a, b, horizon, index)
    at = np.swapaxes(a, -1, -2)
    q = b @ np.swapaxes(b, -1, -2)
    norm = float(np.abs(a).sum(axis=-2).max(initial=0.0))
    steps = max(0, int(np.ceil(np.log2(norm * horizon / 0.5)))) if norm > 0 else 0
    h = horizon / 2.0 ** steps
    y = q * h                                           # h^(k+1)/(k+1)! L^k(Q), k = 0
    w = y.copy()
    if steps:
        z = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
        e = z.copy()
    # With |A h|_1 <= 1/2 the k-th terms are below (2 |A h|)^k / k! <= 1 / k! of the
    # first: 24 terms reach 1e-24.  For a nilpotent A they vanish after 2n - 1.
    for k in range(1, max(_TERMS, 2 * a.shape[-1])):
        y = (a @ y + y @ at) * (h / (k + 1))
        if not np.any(y):
            break
        w = w + y
        if steps and k < _TERMS:
            z = (a @ z) * (h / k)
            e = e + z
        if steps and k >= _TERMS:
            break
    for _ in range(steps):
        w = w + e @ w @ np.swapaxes(e, -1, -2)
        e = e @ e
    return (w + np.swapaxes(w, -1, -2)) / 2


def _nilpotency_index(a):
    """Smallest p <= n with A^p = 0 for every matrix of the batch, or None if A is not nilpotent."""
    index = _nilpotency_indices(a.reshape((-1,) + a.shape[-2:]))
    return int(index.max(initial=1)) if np.all(index > 0) else None


def _nilpotency_indices(a):
    """Per system of a stack (count, n, n): the smallest p <= n with A^p = 0 exactly, 0 if there is none."""
    count, n = a.shape[0], a.shape[-1]
    index = np.zeros(count, dtype=int)
    alive = np.arange(count)
    power = a
    for k in range(1, n + 1):
        zero = ~np.any(power.reshape(alive.size, n * n), axis=1)
        index[alive[zero]] = k
        if zero.all():
            break
        if zero.any():
            alive, power = alive[~zero], power[~zero]
        power = power @ a[alive]
    return index


def _nilpotent_gramian(a, b, horizon, index):
    """W(T) in closed form for a nilpotent A (A^index = 0), batched.

    ``exp(A t) B = sum_i t^i / i! A^i B`` terminates, so
    ``W(T) = sum_{i,j < index} T^(i+j+1) / (i! j! (i+j+1)) (A^i B) (A^j B)^T``,
    computed as ``M (C kron I_m) M^T`` with ``M = [B, AB, ..., A^(index-1) B]``:
    the same series as :func:`_series_doubling` summed in two matrix products.

    Every operation is a product or sum, so for a diagonal scaling by powers of
    two S the Gramian of ``(S A S^-1, S B)`` is ``S W S`` bit for bit (no
    rounding differs): :func:`gramian` scales it without computing it again.
    """
    m = b.shape[-1]
    blocks = [b]
    for _ in range(index - 1):
        blocks.append(a @ blocks[-1])
    big = np.concatenate(blocks, axis=-1)
    i = np.arange(index)
    fact = np.array([math.factorial(k) for k in range(index)], dtype=float)
    order = i[:, None] + i[None, :] + 1
    coeff = horizon ** order / (fact[:, None] * fact[None, :] * order)
    w = (big @ np.kron(coeff, np.eye(m))) @ np.swapaxes(big, -1, -2)
    return (w + np.swapaxes(w, -1, -2)) / 2


def _jacobi_step(diag):
    """Power-of-two factors that bring a diagonal (count, n) near 1 (1 for entries 1e-300 below its largest)."""
    top = diag.max(axis=-1, keepdims=True)
    ok = diag > 1e-300 * np.maximum(top, 1e-300)
    return np.where(ok, 2.0 ** np.round(-0.5 * np.log2(np.where(ok, diag, 1.0))), 1.0)


def _scaled_gramian(a, b, horizon, scale):
    """(W_s, s) for a stack (count, n, n), (count, n, m): the Gramian of the system scaled by s, and s.

    Jacobi (unit-diagonal) scaling, refined: each pass computes the Gramian of
    the scaled system again, whose small diagonal entries are then accurate
    relative to themselves.  Systems with a nilpotent A take the closed form
    (:func:`_nilpotent_gramian`), whose scaled Gramian is the scaled matrix
    exactly, so their passes only rescale its diagonal; the others the
    scaling-and-squaring series (:func:`_series_doubling`) on the scaled system.
    """
    count, n = a.shape[0], a.shape[-1]
    index = _nilpotency_indices(a)
    nil = np.flatnonzero(index > 0)
    if nil.size == count:               # every system (the usual batch): no copies
        return _scaled_nilpotent(a, b, horizon, int(index.max(initial=1)), scale)
    w_s = np.empty((count, n, n))
    s = np.ones((count, n))
    if nil.size:
        w_s[nil], s[nil] = _scaled_nilpotent(a[nil], b[nil], horizon, int(index[nil].max()), scale)
    general = np.flatnonzero(index == 0)
    a_g, b_g = a[general], b[general]
    s_g = np.ones((general.size, n))
    w_g = _finite(lambda: _series_doubling(a_g, b_g, horizon), horizon)
    for _ in range(4 if scale else 0):
        step = _jacobi_step(np.diagonal(w_g, axis1=-2, axis2=-1))
        if np.all(step == 1.0):
            break
        s_g = s_g * step
        a_s = s_g[:, :, None] * a_g / s_g[:, None, :]
        b_s = s_g[:, :, None] * b_g
        w_g = _finite(lambda: _series_doubling(a_s, b_s, horizon), horizon)
    w_s[general], s[general] = w_g, s_g
    return w_s, s


def _scaled_nilpotent(a, b, horizon, index, scale):
    """:func:`_scaled_gramian` of systems whose A are nilpotent (``A^index = 0``): one closed-form Gramian."""
    w0 = _finite(lambda: _nilpotent_gramian(a, b, horizon, index), horizon)
    # the Gramian of the system scaled by s is S W S bit for bit: its diagonal is diag(W) s^2
    diag0 = np.diagonal(w0, axis1=-2, axis2=-1)
    s = np.ones(diag0.shape)
    for _ in range(4 if scale else 0):
        step = _jacobi_step(diag0 * s * s)
        if np.all(step == 1.0):
            break
        s = s * step
    return w0 * s[:, :, None] * s[:, None, :], s


def gramian(A, B, horizon, scale=True):
    """Finite-horizon controllability Gramian W(T) and its measures (batched).

    Parameters
    ----------
    A : array_like, shape (..., n, n)
    B : array_like, shape (..., n, m)
    horizon : float
        T > 0 (s).
    scale : bool, optional
        Compute on a diagonally state-scaled system (default True; the
        result is mapped back exactly, scalings are powers of two).

    Returns
    -------
    GramianResult

    Raises
    ------
    ParameterError
        Bad shapes, non-finite entries or a horizon that is not > 0.

    Notes
    -----
    Each system of the batch is computed as it would be alone (and each
    distinct one once: :func:`~ionocraft.model.vehicle.distinct_rows`).  For a
    nilpotent A (every undamped hover) the Gramian is the terminating series
    of :func:`_nilpotent_gramian`, evaluated once: the scaling passes rescale
    it exactly instead of recomputing it.
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ParameterError(f"A must be square (..., n, n), got shape {a.shape}")
    if b.ndim == a.ndim - 1:
        b = b[..., None]
    if b.ndim < 2 or b.shape[-2] != a.shape[-1]:
        raise ParameterError(f"B must have {a.shape[-1]} rows, got shape {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ParameterError("A and B must be finite")
    try:
        horizon = float(horizon)
    except (TypeError, ValueError):
        raise ParameterError(f"horizon must be a number of seconds, got {horizon!r}") from None
    if not (np.isfinite(horizon) and horizon > 0):
        raise ParameterError(f"horizon must be > 0 s, got {horizon}")
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    n = a.shape[-1]
    a = np.broadcast_to(a, shape + a.shape[-2:]).reshape((-1, n, n))
    b = np.broadcast_to(b, shape + b.shape[-2:]).reshape((-1,) + b.shape[-2:])
    count = a.shape[0]
    # systems that repeat (designs that differ only where A and B do not depend) are computed once
    first, inverse = distinct_rows(np.concatenate([a.reshape(count, n * n), b.reshape(count, b[0].size if count else 0)],
                                                  axis=1))
    if first.size < count:
        a, b = a[first], b[first]
    w_s, s = _scaled_gramian(a, b, horizon, scale)
    w = _finite(w_s / (s[..., :, None] * s[..., None, :]), horizon)
    diag = np.diagonal(w_s, axis1=-2, axis2=-1)
    jac = np.where(diag > 0, 2.0 ** np.round(-0.5 * np.log2(np.where(diag > 0, diag, 1.0))), 1.0)
    s = s * jac
    w_s = w_s * jac[..., :, None] * jac[..., None, :]
    out = (w, s, *_measures(w, w_s, s))
    if first.size < count:
        out = tuple(x[inverse] for x in out)
    w, s, min_eig, trace, log_det, singular = out
    return GramianResult(matrix=w.reshape(shape + (n, n)), horizon=horizon,
                         min_eigenvalue=min_eig.reshape(shape), trace=trace.reshape(shape),
                         log_det=log_det.reshape(shape), singular=singular.reshape(shape),
                         state_scale=s.reshape(shape + (n,)))


def _finite(w, horizon):
    """`w`, or a one-line ParameterError when the horizon made the Gramian overflow float64."""
    if callable(w):
        with np.errstate(over="ignore", invalid="ignore"):
            w = w()
    if not np.all(np.isfinite(w)):
        raise ParameterError(f"horizon {horizon:.6g} s is too long: the Gramian overflows double precision "
                             "(its entries grow like T^(2k-1) along a chain of k integrators, T^7 for "
                             "position from torque); use a shorter horizon")
    return w


def gramian_measures(W):
    """Smallest and largest eigenvalue, trace, log-determinant of Gramians (batched).

    Parameters
    ----------
    W : array_like, shape (..., n, n)
        Symmetric positive semidefinite matrices (Jacobi-scaled internally).

    Returns
    -------
    min_eigenvalue, max_eigenvalue, trace, log_det : numpy.ndarray, shape (...)
    singular : numpy.ndarray of bool, shape (...)

    Notes
    -----
    The smallest eigenvalue of an ill-scaled W is computed as
    ``1 / lambda_max(S W_s^-1 S)`` (the largest eigenvalue of a positive
    definite matrix is accurate to working precision); W counts as singular
    when the scaled ``W_s`` has an eigenvalue below ``100 n eps`` times its
    largest, and then ``min_eigenvalue = 0`` and ``log_det = -inf``.
    """
    w = np.asarray(W, dtype=float)
    if w.ndim < 2 or w.shape[-1] != w.shape[-2]:
        raise ParameterError(f"W must be square (..., n, n), got shape {w.shape}")
    shape, n = w.shape[:-2], w.shape[-1]
    w = w.reshape((-1, n, n))
    diag = np.diagonal(w, axis1=-2, axis2=-1)
    s = np.where(diag > 0, 2.0 ** np.round(-0.5 * np.log2(np.where(diag > 0, diag, 1.0))), 1.0)
    min_eig, trace, log_det, singular = _measures(w, w * s[..., :, None] * s[..., None, :], s)
    max_eig = np.linalg.eigvalsh(w)[..., -1]
    return (min_eig.reshape(shape), max_eig.reshape(shape), trace.reshape(shape), log_det.reshape(shape),
            singular.reshape(shape))


def _measures(w, w_s, s):
    """min eigenvalue, trace, log det and the singular flag of each W of a stack (count, n, n).

    The singular test is the eigenvalue test ``lambda_min(W_s) <= 100 n eps
    lambda_max(W_s)`` on the unit-diagonal scaled Gramian.  Where the bounds
    ``lambda_min >= 1 / tr(W_s^-1)`` and ``lambda_max <= tr(W_s)`` already
    prove it false (the Cholesky factor L of W_s exists), no eigenvalues of
    W_s are computed: the log det comes from L, ``W_s^-1 = L^-T L^-1`` from
    its triangular inverse, and the smallest eigenvalue is
    ``1 / lambda_max(S W_s^-1 S)`` (:func:`_largest_eigenvalue`; the largest
    eigenvalue of a positive definite matrix is accurate to working precision).
    Each system is decided on its own.
    """
    count, n = w.shape[0], w.shape[-1]
    singular = np.zeros(count, dtype=bool)
    logdet_s = np.empty(count)
    y = np.empty((count, n, n))
    chol, fast = batch_cholesky(w_s)
    if fast.any():
        idx = slice(None) if fast.all() else np.flatnonzero(fast)
        x = _triangular_inverse(chol[idx]) * s[idx][:, None, :]     # L^-1 S
        with np.errstate(over="ignore", invalid="ignore"):
            trace_inv = np.einsum("kij,kij,kj->k", x, x, 1.0 / (s[idx] * s[idx]))    # tr(W_s^-1)
        trace_s = np.trace(w_s[idx], axis1=-2, axis2=-1)
        proved = np.isfinite(trace_inv) & (1.0 / trace_inv > 100 * n * _EPS * trace_s)
        y[idx] = np.swapaxes(x, -1, -2) @ x                       # S W_s^-1 S
        logdet_s[idx] = 2 * np.sum(np.log(np.diagonal(chol[idx], axis1=-2, axis2=-1)), axis=-1)
        if not proved.all():
            fast[np.arange(count)[idx][~proved]] = False
    slow = np.flatnonzero(~fast)
    if slow.size:
        ev_s = np.linalg.eigvalsh(w_s[slow])
        sing = ev_s[..., 0] <= 100 * n * _EPS * np.maximum(ev_s[..., -1], 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            logdet_s[slow] = np.sum(np.log(np.where(sing[..., None], 1.0, ev_s)), axis=-1)
        singular[slow] = sing
        inv = np.linalg.inv(np.where(sing[..., None, None], np.eye(n), w_s[slow])) \
            * s[slow][:, :, None] * s[slow][:, None, :]
        y[slow] = (inv + np.swapaxes(inv, -1, -2)) / 2
    trace = np.trace(w, axis1=-2, axis2=-1)
    lam_inv = _largest_eigenvalue(y)
    min_eig = np.where(singular, 0.0, 1.0 / np.where(singular, 1.0, lam_inv))
    logdet = logdet_s - 2 * np.sum(np.log(s), axis=-1)
    log_det = np.where(singular, -np.inf, logdet)
    return min_eig, trace, log_det, singular


def _triangular_inverse(chol):
    """Inverses of the lower-triangular matrices of a stack (count, n, n), by forward substitution."""
    count, n = chol.shape[0], chol.shape[-1]
    x = np.zeros_like(chol)
    diag = np.diagonal(chol, axis1=-2, axis2=-1)
    for i in range(n):
        row = -(chol[:, i:i + 1, :i] @ x[:, :i, :])[:, 0, :] if i else np.zeros((count, n))
        row[:, i] += 1.0
        x[:, i, :] = row / diag[:, i:i + 1]
    return x


#: Squarings of the normalized matrix before the Rayleigh quotient of :func:`_largest_eigenvalue`.
_SQUARINGS = 3
#: Relative gap between the Rayleigh quotient and the Cholesky-certified upper bound.
_CERTIFY_RTOL = 1e-12


def _largest_eigenvalue(y):
    """Largest eigenvalue of each symmetric positive semidefinite matrix of a stack (count, n, n).

    The Rayleigh quotient ``theta`` of a vector from the power method (the
    column of ``(Y / tr Y)^8`` with the largest diagonal entry, improved by
    two steps with Y) is at most ``lambda_max``; where ``theta (1 + 1e-12) I - Y``
    has a Cholesky factor, ``lambda_max <= theta (1 + 1e-12)`` as well
    (Sylvester's law of inertia; the factorization is backward stable), so
    ``theta`` is the largest eigenvalue to that accuracy, and in practice to
    rounding (the quotient's error is the square of the vector's).
    Elsewhere (an eigenvalue gap too small for the power method, Y = 0)
    ``numpy.linalg.eigvalsh`` decides.
    """
    count, n = y.shape[0], y.shape[-1]
    out = np.empty(count)
    if count == 0:
        return out
    trace = np.trace(y, axis1=-2, axis2=-1)
    good = np.isfinite(trace) & (trace > 0)
    p = y / np.where(good, trace, 1.0)[:, None, None]
    # eigenvalues of p in [0, 1], the largest >= 1/n: no normalization needed while squaring
    for _ in range(_SQUARINGS):
        p = p @ p
    col = np.argmax(np.diagonal(p, axis1=-2, axis2=-1), axis=-1)
    v = p[np.arange(count), :, col]
    for _ in range(2):
        v = np.matvec(y, v)
        norm = np.sqrt(np.vecdot(v, v))
        good &= norm > 0
        v = v / np.where(norm > 0, norm, 1.0)[:, None]
    theta = np.vecdot(v, np.matvec(y, v))
    good &= np.isfinite(theta) & (theta > 0)
    idx = np.flatnonzero(good)
    if idx.size:
        m = -y[idx]
        diag = np.arange(n)
        m[:, diag, diag] += (theta[idx] * (1 + _CERTIFY_RTOL))[:, None]
        _, certified = batch_cholesky(m)
        good[idx[~certified]] = False
    out[good] = theta[good]
    rest = np.flatnonzero(~good)
    if rest.size:
        out[rest] = np.linalg.eigvalsh(y[rest])[..., -1]
    return out
