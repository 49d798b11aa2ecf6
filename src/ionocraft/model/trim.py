"""Hover trim: the thrusts that hold a level hover within every thruster's limits.

At hover (eqs. 18 and 29: level attitude, zero velocity and acceleration)
the thrusters must produce the body wrench ``[0, 0, m g, 0, 0, 0]``.  The
trim is the admissible thrust vector ``u`` with ``A u = w_hover`` and
``min_thrust <= u <= max_thrust`` of least norm (for the paper's vehicles the
unique solution: eq. 19, ``F_i = m g / 4``, and eq. 30,
``F_i = m g / (4 cos alpha)``).  When no admissible thrust exists,
:class:`~ionocraft.errors.HoverInfeasibleError` says which limits are
violated and by how much.

>>> from ionocraft.model.vehicle import load_vehicle
>>> trim = hover_trim(load_vehicle("paper-quadcopter"))
>>> bool(np.allclose(trim.thrust, 0.030 * 9.81 / 4))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import HoverInfeasibleError
from .states import N_STATES, YAW
from ..units import format_si

__all__ = ["HoverTrim", "hover_trim", "hover_wrench", "hover_state"]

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


def _scaling(vehicle):
    """Row scaling of the allocation so that forces and torques are O(1)."""
    arm = max([float(np.linalg.norm(t.position)) for t in vehicle.thrusters] + [1e-12])
    arm = max(arm, max(abs(t.reaction_torque) for t in vehicle.thrusters))
    return np.array([1.0, 1.0, 1.0, 1 / arm, 1 / arm, 1 / arm]) / vehicle.weight


def _format_force(value):
    return format_si(value, "N")


def _violations(vehicle, thrust, tol):
    """One message per group of thrusters that violate the same limit by the same amount."""
    limits = vehicle.thrust_limits
    groups = {}
    for i, (u, (lo, hi)) in enumerate(zip(thrust, limits)):
        if u > hi + tol:
            pct = f" ({100 * (u - hi) / hi:.0f}% over)" if hi > 0 else ""
            text = (f"need{{s}} {_format_force(u)}, above max_thrust {_format_force(hi)} "
                    f"by {_format_force(u - hi)}{pct}")
        elif u < lo - tol:
            text = (f"need{{s}} {_format_force(u)}, below min_thrust {_format_force(lo)} "
                    f"by {_format_force(lo - u)}")
        else:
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
    from scipy.optimize import linprog

    alloc = vehicle.allocation_matrix()
    target = hover_wrench(vehicle)
    scale = _scaling(vehicle)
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
            f"{vehicle.name} cannot hover level: no combination of thrusts gives a vertical force "
            f"m g = {_format_force(vehicle.weight)} with zero torque (best residual force "
            f"{_format_force(float(np.linalg.norm(wrench[:3])))}, torque {float(np.linalg.norm(wrench[3:])):.3g} N m)",
            required_thrust=None, violations=["hover wrench outside the range of the allocation matrix"])
    # Rank at the same relative tolerance as the residual test: a direction the
    # thrusters reach only at the 1e-9 level does not make the trim unique.
    rank = np.linalg.matrix_rank(a_s, tol=1e-9 * max(np.linalg.norm(a_s, 2), 1e-300))
    unique = rank == n
    thrust = u0
    if np.any(u0 < limits[:, 0] - tol) or np.any(u0 > limits[:, 1] + tol):
        if unique:
            problems = _violations(vehicle, u0, tol)
            raise HoverInfeasibleError(
                f"{vehicle.name} cannot hover: " + "; ".join(problems), required_thrust=u0,
                violations=problems)
        # Least total limit violation (LP), to decide feasibility and explain.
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
            problems = _violations(vehicle, u_lp, tol)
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
