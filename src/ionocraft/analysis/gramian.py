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
vehicle span many decades.  All functions take stacks of A and B with
leading batch dimensions.

>>> import numpy as np
>>> res = gramian([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], horizon=3.0)   # double integrator
>>> np.round(res.matrix, 12).tolist()        # [[T^3/3, T^2/2], [T^2/2, T]]
[[9.0, 4.5], [4.5, 3.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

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
    trace : numpy.ndarray, shape (...)
    log_det : numpy.ndarray, shape (...)
        Natural log of det W (-inf where singular).
    singular : numpy.ndarray of bool, shape (...)
        True where W(T) is singular to working precision (in the scaled coordinates).
    state_scale : numpy.ndarray, shape (..., n)
        The diagonal scaling S used (W_scaled = S W S).
    """

    matrix: np.ndarray
    horizon: float
    min_eigenvalue: np.ndarray
    max_eigenvalue: np.ndarray
    trace: np.ndarray
    log_det: np.ndarray
    singular: np.ndarray
    state_scale: np.ndarray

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
    p = a
    for k in range(1, a.shape[-1] + 1):
        if not np.any(p):
            return k
        p = p @ a
    return None


def _nilpotent_gramian(a, b, horizon, index):
    """W(T) in closed form for a nilpotent A (A^index = 0), batched.

    ``exp(A t) B = sum_i t^i / i! A^i B`` terminates, so
    ``W(T) = sum_{i,j < index} T^(i+j+1) / (i! j! (i+j+1)) (A^i B) (A^j B)^T``,
    computed as ``M (C kron I_m) M^T`` with ``M = [B, AB, ..., A^(index-1) B]``:
    the same series as :func:`_series_doubling` summed in two matrix products.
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
    a = np.broadcast_to(a, shape + a.shape[-2:])
    b = np.broadcast_to(b, shape + b.shape[-2:])
    s = np.ones(shape + (n,))
    w_s = _finite(lambda: _series_doubling(a, b, horizon), horizon)
    if scale:
        # Jacobi (unit-diagonal) scaling, refined: each pass recomputes the
        # Gramian of the scaled system, whose small diagonal entries are then
        # accurate relative to themselves.
        for _ in range(4):
            diag = np.diagonal(w_s, axis1=-2, axis2=-1)
            top = diag.max(axis=-1, keepdims=True)
            ok = diag > 1e-300 * np.maximum(top, 1e-300)
            step = np.where(ok, 2.0 ** np.round(-0.5 * np.log2(np.where(ok, diag, 1.0))), 1.0)
            if np.all(step == 1.0):
                break
            s = s * step
            a_s = s[..., :, None] * a / s[..., None, :]
            b_s = s[..., :, None] * b
            w_s = _finite(lambda: _series_doubling(a_s, b_s, horizon), horizon)
    w = _finite(w_s / (s[..., :, None] * s[..., None, :]), horizon)
    diag = np.diagonal(w_s, axis1=-2, axis2=-1)
    jac = np.where(diag > 0, 2.0 ** np.round(-0.5 * np.log2(np.where(diag > 0, diag, 1.0))), 1.0)
    s = s * jac
    w_s = w_s * jac[..., :, None] * jac[..., None, :]
    min_eig, max_eig, trace, log_det, singular = _measures(w, w_s, s)
    return GramianResult(matrix=w, horizon=horizon, min_eigenvalue=min_eig, max_eigenvalue=max_eig,
                         trace=trace, log_det=log_det, singular=singular, state_scale=s)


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
    diag = np.diagonal(w, axis1=-2, axis2=-1)
    s = np.where(diag > 0, 2.0 ** np.round(-0.5 * np.log2(np.where(diag > 0, diag, 1.0))), 1.0)
    return _measures(w, w * s[..., :, None] * s[..., None, :], s)


def _measures(w, w_s, s):
    """min/max eigenvalue, trace, log det and the singular flag of W (batched).

    The singular test is the eigenvalue test ``lambda_min(W_s) <= 100 n eps
    lambda_max(W_s)`` on the unit-diagonal scaled Gramian.  Where the norm
    bounds ``lambda_min >= 1 / |W_s^-1|_1`` and ``lambda_max <= |W_s|_1``
    already prove it false (Cholesky succeeded), the log det comes from the
    Cholesky factor and no eigenvalues of W_s are computed.
    """
    n = w.shape[-1]
    shape = w_s.shape[:-2]
    fast = False
    try:
        chol = np.linalg.cholesky(w_s)
        inv_s = np.linalg.inv(w_s)
        bound_min = 1.0 / np.abs(inv_s).sum(axis=-2).max(axis=-1)
        bound_max = np.abs(w_s).sum(axis=-2).max(axis=-1)
        fast = bool(np.all(np.isfinite(inv_s)) and np.all(bound_min > 100 * n * _EPS * bound_max))
    except np.linalg.LinAlgError:
        pass
    if fast:
        singular = np.zeros(shape, dtype=bool)
        logdet_s = 2 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    else:
        ev_s = np.linalg.eigvalsh(w_s)
        singular = ev_s[..., 0] <= 100 * n * _EPS * np.maximum(ev_s[..., -1], 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            logdet_s = np.sum(np.log(np.where(singular[..., None], 1.0, ev_s)), axis=-1)
        inv_s = np.linalg.inv(np.where(singular[..., None, None], np.eye(n), w_s))
    max_eig = np.linalg.eigvalsh(w)[..., -1]
    trace = np.trace(w, axis1=-2, axis2=-1)
    inv = inv_s * s[..., :, None] * s[..., None, :]
    inv = (inv + np.swapaxes(inv, -1, -2)) / 2
    lam_inv = np.linalg.eigvalsh(inv)[..., -1]
    min_eig = np.where(singular, 0.0, 1.0 / np.where(singular, 1.0, lam_inv))
    logdet = logdet_s - 2 * np.sum(np.log(s), axis=-1)
    log_det = np.where(singular, -np.inf, logdet)
    return min_eig, max_eig, trace, log_det, singular
