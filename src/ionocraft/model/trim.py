"""Hover trim: the thrusts that hold a level hover within every thruster's limits.

At hover (eqs. 18 and 29: level attitude, zero velocity and acceleration)
the thrusters must produce the body wrench ``[0, 0, m g, 0, 0, 0]``.  The
trim is the admissible thrust vector ``u`` with ``A u = w_hover`` and
``min_thrust <= u <= max_thrust`` of least norm (for the paper's vehicles the
unique solution: eq. 19, ``F_i = m g / 4``, and eq. 30,
``F_i = m g / (4 cos alpha)``).  When no admissible thrust exists,
:class:`~ionocraft.errors.HoverInfeasibleError` says which limits are
violated and by how much.

:func:`batch_hover_trim` solves the same problem for many designs at once
(:class:`~ionocraft.model.vehicle.BatchVehicles`), with the same scaling,
tolerances and messages, and one SVD per distinct scaled allocation (designs
that differ only in their thrust limits share it).

>>> from ionocraft.model.vehicle import load_vehicle
>>> trim = hover_trim(load_vehicle("paper-quadcopter"))
>>> bool(np.allclose(trim.thrust, 0.030 * 9.81 / 4))
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..errors import HoverInfeasibleError
from ..io.reprs import compact_repr, short_repr
from ..units import format_si
from .states import N_STATES, YAW
from .vehicle import distinct_rows

__all__ = ["HoverTrim", "hover_trim", "hover_wrench", "hover_state", "BatchHoverTrim", "batch_hover_trim"]

_EPS = np.finfo(float).eps

_RESIDUAL_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class HoverTrim:
    """Result of :func:`hover_trim`.

    Attributes
    ----------
    thrust : numpy.ndarray, shape (N,)
        Hover thrust per thruster (N).
    state : numpy.ndarray, shape (12,)
        The hover state (zero except yaw).
    wrench : numpy.ndarray, shape (6,)
        The body wrench the thrust produces (N, N m).
    residual : float
        Relative residual ``|A u - w_hover| / (m g)`` (0 up to rounding).
    at_limit : numpy.ndarray of bool, shape (N,)
        Thrusters whose hover thrust sits on a limit.
    margin : numpy.ndarray, shape (N,)
        Distance (N) from each hover thrust to its nearest limit.
    unique : bool
        True when the allocation has no null space, so the trim is the only
        thrust vector that holds hover.
    """

    def __repr__(self):
        """One line: the hover thrusts, the smallest margin to a limit, unique or not."""
        thrust = ", ".join(f"{u:.4g}" for u in self.thrust[:6]) + (", ..." if len(self.thrust) > 6 else "")
        margin = f"margin {np.min(self.margin):.3g} N" if np.size(self.margin) else ""
        return short_repr(self, f"thrust [{thrust}] N", margin, "unique" if self.unique else "not unique")

    thrust: np.ndarray
    state: np.ndarray
    wrench: np.ndarray
    residual: float
    at_limit: np.ndarray
    margin: np.ndarray
    unique: bool


def hover_wrench(vehicle):
    """Body wrench [0, 0, m g, 0, 0, 0] (N, N m) that holds level hover.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    numpy.ndarray, shape (6,)
    """
    return np.array([0.0, 0.0, vehicle.weight, 0.0, 0.0, 0.0])


def hover_state(yaw=0.0):
    """The 12-state hover equilibrium at a given yaw.

    Parameters
    ----------
    yaw : float, optional
        Yaw angle (rad), default 0.

    Returns
    -------
    numpy.ndarray, shape (12,)
    """
    state = np.zeros(N_STATES)
    state[YAW] = yaw
    return state


def _scaling(weight, position, reaction_torque):
    """Row scaling of the allocation so that forces and torques are O(1).

    `weight` (...), `position` (..., N, 3) and `reaction_torque` (..., N)
    of one design or of many (leading axes); returns (..., 6).
    """
    arm = np.maximum(np.sqrt(np.vecdot(position, position)).max(axis=-1, initial=0.0), 1e-12)
    arm = np.maximum(arm, np.abs(reaction_torque).max(axis=-1, initial=0.0))
    one = np.ones_like(arm)
    return np.stack([one, one, one, 1 / arm, 1 / arm, 1 / arm], axis=-1) / np.asarray(weight)[..., None]


def _level_message(name, weight, wrench):
    """Why no thrust holds level hover: `wrench` is the best residual wrench (6,)."""
    return (f"{name} cannot hover level: no combination of thrusts gives a vertical force "
            f"m g = {_format_force(weight)} with zero torque (best residual force "
            f"{_format_force(float(np.linalg.norm(wrench[:3])))}, torque {float(np.linalg.norm(wrench[3:])):.3g} N m)")


def _format_force(value):
    return format_si(value, "N")


@lru_cache(maxsize=16384)
def _violation(u, lo, hi, tol):
    """The text of one thruster's violated limit (None if it violates none); floats, cached (sweeps repeat them)."""
    if u > hi + tol:
        pct = f" ({100 * (u - hi) / hi:.0f}% over)" if hi > 0 else ""
        return (f"need{{s}} {_format_force(u)}, above max_thrust {_format_force(hi)} "
                f"by {_format_force(u - hi)}{pct}")
    if u < lo - tol:
        return (f"need{{s}} {_format_force(u)}, below min_thrust {_format_force(lo)} "
                f"by {_format_force(lo - u)}")
    return None


def _violations(limits, thrust, tol):
    """One message per group of thrusters that violate the same limit by the same amount (limits (N, 2))."""
    groups = {}
    tol = float(tol)
    thrust = thrust.tolist() if isinstance(thrust, np.ndarray) else thrust
    limits = limits.tolist() if isinstance(limits, np.ndarray) else limits
    for i, (u, (lo, hi)) in enumerate(zip(thrust, limits)):
        text = _violation(float(u), float(lo), float(hi), tol)
        if text is None:
            continue
        groups.setdefault(text, []).append(i + 1)
    out = []
    for text, idx in groups.items():
        if len(idx) == 1:
            out.append(f"thruster {idx[0]} " + text.format(s="s"))
        else:
            out.append(f"thrusters {', '.join(map(str, idx))} each " + text.format(s=""))
    return out


def hover_trim(vehicle, yaw=0.0):
    """Thrusts that hold level hover within the thrust limits.

    Parameters
    ----------
    vehicle : Vehicle
    yaw : float, optional
        Yaw of the hover state (rad); hover thrust does not depend on it.

    Returns
    -------
    HoverTrim

    Raises
    ------
    HoverInfeasibleError
        If no thrust produces the hover wrench, or none does within the limits.
        The message names each violated limit and by how much.
    """
    alloc = vehicle.allocation_matrix()
    target = hover_wrench(vehicle)
    scale = _scaling(vehicle.weight, np.array([t.position for t in vehicle.thrusters]),
                     np.array([t.reaction_torque for t in vehicle.thrusters]))
    a_s = scale[:, None] * alloc
    w_s = scale * target
    n = vehicle.n_thrusters
    limits = vehicle.thrust_limits
    tol = 1e-9 * vehicle.weight

    u0, *_ = np.linalg.lstsq(a_s, w_s, rcond=None)
    residual = float(np.linalg.norm(a_s @ u0 - w_s))
    if residual > 1e-7:
        wrench = alloc @ u0 - target
        raise HoverInfeasibleError(
            _level_message(vehicle.name, vehicle.weight, wrench), required_thrust=None, violations=["hover wrench outside the range of the allocation matrix"])
    # Rank at the same relative tolerance as the residual test: a direction the
    # thrusters reach only at the 1e-9 level does not make the trim unique.
    rank = np.linalg.matrix_rank(a_s, tol=1e-9 * max(np.linalg.norm(a_s, 2), 1e-300))
    unique = rank == n
    thrust = u0
    if np.any(u0 < limits[:, 0] - tol) or np.any(u0 > limits[:, 1] + tol):
        if unique:
            problems = _violations(limits, u0, tol)
            raise HoverInfeasibleError(
                f"{vehicle.name} cannot hover: " + "; ".join(problems), required_thrust=u0,
                violations=problems)
        # Least total limit violation (LP), to decide feasibility and explain.
        from scipy.optimize import linprog  # only here: importing scipy.optimize costs ~0.4 s

        lo = np.where(np.isfinite(limits[:, 0]), limits[:, 0], -1e300) / vehicle.weight
        hi = np.where(np.isfinite(limits[:, 1]), limits[:, 1], 1e300) / vehicle.weight
        # variables: u (n), s_low (n), s_high (n);  lo - s_low <= u <= hi + s_high
        cost = np.concatenate([np.zeros(n), np.ones(2 * n)])
        eye = np.eye(n)
        a_ub = np.block([[-eye, -eye, np.zeros((n, n))], [eye, np.zeros((n, n)), -eye]])
        b_ub = np.concatenate([-lo, hi])
        a_eq = np.hstack([a_s * vehicle.weight, np.zeros((6, 2 * n))])
        bounds = [(None, None)] * n + [(0, None)] * (2 * n)
        lp = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=w_s, bounds=bounds, method="highs")
        u_lp = lp.x[:n] * vehicle.weight
        if lp.fun * vehicle.weight > tol:
            problems = _violations(limits, u_lp, tol)
            raise HoverInfeasibleError(
                f"{vehicle.name} cannot hover within its thrust limits: " + "; ".join(problems),
                required_thrust=u_lp, violations=problems)
        thrust = _least_norm_bounded(a_s, w_s, limits, u_lp, vehicle.weight)
    thrust = np.clip(thrust, limits[:, 0], limits[:, 1])
    dist = np.minimum(thrust - limits[:, 0], limits[:, 1] - thrust)
    return HoverTrim(
        thrust=thrust, state=hover_state(yaw), wrench=alloc @ thrust,
        residual=float(np.linalg.norm(a_s @ thrust - w_s)), at_limit=dist <= 1e-7 * vehicle.weight,
        margin=dist, unique=bool(unique),
    )


def _least_norm_bounded(a_s, w_s, limits, start, weight):
    """min |u|^2 subject to A u = w and the bounds, from a feasible start (SLSQP)."""
    from scipy.optimize import minimize

    lo = limits[:, 0] / weight
    hi = limits[:, 1] / weight
    a_eq = a_s * weight
    res = minimize(
        lambda z: float(z @ z), start / weight, jac=lambda z: 2 * z, method="SLSQP",
        bounds=[(None if not np.isfinite(l) else l, None if not np.isfinite(h) else h) for l, h in zip(lo, hi)],
        constraints=[{"type": "eq", "fun": lambda z: a_eq @ z - w_s, "jac": lambda z: a_eq}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    z = res.x if res.success and np.linalg.norm(a_eq @ res.x - w_s) < 1e-9 else start / weight
    return z * weight


# --------------------------------------------------------------------------- many designs

@dataclass(frozen=True, eq=False)
class BatchHoverTrim:
    """Result of :func:`batch_hover_trim` (leading axis: design).

    Attributes
    ----------
    thrust : numpy.ndarray, shape (n, N)
        Hover thrust per thruster (N); NaN where hover is infeasible or the
        design is invalid.
    feasible : numpy.ndarray of bool, shape (n,)
        True where an admissible thrust holds level hover.
    margin : numpy.ndarray, shape (n,)
        Smallest distance (N) from a hover thrust to its nearest limit;
        negative where infeasible (minus the largest violation of the
        least-norm, or least-violation, thrust); NaN when no thrust at all
        gives the hover wrench, or the design is invalid.
    unique : numpy.ndarray of bool, shape (n,)
        True where the allocation has no null space.
    residual : numpy.ndarray, shape (n,)
        Relative residual ``|A u - w_hover| / (m g)`` of the least-norm thrust.
    errors : list of (str or None)
        Why hover is infeasible (the message of
        :class:`~ionocraft.errors.HoverInfeasibleError`) or the design is
        invalid; None where feasible.
    """

    __repr__ = compact_repr

    thrust: np.ndarray
    feasible: np.ndarray
    margin: np.ndarray
    unique: np.ndarray
    residual: np.ndarray
    errors: list = field(repr=False)

    def subset(self, index):
        """The designs selected by integer `index`.

        Parameters
        ----------
        index : array_like of int
        """
        index = np.asarray(index)
        return BatchHoverTrim(thrust=self.thrust[index], feasible=self.feasible[index],
                              margin=self.margin[index], unique=self.unique[index],
                              residual=self.residual[index], errors=[self.errors[i] for i in index])


def _least_norm_hover(a_s, w_s):
    """Least-norm u with ``A_s u = [0, 0, w_s, 0, 0, 0]`` per design (one batched SVD, lstsq's cutoff).

    Returns the thrust (n, N), the residual norm (n,) and the rank of A_s at
    relative tolerance 1e-9 (n,).
    """
    n, m = a_s.shape[0], a_s.shape[2]
    u, s, vt = np.linalg.svd(a_s, full_matrices=False)
    smax = s[:, :1]
    cut = _EPS * max(6, m) * smax            # lstsq's rcond=None cutoff
    inv = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
    coef = u[:, 2, :] * w_s[:, None] * inv   # U^T w_s / s
    u0 = np.einsum("nkj,nk->nj", vt, coef)
    w_target = np.zeros((n, 6))
    w_target[:, 2] = w_s
    residual = np.linalg.norm(np.einsum("nij,nj->ni", a_s, u0) - w_target, axis=1)
    rank = np.sum(s > 1e-9 * smax, axis=1)
    return u0, residual, rank


def batch_hover_trim(vehicles):
    """Least-norm admissible hover thrust of many designs (:func:`hover_trim` over a batch).

    Per design, the allocation rows are scaled as in :func:`hover_trim` and
    the least-norm solution of ``A u = [0, 0, m g, 0, 0, 0]`` comes from one
    batched SVD (the cutoff of ``lstsq``), once per distinct scaled
    allocation and weight (:func:`~ionocraft.model.vehicle.distinct_rows`).
    When it lies within the thrust
    limits it is the trim.  When it does not and the allocation is
    injective (unique trim), hover is infeasible, with the message of
    ``hover_trim``.  When it does not and the thrusters are redundant, the
    design goes through ``hover_trim`` itself (LP feasibility and bounded
    least norm).

    Parameters
    ----------
    vehicles : ionocraft.model.vehicle.BatchVehicles

    Returns
    -------
    BatchHoverTrim

    >>> from ionocraft.model.vehicle import batch_vehicles, load_vehicle
    >>> trim = batch_hover_trim(batch_vehicles(load_vehicle("paper-ehdav"), {"max_thrust": [5e-4, 1e-4]}))
    >>> trim.feasible.tolist()
    [True, False]
    """
    bv = vehicles
    n, m = bv.n_designs, bv.n_thrusters
    alloc = bv.allocation_matrix()
    weight = bv.weight
    scale = _scaling(weight, bv.position, bv.reaction_torque)
    a_s = scale[:, :, None] * alloc
    w_s = scale[:, 2] * weight               # [0, 0, 1, 0, 0, 0] up to rounding, as in hover_trim
    # designs that differ only in their thrust limits share the least-norm thrust: one SVD each
    first, inverse = distinct_rows(np.concatenate([a_s.reshape(n, 6 * m), w_s[:, None]], axis=1))
    u0, residual, rank = (x[inverse] for x in _least_norm_hover(a_s[first], w_s[first]))
    unique = rank == m
    lo, hi = bv.min_thrust, bv.max_thrust
    tol = 1e-9 * weight[:, None]
    inside = ~np.any((u0 < lo - tol) | (u0 > hi + tol), axis=1)
    level = residual <= 1e-7
    with np.errstate(invalid="ignore"):
        dist = np.minimum(u0 - lo, hi - u0).min(axis=1)
    feasible = bv.valid & level & inside
    thrust = np.where(feasible[:, None], np.clip(u0, lo, hi), np.nan)
    clipped = np.minimum(thrust - lo, hi - thrust).min(axis=1)
    margin = np.where(feasible, clipped, np.where(level & bv.valid, dist, np.nan))
    errors = [None] * n
    bad = np.flatnonzero(~feasible)
    # The message of a unique trim depends only on its thrust, limits and tolerance: one message per
    # distinct row of them (designs that differ in arm length, say, share it), from plain floats.
    text_bad = bad[bv.valid[bad] & level[bad] & unique[bad]]
    if text_bad.size:
        rows = np.concatenate([u0[text_bad], lo[text_bad], hi[text_bad], tol[text_bad]], axis=1)
        first_bad, group = distinct_rows(rows)
        messages = [f"{bv.name} cannot hover: " + "; ".join(_violations(limits, thrust, t))
                    for thrust, limits, t in zip(u0[text_bad[first_bad]].tolist(),
                                                 np.stack([lo, hi], axis=2)[text_bad[first_bad]].tolist(),
                                                 tol[text_bad[first_bad], 0].tolist())]
        for i, g in zip(text_bad.tolist(), group.tolist()):
            errors[i] = messages[g]
    for i in bad:
        if errors[i] is not None:
            continue
        if not bv.valid[i]:
            errors[i] = bv.errors[i]
            continue
        if not level[i]:
            wrench = alloc[i] @ u0[i] - np.array([0.0, 0.0, weight[i], 0.0, 0.0, 0.0])
            errors[i] = _level_message(bv.name, weight[i], wrench)
            continue
        try:     # redundant thrusters: the single-design LP decides
            trim = hover_trim(bv.vehicle(i))
        except HoverInfeasibleError as exc:
            errors[i] = str(exc)
            if exc.required_thrust is not None:
                req = np.asarray(exc.required_thrust)
                margin[i] = np.minimum(req - lo[i], hi[i] - req).min()
        else:
            feasible[i] = True
            thrust[i] = trim.thrust
            margin[i] = trim.margin.min()
    return BatchHoverTrim(thrust=thrust, feasible=feasible, margin=margin, unique=unique,
                          residual=residual, errors=errors)
