"""Batched linear-algebra pieces of the Riccati solver: Lyapunov equations and safe inverses (N systems at once).

:func:`_lyapunov_smith` (the squared Smith iteration of the Cayley
transform) and :func:`_lyapunov_direct` (the Kronecker form, chunked) solve
``Ac^T X + X Ac = -C`` for a batch; :func:`_inv_safe` and :func:`_solve_safe`
give NaN where a matrix is singular instead of raising, so that one bad
system of a batch does not stop the others.  Used by
:mod:`ionocraft.control.riccati`'s Newton-Kleinman refinement.
"""

from __future__ import annotations

import numpy as np

__all__ = []

#: squaring limit of the Smith iteration and of the Riccati solver's Hurwitz certificate; the Smith iteration
#: stops at |M|_F^2 < _SMITH_TOL, M the current power of the Cayley transform: X relative to about 1e-6,
#: enough for Newton's steps (the correction is what is inexact, not the residual)
_SQUARINGS = 40
_SMITH_TOL = 1e-3
#: designs per direct (Kronecker) Lyapunov solve in the retry: s^4 doubles each
_KRON_CHUNK = 128


def _fro2(x):
    """Squared Frobenius norms of a stack."""
    return np.einsum("nij,nij->n", x, x)


def _inv_safe(x):
    """np.linalg.inv on a stack; a singular (or non-finite) matrix gives NaN instead of raising."""
    try:
        return np.linalg.inv(x)
    except np.linalg.LinAlgError:
        pass
    out = np.full_like(x, np.nan)
    for i, xi in enumerate(x):
        try:
            out[i] = np.linalg.inv(xi)
        except np.linalg.LinAlgError:
            pass
    return out


def _solve_safe(m, rhs):
    """np.linalg.solve on a stack; a singular (or non-finite) system gives NaN instead of raising."""
    try:
        return np.linalg.solve(m, rhs)
    except np.linalg.LinAlgError:
        pass
    out = np.full(rhs.shape, np.nan)
    for i in range(m.shape[0]):
        try:
            out[i] = np.linalg.solve(m[i], rhs[i])
        except np.linalg.LinAlgError:
            pass
    return out


def _lyapunov_smith(ac, c, act, gamma, f, have_f):
    """X with ``Ac^T X + X Ac = -C`` by the squared Smith iteration (NaN where it does not converge).

    Cayley transform ``Ad = (Ac - gamma I)^-1 (Ac + gamma I) = I + 2 gamma F``
    with ``F = (Ac - gamma I)^-1``: the equation becomes ``X = Ad^T X Ad + Cd``,
    ``Cd = 2 gamma F^T C F``, solved by ``X <- X + M^T X M``, ``M <- M^2``
    from ``M = Ad`` until ``|M|_F^2 < _SMITH_TOL`` (the rest below about
    1e-6 relative).  The shift, the geometric mean of the eigenvalue moduli
    of Ac, is cached per design in `gamma` (computed here where NaN);
    later steps refine the previous F (cached in `f`) by two Newton--Schulz
    steps, falling back to an inversion when that does not reach rounding
    level.
    """
    k, s = ac.shape[:2]
    eye = np.eye(s)
    new = ~have_f[act]
    unset = np.flatnonzero(np.isnan(gamma[act]))
    if unset.size:
        sign, logdet = np.linalg.slogdet(ac[unset])
        good = (sign != 0) & np.isfinite(logdet)
        gamma[act[unset]] = np.where(good, np.exp(np.where(good, logdet, 0.0) / s), np.nan)
    gam = gamma[act][:, None, None]
    shifted = ac - gam * eye
    fa = np.full((k, s, s), np.nan)
    old = np.flatnonzero(~new)
    if old.size:
        fo, mo = f[act[old]], shifted[old]
        for _ in range(2):
            fo = fo @ (2 * eye - mo @ fo)
        close = _fro2(eye - mo @ fo) < 1e-24
        fa[old[close]] = fo[close]
        new[old[~close]] = True
    if new.any():
        fa[new] = _inv_safe(shifted[new])
    f[act] = fa
    have_f[act] = np.isfinite(fa).all(axis=(1, 2))
    x = 2 * gam * (np.swapaxes(fa, 1, 2) @ c @ fa)
    m = eye + 2 * gam * fa
    out = np.full((k, s, s), np.nan)
    idx = np.flatnonzero(np.isfinite(x).all(axis=(1, 2)))
    m, x = m[idx], x[idx]
    for _ in range(_SQUARINGS):
        if idx.size == 0:
            break
        x = x + np.swapaxes(m, 1, 2) @ x @ m
        norm2 = _fro2(m)
        fin = norm2 < _SMITH_TOL                 # the rest, |M^2|^2 < |M|^4 relative, is negligible
        if fin.any():
            out[idx[fin]] = x[fin]
            keep = ~fin & (norm2 < 1e300)
            idx, m, x = idx[keep], m[keep], x[keep]
        m = m @ m
    return out


def _lyapunov_direct(ac, c):
    """X with ``Ac^T X + X Ac = -C`` from the Kronecker form ``(Ac^T (x) I + I (x) Ac^T) vec X = -vec C``.

    ``s^2 x s^2`` systems, solved ``_KRON_CHUNK`` designs at a time (NaN where singular).
    """
    k, s = ac.shape[:2]
    eye = np.eye(s)
    act_t = np.swapaxes(ac, 1, 2)
    out = np.empty((k, s, s))
    for start in range(0, k, _KRON_CHUNK):
        at = act_t[start:start + _KRON_CHUNK]
        # row-major vec: vec(Ac^T X) = (Ac^T (x) I) vec X, vec(X Ac) = (I (x) Ac^T) vec X
        kron = (at[:, :, None, :, None] * eye[None, None, :, None, :]
                + eye[None, :, None, :, None] * at[:, None, :, None, :]).reshape(-1, s * s, s * s)
        x = _solve_safe(kron, -c[start:start + _KRON_CHUNK].reshape(-1, s * s, 1))
        out[start:start + _KRON_CHUNK] = x.reshape(-1, s, s)
    return 0.5 * (out + np.swapaxes(out, 1, 2))
