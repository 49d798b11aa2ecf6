"""Batched continuous-time LQR: thousands of small Riccati equations at once.

:func:`batch_lqr_gain` solves ``A^T P + P A - P B R^-1 B^T P + Q = 0`` for a
stack of designs with NumPy's stacked linear algebra (LAPACK per matrix, one
Python loop per iteration, not per design), in blocks of 256 designs:

1. exact scaling by powers of two: the inputs so that ``R`` has a unit
   diagonal, the states by a symplectic balancing of the Hamiltonian (the
   sweep's linearizations mix weights from 0.0025 to 400 with input
   matrices of 1e3 to 1e7);
2. the matrix sign function of the Hamiltonian
   ``H = [[A, -G], [-Q, -A^T]]``, ``G = B R^-1 B^T``: Newton's iteration
   with determinant scaling (Byers 1987), continued by the inverse-free
   Newton--Schulz iteration once inside its region of convergence (Kenney
   and Laub 1991), to a loose tolerance;
3. Roberts' formula: P from the least-squares solution of
   ``[W12; W22 + I] P = -[W11 + I; W21]``, ``W = sign(H)`` (normal
   equations), symmetrized;
4. Newton--Kleinman steps in residual form, ``P += X`` with
   ``(A - G P)^T X + X (A - G P) = -res(P)`` solved by the squared Smith
   iteration on its Cayley transform, until the correction is below 1e-12
   relative (or the residual stops decreasing: rounding level);
5. a certificate that ``A - G P`` is Hurwitz: Cholesky factors of P and of
   ``Q + P G P - res`` (Lyapunov), else powers of the Cayley transform of
   ``A - G P`` of norm below one.

Designs the fast pass cannot finish go through a careful one (sign function
to rounding, Roberts by QR, Lyapunov equations in Kronecker form).  Designs
so ill-conditioned that rounding in the residual leaves an estimated error
above 1e-11 in P are solved again by :func:`scipy.linalg.solve_continuous_are`
(backward stable; none of the sweep's linearizations, but random systems
with one input often are).  A design without a certified stabilizing
solution is never returned silently: it raises
:class:`~ionocraft.errors.ParameterError` naming the designs, or, with
``on_failure="nan"``, gets NaN gains.

>>> import numpy as np
>>> A = np.array([[[0.0, 1.0], [0.0, 0.0]]])
>>> B = np.array([[[0.0], [1.0]]])
>>> batch_lqr_gain(A, B, np.eye(2), np.eye(1)).round(12).tolist()
[[[1.0, 1.732050807569]]]
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .lyapunov import _SQUARINGS, _fro2, _inv_safe, _lyapunov_direct, _lyapunov_smith, _solve_safe

__all__ = ["batch_lqr_gain"]

_EPS = np.finfo(float).eps

#: designs per block: a stack of 2s x 2s matrices of 256 designs takes 1.2 MB (stays in cache)
_CHUNK = 256

#: sign iteration limit; in the fast pass it stops at |I - Z^2|_F below _SIGN_TOL (Newton--Kleinman
#: polishes the rest), in the retry of designs the fast pass could not finish at _SIGN_TOL_RETRY (or
#: where |I - Z^2| stalls at rounding); Newton's determinant scaling is switched off below a relative
#: change _SIGN_UNSCALED; Newton-Schulz is tried once Newton's change is below _SIGN_NS_TRY, taken
#: where a bound on the spectral radius of I - Z^2 is below _SIGN_NS_RADIUS (it then converges), and
#: given up (back to Newton) should |I - Z^2|_F exceed _SIGN_NS_DIVERGED
_SIGN_MAXITER = 40
_SIGN_TOL = 1e-5
_SIGN_TOL_RETRY = 1e-12
_SIGN_UNSCALED = 1e-2
_SIGN_NS_TRY = 3.0
_SIGN_NS_RADIUS = 0.9
_SIGN_NS_DIVERGED = 1e3

#: Newton-Kleinman: step limit, correction |X|_F / |P|_F below which a design stops (otherwise once its
#: residual no longer halves), and the largest relative residual (|res|_F / |N|_F, see _residual;
#: scaled coordinates) accepted
_NK_MAXITER = 8
_NK_XTOL = 1e-12
_NK_ACCEPT = 1e-10

#: estimated relative error of P (the last Newton correction, see _newton_kleinman) above which a design
#: is solved again by SciPy's Schur method (ill-conditioned designs; none of the sweep's linearizations)
_ERROR_FALLBACK = 1e-11

#: symplectic balancing sweeps (damped Jacobi)
_BALANCE_SWEEPS = 4



def batch_lqr_gain(A, B, Q, R, *, return_P=False, on_failure="raise"):
    """LQR gains ``K = R^-1 B^T P`` of many designs, ``P`` the stabilizing solution of the CARE.

    Solves ``A^T P + P A - P B R^-1 B^T P + Q = 0`` per design (the
    equation of :func:`scipy.linalg.solve_continuous_are` and
    :func:`control.lqr`) for a stack of small systems, vectorized over the
    designs: matrix sign function of the Hamiltonian (scaled Newton
    iteration), Roberts' formula, Newton--Kleinman steps to rounding level
    and a Hurwitz certificate (see the module documentation).  About 0.1 ms
    per 12-state design, against 1 ms or more for SciPy's solver.

    Parameters
    ----------
    A : array_like, shape (n, s, s)
        State matrices of the n designs.
    B : array_like, shape (n, s, m)
        Input matrices.
    Q : array_like, shape (s, s) or (n, s, s)
        State weight (symmetric, positive semidefinite with ``(Q, A)``
        detectable for a stabilizing solution to exist), one for all designs
        or one per design.
    R : array_like, shape (m, m) or (n, m, m)
        Input weight (symmetric positive definite), shared or per design.
    return_P : bool, optional
        Also return the Riccati solutions (default False).
    on_failure : {'raise', 'nan'}, optional
        What a design without a stabilizing solution gets: ``'raise'``
        (default) raises :class:`~ionocraft.errors.ParameterError` naming
        how many and which designs failed; ``'nan'`` returns NaN in those
        designs' K (and P), so ``np.isnan(K).any(axis=(1, 2))`` marks them.

    Returns
    -------
    K : numpy.ndarray, shape (n, m, s)
        Gains: ``u = -K x`` minimizes ``integral x^T Q x + u^T R u``.
    P : numpy.ndarray, shape (n, s, s)
        Symmetric stabilizing solutions (only with `return_P`).

    Raises
    ------
    ParameterError
        If an argument has the wrong shape or is not real, `Q` or `R` is not
        symmetric, `on_failure` is unknown, or (with
        ``on_failure='raise'``) a design has no stabilizing solution: an
        unstabilizable ``(A, B)``, an undetectable mode of ``(Q, A)`` on the
        imaginary axis, non-finite entries, ``R`` not positive definite, or
        no convergence.

    Notes
    -----
    A design succeeds only when ``A - B K`` is certified Hurwitz and its
    residual is below 1e-10 relative to the rounding scale
    ``|A|^T |P| + |P| |A| + |P| |G| |P| + |Q|`` (in the balanced
    coordinates); on the sweep's linearizations the relative residual
    ``|res|_F / (2 |A^T P|_F + |P G P|_F + |Q|_F)`` is about 1e-16 and the
    gains are within 1e-15 of the exact ones (SciPy's within 2e-11).
    Gains of designs that fail are NaN (``on_failure='nan'``), never
    extrapolated.

    Examples
    --------
    The double integrator with unit weights: ``K = [1, sqrt(3)]``.

    >>> import numpy as np
    >>> A = np.array([[[0.0, 1.0], [0.0, 0.0]]])
    >>> B = np.array([[[0.0], [1.0]]])
    >>> K, P = batch_lqr_gain(A, B, np.eye(2), np.array([[1.0]]), return_P=True)
    >>> K.round(12).tolist(), P.round(12).tolist()
    ([[[1.0, 1.732050807569]]], [[[1.732050807569, 1.0], [1.0, 1.732050807569]]])
    """
    if on_failure not in ("raise", "nan"):
        raise ParameterError(f"on_failure must be 'raise' or 'nan', got {on_failure!r}")
    a, b, q, r = _checked(A, B, Q, R)
    n, s, m = b.shape
    k_out = np.full((n, m, s), np.nan)
    p_out = np.full((n, s, s), np.nan) if return_P else None
    failed = np.zeros(n, dtype=bool)
    with np.errstate(all="ignore"):             # failures are flagged per design, not warned about
        for start in range(0, n, _CHUNK):
            sl = slice(start, min(n, start + _CHUNK))
            qc = q if q.shape[0] == 1 else q[sl]
            rc = r if r.shape[0] == 1 else r[sl]
            k, p, ok = _solve_block(a[sl], b[sl], np.broadcast_to(qc, (sl.stop - start, s, s)),
                                    np.broadcast_to(rc, (sl.stop - start, m, m)))
            k_out[sl][ok] = k[ok]
            if return_P:
                p_out[sl][ok] = p[ok]
            failed[sl] = ~ok
    if on_failure == "raise" and failed.any():
        bad = np.flatnonzero(failed)
        shown = ", ".join(map(str, bad[:20])) + (", ..." if bad.size > 20 else "")
        raise ParameterError(
            f"no stabilizing solution of the LQR Riccati equation found for {bad.size} of {n} designs "
            f"(indices {shown}): unstabilizable (A, B), an undetectable (Q, A) mode on the imaginary axis, "
            "non-finite entries, R not positive definite, or no convergence; on_failure='nan' returns NaN "
            "gains for them instead")
    return (k_out, p_out) if return_P else k_out


def _checked(A, B, Q, R):
    """The arguments as float arrays (Q and R with a leading design axis of 1 or n); shape errors raised."""
    arrays = []
    for name, x in (("A", A), ("B", B), ("Q", Q), ("R", R)):
        try:
            x = np.asarray(x)
            if np.iscomplexobj(x):
                raise TypeError("complex values")
            arrays.append(np.asarray(x, dtype=float))
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{name} must be a real numeric array: {exc}") from None
    a, b, q, r = arrays
    if a.ndim != 3 or a.shape[1] != a.shape[2] or a.shape[1] == 0:
        raise ParameterError(f"A must have shape (n, s, s) with s >= 1, got {a.shape}")
    n, s = a.shape[:2]
    if b.ndim != 3 or b.shape[:2] != (n, s) or b.shape[2] == 0:
        raise ParameterError(f"B must have shape (n, s, m) = ({n}, {s}, m) with m >= 1 for A of shape {a.shape}, "
                             f"got {b.shape}")
    m = b.shape[2]
    if q.shape not in ((s, s), (n, s, s)):
        raise ParameterError(f"Q must have shape ({s}, {s}) or ({n}, {s}, {s}), got {q.shape}")
    if r.shape not in ((m, m), (n, m, m)):
        raise ParameterError(f"R must have shape ({m}, {m}) or ({n}, {m}, {m}), got {r.shape}")
    q, r = q.reshape((-1, s, s)), r.reshape((-1, m, m))
    for name, x in (("Q", q), ("R", r)):
        if x.size == 0:
            continue
        with np.errstate(invalid="ignore"):
            asym = np.abs(x - np.swapaxes(x, 1, 2)).max(axis=(1, 2)) > 100 * _EPS * np.abs(x).max(axis=(1, 2))
        if asym.any():
            bad = np.flatnonzero(asym)
            where = "" if x.shape[0] == 1 else f" in {bad.size} designs (indices {', '.join(map(str, bad[:20]))}" \
                                                 f"{', ...' if bad.size > 20 else ''})"
            raise ParameterError(f"{name} must be symmetric{where}")
    return a, b, q, r


def _solve_block(a, b, q, r):
    """Gains, solutions and success flags of one block of designs (original coordinates)."""
    m = b.shape[2]
    ok = np.isfinite(a).all(axis=(1, 2)) & np.isfinite(b).all(axis=(1, 2)) & \
        np.isfinite(q).all(axis=(1, 2)) & np.isfinite(r).all(axis=(1, 2))
    eye_m = np.eye(m)
    if not ok.all():                             # neutral numbers for the batched algebra; flagged failed
        keep = ok[:, None, None]
        a, b, q, r = np.where(keep, a, 0.0), np.where(keep, b, 0.0), np.where(keep, q, 0.0), np.where(keep, r, eye_m)
    # inputs u = S u~ by powers of two making the diagonal of R~ = S R S about one
    rd = np.diagonal(r, axis1=1, axis2=2)
    ok &= (rd > 0).all(axis=1)
    su = np.exp2(np.round(-0.5 * np.log2(np.where(rd > 0, rd, 1.0))))
    rs = r * su[:, :, None] * su[:, None, :]
    bs = b * su[:, None, :]
    pd = _positive_definite(rs)                  # R positive definite
    ok &= pd
    rs = np.where(pd[:, None, None], rs, eye_m)
    rinv_bt = np.linalg.solve(rs, np.swapaxes(bs, 1, 2))               # R~^-1 B^T S
    g = bs @ rinv_bt
    g = 0.5 * (g + np.swapaxes(g, 1, 2))
    # states x = T x~ by powers of two balancing the Hamiltonian
    t = _balance(a, g, q)
    ti = 1.0 / t
    a_s = a * ti[:, :, None] * t[:, None, :]
    g_s = g * ti[:, :, None] * ti[:, None, :]
    q_s = q * t[:, :, None] * t[:, None, :]
    p_s, status, error = _riccati(a_s, g_s, q_s, ok, fast=True)
    retry = np.flatnonzero(status == _LATE_FAILURE)
    if retry.size:                               # sign converged, polish failed: the careful pass
        p_s[retry], status[retry], error[retry] = _riccati(a_s[retry], g_s[retry], q_s[retry],
                                                           np.ones(retry.size, dtype=bool), fast=False)
    ok = status == _SOLVED
    # back: P = T^-1 P~ T^-1, K = S K~ T^-1 with K~ = R~^-1 B~^T P~ and B~ = T^-1 B S
    k = ((rinv_bt * ti[:, None, :]) @ p_s) * su[:, :, None] * ti[:, None, :]
    p = p_s * ti[:, :, None] * ti[:, None, :]
    for i in np.flatnonzero(ok & (error > _ERROR_FALLBACK)):
        _schur_fallback(a[i], b[i], q[i], r[i], k, p, i)
    return k, p, ok


def _schur_fallback(a, b, q, r, k, p, i):
    """Design i by SciPy's Schur-vector solver, kept if its closed loop is Hurwitz (k, p updated in place).

    For designs so ill-conditioned that rounding in the Riccati residual
    limits Newton's refinement (estimated relative error above
    ``_ERROR_FALLBACK``), the backward-stable ordered-QZ solver of
    :func:`scipy.linalg.solve_continuous_are` is more accurate.
    """
    import scipy.linalg

    try:
        p_i = scipy.linalg.solve_continuous_are(a, b, q, r)
        k_i = np.linalg.solve(r, b.T @ p_i)
    except (np.linalg.LinAlgError, ValueError):
        return
    if np.isfinite(k_i).all() and np.linalg.eigvals(a - b @ k_i).real.max() < 0:
        k[i], p[i] = k_i, 0.5 * (p_i + p_i.T)


#: per-design outcome of _riccati
_SOLVED, _SIGN_FAILURE, _LATE_FAILURE = 0, 1, 2


def _positive_definite(x):
    """Whether each matrix of a stack has a Cholesky factor (one by one only when the batched call fails)."""
    try:
        np.linalg.cholesky(x)
        return np.ones(x.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        pass
    out = np.zeros(x.shape[0], dtype=bool)
    for i, xi in enumerate(x):
        try:
            np.linalg.cholesky(xi)
            out[i] = True
        except np.linalg.LinAlgError:
            pass
    return out


def _balance(a, g, q):
    """Power-of-two state scaling t (n, s) balancing the Hamiltonian (a symplectic diagonal similarity).

    Scaling state i by t_i (``x = T x~``) divides row i of A and row and
    column i of G by t_i and multiplies column i of A and row and column i
    of Q by it; the lower blocks of H are transposes of these.  Damped
    simultaneous sweeps move each log2 t_i half-way towards the value that
    equates the Frobenius norm of row i of [A, G] with that of column i of
    [A; Q] (off-diagonal A), as LAPACK's gebal does for a general matrix:
    this minimizes the Frobenius norm of the scaled Hamiltonian (a convex
    function of log t).
    """
    n, s = a.shape[:2]
    a2 = a * a
    a2[:, np.arange(s), np.arange(s)] = 0.0
    a2t = np.swapaxes(a2, 1, 2)
    g2, q2 = g * g, q * q
    logt = np.zeros((n, s))
    for _ in range(_BALANCE_SWEEPS):
        # squared norms: row i of A~ and G~ is sum_j a_ij^2 t_j^2 / t_i^2 + g_ij^2 / (t_i^2 t_j^2), column i
        # of A~ and Q~ is sum_j a_ji^2 t_i^2 / t_j^2 + q_ij^2 t_i^2 t_j^2: the ratio, with the common t_i^2
        t2 = np.exp2(2 * logt)[:, :, None]
        ti2 = 1.0 / t2
        row = (a2 @ t2 + g2 @ ti2)[:, :, 0]
        col = (a2t @ ti2 + q2 @ t2)[:, :, 0] * (t2 * t2)[:, :, 0]
        good = (row > 0) & (col > 0) & np.isfinite(row) & np.isfinite(col)
        logt += np.clip(0.125 * np.log2(np.where(good, row, 1.0) / np.where(good, col, 1.0)), -32, 32)
    return np.exp2(np.round(logt))


def _riccati(a, g, q, ok, fast):
    """Stabilizing P of A^T P + P A - P G P + Q = 0 for a stack (scaled coordinates), status, error estimate.

    `fast` (the first pass): sign function to a loose tolerance, Roberts by
    the normal equations, Lyapunov equations by the squared Smith
    iteration.  Otherwise (the retry): sign function to rounding, Roberts
    by QR, Lyapunov equations solved directly (Kronecker form).
    """
    z, sign_ok, gmean = _sign(a, g, q, ok, _SIGN_TOL if fast else _SIGN_TOL_RETRY)
    p = _roberts(z, sign_ok, qr=not fast)
    p, nk_ok, error = _newton_kleinman(a, g, q, p, sign_ok, smith=fast, shift=gmean)
    status = np.where(nk_ok, _SOLVED, np.where(sign_ok, _LATE_FAILURE, _SIGN_FAILURE))
    status[~ok] = _SIGN_FAILURE                  # invalid input: no retry
    return p, status, error


def _sign(a, g, q, ok, tol):
    """sign(H) of the Hamiltonians ``H = [[A, -G], [-Q, -A^T]]`` of a stack, and which converged.

    Newton's iteration ``Z <- (c Z + (c Z)^-1) / 2`` with determinant
    scaling ``c = |det Z|^(-1/2s)`` (Byers 1987) while the relative change
    is above ``_SIGN_UNSCALED``.  Once Newton's change is below
    ``_SIGN_NS_TRY``, a design whose ``E = I - Z^2`` has spectral radius
    below ``_SIGN_NS_RADIUS`` (bounded by ``|E|_F`` and ``|E^4|_F^(1/4)``)
    continues with the inverse-free Newton--Schulz iteration
    ``Z <- Z (I + E / 2)`` (Kenney and Laub 1991; then
    ``E <- E^2 (3 I + E) / 4``, which shrinks every eigenvalue of modulus
    below one and keeps the eigenvalues of Z off the imaginary axis:
    quadratic, two matrix products instead of an inversion).  A design
    stops being updated once ``|E|_F`` is below `tol` or stalls at rounding
    level.  An eigenvalue on the imaginary axis shows as a singular iterate
    or no convergence.  The iterates of the designs still running are kept
    contiguous in preallocated buffers (fresh megabyte-sized temporaries
    cost page faults comparable to the arithmetic).

    Returns sign(H), the convergence flags and ``|det H|^(1/2s)``, the
    geometric mean of the eigenvalue moduli of H (NaN where not computed).
    """
    n, s = a.shape[:2]
    z = np.empty((n, 2 * s, 2 * s))
    z[:, :s, :s] = a
    z[:, :s, s:] = -g
    z[:, s:, :s] = -q
    z[:, s:, s:] = -np.swapaxes(a, 1, 2)
    conv = np.zeros(n, dtype=bool)
    gmean = np.full(n, np.nan)
    act = np.flatnonzero(ok)                     # designs still iterating
    cur, nxt, work = z[act], np.empty((act.size, 2 * s, 2 * s)), np.empty((act.size, 2 * s, 2 * s))
    try_ns = np.zeros(act.size, dtype=bool)      # Newton's change is small: test Newton-Schulz's radius
    in_ns = np.zeros(act.size, dtype=bool)       # admitted to Newton-Schulz
    scaled = np.ones(act.size, dtype=bool)
    last_e = np.full(act.size, np.inf)
    last_d = np.full(act.size, np.inf)
    half_eye = 0.5 * np.eye(2 * s)
    for it in range(_SIGN_MAXITER):
        k = act.size
        if k == 0:
            break
        za, za_next, tmp = cur[:k], nxt[:k], work[:k]
        done, bad = np.zeros(k, dtype=bool), np.zeros(k, dtype=bool)
        newton = ~try_ns
        cand = np.flatnonzero(try_ns)
        if cand.size:                            # Newton-Schulz where it converges
            whole = cand.size == k
            x = za if whole else za[cand]
            e = np.matmul(x, x, out=tmp) if whole else x @ x       # becomes E / 2 = (I - Z^2) / 2
            e *= -0.5
            e += half_eye
            en = 2 * np.sqrt(_fro2(e))
            finite = np.isfinite(en)
            # admitted while the spectral radius of E is below one: rho(E) <= |E|_F and <= |E^4|_F^(1/4)
            was = in_ns[cand]
            inside = finite & np.where(was, en < _SIGN_NS_DIVERGED, en < _SIGN_NS_RADIUS)
            test = np.flatnonzero(finite & ~was & ~inside)
            if test.size:
                e2 = e[test] @ e[test]
                inside[test] = 2 * _fro2(e2 @ e2) ** 0.125 < _SIGN_NS_RADIUS
            in_ns[cand] = inside
            newton[cand[~inside & finite]] = True
            stall = (en > 0.5 * last_e[cand]) & (en < 1e-3)              # rounding level
            done[cand[inside & ((en <= tol) | stall)]] = True
            last_e[cand] = en
            bad[cand[~finite]] = True
            step = inside & ~stall
            if whole:                            # Z <- Z + Z (E / 2); unchanged where not stepping
                np.matmul(x, e, out=za_next)
                za_next += x
                if not step.all():
                    za_next[~step] = x[~step]
            else:
                za_next[cand] = x
                if step.any():
                    xs = x[step]
                    za_next[cand[step]] = xs + xs @ e[step]
        nt = np.flatnonzero(newton & ~bad)
        if nt.size:                              # Newton, determinant-scaled while far
            whole = nt.size == k
            x = za if whole else za[nt]
            c = np.ones(nt.size)
            sc = scaled[nt]
            if sc.any():
                sign, logdet = np.linalg.slogdet(x if sc.all() else x[sc])
                singular = (sign == 0) | ~np.isfinite(logdet)
                c[sc] = np.where(singular, np.nan, np.exp(-np.where(singular, 0.0, logdet) / (2 * s)))
                if it == 0:
                    gmean[act[nt[sc]]] = 1.0 / c[sc]
            finite = np.isfinite(c)
            new = _inv_safe(x if finite.all() else np.where(finite[:, None, None], x, np.nan))
            new *= (0.5 / c)[:, None, None]
            t = tmp if whole else np.empty_like(x)
            np.multiply(x, (0.5 * c)[:, None, None], out=t)
            new += t
            np.subtract(new, x, out=t)
            delta = np.sqrt(_fro2(t) / _fro2(new))
            fin = np.isfinite(delta)
            bad[nt[~fin]] = True
            scaled[nt[delta < _SIGN_UNSCALED]] = False
            try_ns[nt[delta < _SIGN_NS_TRY]] = True
            # Newton itself converged (Newton-Schulz not admitted): tiny change, or stalled at rounding
            done[nt[(delta < 1e-3 * tol) | ((delta > 0.5 * last_d[nt]) & (delta < 1e-8))]] = True
            last_d[nt] = delta
            if whole:
                za_next[...] = new
            else:
                za_next[nt] = new
        cur, nxt = nxt, cur                      # the new iterates are current
        fin = done | bad
        if fin.any():
            za = cur[:k]
            z[act[fin]] = za[fin]
            conv[act[done & ~bad]] = True
            keep = ~fin
            kept = int(keep.sum())
            cur[:kept] = za[keep]
            act, try_ns, in_ns, scaled = act[keep], try_ns[keep], in_ns[keep], scaled[keep]
            last_e, last_d = last_e[keep], last_d[keep]
    return z, conv, gmean


def _roberts(z, ok, qr):
    """P from the sign: ``(sign(H) + I) [I; P] = 0``, i.e. ``[Z12; Z22 + I] P = -[Z11 + I; Z21]`` (least squares)."""
    s = z.shape[1] // 2
    eye = np.eye(s)
    top = z[:, :, s:].copy()                     # [Z12; Z22 + I]
    rhs = -z[:, :, :s]                           # -[Z11 + I; Z21]
    diag = np.arange(s)
    top[:, s + diag, diag] += 1.0
    rhs[:, diag, diag] -= 1.0
    if not ok.all():                             # failed designs: a harmless system (P = 0)
        top = np.where(ok[:, None, None], top, np.concatenate([eye, eye]))
        rhs = np.where(ok[:, None, None], rhs, 0.0)
    if qr:
        qm, rm = np.linalg.qr(top)
        p = _solve_safe(rm, np.swapaxes(qm, 1, 2) @ rhs)
    else:
        top_t = np.swapaxes(top, 1, 2)
        p = _solve_safe(top_t @ top, top_t @ rhs)
    return 0.5 * (p + np.swapaxes(p, 1, 2))


def _residual(a, g, q, p):
    """Riccati residual ``A^T P + P A - P G P + Q`` (symmetrized), its relative size, ``A - G P``, ``P G P``, |N|.

    The relative size is ``|res|_F / |N|_F`` with
    ``N = |A|^T |P| + |P| |A| + |P| |G| |P| + |Q|`` (entrywise absolute
    values), the scale of the rounding errors in forming the residual: about
    the unit roundoff once P is as accurate as the residual can tell.
    """
    pa = p @ a
    pg = p @ g
    pgp = pg @ p
    res = pa + np.swapaxes(pa, 1, 2) - pgp + q
    res = 0.5 * (res + np.swapaxes(res, 1, 2))
    abs_p = np.abs(p)
    bound = np.swapaxes(np.abs(a), 1, 2) @ abs_p
    bound += np.swapaxes(bound, 1, 2) + abs_p @ np.abs(g) @ abs_p + np.abs(q)
    norm_n = np.sqrt(_fro2(bound))
    rel = np.sqrt(_fro2(res)) / np.where(norm_n > 0, norm_n, 1.0)
    return res, np.where(np.isfinite(rel), rel, np.inf), a - np.swapaxes(pg, 1, 2), pgp, norm_n


def _newton_kleinman(a, g, q, p, ok, smith, shift):
    """Newton steps ``P += X``, ``(A - G P)^T X + X (A - G P) = -res(P)``, then the Hurwitz certificate.

    A design stops once its correction is below ``_NK_XTOL`` relative to P
    (it then takes that last correction), or once its residual no longer
    halves (rounding: it keeps its best iterate), or after ``_NK_MAXITER``
    steps.  It succeeds when its residual is at most ``_NK_ACCEPT`` relative
    (see :func:`_residual`) and ``A - G P`` is certified Hurwitz.  The
    relative size of the last correction estimates the error of P: the
    Lyapunov solve amplifies the rounding in the residual.  With `smith`,
    the Lyapunov equations are solved by the squared Smith iteration (its
    Cayley shift fixed per design: `shift`, the geometric mean of the
    eigenvalue moduli of the Hamiltonian, equal to that of ``A - G P``;
    the inverse then updated by Newton--Schulz), otherwise directly in
    Kronecker form.

    Returns P, the success flags and the error estimates.
    """
    n, s = a.shape[:2]
    best_rel = np.full(n, np.inf)
    best_p = p.copy()
    cert_p = p.copy()                            # the P whose residual the certificate uses
    best_res, best_pgp, best_n = np.zeros_like(p), np.zeros_like(p), np.zeros(n)
    norm_last = np.zeros(n)                      # |X|_F of a last correction taken after the residual
    error = np.full(n, np.inf)
    act = np.flatnonzero(ok)
    gamma = np.where(np.isfinite(shift) & (shift > 0), shift, np.nan)
    f = np.zeros((n, s, s)) if smith else None
    have_f = np.zeros(n, dtype=bool)
    for it in range(_NK_MAXITER):
        if act.size == 0:
            break
        pa = p[act]
        res, rel, ac, pgp, norm_n = _residual(a[act], g[act], q[act], pa)
        better = rel < best_rel[act]
        go = rel < 0.5 * best_rel[act]          # still converging
        sel = act[better]
        best_p[sel], cert_p[sel], best_rel[sel] = pa[better], pa[better], rel[better]
        best_res[sel], best_pgp[sel], best_n[sel] = res[better], pgp[better], norm_n[better]
        act, res, ac, pa = act[go], res[go], ac[go], pa[go]
        if act.size == 0:
            break
        if smith:
            x = _lyapunov_smith(ac, res, act, gamma, f, have_f)
        else:
            x = _lyapunov_direct(ac, res)
        norm_x = np.sqrt(_fro2(x))
        ratio = norm_x / np.maximum(np.sqrt(_fro2(pa)), np.finfo(float).tiny)
        fin = np.isfinite(ratio)
        error[act[fin]] = ratio[fin]
        pn = pa + x
        pn = 0.5 * (pn + np.swapaxes(pn, 1, 2))
        last = fin & (ratio <= _NK_XTOL)
        if last.any():                           # converged: take the correction, stop
            best_p[act[last]] = pn[last]
            norm_last[act[last]] = norm_x[last]
        more = fin & ~last
        act = act[more]
        p[act] = pn[more]
    accepted = ok & (best_rel <= _NK_ACCEPT)
    idx = np.flatnonzero(accepted)
    if idx.size:
        hurwitz = _certify_hurwitz(a[idx], g[idx], q[idx], cert_p[idx], best_res[idx], best_pgp[idx], best_n[idx],
                                   norm_last[idx])
        accepted[idx[~hurwitz]] = False
    return best_p, accepted, error


def _certify_hurwitz(a, g, q, p, res, pgp, norm_n, norm_x):
    """Whether ``A - G P`` is Hurwitz, by a Lyapunov certificate, else by powers of its Cayley transform.

    ``(A - G P)^T P + P (A - G P) = -(Q + P G P - res)``: when P and
    ``Q + P G P - res`` are positive definite (Cholesky, with a margin
    above rounding), ``A - G P`` is Hurwitz (Lyapunov).  Otherwise (Q only
    semidefinite, say), ``|Ad^(2^j)|_F < 1/2`` for some j, Ad the Cayley
    transform of ``A - G P`` (shift: the geometric mean of its eigenvalue
    moduli), bounds the spectral radius of Ad below one, i.e. the
    eigenvalues of ``A - G P`` in the open left half plane.  `norm_n` is
    the scale of the rounding errors in `res` (see :func:`_residual`);
    `norm_x` the norm of a last correction X added to P after its residual
    was formed: the Lyapunov margin also covers ``A - G (P + X)``
    (``2 |P| |G X| < lambda_min``).
    """
    n, s = a.shape[:2]
    m = q + pgp - res
    eye = np.eye(s)
    norm_p = np.sqrt(_fro2(p))
    margin = 1e-12 * np.sqrt(_fro2(m)) + 100 * _EPS * norm_n + 2 * norm_p * np.sqrt(_fro2(g)) * norm_x
    stack = np.concatenate([p - (1e-13 * norm_p)[:, None, None] * eye, m - margin[:, None, None] * eye])
    pd = _positive_definite(stack)
    hurwitz = pd[:n] & pd[n:]
    rest = np.flatnonzero(~hurwitz)
    if rest.size:
        acr = a[rest] - g[rest] @ p[rest]
        sign, logdet = np.linalg.slogdet(acr)
        good = (sign != 0) & np.isfinite(logdet)
        gam = np.exp(np.where(good, logdet, 0.0) / s)[:, None, None]
        ad = eye + 2 * gam * _inv_safe(np.where(good[:, None, None], acr - gam * eye, np.nan))
        hurwitz[rest] = _contracts(ad)
    return hurwitz


def _contracts(ad):
    """Whether some ``|ad^(2^j)|_F < 1/2`` (j < _SQUARINGS): then the spectral radius of ad is below one."""
    out = np.zeros(ad.shape[0], dtype=bool)
    idx = np.flatnonzero(np.isfinite(ad).all(axis=(1, 2)))
    m = ad[idx]
    for _ in range(_SQUARINGS):
        if idx.size == 0:
            break
        norm2 = _fro2(m)
        out[idx[norm2 < 0.25]] = True
        keep = (norm2 >= 0.25) & (norm2 < 1e300)
        idx, m = idx[keep], m[keep]
        m = m @ m
    return out
