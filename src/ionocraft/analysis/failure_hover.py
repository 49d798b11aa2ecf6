"""Does a design survive the loss of any one thruster?  Relaxed hovers of many designs at once.

For each design and each single lost thruster, this module looks for a
relaxed hover (:mod:`ionocraft.analysis.relaxed_hover`: constant thrusts and
a constant spin ``w = r n`` about a vertical axis n with ``tau(u) = w x J w
+ D w`` and ``F(u) = m g n``) of the remaining thrusters, with every thrust
at or above its lower limit, and reports how far the best one found stays
below the upper limits.  The search is a multistart Levenberg-Marquardt
solve of the same four scaled equations, batched over designs, failures
and starting points in NumPy (every row one small 4 x (k + 1) system), not a
:func:`scipy.optimize.least_squares` call per start: the same solutions to
rounding, hundreds of designs per second where
:func:`~ionocraft.analysis.relaxed_hover.relaxed_hover` takes seconds for one
failure of one design.

The search has no upper thrust limit, so that a design that cannot survive
is told by how much: the *headroom* of a solution is the smallest distance
of a working thrust to its upper limit (N), negative when a thrust is above
it; the best solution of a failure is the one of largest headroom, and the
design's margin is the smallest of these over the failures (the worst
failure).  A thrust that sits on its lower limit (zero: the ionocraft's
thruster beside the lost one) is within the limits.  Where the working
thrusters leave a family of solutions (more than three of them), the
headroom is that of the best member found: a lower bound.

>>> from ionocraft.model.vehicle import load_vehicle
>>> res = single_failure_hover_of(load_vehicle("paper-ehdav"))
>>> bool(res.survives[0]), int(res.worst[0]) in (1, 2, 3, 4)
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .relaxed_hover import RESIDUAL_TOLERANCE, reduced_attitude_controllable, reduced_attitude_linearization

__all__ = ["FailureHover", "single_failure_hover", "single_failure_hover_of", "DEFAULT_STARTS"]

#: Starting points per design and failure (the level hover's thrusts first, then random thrusts and rates).
DEFAULT_STARTS = 12
#: Levenberg-Marquardt iterations at most per start.
MAX_ITERATIONS = 40
#: A headroom above -this x the weight counts as within the limits: the accuracy of a solution's thrusts (its
#: residuals are below RESIDUAL_TOLERANCE, scaled by m g), e.g. a family's best member with the rotor opposite a
#: lost one at zero and the others at m g / 4 (a hexacopter), found to 1e-11 m g.
WITHIN = 1e-9


@dataclass(frozen=True)
class FailureHover:
    """The best relaxed hover of each design with each single thruster lost (:func:`single_failure_hover`).

    Attributes
    ----------
    headroom : numpy.ndarray, shape (n, M)
        Column j: thruster j + 1 lost; the best solution's smallest distance (N) of a working thrust below its
        upper limit (negative: above it; NaN: no relaxed hover found even beyond the limits).
    rate : numpy.ndarray, shape (n, M)
        Its spin rate (rad/s; 0: a level hover).
    thrust : numpy.ndarray, shape (n, M, M)
        Its thrusts (N; 0 for the lost thruster).
    controllable : numpy.ndarray of bool, shape (n, M)
        Whether its linearized reduced attitude (2 + 3 states) is controllable from the working thrusters.
    survives : numpy.ndarray of bool, shape (n,)
        A relaxed hover within the limits for every single failure (a headroom >= -:data:`WITHIN` m g).
    margin : numpy.ndarray, shape (n,)
        The smallest headroom over the failures (N; NaN where a failure has no solution at all).
    worst : numpy.ndarray of int, shape (n,)
        The thruster (from 1) whose loss gives that margin.
    starts : int
        Starting points per design and failure.
    """

    headroom: np.ndarray
    rate: np.ndarray
    thrust: np.ndarray
    controllable: np.ndarray
    survives: np.ndarray
    margin: np.ndarray
    worst: np.ndarray
    starts: int


def _residuals(z, Wf, Wt, J, D, weight, length):
    """Scaled residuals (R, 4) of the relaxed-hover equations at z = (thrusts, rate), rows of problems."""
    u, r = z[:, :-1], z[:, -1]
    F = np.sum(Wf * u[:, None, :], axis=2)        # (sums, not einsum: the same bits in any batch)
    size = np.sqrt(np.sum(F * F, axis=1))
    n = np.where(size[:, None] > 0, F / np.where(size > 0, size, 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
    w = r[:, None] * n
    torque = np.sum(Wt * u[:, None, :], axis=2) - np.cross(w, J * w) - D * w
    return np.column_stack([(size - weight) / weight, torque / (weight * length)[:, None]])


def _solve(z, lower, scale, args):
    """Projected Levenberg-Marquardt from starts z (R, k + 1) with z[:, :k] >= lower: (z, max |residual|)."""
    R, p = z.shape
    lam = np.full(R, 1e-3)
    f = _residuals(z, *args)
    cost = np.sum(f * f, axis=1)
    eye = np.eye(p)
    h = 1e-7 * scale
    for _ in range(MAX_ITERATIONS):
        # rows still working: not converged, and not stalled (a damping this large: no root near)
        live = (np.max(np.abs(f), axis=1) > 0.1 * RESIDUAL_TOLERANCE) & (lam < 1e6)
        if not live.any():
            break
        idx = np.flatnonzero(live)
        zl, fl = z[idx], f[idx]
        sub = tuple(a[idx] for a in args)
        jac = np.empty((idx.size, 4, p))
        for j in range(p):               # central differences in the scaled unknowns
            e = np.zeros_like(zl)
            e[:, j] = h[idx, j]
            jac[:, :, j] = (_residuals(zl + e, *sub) - _residuals(zl - e, *sub)) / (2e-7)
        jtj = np.sum(jac[:, :, :, None] * jac[:, :, None, :], axis=1)
        g = np.sum(jac * fl[:, :, None], axis=1)
        diag = np.diagonal(jtj, axis1=1, axis2=2)
        system = jtj + lam[idx, None, None] * (diag[:, :, None] * eye + 1e-12 * eye)
        try:
            step = -np.linalg.solve(system, g[..., None])[..., 0] * scale[idx]
        except np.linalg.LinAlgError:
            step = -np.stack([np.linalg.lstsq(s, gg, rcond=None)[0] for s, gg in zip(system, g)]) * scale[idx]
        trial = zl + step
        trial[:, :-1] = np.maximum(trial[:, :-1], lower[idx])
        ft = _residuals(trial, *sub)
        ct = np.sum(ft * ft, axis=1)
        better = np.isfinite(ct) & (ct < cost[idx])
        z[idx[better]], f[idx[better]], cost[idx[better]] = trial[better], ft[better], ct[better]
        lam[idx] = np.where(better, np.maximum(lam[idx] / 5.0, 1e-12), np.minimum(lam[idx] * 4.0, 1e12))
    return z, np.max(np.abs(f), axis=1)


def _controllable(Wt, J, D, n, r):
    """The PBH test of the reduced attitude's linearization, batched (Wt: the working thrusters' torque rows)."""
    W = np.concatenate([np.zeros(Wt.shape[:-2] + (3, Wt.shape[-1])), Wt], axis=-2)
    A, B = reduced_attitude_linearization(W, J, D, n, r)
    return reduced_attitude_controllable(A, B)


def single_failure_hover(allocation, thrust_limits, inertia, damping, weight, starts=DEFAULT_STARTS, seed=0):
    """The best relaxed hover of each design with each single thruster lost, batched over the designs.

    Parameters
    ----------
    allocation : array_like, shape (n, 6, M)
        Allocation matrices (thrusts to body force and torque).
    thrust_limits : array_like, shape (n, M, 2)
        Lower and upper thrust limits (N; the upper may be inf).
    inertia : array_like, shape (n, 3)
        Principal inertias (kg m^2).
    damping : array_like, shape (n, 3) or (n, 6)
        Rotational damping (N m s/rad; of six, the last three: roll, pitch, yaw).
    weight : array_like, shape (n,)
        m g (N).
    starts : int, optional
        Starting points per design and failure (default :data:`DEFAULT_STARTS`).
    seed : int, optional
        Seed of the starting points.

    Returns
    -------
    FailureHover
    """
    W = np.asarray(allocation, dtype=float)
    n, _, M = W.shape
    limits = np.asarray(thrust_limits, dtype=float).reshape(n, M, 2)
    J = np.asarray(inertia, dtype=float).reshape(n, 3)
    D = np.asarray(damping, dtype=float).reshape(n, -1)[:, -3:]
    weight = np.asarray(weight, dtype=float).reshape(n)
    S = max(int(starts), 1)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 29, 5])
    if M < 2:
        nothing = np.full((n, M), np.nan)
        return FailureHover(headroom=nothing, rate=nothing, thrust=np.full((n, M, M), np.nan),
                            controllable=np.zeros((n, M), dtype=bool), survives=np.zeros(n, dtype=bool),
                            margin=np.full(n, np.nan), worst=np.ones(n, dtype=np.int64), starts=S)
    # one problem per design and lost thruster (row p = design p // M, thruster p % M lost), all solved at once
    work = np.array([[i for i in range(M) if i != j] for j in range(M)])           # (M, k)
    k = M - 1
    P = n * M
    Wk = np.moveaxis(W[:, :, work], 1, 2).reshape(P, 6, k)
    lo = limits[:, work, 0].reshape(P, k)
    hi = limits[:, work, 1].reshape(P, k)
    Jp, Dp, wp = np.repeat(J, M, axis=0), np.repeat(D, M, axis=0), np.repeat(weight, M)
    length = np.maximum(np.max(np.linalg.norm(Wk[:, 3:], axis=1), axis=1), 1e-12)
    natural = np.sqrt(wp * length / Jp.min(axis=1))
    cap = np.maximum(np.minimum(hi, 2.0 * wp[:, None]), lo + wp[:, None])
    # the starts: the level hover's thrusts (no spin), then thrusts uniform in [lo, cap] with spins
    # log-uniform over 0.01 to 10 natural rates (and damping's rate), both signs
    # (the same unit draws for every problem: a design's answer does not depend on the batch it is in)
    u0 = lo[:, None, :] + (cap - lo)[:, None, :] * rng.uniform(size=(S, k))[None]
    level = np.linalg.pinv(Wk[:, :3])[:, :, 2] * wp[:, None]
    u0[:, 0] = np.clip(level, lo, cap)
    factor = 10.0 ** rng.uniform(-2.0, 1.0, size=S) * rng.choice([-1.0, 1.0], size=S)
    r0 = natural[:, None] * factor[None, :]
    r0[:, :2] = 0.0
    damped = np.max(Dp, axis=1) > 0
    if damped.any() and S > 4:
        r0[damped, 2:4] = ((wp * length / np.where(damped, np.max(Dp, axis=1), 1.0))[damped, None]
                           * np.array([1.0, -1.0]))
    z0 = np.concatenate([u0, r0[..., None]], axis=2).reshape(P * S, k + 1)
    rep = np.repeat(np.arange(P), S)
    scale = np.concatenate([(cap - lo)[rep], natural[rep, None]], axis=1)
    args = (Wk[rep, :3], Wk[rep, 3:], Jp[rep], Dp[rep], wp[rep], length[rep])
    z, res = _solve(z0, lo[rep], scale, args)
    ok = (res <= RESIDUAL_TOLERANCE) & np.all(np.isfinite(z), axis=1)
    room = np.where(ok, np.min(hi[rep] - z[:, :-1], axis=1), -np.inf).reshape(P, S)
    # the largest headroom; among solutions as good (a family), the slowest spin (a level hover if any)
    top = np.max(room, axis=1, keepdims=True)
    spin = np.abs(z[:, -1]).reshape(P, S)
    best = np.argmin(np.where(room >= top - 1e-9 * wp[:, None], spin, np.inf), axis=1)
    best = np.where(np.isfinite(top[:, 0]), best, 0)
    found = np.isfinite(room[np.arange(P), best])
    zb = z[(np.arange(P) * S + best)[found]]
    headroom = np.full(P, np.nan)
    rate = np.full(P, np.nan)
    thrust = np.full((P, M), np.nan)
    controllable = np.zeros(P, dtype=bool)
    headroom[found] = room[found, best[found]]
    rate[found] = zb[:, -1]
    full = np.zeros((int(found.sum()), M))
    np.put_along_axis(full, work[np.flatnonzero(found) % M], zb[:, :-1], axis=1)
    thrust[found] = full
    if found.any():
        F = np.sum(Wk[found, :3] * zb[:, None, :-1], axis=2)
        axis = F / np.linalg.norm(F, axis=1, keepdims=True)
        controllable[found] = _controllable(Wk[found, 3:], Jp[found], Dp[found], axis, zb[:, -1])
    headroom, rate = headroom.reshape(n, M), rate.reshape(n, M)
    thrust, controllable = thrust.reshape(n, M, M), controllable.reshape(n, M)
    within = headroom >= -WITHIN * weight[:, None]
    survives = np.all(within, axis=1)
    filled = np.where(np.isnan(headroom), -np.inf, headroom)
    worst = np.argmin(filled, axis=1)
    margin = headroom[np.arange(n), worst]
    return FailureHover(headroom=headroom, rate=rate, thrust=thrust, controllable=controllable, survives=survives,
                        margin=margin, worst=worst + 1, starts=S)


def single_failure_hover_of(vehicle, damping=None, starts=DEFAULT_STARTS, seed=0):
    """:func:`single_failure_hover` of one vehicle (a batch of one).

    Parameters
    ----------
    vehicle : Vehicle
    damping : array_like, shape (6,), optional
        Damping instead of the vehicle's.
    starts, seed : int, optional
        As for :func:`single_failure_hover`.

    Returns
    -------
    FailureHover
    """
    d = np.asarray(vehicle.damping if damping is None else damping, dtype=float)
    return single_failure_hover(vehicle.allocation_matrix()[None], vehicle.thrust_limits[None],
                                np.asarray(vehicle.inertia, dtype=float)[None], d[None],
                                np.array([vehicle.mass * vehicle.gravity]), starts=starts, seed=seed)

