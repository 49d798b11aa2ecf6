"""Relaxed hover: hovering in place while spinning, for any thruster layout and any set of lost thrusters.

A vehicle that cannot hold a level hover (a lost thruster, a layout with too
few) may still hover in place while it rotates at a constant rate about an
axis that stays vertical (Mueller and D'Andrea, "Stability and control of a
quadrocopter despite the complete loss of one, two, or three propellers",
ICRA 2014; "Relaxed hover solutions for multicopters", IJRR 2016).  With
constant thrusts u (within their limits) and a constant body angular
velocity ``w = r n`` (``|n| = 1``, body frame), the vehicle stays in place when

* the Euler equations are in equilibrium, ``tau(u) = w x J w + D w`` (J the
  principal inertias, D the rotational damping), and
* the total force is ``m g`` along the rotation axis, ``F(u) = m g n``: then
  ``R n`` is constant (vertical) while the body turns about it, and so is the
  force in the world.

Unknowns: the k working thrusters' thrusts and the rate r; equations: four
(the force's size and the three torques, n being the force's direction).
k = 3 gives isolated solutions, k > 3 families (a level hover, r = 0, among
them for a healthy vehicle), k < 3 solutions only for special layouts.
:func:`relaxed_hover` finds them by a multistart of bounded least squares
(:func:`scipy.optimize.least_squares`), keeps those whose residual is at
rounding level, and for each reports the thrusts, the spin rate and axis, the
thrust margin and whether the linearized reduced attitude (the world's up
direction in body axes, two states, and the body rates, three) is
controllable from the working thrusters.

>>> from ionocraft.model.vehicle import load_vehicle
>>> res = relaxed_hover(load_vehicle("paper-ehdav"), failed=[1])
>>> res.solutions[0].rate_rad_s != 0.0                  # the three-thruster ionocraft spins
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError

__all__ = ["RelaxedHover", "RelaxedHoverSolution", "relaxed_hover", "reduced_attitude_linearization", "plane_basis",
           "reduced_attitude_controllable", "PBH_TOLERANCE"]

#: A candidate counts as a solution when its residuals (force over m g, torques over m g l) are below this.
RESIDUAL_TOLERANCE = 1e-10
#: Two solutions are the same when their thrusts (over the largest) and rates (over the rate scale) agree to this.
SAME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class RelaxedHoverSolution:
    """One relaxed hover (or a representative of a family of them).

    Attributes
    ----------
    thrust : numpy.ndarray, shape (M,)
        Thrusts (N) of all thrusters (0 for the failed ones).
    rate_rad_s : float
        Spin rate r (rad/s) about the axis, signed (w = r n).
    axis_body : numpy.ndarray, shape (3,)
        Unit spin axis n in body axes; vertical (up) in the world.
    angular_velocity_body : numpy.ndarray, shape (3,)
        w = r n (rad/s), body axes.
    margin_n : float
        Smallest distance (N) of a working thruster's thrust to its limits.
    family_dimension : int
        0: an isolated solution; d > 0: a member (the one of largest margin found) of a d-parameter family.
    controllable : bool
        Whether the linearized reduced attitude (2 + 3 states) is controllable from the working thrusters.
    open_loop_eigenvalues : numpy.ndarray
        Eigenvalues (1/s) of the reduced attitude's linearization without control.
    residual : float
        Largest scaled residual of the equilibrium equations.
    family_rates_rad_s : tuple
        For a family: the smallest and largest spin rate (rad/s) among the members found (the search's
        sample of it, not its bounds); empty for an isolated solution.
    """

    thrust: np.ndarray
    rate_rad_s: float
    axis_body: np.ndarray
    angular_velocity_body: np.ndarray
    margin_n: float
    family_dimension: int
    controllable: bool
    open_loop_eigenvalues: np.ndarray
    residual: float
    family_rates_rad_s: tuple = ()

    @property
    def level(self):
        """A level hover: no spin."""
        return self.rate_rad_s == 0.0

    def to_dict(self):
        """JSON-ready dict (SI units in the keys)."""
        eig = np.asarray(self.open_loop_eigenvalues)
        return {"thrust_n": self.thrust.tolist(), "rate_rad_s": self.rate_rad_s,
                "rate_rev_s": self.rate_rad_s / (2 * math.pi), "axis_body": self.axis_body.tolist(),
                "angular_velocity_body_rad_s": self.angular_velocity_body.tolist(), "margin_n": self.margin_n,
                "family_dimension": self.family_dimension, "level": self.level,
                "reduced_attitude_controllable": self.controllable,
                "open_loop_eigenvalues_real": eig.real.tolist(), "open_loop_eigenvalues_imag": eig.imag.tolist(),
                "residual": self.residual,
                "family_rates_found_rad_s": list(self.family_rates_rad_s) or None}


@dataclass(frozen=True)
class RelaxedHover:
    """The relaxed hovers of a vehicle with some thrusters lost (:func:`relaxed_hover`).

    Attributes
    ----------
    vehicle : str
    failed : tuple of int
        The lost (or unused) thrusters, numbered from 1.
    solutions : list of RelaxedHoverSolution
        Largest thrust margin first; empty when there is none.
    reason : str
        Why there is none (empty when there are solutions).
    starts : int
        Starting points of the search.
    """

    vehicle: str
    failed: tuple
    solutions: list = field(default_factory=list)
    reason: str = ""
    starts: int = 0

    def to_dict(self):
        """JSON-ready dict."""
        return {"vehicle": self.vehicle, "failed_thrusters": list(self.failed), "n_solutions": len(self.solutions),
                "solutions": [s.to_dict() for s in self.solutions], "reason": self.reason or None,
                "search": {"method": "multistart bounded least squares (scipy.optimize.least_squares)",
                           "starts": self.starts, "residual_tolerance": RESIDUAL_TOLERANCE},
                "definition": ("constant thrusts within limits and body rates w = r n with tau(u) = w x J w + D w "
                               "and F(u) = m g n (the spin axis n vertical)")}

    def text(self):
        """The answer in a few lines."""
        lost = ", ".join(str(i) for i in self.failed) or "none"
        head = f"{self.vehicle}: relaxed hover with thrusters lost: {lost}"
        if not self.solutions:
            return f"{head}\n  no solution: {self.reason}"
        lines = [head]
        for i, s in enumerate(self.solutions, 1):
            kind = "level hover" if s.level else f"spin {s.rate_rad_s:+.4g} rad/s ({s.rate_rad_s / (2 * math.pi):+.3g} rev/s)"
            fam = ""
            if s.family_dimension:
                lo_r, hi_r = s.family_rates_rad_s
                fam = (f", one of a {s.family_dimension}-parameter family (members found with rates "
                       f"{lo_r:+.4g} to {hi_r:+.4g} rad/s)")
            axis = ", ".join(f"{c:+.4f}" for c in s.axis_body)
            thrusts = ", ".join(f"{u:.4g}" for u in s.thrust)
            lines.append(f"  {i}. {kind}{fam}: axis (body) [{axis}], thrusts [{thrusts}] N, margin {s.margin_n:.3g} N, "
                         f"reduced attitude {'controllable' if s.controllable else 'NOT controllable'}")
        return "\n".join(lines)


def _parts(vehicle, failed):
    """Allocation rows of the working thrusters, their limits, and the vehicle's constants."""
    m = vehicle.n_thrusters
    bad = [i for i in failed if not (isinstance(i, (int, np.integer)) and 1 <= i <= m)]
    if bad:
        raise ParameterError(f"thruster {bad[0]!r} does not exist: {vehicle.name} has thrusters 1 to {m}")
    if len(set(failed)) != len(failed):
        raise ParameterError("a failed thruster is given twice")
    working = [j for j in range(m) if j + 1 not in set(failed)]
    W = np.asarray(vehicle.allocation_matrix(), dtype=float)[:, working]
    lo, hi = np.asarray(vehicle.thrust_limits, dtype=float)[working].T
    return working, W, lo, hi


def _residual_parts(W, J, D, weight):
    def residual(z):
        u, r = z[:-1], z[-1]
        F = W[:3] @ u
        size = math.sqrt(float(F @ F))
        n = F / size if size > 0 else np.array([0.0, 0.0, 1.0])
        w = r * n
        torque = W[3:] @ u - np.cross(w, J * w) - D * w
        return np.concatenate([[(size - weight) / weight], torque / weight])
    return residual


def reduced_attitude_linearization(W, inertia, damping, axis, rate):
    """The linearized reduced attitude about a relaxed hover: (A (..., 5, 5), B (..., 5, k)), batched.

    States: the world's up direction in body axes, zeta = R^T e_z, in two
    coordinates of the plane normal to the axis n (zeta' = zeta x w), and the
    body rates (J w' = tau - w x J w - D w); inputs: the working thrusts.

    Parameters
    ----------
    W : array_like, shape (..., 6, k)
        Allocation of the working thrusters (force, torque; body axes).
    inertia, damping : array_like, shape (..., 3)
        Principal inertias (kg m^2) and rotational damping (N m s/rad).
    axis : array_like, shape (..., 3)
        The spin axis n (body, unit).
    rate : float or array_like, shape (...)
        r (rad/s).

    Returns
    -------
    A, B : numpy.ndarray
        Leading axes those of the arguments (none for one relaxed hover).
    """
    J = np.asarray(inertia, dtype=float)
    D = np.asarray(damping, dtype=float)
    n = np.asarray(axis, dtype=float)
    W = np.asarray(W, dtype=float)
    w = np.asarray(rate, dtype=float)[..., None] * n
    E = plane_basis(n)
    Et = np.swapaxes(E, -1, -2)
    eye = np.eye(3)
    # d zeta = E a: a' = E^T (E a x w + n x d w); J d w' = W_tau d u - (d w x J w + w x J d w) - D d w
    lead = np.broadcast_shapes(J.shape[:-1], D.shape[:-1], n.shape[:-1], w.shape[:-1], W.shape[:-2])
    A = np.zeros(lead + (5, 5))
    A[..., :2, :2] = Et @ (-_skew(w)) @ E
    A[..., :2, 2:] = Et @ _skew(n)
    A[..., 2:, 2:] = (_skew(J * w) - _skew(w) * J[..., None, :] - D[..., :, None] * eye) / J[..., :, None]
    B = np.zeros(lead + (5, W.shape[-1]))
    B[..., 2:, :] = W[..., 3:, :] / J[..., :, None]
    return A, B


def _skew(v):
    """The cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def plane_basis(axis):
    """The orthonormal basis E (..., 3, 2) of the plane normal to a unit axis that the reduced attitude uses.

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        The unit spin axis n (body).

    Returns
    -------
    numpy.ndarray, shape (..., 3, 2)
        Columns e1 and n x e1.
    """
    n = np.asarray(axis, dtype=float)
    helper = np.eye(3)[np.argmin(np.abs(n), axis=-1)]
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(n, e1)], axis=-1)


#: Relative size (to the largest singular value) below which a PBH matrix ``[lambda I - A, B]`` has lost rank.
PBH_TOLERANCE = 1e-8


def reduced_attitude_controllable(A, B):
    """Whether linearizations (A, B) are controllable, by the PBH test on a scaled B, batched.

    ``[lambda I - A, B]`` must have full row rank at every eigenvalue of A.
    B is scaled to the size of A first (its column space is what counts):
    a spin of 200 rad/s gives A entries of 200 and B entries of 1e6 per
    newton, whose Kalman matrix ``[B, AB, ..., A^4 B]`` spans 24 orders of
    magnitude and has no meaningful rank in floating point.

    Parameters
    ----------
    A : array_like, shape (..., n, n)
    B : array_like, shape (..., n, k)

    Returns
    -------
    numpy.ndarray of bool, shape (...)

    >>> bool(reduced_attitude_controllable(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])))
    True
    >>> bool(reduced_attitude_controllable(np.eye(2), np.array([[1.0], [1.0]])))
    False
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[-1]
    size_a = np.linalg.norm(A, axis=(-2, -1))
    size_b = np.linalg.norm(B, axis=(-2, -1))
    scale = np.where(size_b > 0, np.maximum(size_a, 1.0) / np.where(size_b > 0, size_b, 1.0), 0.0)
    Bs = B * scale[..., None, None]
    lam = np.linalg.eigvals(A)                                       # (..., n)
    eye = np.eye(n)
    M = np.concatenate([np.broadcast_to(lam[..., :, None, None] * eye - A[..., None, :, :], lam.shape + (n, n)),
                        np.broadcast_to(Bs[..., None, :, :].astype(complex), lam.shape + Bs.shape[-2:])], axis=-1)
    sv = np.linalg.svd(M, compute_uv=False)                          # (..., n, n)
    ok = sv[..., n - 1] > PBH_TOLERANCE * np.maximum(sv[..., 0], 1e-300)
    return np.all(ok, axis=-1) & (size_b > 0)


def relaxed_hover(vehicle, failed=(), damping=None, starts=60, seed=0):
    """Every relaxed hover of a vehicle with thrusters lost (or unused).

    Parameters
    ----------
    vehicle : Vehicle
    failed : sequence of int, optional
        Thrusters (numbered from 1) that give no thrust.
    damping : array_like, shape (6,), optional
        Damping to use instead of the vehicle's (x, y, z in N s/m, roll, pitch, yaw in N m s/rad; only
        the rotational three act on a vehicle at rest).
    starts : int, optional
        Starting points of the multistart search (default 60; thrusts
        uniform within their limits, capped at 2 m g, rates log-spaced
        around the vehicle's natural rates, both signs).
    seed : int, optional
        Seed of the starting points.

    Returns
    -------
    RelaxedHover
        The solutions found (largest thrust margin first), or the reason there are none.

    Raises
    ------
    ParameterError
        An unknown thruster, or fewer than one working thruster.
    """
    failed = tuple(int(i) if isinstance(i, (int, np.integer)) or (isinstance(i, float) and i.is_integer()) else i
                   for i in failed)
    working, W, lo, hi = _parts(vehicle, failed)
    D_given = np.asarray(vehicle.damping if damping is None else damping, dtype=float).reshape(-1)
    key = (vehicle.name, float(vehicle.mass), float(vehicle.gravity), W.tobytes(), lo.tobytes(), hi.tobytes(),
           np.asarray(vehicle.inertia, dtype=float).tobytes(), D_given.tobytes(), failed, int(starts), int(seed))
    if key in _FOUND:                   # the same search again (a simulation's controller, a test): its answer
        return _FOUND[key]
    out = _relaxed_hover(vehicle, failed, working, W, lo, hi, damping, starts, seed)
    if len(_FOUND) >= 32:
        _FOUND.clear()
    _FOUND[key] = out
    return out


#: The answers of :func:`relaxed_hover` by its inputs' numbers (the search takes a second or two).
_FOUND = {}


def _relaxed_hover(vehicle, failed, working, W, lo, hi, damping, starts, seed):
    if not working:
        raise ParameterError("every thruster failed: nothing can hover")
    J = np.asarray(vehicle.inertia, dtype=float)
    D = np.asarray(vehicle.damping if damping is None else damping, dtype=float).reshape(-1)
    if D.shape != (6,) or not np.all(np.isfinite(D)) or np.any(D < 0):
        raise ParameterError("damping must be six finite numbers >= 0 (x, y, z in N s/m; roll, pitch, yaw in N m s/rad)")
    D = D[3:]
    weight = vehicle.mass * vehicle.gravity
    length = max(float(np.max(np.linalg.norm(W[3:], axis=0))), 1e-12)   # torque per newton (m)
    residual = _residual_parts(W, J, D, weight)
    k = len(working)
    cap = np.minimum(hi, 2.0 * weight)
    # rates: the natural rate of torque against inertia, and of torque against damping, both signs
    natural = math.sqrt(weight * length / float(J.min()))
    scales = [natural * f for f in (0.01, 0.1, 0.3, 1.0, 3.0, 10.0)]
    if np.any(D > 0):
        scales += [weight * length / float(d) for d in D if d > 0]
    found = _search(residual, lo, hi, cap, W, weight, natural, scales, starts, seed)
    n_starts = max(int(starts), 1)
    def described(points):
        out = []
        for z in _distinct(points, max(float(np.max(cap)), 1e-300), natural):
            u, r = z[:-1], float(z[-1])
            # the rank of the Jacobian in scaled unknowns (thrusts over their range, rate over the natural rate)
            jac = _jacobian(residual, z) * np.append(np.maximum(cap - lo, 1e-300), natural)
            sv = np.linalg.svd(jac, compute_uv=False)
            rank = int(np.sum(sv > 1e-7 * sv[0])) if sv.size and sv[0] > 0 else 0
            family = (k + 1) - rank
            if family > 0 and abs(r) < 1e-9 * natural:
                r = 0.0
            F = W[:3] @ u
            n = F / np.linalg.norm(F)
            A, B = reduced_attitude_linearization(W, J, D, n, r)
            thrust = np.zeros(vehicle.n_thrusters)
            thrust[working] = u
            margin = float(np.min(np.minimum(u - lo, hi - u)))
            out.append(RelaxedHoverSolution(
                thrust=thrust, rate_rad_s=r, axis_body=n, angular_velocity_body=r * n, margin_n=margin,
                family_dimension=int(family), controllable=bool(reduced_attitude_controllable(A, B)),
                open_loop_eigenvalues=np.linalg.eigvals(A),
                residual=float(np.max(np.abs(residual(np.append(u, r)))))))
        return out

    out = described(found)
    beyond = []
    if not out:
        # a second search without the upper limits: solutions on a limit the first missed, or how far off they are
        beyond = _search(residual, lo, np.full_like(hi, np.inf), cap, W, weight, natural, scales,
                         max(10, int(starts) // 4), seed + 1)
        out = described([z for z in beyond if np.all(z[:-1] <= hi)])
    out.sort(key=lambda s: (-s.margin_n, abs(s.rate_rad_s)))
    out = _families(out)
    reason = ""
    if not out:
        if beyond:
            need = min(beyond, key=lambda z: float(np.max(z[:-1] - hi)))
            j = int(np.argmax(need[:-1] - hi))
            reason = (f"the relaxed hover that needs the least asks thruster {working[j] + 1} for "
                      f"{need[j]:.4g} N, above its limit {hi[j]:.4g} N (spin {need[-1]:+.4g} rad/s)")
        else:
            reason = _no_solution_reason(W, J, D, weight, lo, hi)
    return RelaxedHover(vehicle=vehicle.name, failed=failed, solutions=out, reason=reason, starts=n_starts)


def _search(residual, lo, hi, cap, W, weight, natural, scales, starts, seed):
    """The zero-residual points of a multistart of bounded least squares from `starts` points."""
    from scipy.optimize import least_squares

    k = lo.size
    rng = np.random.default_rng(seed)
    found = []
    for i in range(max(int(starts), 1)):
        u0 = lo + (cap - lo) * rng.uniform(size=k)
        r0 = 0.0 if i < 2 else float(rng.choice(scales)) * rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)
        if i == 0:                      # the level hover's thrusts, not spinning: a healthy vehicle's answer
            u0 = np.clip(np.linalg.lstsq(W[:3], [0.0, 0.0, weight], rcond=None)[0], lo, cap)
        z0 = np.concatenate([np.clip(u0, lo, hi), [r0]])
        try:
            sol = least_squares(residual, z0, bounds=(np.append(lo, -np.inf), np.append(hi, np.inf)),
                                x_scale=np.append(np.maximum(cap - lo, 1e-300), max(natural, 1e-300)),
                                xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=40)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if np.all(np.isfinite(sol.x)) and np.max(np.abs(sol.fun)) <= RESIDUAL_TOLERANCE:
            found.append(_polish(residual, sol.x, lo, hi, cap))
    return found


def _polish(residual, z, lo, hi, cap):
    """Newton steps on the thrusts off their limits (those within 1e-7 of their range from a limit put on it)
    and the rate: the solution to rounding, a thrust that sits on a limit exactly there."""
    z = np.array(z, dtype=float)
    k = lo.size
    span = np.maximum(cap - lo, 1e-300)
    at_lo = np.abs(z[:k] - lo) <= 1e-7 * span
    at_hi = np.isfinite(hi) & (np.abs(z[:k] - hi) <= 1e-7 * span)
    z[:k][at_lo] = lo[at_lo]
    z[:k][at_hi] = hi[at_hi]
    free = np.append(~(at_lo | at_hi), True)
    for _ in range(4):
        f = residual(z)
        jac = _jacobian(residual, z)[:, free]
        step = np.linalg.lstsq(jac, -f, rcond=None)[0]
        trial = z.copy()
        trial[free] += step
        trial[:k] = np.clip(trial[:k], lo, hi)
        if not np.max(np.abs(residual(trial))) < np.max(np.abs(f)):
            break
        z = trial
    return z


def _jacobian(fun, z):
    """Central differences of the scaled residuals (for the rank: isolated solution or family)."""
    cols = []
    for j in range(z.size):
        h = 1e-6 * max(abs(z[j]), 1e-3 * max(np.abs(z).max(), 1e-12))
        e = np.zeros_like(z)
        e[j] = h
        cols.append((fun(z + e) - fun(z - e)) / (2 * h))
    return np.column_stack(cols)


def _distinct(points, thrust_scale, rate_scale):
    """The points that differ (thrusts over `thrust_scale`, rate over `rate_scale`) by more than SAME_TOLERANCE.

    Members of one family found from different starts count as one (the first, then the largest margin
    is kept by the caller's sort); for that, points whose thrusts are within 1e-3 of each other and whose
    rates have the same sign are merged.
    """
    out = []
    for z in points:
        scaled = np.append(z[:-1] / thrust_scale, z[-1] / max(rate_scale, 1e-300))
        if any(np.max(np.abs(scaled - o[1])) < SAME_TOLERANCE for o in out):
            continue
        out.append((z, scaled))
    return [z for z, _ in out]


def _no_solution_reason(W, J, D, weight, lo, hi):
    """Why no relaxed hover exists, in one line (the most telling of the checks)."""
    F_max = np.sum(np.linalg.norm(W[:3], axis=0) * np.where(np.isfinite(hi), hi, np.inf))
    if F_max < weight:
        return f"the working thrusters give at most {F_max:.3g} N, less than the weight {weight:.3g} N"
    if not np.any(D > 0):
        return ("none found, even beyond the upper thrust limits: the gyroscopic torque w x J w has no "
                "component along the spin axis, so without rotational damping the working thrusters must give "
                "no torque about the axis along which their force points, and they cannot (rotor drag torque "
                "needs a yaw damping to balance it, as Mueller and D'Andrea assume)")
    return "none found, even beyond the upper thrust limits"


def _families(solutions):
    """The isolated solutions, and one entry per kind of family member found.

    Members of families (a vehicle with more working thrusters than the four
    equations need) come from every start; kept are the level hover (r = 0)
    with the rates of the members that share its thrusts and axis (a spin
    about the thrust axis that costs no torque), and the non-level member of
    largest margin with the rates of the other members.
    """
    isolated = [s for s in solutions if s.family_dimension == 0]
    members = [s for s in solutions if s.family_dimension > 0]
    out = list(isolated)
    level = [s for s in members if s.level]
    rest = list(members)
    if level:
        base = level[0]
        scale = max(float(np.max(np.abs(base.thrust))), 1e-300)
        same = [s for s in members if np.max(np.abs(s.thrust - base.thrust)) <= 1e-6 * scale
                and np.max(np.abs(s.axis_body - base.axis_body)) <= 1e-6]
        rates = [s.rate_rad_s for s in same]
        out.append(replace(base, family_rates_rad_s=(min(rates), max(rates)),
                           family_dimension=max(s.family_dimension for s in same)))
        rest = [s for s in members if not any(s is t for t in same)]
    if rest:
        best = max(rest, key=lambda s: s.margin_n)
        rates = [s.rate_rad_s for s in rest]
        out.append(replace(best, family_rates_rad_s=(min(rates), max(rates)),
                           family_dimension=max(s.family_dimension for s in rest)))
    return out
