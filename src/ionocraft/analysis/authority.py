"""Control authority under thrust limits: ACAI, positive controllability, failures.

The Kalman rank (eq. 22 of the paper) ignores that thrusters only push and
saturate.  This module answers the questions a designer asks instead.

**ACAI** (available control authority index; Du, Quan, Yang, Cai,
"Controllability analysis for multirotor helicopter rotor degradation and
failure", J. Guidance, Control, and Dynamics 38(5), 2015): the signed
Euclidean distance from the hover wrench ``[m g, 0, 0, 0]`` to the boundary
of the attainable set of ``[thrust along body z, roll, pitch, yaw torque]``
(:mod:`ionocraft.analysis.wrench_set`), in SI units (N and N m, mixed, as published)
or normalized (torques divided by a reference length, default the largest
thruster distance from the centre of mass, so that every axis is in N).
Positive: hover with margin in every direction; 0: some direction is lost
(for example yaw at alpha = 0); negative: hover is impossible.

**Positive controllability** (R. F. Brammer, "Controllability in linear
autonomous systems with positive controllers", SIAM J. Control 10(2), 1972):
``dx/dt = A x + B u`` with u in a set Omega that contains 0 (deviation from
hover) and has an interior is controllable iff the Kalman rank is full and no
real eigenvector v of A^T has ``v^T B u <= 0`` for every u in Omega.  For
each real eigenvalue, the eigenspace is searched exactly: a nonzero v in the
span of V with ``max_u v^T B u <= 0`` exists iff 0 is not an interior point
of the zonotope ``V^T B Omega`` (a separating hyperplane), decided with the
zonotope machinery of :mod:`ionocraft.analysis.wrench_set`.  For the undamped hover
A is nilpotent, its only eigenvalue is 0 with eigenvectors
``z_dot, pitch_dot, roll_dot, yaw_dot``, and the condition is exactly
ACAI > 0 (Du et al.): the two routes are tested against each other.

**Failures**: an efficiency per thruster (1 nominal, 0.5 half thrust: its
max_thrust is scaled, its min kept; 0 failed: it produces nothing), and an
enumeration of every single (or double) failure with ACAI and verdict.

>>> from ionocraft.model.vehicle import load_vehicle
>>> res = authority(load_vehicle("paper-ehdav", {"alpha": 0.0}), horizon=None)
>>> res.acai.value, res.positively_controllable, res.controllability_rank
(0.0, False, 10)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np

from ..errors import HoverInfeasibleError, ParameterError
from ..io.display import RichDisplay
from ..io.reprs import compact_repr, short_repr
from ..model.expressions import evaluate
from ..model.linearization import jacobians
from ..model.states import STATE_NAMES, WRENCH_NAMES
from ..model.trim import hover_trim, hover_wrench
from ..model.vehicle import distinct_rows
from ..units import format_si
from .gramian import gramian
from .linear_controllability import controllability
from .wrench_set import (
    ACAI_AXES,
    Zonotope,
    attainable_wrench_set,
    cleaned_allocation,
    zonotope_from_limits,
)

__all__ = [
    "ACAIResult",
    "acai",
    "acai_from_allocation",
    "reference_length",
    "apply_efficiency",
    "parse_efficiency",
    "EigenvectorCheck",
    "PositiveControllabilityResult",
    "positive_controllability",
    "real_eigenspaces",
    "AuthorityResult",
    "authority",
    "FailureCase",
    "failure_analysis",
    "yaw_torque_authority",
    "RTOL",
]

#: Batch size from which :func:`acai_from_allocation` looks for designs that share their attainable set, and
#: the share of distinct sets below which it computes each set's facets once (the same bits either way).
_DISTINCT_FROM = 64
_DISTINCT_SHARE = 0.5

#: Relative margin below which an interior point counts as on the boundary
#: (in row-equilibrated coordinates, see
#: :meth:`ionocraft.analysis.wrench_set.Zonotope.relative_signed_distance`).
RTOL = 1e-9
_EPS = np.finfo(float).eps


# ---------------------------------------------------------------------- ACAI

def reference_length(vehicle):
    """Default length (m) that turns torques into forces for the normalized ACAI.

    The largest distance of a thruster from the centre of mass (1 m if
    every thruster sits at the centre).

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    float

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> reference_length(load_vehicle("paper-ehdav"))
    0.01
    """
    arm = max((float(np.linalg.norm(t.position)) for t in vehicle.thrusters), default=0.0)
    return arm if arm > 0 else 1.0


def _acai_weights(normalized, length, weights):
    if weights is not None:
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.size != len(ACAI_AXES) or np.any(w <= 0) or not np.all(np.isfinite(w)):
            raise ParameterError(f"ACAI weights must be {len(ACAI_AXES)} positive numbers "
                                 f"(for {', '.join(ACAI_AXES)}), got {weights!r}")
        return w, "weighted"
    if normalized:
        if not (np.isfinite(length) and length > 0):
            raise ParameterError(f"reference length must be > 0 m, got {length}")
        return np.array([1.0, 1 / length, 1 / length, 1 / length]), "normalized"
    return np.ones(len(ACAI_AXES)), "SI"


@dataclass(frozen=True, eq=False)
class ACAIResult(RichDisplay):
    """Result of :func:`acai`.

    Attributes
    ----------
    value : float
        The ACAI: signed distance of the hover wrench to the boundary of the
        attainable set, in the space below (positive inside).
    relative_margin : float
        The same point's signed distance in row-equilibrated coordinates
        divided by the set's size (dimensionless; what the verdict thresholds).
    positive : bool
        ``relative_margin > RTOL``: the hover wrench is an interior point.
    space : str
        ``'SI'``, ``'normalized'`` or ``'weighted'``.
    axes, units : tuple of str
    weights : numpy.ndarray, shape (4,)
        Multiplier of each axis (1 in SI; ``1 / L`` on torques normalized).
    reference_length : float or None
        L (m) for the normalized space.
    hover_point : numpy.ndarray, shape (4,)
        The hover wrench in this space.
    zonotope : Zonotope
        The attainable set in this space.
    """

    __repr__ = compact_repr

    value: float
    relative_margin: float
    positive: bool
    space: str
    axes: tuple
    units: tuple
    weights: np.ndarray
    reference_length: float | None
    hover_point: np.ndarray
    zonotope: Zonotope = field(repr=False)

    def _display_title(self):
        return f"available control authority index (ACAI, {self.space})"

    def _display_rows(self):
        rows = [("ACAI", self.value, ", ".join(dict.fromkeys(u for u in self.units if u))),
                ("relative to the wrench set's size", self.relative_margin, ""),
                ("hover point inside the attainable set", self.positive, "")]
        rows += [(f"hover point {a}", h, u) for a, h, u in zip(self.axes, self.hover_point, self.units)]
        return rows

    def space_dict(self):
        """The space the value is measured in: axes, units, weights, kind."""
        return {"space": self.space, "axes": list(self.axes), "units": list(self.units),
                "weights": [float(w) for w in self.weights], "reference_length_m": self.reference_length}

    def describe(self):
        """One line: value, space and units."""
        axes = ", ".join(f"{a} ({u})" for a, u in zip(self.axes, self.units))
        if self.space == "normalized":
            where = f"normalized: torques / {self.reference_length:.4g} m"
        else:
            where = self.space
        return f"{self.value:.6g} in [{axes}] ({where})"


def acai(vehicle, normalized=False, reference_length=None, weights=None):
    """Available control authority index of a vehicle at hover (Du et al. 2015).

    Parameters
    ----------
    vehicle : Vehicle
        Apply :func:`apply_efficiency` first for degraded or failed thrusters.
    normalized : bool, optional
        Divide the torques by `reference_length` so every axis is in N
        (default False: SI, N and N m as published).
    reference_length : float, optional
        L (m) for the normalized space; default :func:`reference_length`.
    weights : array_like, shape (4,), optional
        Explicit positive multipliers of ``force_z, torque_roll_x,
        torque_pitch_y, torque_yaw_z`` (overrides `normalized`).

    Returns
    -------
    ACAIResult

    Examples
    --------
    A quadcopter's hover thrust sits mid-range; its ACAI is limited by yaw:

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> res = acai(load_vehicle("paper-quadcopter"))
    >>> res.positive, res.units
    (True, ('N', 'N m', 'N m', 'N m'))
    """
    length = _default_length(vehicle) if reference_length is None else float(reference_length)
    w, space = _acai_weights(normalized, length, weights)
    zono = attainable_wrench_set(vehicle, axes=ACAI_AXES, weights=w)
    point = np.array([vehicle.weight, 0.0, 0.0, 0.0]) * w
    units = ("N", "N", "N", "N") if space == "normalized" else tuple(zono.units)
    value = float(zono.signed_distance(point))
    margin = float(zono.relative_signed_distance(point))
    return ACAIResult(value=value, relative_margin=margin, positive=bool(margin > RTOL), space=space,
                      axes=ACAI_AXES, units=units, weights=w,
                      reference_length=length if space == "normalized" else None,
                      hover_point=point, zonotope=replace(zono, units=units))


def _default_length(vehicle):
    return reference_length(vehicle)


def acai_from_allocation(allocation, lower, upper, weight, normalized=False, reference_length=None,
                         weights=None):
    """ACAI of stacked designs straight from allocation matrices (vectorized).

    Parameters
    ----------
    allocation : array_like, shape (..., 6, N)
        Allocation matrices (rows :data:`ionocraft.model.states.WRENCH_NAMES`).
    lower, upper : array_like, shape (..., N)
        Thrust limits (N), efficiencies already applied.
    weight : array_like, shape (...)
        m g (N) of each design.
    normalized : bool, optional
        Torques divided by `reference_length` (default False: SI).
    reference_length : array_like, shape (...), optional
        L (m) per design; required when `normalized`.
    weights : array_like, shape (4,), optional
        Explicit axis multipliers (overrides `normalized`).

    Returns
    -------
    value : numpy.ndarray, shape (...)
        The ACAI of each design.
    relative_margin : numpy.ndarray, shape (...)
        Dimensionless margin; ``relative_margin > RTOL`` is the verdict.

    Examples
    --------
    >>> from ionocraft.model.vehicle import load_vehicle
    >>> vs = [load_vehicle("paper-ehdav", {"alpha": a}) for a in (0.0, 0.3)]
    >>> alloc = np.stack([v.allocation_matrix() for v in vs])
    >>> lim = np.stack([v.thrust_limits for v in vs])
    >>> val, margin = acai_from_allocation(alloc, lim[..., 0], lim[..., 1], [v.weight for v in vs])
    >>> bool(val[0] == 0.0), bool(margin[1] > RTOL)
    (True, True)
    """
    a = np.asarray(allocation, dtype=float)
    if a.ndim < 2 or a.shape[-2] != 6:
        raise ParameterError(f"allocation must have 6 rows ({', '.join(WRENCH_NAMES)}), got shape {a.shape}")
    a = a[..., [WRENCH_NAMES.index(x) for x in ACAI_AXES], :]
    mg = np.asarray(weight, dtype=float)
    if weights is not None or not normalized:
        w, _ = _acai_weights(normalized and weights is None, 1.0, weights)
        w = np.broadcast_to(w, mg.shape + (4,))
    else:
        if reference_length is None:
            raise ParameterError("normalized ACAI needs reference_length (m) per design")
        length = np.asarray(reference_length, dtype=float)
        if np.any(~np.isfinite(length)) or np.any(length <= 0):
            raise ParameterError("reference lengths must be > 0 m")
        inv = 1.0 / length
        w = np.stack(np.broadcast_arrays(np.ones_like(inv), inv, inv, inv), axis=-1)
        w = np.broadcast_to(w, np.broadcast_shapes(w.shape, mg.shape + (4,)))
    aw = a * w[..., :, None]
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    point = np.zeros(w.shape)
    point[..., 0] = mg * w[..., 0]
    batch = np.broadcast_shapes(aw.shape[:-2], lo.shape[:-1], hi.shape[:-1], point.shape[:-1])
    n = math.prod(batch)
    if n >= _DISTINCT_FROM:
        # designs that share the attainable set (a sweep over mass, inertia, damping): its facets once each
        aw = np.broadcast_to(aw, batch + aw.shape[-2:]).reshape((n,) + aw.shape[-2:])
        lo = np.broadcast_to(lo, batch + lo.shape[-1:]).reshape(n, -1)
        hi = np.broadcast_to(hi, batch + hi.shape[-1:]).reshape(n, -1)
        first, inverse = distinct_rows(np.concatenate([aw.reshape(n, -1), lo, hi], axis=1))
        if first.size <= _DISTINCT_SHARE * n:
            distinct = zonotope_from_limits(aw[first], lo[first], hi[first])
            distinct.facet_candidates()
            distinct.rank()
            zono = distinct.take(inverse)
            p = np.broadcast_to(point, batch + point.shape[-1:]).reshape(n, -1)
            return (zono.signed_distance(p).reshape(batch), zono.relative_signed_distance(p).reshape(batch))
    zono = zonotope_from_limits(aw, lo, hi)
    return zono.signed_distance(point), zono.relative_signed_distance(point)


# ---------------------------------------------------------------------- efficiency

def apply_efficiency(vehicle, efficiency):
    """A copy of the vehicle with degraded or failed thrusters.

    Parameters
    ----------
    vehicle : Vehicle
    efficiency : array_like, shape (N,) or None
        Per thruster in [0, 1]: 1 nominal; 0 < e < 1 scales its max_thrust
        (its min_thrust is kept, or lowered to the new max); 0 means failed:
        its limits become [0, 0].  None returns the vehicle unchanged.

    Returns
    -------
    Vehicle

    Raises
    ------
    ParameterError
        Wrong length or a value outside [0, 1].
    """
    if efficiency is None:
        return vehicle
    eff = np.asarray(efficiency, dtype=float).reshape(-1)
    n = vehicle.n_thrusters
    if eff.size != n:
        raise ParameterError(f"efficiency needs {n} values (one per thruster), got {eff.size}")
    if np.any(~np.isfinite(eff)) or np.any(eff < 0) or np.any(eff > 1):
        raise ParameterError(f"efficiency values must lie in [0, 1], got {eff.tolist()}")
    thrusters = []
    for t, e in zip(vehicle.thrusters, eff):
        if e == 1.0:
            thrusters.append(t)
        elif e == 0.0:
            thrusters.append(replace(t, min_thrust=0.0, max_thrust=0.0))
        else:
            new_max = e * t.max_thrust
            thrusters.append(replace(t, max_thrust=new_max, min_thrust=min(t.min_thrust, new_max)))
    return vehicle.with_thrusters(thrusters)


def parse_efficiency(items, n_thrusters):
    """Parse ``I=VALUE`` strings (1-based thruster index) into an efficiency array.

    Parameters
    ----------
    items : iterable of str
        For example ``["2=0.5", "4=0"]``; VALUE may be an arithmetic expression.
    n_thrusters : int

    Returns
    -------
    numpy.ndarray, shape (n_thrusters,)
        Ones except where given.

    Raises
    ------
    ParameterError
        Malformed item, index out of 1..N, value outside [0, 1], or an index given twice.

    >>> parse_efficiency(["2=0.5"], 4).tolist()
    [1.0, 0.5, 1.0, 1.0]
    """
    eff = np.ones(int(n_thrusters))
    seen = set()
    for item in items or ():
        if "=" not in item:
            raise ParameterError(f"--efficiency expects I=VALUE (thruster number 1..{n_thrusters}, "
                                 f"value in [0, 1]), got {item!r}")
        left, right = (s.strip() for s in item.split("=", 1))
        try:
            index = int(left)
        except ValueError:
            raise ParameterError(f"--efficiency {item!r}: thruster number must be an integer "
                                 f"1..{n_thrusters}") from None
        if not 1 <= index <= n_thrusters:
            raise ParameterError(f"--efficiency {item!r}: thruster {index} does not exist "
                                 f"(this vehicle has thrusters 1..{n_thrusters})")
        if index in seen:
            raise ParameterError(f"--efficiency: thruster {index} given twice")
        seen.add(index)
        try:
            value = evaluate(right, {})
        except ParameterError as exc:
            raise ParameterError(f"--efficiency {item!r}: {exc}") from None
        if not 0.0 <= value <= 1.0:
            raise ParameterError(f"--efficiency {item!r}: efficiency must lie in [0, 1] "
                                 "(1 nominal, 0.5 half thrust, 0 failed)")
        eff[index - 1] = value
    return eff


# ---------------------------------------------------------------------- Brammer

def _pivot_columns(m, k):
    """The first `k` column pivots of a QR factorization with column pivoting of `m` (Businger and Golub).

    The selection rule of LAPACK's ``dgeqp3`` (``scipy.linalg.qr(m, pivoting=True)``): each step takes the
    column with the largest norm after the columns taken before are projected out.  Between columns of equal
    norm (a symmetric vehicle's) rounding decides, in LAPACK too: on every preset and example vehicle the
    pivots are LAPACK's (``tests/test_authority.py``); where they are not, the basis is another of the same
    eigenspace, in the same reduced echelon form.
    Here in NumPy, for the few columns of an eigenspace basis: SciPy's linear algebra takes longer to
    import than the whole ``ionocraft authority`` answer.

    Parameters
    ----------
    m : numpy.ndarray, shape (k, n)
    k : int

    Returns
    -------
    numpy.ndarray of int, shape (k,)
    """
    r = np.array(m, dtype=float)
    taken = []
    for _ in range(k):
        norms = np.einsum("ij,ij->j", r, r)
        norms[taken] = -1.0
        p = int(np.argmax(norms))
        taken.append(p)
        q = r[:, p] / np.sqrt(norms[p])
        r = r - np.outer(q, q @ r)
        r = r - np.outer(q, q @ r)           # twice is enough (Kahan): the projection stays orthogonal
    return np.array(taken, dtype=int)


def real_eigenspaces(A):
    """Real eigenvalues of A^T and an eigenvector basis for each.

    Zero is tested exactly (``A`` numerically singular).  Its computed
    eigenvalues scatter by about ``eps^(1/k) |A|`` for a Jordan block of size
    k (k is the index of A: the first k with ``rank A^k = rank A^(k+1)``),
    so those within that radius are taken as 0.  The others are clustered
    at relative distance 1e-6 and kept when their imaginary part is below
    1e-6 of their modulus.  Each eigenspace is the numerical null space of
    ``A^T - lambda I`` (singular values below ``max(1000 n eps |A|, 10 r)``,
    r the cluster radius), in reduced echelon form (each basis vector has a
    pivot state with coefficient 1 and no other basis vector uses it).

    Parameters
    ----------
    A : array_like, shape (n, n)

    Returns
    -------
    list of (float, numpy.ndarray)
        ``(eigenvalue, V)`` with V of shape (n, k), k >= 1.
    """
    a = np.asarray(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ParameterError(f"A must be square, got shape {a.shape}")
    n = a.shape[0]
    norm = max(float(np.linalg.norm(a, 1)), 1e-300)
    tol0 = 1000 * n * _EPS * norm
    out = []
    lam = np.linalg.eigvals(a) if n else np.zeros(0)
    rest = list(lam)
    if n and np.linalg.svd(a, compute_uv=False)[-1] <= tol0:
        index, prev, power = n, n, np.eye(n)
        for k in range(1, n + 1):
            power = power @ (a / norm)
            r = int(np.sum(np.linalg.svd(power, compute_uv=False) > tol0 / norm))
            if r == prev:
                index = k - 1
                break
            prev = r
        radius0 = 10 * _EPS ** (1.0 / max(index, 1)) * norm
        rest = [x for x in lam if abs(x) > radius0]
        out.append((0.0, radius0))
    while rest:
        seed = rest[0]
        close = [x for x in rest if abs(x - seed) <= 1e-6 * max(abs(seed), 1e-3 * norm)]
        rest = [x for x in rest if abs(x - seed) > 1e-6 * max(abs(seed), 1e-3 * norm)]
        centre = complex(np.mean(close))
        radius = max(abs(x - centre) for x in close)
        if abs(centre.imag) <= 1e-6 * abs(centre) + radius:
            out.append((float(centre.real), radius))
    spaces = []
    for value, radius in out:
        m = a.T - value * np.eye(n)
        _, s, vt = np.linalg.svd(m)
        tol = max(tol0, 10 * radius) if value != 0.0 else tol0
        k = int(np.sum(s <= tol))
        if k == 0:
            continue
        basis = vt[n - k:].T                                   # (n, k) orthonormal
        pivots = np.sort(_pivot_columns(basis.T, k))
        basis = basis @ np.linalg.inv(basis[pivots, :])        # identity on the pivot rows
        basis[np.abs(basis) <= 1e-12] = 0.0
        if any(abs(v - value) <= 1e-9 * max(abs(value), 1.0) for v, _ in spaces):
            continue
        spaces.append((value, basis))
    return spaces


@dataclass(frozen=True, eq=False)
class EigenvectorCheck:
    """Brammer's eigenvector condition at one real eigenvalue of A^T.

    Attributes
    ----------
    eigenvalue : float
    dimension : int
        Dimension of the eigenspace.
    relative_margin : float
        How far 0 is inside ``V^T B Omega`` (dimensionless, row-equilibrated;
        <= 0: not an interior point).
    holds : bool
        True when no eigenvector v in the eigenspace has ``v^T B u <= 0`` for all u.
    violating_vector : dict or None
        When it fails: such a v, as {state name: coefficient} (largest 1).
    """

    __repr__ = compact_repr

    eigenvalue: float
    dimension: int
    relative_margin: float
    holds: bool
    violating_vector: dict | None = None


@dataclass(frozen=True, eq=False)
class PositiveControllabilityResult:
    """Result of :func:`positive_controllability`.

    Attributes
    ----------
    controllable : bool
        Both parts hold.
    rank : int
        Kalman rank of (A, B restricted to inputs with a nonzero range).
    n_states : int
    rank_full : bool
    eigenvector_condition : bool
        No real eigenvector of A^T with ``v^T B u <= 0`` on Omega.
    checks : list of EigenvectorCheck
        One per real eigenvalue.
    active_inputs : list of int
        Inputs (0-based) whose range is not a single point; the others
        (failed thrusters) are dropped.
    rtol : float
    """

    __repr__ = compact_repr

    controllable: bool
    rank: int
    n_states: int
    rank_full: bool
    eigenvector_condition: bool
    checks: list
    active_inputs: list
    rtol: float

    def to_dict(self):
        """JSON-ready dictionary."""
        return {"positively_controllable": self.controllable, "controllability_rank": self.rank,
                "n_states": self.n_states, "rank_full": self.rank_full,
                "eigenvector_condition": self.eigenvector_condition,
                "eigenvalue_checks": [{"eigenvalue": c.eigenvalue, "dimension": c.dimension,
                                       "relative_margin": c.relative_margin, "holds": c.holds,
                                       "violating_vector": c.violating_vector} for c in self.checks],
                "active_inputs": [i + 1 for i in self.active_inputs], "rtol": self.rtol}


def positive_controllability(A, B, lower, upper, state_names=None, rtol=RTOL):
    """Controllability with bounded, sign-constrained inputs (Brammer 1972).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    lower, upper : array_like, shape (m,)
        The input set Omega = {lower <= u <= upper} (deviations from the
        operating point); it must contain 0.  Inputs with
        ``lower == upper`` have no authority and are dropped.
    state_names : sequence of str, optional
        For the violating vectors (default the paper's names when n = 12).
    rtol : float, optional
        Relative interior margin below which a point counts as on the
        boundary (default :data:`RTOL`).

    Returns
    -------
    PositiveControllabilityResult

    Raises
    ------
    ParameterError
        Bad shapes, or an Omega that does not contain 0.

    Examples
    --------
    A double integrator pushed one way only is not controllable; two ways it is:

    >>> A = [[0.0, 1.0], [0.0, 0.0]]
    >>> positive_controllability(A, [[0.0], [1.0]], [0.0], [1.0]).controllable
    False
    >>> positive_controllability(A, [[0.0], [1.0]], [-1.0], [1.0]).controllable
    True
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if b.ndim == 1:
        b = b[:, None]
    if a.ndim != 2 or a.shape[0] != a.shape[1] or b.ndim != 2 or b.shape[0] != a.shape[0]:
        raise ParameterError(f"A must be n x n and B n x m, got {a.shape} and {b.shape}")
    lo = np.asarray(lower, dtype=float).reshape(-1)
    hi = np.asarray(upper, dtype=float).reshape(-1)
    if lo.size != b.shape[1] or hi.size != b.shape[1]:
        raise ParameterError(f"input limits need {b.shape[1]} values each")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ParameterError("input limits must be finite")
    scale = np.maximum(np.abs(lo), np.abs(hi))
    if np.any(lo > 1e-12 * scale) or np.any(hi < -1e-12 * scale):
        raise ParameterError("the input set must contain 0 (deviations from an operating point "
                             "inside the limits)")
    n = a.shape[0]
    names = list(state_names) if state_names is not None else (
        list(STATE_NAMES) if n == len(STATE_NAMES) else [f"x{i + 1}" for i in range(n)])
    active = [j for j in range(b.shape[1]) if hi[j] - lo[j] > 1e-12 * max(scale[j], 1e-300)]
    b_act = b[:, active]
    lo_act, hi_act = np.minimum(lo[active], 0.0), np.maximum(hi[active], 0.0)
    rank = controllability(a, b_act, state_names=names, pbh=False).rank if active else 0
    checks = []
    for value, basis in real_eigenspaces(a):
        w = basis.T @ b_act                                    # (k, m')
        k = basis.shape[1]
        zono = zonotope_from_limits(w, lo_act, hi_act)
        margin = float(zono.relative_signed_distance(np.zeros(k))) if active else 0.0
        holds = bool(margin > rtol)
        vec = None
        if not holds:
            vec = _violating_vector(zono, basis, names)
        checks.append(EigenvectorCheck(eigenvalue=value, dimension=k, relative_margin=margin,
                                       holds=holds, violating_vector=vec))
    eig_ok = all(c.holds for c in checks)
    return PositiveControllabilityResult(controllable=bool(rank == n and eig_ok), rank=int(rank), n_states=n,
                                         rank_full=bool(rank == n), eigenvector_condition=bool(eig_ok),
                                         checks=checks, active_inputs=active, rtol=float(rtol))


def _violating_vector(zono, basis, names):
    """An eigenvector v (state covector) with max over Omega of v^T B u <= 0."""
    k = basis.shape[1]
    g = zono.generators
    scale = np.where(np.abs(g).max(axis=-1) > 0, 1 / np.where(np.abs(g).max(axis=-1) > 0,
                                                               np.abs(g).max(axis=-1), 1), 1.0)
    zs = Zonotope(zono.center * scale, g * scale[:, None])
    if not bool(zs.full_dimensional()) or g.shape[1] == 0:
        if g.shape[1] == 0:
            n_s = np.eye(k)[0]
        else:
            u, _, _ = np.linalg.svd(g * scale[:, None])
            n_s = u[:, -1]
        # orientation: any vector orthogonal to the range works (v^T B u = 0 for all u)
    else:
        normals, offsets = zs.facet_candidates()
        n_s = normals[int(np.argmin(offsets))]
    c = n_s * scale                         # back to V^T B coordinates
    v = basis @ c
    v = v / np.abs(v).max()
    return {names[i]: float(v[i]) for i in range(v.size) if abs(v[i]) > 1e-12}


# ---------------------------------------------------------------------- one vehicle

@dataclass(frozen=True, eq=False)
class AuthorityResult(RichDisplay):
    """Result of :func:`authority`.

    Attributes
    ----------
    vehicle_name : str
    model : str
    efficiency : numpy.ndarray, shape (N,)
    hover_feasible : bool
    hover_thrust : numpy.ndarray, shape (N,)
        The hover trim (N); when hover is infeasible, the least-squares
        thrust that ignores the limits (used only to linearize).
    hover_message : str
        Why hover is infeasible ('' otherwise).
    acai : ACAIResult
        In SI units.
    acai_normalized : ACAIResult
        Torques divided by the reference length.
    controllability_rank : int
        Kalman rank of the hover linearization, failed thrusters dropped.
    n_states : int
    positive : PositiveControllabilityResult or None
        Brammer's test (None when hover is infeasible: no equilibrium).
    positively_controllable : bool
    gramian : GramianResult or None
        Finite-horizon Gramian of the hover linearization (None if not asked).
    """

    def __repr__(self):
        """One line: vehicle, model, ACAI and its verdict, rank, positive controllability."""
        return short_repr(self, repr(self.vehicle_name), f"model {self.model}",
                          f"ACAI {self.acai.value:.4g} ({'positive' if self.acai.positive else 'not positive'})",
                          f"rank {self.controllability_rank} of {self.n_states}",
                          "positively controllable" if self.positively_controllable else "not positively controllable",
                          "" if self.hover_feasible else "cannot hover")

    vehicle_name: str
    model: str
    efficiency: np.ndarray
    hover_feasible: bool
    hover_thrust: np.ndarray
    hover_message: str
    acai: ACAIResult
    acai_normalized: ACAIResult
    controllability_rank: int
    n_states: int
    positive: PositiveControllabilityResult | None
    positively_controllable: bool
    gramian: object = None

    def _display_title(self):
        return f"control authority of {self.vehicle_name} (model {self.model})"

    def _display_rows(self):
        return [("hover feasible", self.hover_feasible, ""),
                ("ACAI", self.acai.value, ", ".join(dict.fromkeys(u for u in self.acai.units if u))),
                ("ACAI relative", self.acai.relative_margin, ""),
                ("controllability rank", f"{self.controllability_rank} of {self.n_states}", ""),
                ("positively controllable", self.positively_controllable, ""),
                ("thrust efficiency per thruster", [float(e) for e in self.efficiency], "")]

    def to_dict(self):
        """JSON-ready dictionary (keys documented in docs/authority.md)."""
        out = {
            "vehicle": self.vehicle_name, "model": self.model,
            "efficiency": [float(e) for e in self.efficiency],
            "hover_feasible": self.hover_feasible,
            "hover_thrust": [float(t) for t in self.hover_thrust] if self.hover_feasible else None,
            "hover_message": self.hover_message,
            "acai": self.acai.value, "acai_space": self.acai.space_dict(),
            "acai_relative_margin": self.acai.relative_margin, "acai_positive": self.acai.positive,
            "acai_normalized": self.acai_normalized.value,
            "acai_normalized_space": self.acai_normalized.space_dict(),
            "positively_controllable": self.positively_controllable,
            "controllability_rank": self.controllability_rank, "n_states": self.n_states,
            "rank_full": self.controllability_rank == self.n_states,
            "eigenvector_condition": (self.positive.eigenvector_condition if self.positive else None),
            "eigenvalue_checks": (self.positive.to_dict()["eigenvalue_checks"] if self.positive else None),
        }
        out["gramian"] = self.gramian.to_dict() if self.gramian is not None else None
        return out

    def text(self):
        """Readable multi-line summary."""
        lines = [f"{self.vehicle_name} ({self.model} model)"]
        if np.any(self.efficiency != 1):
            lines.append("  efficiency: " + ", ".join(f"{i + 1}={e:g}" for i, e in enumerate(self.efficiency)
                                                      if e != 1))
        if self.hover_feasible:
            lines.append("  hover thrust: " + ", ".join(format_si(t, "N") for t in self.hover_thrust))
        else:
            lines.append(f"  hover INFEASIBLE: {self.hover_message}")
        lines.append(f"  ACAI = {self.acai.describe()}")
        lines.append(f"  ACAI normalized = {self.acai_normalized.describe()}")
        lines.append(f"  relative margin {self.acai.relative_margin:.3g} (hover wrench "
                     f"{'inside' if self.acai.positive else 'NOT inside'} the attainable set)")
        dropped = " (failed thrusters dropped)" if any(e == 0 for e in self.efficiency) else ""
        lines.append(f"  Kalman rank {self.controllability_rank} of {self.n_states}{dropped}"
                     + ("" if self.hover_feasible else
                                                      ", at the least-squares thrust (not an equilibrium)"))
        if self.positive is not None:
            for c in self.positive.checks:
                state = "holds" if c.holds else "FAILS"
                extra = ""
                if c.violating_vector:
                    extra = "; v = " + " + ".join(f"{v:+.3g} {k}" for k, v in c.violating_vector.items()) \
                            + " has v^T B u <= 0 for every admissible u"
                lines.append(f"  eigenvector condition at eigenvalue {c.eigenvalue:.4g} "
                             f"(eigenspace dimension {c.dimension}): {state}, margin {c.relative_margin:.3g}{extra}")
        lines.append(f"  => {'POSITIVELY CONTROLLABLE' if self.positively_controllable else 'NOT positively controllable'}"
                     " (Brammer: full rank and no real eigenvector of A^T with v^T B u <= 0 on the thrust set)")
        if self.gramian is not None:
            g = self.gramian
            lines.append(f"  Gramian W(T = {g.horizon:g} s): min eigenvalue {float(g.min_eigenvalue):.4g}, "
                         f"trace {float(g.trace):.4g}, log det {float(g.log_det):.4g}")
        return "\n".join(lines)


def _hover_thrust(vehicle):
    """(feasible, thrust, message): the trim, or the least-squares thrust ignoring limits."""
    try:
        return True, hover_trim(vehicle).thrust, ""
    except HoverInfeasibleError as exc:
        alloc = cleaned_allocation(vehicle)
        limits = vehicle.thrust_limits
        active = limits[:, 1] > limits[:, 0]
        u = np.zeros(vehicle.n_thrusters)
        if np.any(active):
            u[active] = np.linalg.lstsq(alloc[:, active], hover_wrench(vehicle), rcond=None)[0]
        return False, u, str(exc)


def authority(vehicle, efficiency=None, model="paper", horizon=1.0, reference_length=None):
    """ACAI, positive controllability and Gramian of a vehicle at hover.

    Parameters
    ----------
    vehicle : Vehicle
    efficiency : array_like, shape (N,), optional
        Thruster efficiencies (see :func:`apply_efficiency`); default all 1.
    model : {'paper', 'rigid_body'}, optional
        Dynamic model of the linearization.
    horizon : float or None, optional
        Gramian horizon T (s), default 1; None skips the Gramian.
    reference_length : float, optional
        L (m) of the normalized ACAI (default :func:`reference_length`).

    Returns
    -------
    AuthorityResult
    """
    length = _default_length(vehicle) if reference_length is None else float(reference_length)
    eff = np.ones(vehicle.n_thrusters) if efficiency is None else np.asarray(efficiency, dtype=float).reshape(-1)
    v = apply_efficiency(vehicle, eff)
    acai_si = acai(v)
    acai_n = acai(v, normalized=True, reference_length=length)
    feasible, thrust, message = _hover_thrust(v)
    a, b = jacobians(v, thrust=thrust, model=model)
    limits = v.thrust_limits
    lo, hi = limits[:, 0] - thrust, limits[:, 1] - thrust
    positive = None
    if feasible:
        lo = np.minimum(lo, 0.0)
        hi = np.maximum(hi, 0.0)
        positive = positive_controllability(a, b, lo, hi)
        rank = positive.rank
    else:
        active = [j for j in range(v.n_thrusters) if limits[j, 1] > limits[j, 0]]
        rank = controllability(a, b[:, active], pbh=False).rank if active else 0
    gram = None
    if horizon is not None:
        active = [j for j in range(v.n_thrusters) if limits[j, 1] > limits[j, 0]]
        gram = gramian(a, b[:, active], horizon)
    return AuthorityResult(vehicle_name=vehicle.name, model=model, efficiency=eff, hover_feasible=feasible,
                           hover_thrust=thrust, hover_message=message, acai=acai_si, acai_normalized=acai_n,
                           controllability_rank=int(rank), n_states=a.shape[0], positive=positive,
                           positively_controllable=bool(positive.controllable) if positive else False,
                           gramian=gram)


# ---------------------------------------------------------------------- failures

@dataclass(frozen=True, eq=False)
class FailureCase:
    """One failure combination of :func:`failure_analysis`.

    Attributes
    ----------
    failed : tuple of int
        Failed thrusters, 1-based.
    acai : float
        SI ACAI after the failure.
    acai_normalized : float
    hover_feasible : bool
    controllability_rank : int
    positively_controllable : bool
    result : AuthorityResult
    """

    __repr__ = compact_repr

    failed: tuple
    acai: float
    acai_normalized: float
    hover_feasible: bool
    controllability_rank: int
    positively_controllable: bool
    result: AuthorityResult = field(repr=False)

    def to_dict(self):
        """JSON-ready dictionary."""
        return {"failed": list(self.failed), "acai": self.acai, "acai_normalized": self.acai_normalized,
                "hover_feasible": self.hover_feasible, "controllability_rank": self.controllability_rank,
                "positively_controllable": self.positively_controllable}


def failure_analysis(vehicle, max_failures=1, efficiency=None, model="paper", reference_length=None):
    """Every single (and optionally double) thruster failure with ACAI and verdict.

    Parameters
    ----------
    vehicle : Vehicle
    max_failures : {1, 2}, optional
        1: each thruster alone; 2: also every pair.
    efficiency : array_like, shape (N,), optional
        Degradation applied before the failures (default all 1).
    model : {'paper', 'rigid_body'}, optional
    reference_length : float, optional
        L (m) of the normalized ACAI.

    Returns
    -------
    list of FailureCase
        Singles in thruster order, then pairs.

    Raises
    ------
    ParameterError
        For `max_failures` other than 1 or 2.

    Examples
    --------
    A quadcopter survives no single failure:

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> [c.positively_controllable for c in failure_analysis(load_vehicle("paper-quadcopter"))]
    [False, False, False, False]
    """
    if max_failures not in (1, 2):
        raise ParameterError(f"failures must be 1 or 2, got {max_failures!r}")
    base = np.ones(vehicle.n_thrusters) if efficiency is None else np.asarray(efficiency, dtype=float).reshape(-1)
    length = _default_length(vehicle) if reference_length is None else float(reference_length)
    cases = []
    for k in range(1, max_failures + 1):
        for combo in combinations(range(vehicle.n_thrusters), k):
            eff = base.copy()
            eff[list(combo)] = 0.0
            res = authority(vehicle, efficiency=eff, model=model, horizon=None, reference_length=length)
            cases.append(FailureCase(failed=tuple(i + 1 for i in combo), acai=res.acai.value,
                                     acai_normalized=res.acai_normalized.value,
                                     hover_feasible=res.hover_feasible,
                                     controllability_rank=res.controllability_rank,
                                     positively_controllable=res.positively_controllable, result=res))
    return cases


# ---------------------------------------------------------------------- yaw authority

def yaw_torque_authority(vehicle):
    """Largest yaw torque each way while the rest of the hover wrench is held.

    Solves two linear programs: maximize and minimize the body yaw torque
    over thrusts within their limits subject to ``force_x = force_y = 0``,
    ``force_z = m g`` and zero roll and pitch torque.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    (float, float)
        ``(most negative, most positive)`` yaw torque (N m); ``(nan, nan)``
        when hover itself is infeasible.

    Examples
    --------
    For the EHDAV with enough thrust it is ``m g l tan(alpha)`` each way:

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> v = load_vehicle("paper-ehdav", {"alpha": 0.3})
    >>> lo, hi = yaw_torque_authority(v)
    >>> bool(np.isclose(hi, v.weight * 0.01 * np.tan(0.3), rtol=1e-6))
    True
    """
    from scipy.optimize import linprog

    alloc = cleaned_allocation(vehicle)
    limits = vehicle.thrust_limits
    mg = vehicle.weight
    length = reference_length(vehicle)
    rows = [WRENCH_NAMES.index(x) for x in ("force_x", "force_y", "force_z", "torque_roll_x", "torque_pitch_y")]
    yaw = WRENCH_NAMES.index("torque_yaw_z")
    row_scale = np.array([1.0, 1.0, 1.0, 1 / length, 1 / length])
    a_eq = alloc[rows] * row_scale[:, None]               # per unit of u / (m g)
    b_eq = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    bounds = [(lo / mg if np.isfinite(lo) else None, hi / mg if np.isfinite(hi) else None) for lo, hi in limits]
    out = []
    for sign in (1.0, -1.0):
        res = linprog(-sign * alloc[yaw] / length, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
        if res.status == 2:
            return float("nan"), float("nan")
        if res.status == 3:
            out.append(sign * np.inf)
            continue
        if not res.success:
            return float("nan"), float("nan")
        out.append(float(alloc[yaw] @ res.x) * mg)
    return min(out), max(out)
