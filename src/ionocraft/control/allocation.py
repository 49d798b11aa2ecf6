"""Constrained control allocation: the thrusts within their limits closest to a demanded wrench, with priorities.

The hover LQR asks for thrust deviations; what they mean is a body wrench:
vertical force and three torques, ``w = A u`` with ``A`` the rows (force z,
torque x (roll), torque y (pitch), torque z (yaw)) of the allocation
matrix.  When the command ``u_c`` leaves the thrust box ``[min_thrust,
max_thrust]`` (an ion thruster only pushes), clipping each thruster
changes every component of the wrench at once.  The allocator instead
solves, per vehicle and control step, the weighted least-squares problem::

    min_u  sum_k p_k (a_k . (u - u_c))^2 / |a_k|^2 + gamma |u - u_c|^2,   min_thrust <= u <= max_thrust,

that is ``min (u - u_c)^T H (u - u_c)`` over the box: the projection of
the LQR's command onto the box in the metric ``H`` (:func:`allocation_metric`).
The weights give priorities as PX4's allocator does: the vertical force and
the roll and pitch torques weigh :data:`PRIORITY` times the yaw torque
(each row normalized, so the weights compare thrust-sized errors), and
``gamma`` (:data:`REGULARIZATION`) keeps the thrusts near the command in the
directions that change no wrench (more than four thrusters).  A command
inside the box is returned unchanged (it is the minimizer), so the
allocating controller flies exactly the LQR's numbers until a limit is hit.

The problem is strictly convex and solved exactly (to rounding) by a primal
active-set method (Nocedal and Wright, *Numerical Optimization*, 16.5),
started from the clipped command, whose free set is solved by Cholesky:
plain scalar Python over arrays, compiled into the simulation kernel by
:func:`make_allocator` like the control law, and checked against SciPy's
bounded least squares (``scipy.optimize.lsq_linear``, BVLS) in the tests.

>>> import numpy as np
>>> from ionocraft.model.vehicle import load_vehicle
>>> v = load_vehicle("paper-ehdav")
>>> u = allocate(v, [0.0006, 0.0002, 0.0001, 0.0002])         # thruster 1 above its 0.5 mN limit
>>> bool(np.all(u <= v.thrust_limits[:, 1] + 1e-15)), bool(np.all(u >= 0))
(True, True)
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = ["PRIORITY", "REGULARIZATION", "WRENCH_ROWS", "allocate", "allocation_metric", "make_allocator"]

#: Rows of the 6 x M allocation matrix the allocator matches: force z, torque x (roll), y (pitch), z (yaw).
WRENCH_ROWS = (2, 3, 4, 5)
#: Weight of the vertical force and the roll and pitch torques relative to the yaw torque.
PRIORITY = 1e3
#: Weight of the distance to the command itself (N^-2 relative to the unit-norm rows).
REGULARIZATION = 1e-6
#: Iterations of the active-set method before the current (feasible) point is returned.
MAX_ITERATIONS_PER_THRUSTER = 4


def allocation_metric(alloc, priority=PRIORITY, regularization=REGULARIZATION):
    """The metric ``H`` of the allocation problem from allocation matrices.

    Parameters
    ----------
    alloc : array_like, shape (6, M) or (N, 6, M)
        Allocation matrices (force x, y, z; torque x, y, z per unit thrust).
    priority : float, optional
        Weight of the vertical force and the roll and pitch torques relative
        to the yaw torque (default :data:`PRIORITY`).
    regularization : float, optional
        ``gamma`` (default :data:`REGULARIZATION`).

    Returns
    -------
    numpy.ndarray, shape (M, M) or (N, M, M)
        ``sum_k p_k a_k a_k^T / |a_k|^2 + gamma I`` (rows with no authority,
        for example yaw at alpha = 0, left out), symmetric positive definite.
    """
    a = np.asarray(alloc, dtype=float)
    single = a.ndim == 2
    a = a[None] if single else a
    if a.ndim != 3 or a.shape[1] != 6:
        raise ParameterError(f"allocation matrices must have shape (6, M) or (N, 6, M), got {np.shape(alloc)}")
    if not (priority > 0 and regularization > 0):
        raise ParameterError("allocation priority and regularization must be > 0")
    rows = a[:, list(WRENCH_ROWS), :]
    norm = np.linalg.norm(rows, axis=2, keepdims=True)
    unit = np.divide(rows, norm, out=np.zeros_like(rows), where=norm > 1e-300)
    weights = np.array([priority, priority, priority, 1.0])
    h = np.einsum("nkm,k,nkl->nml", unit, weights, unit) + regularization * np.eye(a.shape[2])
    return h[0] if single else h


def make_allocator(jit=None):
    """Instantiate the allocator, decorated with `jit` (e.g. numba): ``project(H, b, c, lo, hi, u, ...)``.

    Parameters
    ----------
    jit : callable, optional
        Decorator of the functions (default none: interpreted).

    Returns
    -------
    callable
        ``project(H, b, c, lo, hi, u, status, g, p, chol)``: for column `b`
        of the (M, n) arrays `c` (command), `lo`, `hi` (limits) writes
        ``u[:, b]``, the minimizer of ``(u - c)^T H (u - c)`` over the box,
        ``H[i, j]`` read at row ``i M + j`` of the (>= M^2, n) array `H`
        (the layout of :attr:`ionocraft.control.law.Controller.options`);
        `status` (M,) int, `g`, `p` (M,) and `chol` (M, M) are scratch
        arrays.
    """
    wrap = jit if jit is not None else (lambda f: f)

    @wrap
    def solve_free(H, b, status, g, p, chol, m):
        """p = -H_FF^{-1} g_F on the free set (status 0), 0 elsewhere (Cholesky of H_FF in `chol`)."""
        idx = np.empty(m, dtype=np.int64)
        nf = 0
        for i in range(m):
            p[i] = 0.0
            if status[i] == 0:
                idx[nf] = i
                nf += 1
        for r in range(nf):
            for s in range(r + 1):
                acc = H[idx[r] * m + idx[s], b]
                for t in range(s):
                    acc -= chol[r, t] * chol[s, t]
                if r == s:
                    chol[r, r] = np.sqrt(acc) if acc > 0.0 else 1e-300
                else:
                    chol[r, s] = acc / chol[s, s]
        # forward: L y = -g_F ; back: L^T p_F = y   (y kept in p's free slots)
        for r in range(nf):
            acc = -g[idx[r]]
            for t in range(r):
                acc -= chol[r, t] * p[idx[t]]
            p[idx[r]] = acc / chol[r, r]
        for r in range(nf - 1, -1, -1):
            acc = p[idx[r]]
            for t in range(r + 1, nf):
                acc -= chol[t, r] * p[idx[t]]
            p[idx[r]] = acc / chol[r, r]
        return nf

    @wrap
    def project(H, b, c, lo, hi, u, status, g, p, chol):
        """u[:, b] = argmin over lo <= u <= hi of (u - c)^T H (u - c) (primal active set from the clipped c)."""
        m = c.shape[0]
        for i in range(m):
            ci = c[i, b]
            if ci < lo[i, b]:
                u[i, b] = lo[i, b]
                status[i] = 1          # at its lower bound
            elif ci > hi[i, b]:
                u[i, b] = hi[i, b]
                status[i] = 2          # at its upper bound
            else:
                u[i, b] = ci
                status[i] = 0
        solved = False
        for _ in range(MAX_ITERATIONS_PER_THRUSTER * m + 8):
            for i in range(m):
                acc = 0.0
                for j in range(m):
                    acc += H[i * m + j, b] * (u[j, b] - c[j, b])
                g[i] = acc
            if not solved:
                solve_free(H, b, status, g, p, chol, m)
                alpha = 1.0
                block = -1
                for i in range(m):
                    if status[i] != 0:
                        continue
                    if p[i] < 0.0:
                        r = (lo[i, b] - u[i, b]) / p[i]
                        if r < alpha:
                            alpha, block = r, i
                    elif p[i] > 0.0:
                        r = (hi[i, b] - u[i, b]) / p[i]
                        if r < alpha:
                            alpha, block = r, i
                if alpha < 0.0:
                    alpha = 0.0
                for i in range(m):
                    if status[i] == 0:
                        u[i, b] += alpha * p[i]
                if block >= 0:
                    if p[block] < 0.0:
                        u[block, b] = lo[block, b]
                        status[block] = 1
                    else:
                        u[block, b] = hi[block, b]
                        status[block] = 2
                else:
                    solved = True
                continue
            # u minimizes over the free set: release the bound with the most negative multiplier, if any
            worst = 0.0
            k = -1
            for i in range(m):
                if status[i] == 1:
                    lam = g[i]
                elif status[i] == 2:
                    lam = -g[i]
                else:
                    continue
                if lam < worst:
                    worst, k = lam, i
            if k < 0:
                return
            status[k] = 0
            solved = False

    return project


#: The allocator, interpreted.
PROJECT = make_allocator()


def allocate(vehicle, thrust_command, priority=PRIORITY, regularization=REGULARIZATION):
    """The admissible thrusts (N) closest to a thrust command's wrench, with priorities (see the module).

    Parameters
    ----------
    vehicle : Vehicle
    thrust_command : array_like, shape (M,) or (n, M)
        Thrust commands (N), for example the LQR's.
    priority, regularization : float, optional
        See :func:`allocation_metric`.

    Returns
    -------
    numpy.ndarray, shape like `thrust_command`
        Thrusts within ``vehicle.thrust_limits``; a command inside them is
        returned unchanged.
    """
    try:
        cmd = np.asarray(thrust_command, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("thrust_command must be numbers (N)") from None
    m = vehicle.n_thrusters
    if not np.all(np.isfinite(cmd)):
        raise ParameterError("thrust_command must be finite numbers (N)")
    if cmd.shape[-1:] != (m,) or cmd.ndim > 2:
        raise ParameterError(f"thrust_command must have shape ({m},) or (n, {m}), got {cmd.shape}")
    c = np.ascontiguousarray(np.atleast_2d(cmd).T)
    n = c.shape[1]
    h = np.repeat(allocation_metric(vehicle.allocation_matrix(), priority, regularization).reshape(m * m, 1), n, axis=1)
    limits = vehicle.thrust_limits
    lo = np.repeat(limits[:, :1], n, axis=1)
    hi = np.repeat(limits[:, 1:], n, axis=1)
    u = np.empty_like(c)
    status = np.zeros(m, dtype=np.int64)
    g, p, chol = np.empty(m), np.empty(m), np.empty((m, m))
    for b in range(n):
        PROJECT(h, b, c, lo, hi, u, status, g, p, chol)
    return u.T.reshape(cmd.shape)
