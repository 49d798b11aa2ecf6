"""Attainable wrench set: the zonotope of body wrenches the thrusters can produce.

With thrusts ``u`` inside their limits ``min_thrust <= u <= max_thrust`` the
body wrench ``A u`` (allocation matrix A, :meth:`ionocraft.model.vehicle.Vehicle.allocation_matrix`)
fills the zonotope

    Z = {c + G s : -1 <= s_j <= 1},   c = A (lo + hi) / 2,   G = A diag((hi - lo) / 2)

in any chosen subset of the six wrench axes
(:data:`ionocraft.model.states.WRENCH_NAMES`).  :class:`Zonotope` gives its facets
(hyperplane enumeration over (d-1)-subsets of generators), its vertices
(when 2^N is small), its exact volume, its support function and the signed
distance of any point to its boundary: the smallest facet slack inside
(positive), 0 on the boundary, minus the true Euclidean distance outside
(computed by an exact projection, see :meth:`Zonotope.project`).  A
zonotope of lower dimension than its space has no interior: every point is
on or outside it, its signed distance is <= 0.

Everything is vectorized over leading batch dimensions of the centre and
generators (stacked designs), N = 1 being the single case.  A point outside
whose nearest point is the vertex of the signs of ``G^T (p - c)`` (a hover
wrench beyond every thruster's maximum) is projected there, proved by the
optimality conditions, before any enumeration.

>>> import numpy as np
>>> z = zonotope_from_limits(np.eye(2), lower=[0, 0], upper=[2, 2])   # the square [0, 2]^2
>>> float(z.signed_distance([1.0, 1.5])), float(z.signed_distance([3.0, 1.0])), float(z.volume())
(0.5, -1.0, 4.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations, product

import numpy as np

from ..errors import ParameterError, VehicleError
from ..io.reprs import compact_repr
from ..model.states import WRENCH_NAMES, WRENCH_UNITS
from .linear_controllability import batch_cholesky

__all__ = [
    "ACAI_AXES",
    "Zonotope",
    "zonotope_from_limits",
    "attainable_wrench_set",
    "axis_indices",
    "cleaned_allocation",
    "enumeration_size",
]

#: The space of Du et al. (2015): thrust along body z, roll, pitch and yaw torque.
ACAI_AXES = ("force_z", "torque_roll_x", "torque_pitch_y", "torque_yaw_z")

_EPS = np.finfo(float).eps
#: A (d-1)-subset of generators spans a hyperplane when the norm of its
#: (row-equilibrated) generalized cross product exceeds this times the
#: product of the generator norms (the sine of the "angle" it spans).
_DEGENERATE_RTOL = 1e-11
#: Relative singular-value threshold for the rank of the (row-equilibrated) generators.
_RANK_RTOL = 1e-11
#: Largest number of candidate faces the batched exact projection enumerates;
#: beyond it, bounded least squares (scipy.optimize.lsq_linear, 'bvls') runs point by point.
_ENUMERATION_LIMIT = 20000


def axis_indices(axes):
    """Row indices in the 6-row allocation matrix of wrench axis names.

    Parameters
    ----------
    axes : sequence of str
        Names from :data:`ionocraft.model.states.WRENCH_NAMES`.

    Returns
    -------
    list of int

    Raises
    ------
    ParameterError
        For an unknown or repeated name, or an empty list.

    >>> axis_indices(ACAI_AXES)
    [2, 3, 4, 5]
    """
    axes = list(axes)
    if not axes:
        raise ParameterError("choose at least one wrench axis: " + ", ".join(WRENCH_NAMES))
    out = []
    for name in axes:
        if name not in WRENCH_NAMES:
            raise ParameterError(f"unknown wrench axis {name!r}; axes are: {', '.join(WRENCH_NAMES)}")
        if WRENCH_NAMES.index(name) in out:
            raise ParameterError(f"wrench axis {name!r} given twice")
        out.append(WRENCH_NAMES.index(name))
    return out


def enumeration_size(n_generators, dimension):
    """Number of candidate faces the exact batched projection examines.

    A point's projection onto the zonotope has at most ``rank`` generators
    strictly inside their range; the others sit at -1 or +1.  The candidates
    are ``sum_k C(N, k) 2^(N-k)`` for ``k <= min(d, N)``.

    Parameters
    ----------
    n_generators : int
    dimension : int

    Returns
    -------
    int

    >>> enumeration_size(4, 4)
    81
    """
    n, d = int(n_generators), int(dimension)
    return sum(math.comb(n, k) * 2 ** (n - k) for k in range(0, min(d, n) + 1))


@lru_cache(maxsize=64)
def _subsets(n, k):
    items = list(combinations(range(n), k))
    return np.array(items, dtype=int).reshape(len(items), k)


@lru_cache(maxsize=64)
def _sign_patterns(k):
    items = list(product((-1.0, 1.0), repeat=k))
    return np.array(items, dtype=float).reshape(len(items), k)


def _row_scale(generators):
    """Per-row positive scale 1 / max |G_ij| (1 for a zero row): equilibrates the coordinates."""
    top = np.abs(generators).max(axis=-1, initial=0.0)
    return np.where(top > 0, 1.0 / np.where(top > 0, top, 1.0), 1.0)


#: Where ``G G^T - (2^-16 |G|_F)^2 I`` has a Cholesky factor, the generators G have full row rank
#: with their smallest singular value above 2^-16 |G|_F (up to rounding), far above the rank tolerance.
_CERTIFIED_GAP = 2.0 ** -16


def _generator_rank(g):
    """Rank of each (row-equilibrated) generator matrix of a stack (..., d, N), at relative tolerance 1e-11.

    The count of singular values above ``1e-11 s_1`` (``numpy.linalg.svd``);
    a matrix whose Gram matrix minus ``(2^-16 |G|_F)^2 I`` is positive
    definite (a Cholesky factor exists) has rank d without the SVD, since its
    singular values are all above ``2^-16 |G|_F >= 2^-16 s_1`` up to rounding.
    """
    d, n = g.shape[-2:]
    shape = g.shape[:-2]
    flat = g.reshape((-1, d, n))
    rank = np.zeros(flat.shape[0], dtype=int)
    sure = np.zeros(flat.shape[0], dtype=bool)
    if n >= d:
        gram = flat @ np.swapaxes(flat, -1, -2)
        frob = np.trace(gram, axis1=-2, axis2=-1)
        diag = np.arange(d)
        gram[:, diag, diag] -= (_CERTIFIED_GAP ** 2 * frob)[:, None]
        sure = batch_cholesky(gram)[1] & (frob > 0) & np.isfinite(frob)
        rank[sure] = d
    rest = np.flatnonzero(~sure)
    if rest.size:
        s = np.linalg.svd(flat[rest], compute_uv=False)
        top = s[..., :1]
        rank[rest] = np.sum(s > _RANK_RTOL * np.where(top > 0, top, np.inf), axis=-1)
    return rank.reshape(shape)


def _cofactor_normals(m):
    """Generalized cross product of the d-1 columns of m (..., d, d-1): a vector orthogonal to them."""
    d = m.shape[-2]
    if d == 2:
        return np.stack([m[..., 1, 0], -m[..., 0, 0]], axis=-1)
    if d == 3:
        return np.cross(m[..., :, 0], m[..., :, 1])
    if d == 4:
        # minors of the 4 x 3 matrix without each row: explicit 3 x 3 determinants
        r = [m[..., i, :] for i in range(4)]
        cols = []
        for i in range(4):
            a, b, c = (r[j] for j in range(4) if j != i)
            det = (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
                   - a[..., 1] * (b[..., 0] * c[..., 2] - b[..., 2] * c[..., 0])
                   + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))
            cols.append(det if i % 2 == 0 else -det)
        return np.stack(cols, axis=-1)
    cols = []
    for i in range(d):
        rows = [r for r in range(d) if r != i]
        cols.append((-1.0) ** i * np.linalg.det(m[..., rows, :]))
    return np.stack(cols, axis=-1)


@dataclass(frozen=True, eq=False)
class Zonotope:
    """The zonotope ``{center + generators @ s : -1 <= s <= 1}`` (batched).

    Attributes
    ----------
    center : numpy.ndarray, shape (..., d)
    generators : numpy.ndarray, shape (..., d, N)
        Half-width generators (column j spans ``center +- generators[:, j]``).
    axes : tuple of str
        Name of each coordinate.
    units : tuple of str
        Unit of each coordinate.
    """

    __repr__ = compact_repr

    center: np.ndarray
    generators: np.ndarray
    axes: tuple = ()
    units: tuple = ()

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float)
        g = np.asarray(self.generators, dtype=float)
        if g.ndim < 2 or c.shape[-1:] != g.shape[-2:-1]:
            raise ParameterError(f"zonotope centre {c.shape} and generators {g.shape} do not match")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(g))):
            raise ParameterError("zonotope centre and generators must be finite (finite thrust limits)")
        shape = np.broadcast_shapes(c.shape[:-1], g.shape[:-2])
        object.__setattr__(self, "center", np.broadcast_to(c, shape + c.shape[-1:]))
        object.__setattr__(self, "generators", np.broadcast_to(g, shape + g.shape[-2:]))
        d = c.shape[-1]
        object.__setattr__(self, "axes", tuple(self.axes) if self.axes else tuple(f"w{i + 1}" for i in range(d)))
        object.__setattr__(self, "units", tuple(self.units) if self.units else ("",) * d)
        object.__setattr__(self, "_cache", {})

    # ------------------------------------------------------------------ basic properties
    @property
    def dimension(self):
        """Dimension d of the space."""
        return self.center.shape[-1]

    @property
    def n_generators(self):
        """Number of generators N."""
        return self.generators.shape[-1]

    @property
    def batch_shape(self):
        """Leading batch dimensions."""
        return self.center.shape[:-1]

    def rank(self):
        """Dimension of the zonotope's affine hull (rank of the generators), batched.

        Decided on the row-equilibrated generators at relative tolerance 1e-11.

        Returns
        -------
        numpy.ndarray of int, shape batch_shape
        """
        if "rank" not in self._cache:
            g = self.generators * _row_scale(self.generators)[..., :, None]
            if self.n_generators == 0:
                self._cache["rank"] = np.zeros(self.batch_shape, dtype=int)
            else:
                self._cache["rank"] = _generator_rank(g)
        return self._cache["rank"]

    def take(self, index):
        """The zonotopes at `index` of a one-dimensional batch, with what was computed of them (facets, rank).

        For a batch with repeated zonotopes (designs that differ only in
        where the point is, such as a sweep over mass): compute the facets
        of each distinct zonotope once, then expand.

        Parameters
        ----------
        index : array_like of int
            Batch entries, repeats allowed.

        Returns
        -------
        Zonotope
            Batch shape ``index.shape``.
        """
        if len(self.batch_shape) != 1:
            raise ParameterError(f"take works on a one-dimensional batch; this one has shape {self.batch_shape}")
        index = np.asarray(index, dtype=np.intp)
        out = Zonotope(self.center[index], self.generators[index], self.axes, self.units)
        for key, value in self._cache.items():
            out._cache[key] = tuple(v[index] for v in value) if isinstance(value, tuple) else value[index]
        return out

    def full_dimensional(self):
        """True where the zonotope has an interior (rank d), batched."""
        return self.rank() == self.dimension

    def bounds(self):
        """Per-axis interval ``center -+ sum_j |g_j|``: array (..., d, 2)."""
        half = np.abs(self.generators).sum(axis=-1)
        return np.stack([self.center - half, self.center + half], axis=-1)

    def support(self, direction):
        """Support function ``h(v) = max_{x in Z} v . x`` and a maximizing point.

        Parameters
        ----------
        direction : array_like, shape (..., d)

        Returns
        -------
        value : numpy.ndarray, shape (...)
        point : numpy.ndarray, shape (..., d)
        """
        v = np.asarray(direction, dtype=float)
        proj = np.einsum("...d,...dn->...n", v, self.generators)
        point = self.center + np.einsum("...dn,...n->...d", self.generators, np.sign(proj))
        value = np.einsum("...d,...d->...", v, self.center) + np.abs(proj).sum(axis=-1)
        return value, point

    # ------------------------------------------------------------------ facets
    def facet_candidates(self):
        """Supporting hyperplanes from every (d-1)-subset of generators (batched).

        For each subset whose generators span a hyperplane, the unit normal n
        orthogonal to them gives two facets ``n . x <= h(n)`` and
        ``-n . x <= h(-n)``.  The normals are computed as generalized cross
        products in row-equilibrated coordinates and mapped back, so axes of
        very different magnitude (N next to N m of a milligram vehicle) are
        handled accurately.  Degenerate subsets (parallel or dependent
        generators) get a zero normal and offset +inf, so they never bind.

        Returns
        -------
        normals : numpy.ndarray, shape (..., 2 S, d)
            Unit outward normals (zero for degenerate subsets).
        offsets : numpy.ndarray, shape (..., 2 S)
            Support values ``h(n)`` (+inf for degenerate subsets).
        """
        return self._facets()[:2]

    def _facets(self):
        """Facets in the original and in the row-equilibrated coordinates (cached)."""
        if "facets" in self._cache:
            return self._cache["facets"]
        d, n = self.dimension, self.n_generators
        scale = _row_scale(self.generators)
        gs = self.generators * scale[..., :, None]
        cs = self.center * scale
        subsets = _subsets(n, d - 1)
        if subsets.shape[0] == 0:
            shape = self.batch_shape
            empty = (np.zeros(shape + (0, d)), np.zeros(shape + (0,)))
            self._cache["facets"] = empty + empty
            return self._cache["facets"]
        m = gs[..., :, subsets]                       # (..., d, S, d-1)
        m = np.moveaxis(m, -2, -3)                    # (..., S, d, d-1)
        ns = _cofactor_normals(m)                     # (..., S, d)
        col_norms = np.linalg.norm(gs, axis=-2)       # (..., N)
        bound = np.prod(col_norms[..., subsets], axis=-1) if d > 1 else np.ones(ns.shape[:-1])
        size = np.linalg.norm(ns, axis=-1)
        valid = size > _DEGENERATE_RTOL * bound
        normal = ns * scale[..., None, :]             # back to the original coordinates
        length = np.linalg.norm(normal, axis=-1)
        valid &= length > 0
        out = []
        for vec, gen, cen in ((normal, self.generators, self.center), (ns, gs, cs)):
            norm = np.linalg.norm(vec, axis=-1)
            unit = np.where(valid[..., None], vec / np.where(norm > 0, norm, 1.0)[..., None], 0.0)
            spread = np.abs(unit @ gen).sum(axis=-1)
            offset_c = np.matvec(unit, cen)
            h_plus = np.where(valid, offset_c + spread, np.inf)
            h_minus = np.where(valid, -offset_c + spread, np.inf)
            out += [np.concatenate([unit, -unit], axis=-2), np.concatenate([h_plus, h_minus], axis=-1)]
        self._cache["facets"] = tuple(out)
        return self._cache["facets"]

    def facets(self):
        """The distinct facets ``normals @ x <= offsets`` of one zonotope.

        Parallel subsets that give the same hyperplane are merged.  For a
        zonotope of lower dimension the result describes its affine hull
        (pairs of opposite hyperplanes with zero thickness) or is empty.

        Returns
        -------
        normals : numpy.ndarray, shape (F, d)
        offsets : numpy.ndarray, shape (F,)

        Raises
        ------
        ParameterError
            For a batch of zonotopes (use :meth:`facet_candidates`).
        """
        self._require_single("facets")
        normals, offsets = self.facet_candidates()
        keep = np.isfinite(offsets)
        normals, offsets = normals[keep], offsets[keep]
        if normals.shape[0] == 0:
            return normals, offsets
        scale = max(float(np.abs(self.generators).sum()), float(np.abs(self.center).max(initial=0.0)), 1e-300)
        out_n, out_h = [], []
        for nv, hv in zip(normals, offsets):
            if any(np.abs(nv - m).max() < 1e-9 and abs(hv - h) <= 1e-9 * scale for m, h in zip(out_n, out_h)):
                continue
            out_n.append(nv)
            out_h.append(hv)
        return np.array(out_n), np.array(out_h)

    # ------------------------------------------------------------------ vertices and volume
    def vertices(self, max_generators=16):
        """The vertices of one zonotope (all extreme points among the 2^N sign combinations).

        Parameters
        ----------
        max_generators : int, optional
            Refuse more nonzero generators than this (2^N points), default 16.

        Returns
        -------
        numpy.ndarray, shape (V, d)

        Raises
        ------
        ParameterError
            For a batch, or too many generators.
        """
        self._require_single("vertices")
        g = self.generators
        nonzero = np.abs(g).max(axis=0) > 0
        g = g[:, nonzero]
        n = g.shape[1]
        if n > max_generators:
            raise ParameterError(f"{n} generators give 2^{n} candidate vertices; the limit is "
                                 f"2^{max_generators} (max_generators)")
        if n == 0:
            return self.center[None, :].copy()
        points = self.center + _sign_patterns(n) @ g.T
        # Work in the affine hull: an orthonormal basis of the generators' range.
        scale = _row_scale(g)
        u, s, _ = np.linalg.svd(g * scale[:, None], full_matrices=False)
        r = int(np.sum(s > _RANK_RTOL * s[0]))
        basis = np.linalg.qr((u[:, :r] / scale[:, None]))[0]       # orthonormal in original coordinates
        local = Zonotope(center=np.zeros(r), generators=basis.T @ g)
        coords = (points - self.center) @ basis
        if r == 1:
            lo, hi = float(coords.min()), float(coords.max())
            pick = [int(np.argmin(coords)), int(np.argmax(coords))]
            return points[pick] if hi > lo else points[pick[:1]]
        normals, offsets = local.facets()
        slack = offsets[None, :] - coords @ normals.T
        size = float(np.abs(local.generators).sum())
        active = slack <= 1e-9 * size
        keep = []
        for i in range(points.shape[0]):
            act = normals[active[i]]
            if act.shape[0] >= r and np.linalg.matrix_rank(act, tol=1e-9) == r:
                keep.append(i)
        verts = points[keep]
        # drop duplicates (coincident sign combinations)
        _, idx = np.unique(np.round(verts / max(size, 1e-300), 10), axis=0, return_index=True)
        return verts[np.sort(idx)]

    def volume(self):
        """Exact d-dimensional volume ``2^d sum_{|S| = d} |det G_S|`` (batched; 0 if N < d).

        Returns
        -------
        numpy.ndarray, shape batch_shape
        """
        d, n = self.dimension, self.n_generators
        subsets = _subsets(n, d)
        if subsets.shape[0] == 0:
            return np.zeros(self.batch_shape)
        m = np.moveaxis(self.generators[..., :, subsets], -2, -3)     # (..., S, d, d)
        return 2.0 ** d * np.abs(np.linalg.det(m)).sum(axis=-1)

    # ------------------------------------------------------------------ distances
    def project(self, points):
        """Nearest point of the zonotope (Euclidean) and the distance to it (batched, exact).

        The projection ``min |c + G s - p|`` over ``-1 <= s <= 1`` is a
        box-constrained least-squares problem.  Some solution has at most
        ``rank`` generators strictly inside their range and the others at
        -1 or +1 (a vertex of the solution set), and there the free
        coefficients solve the normal equations; so the minimum over all
        such candidate faces (free set of size <= d, signs of the rest),
        each solved by least squares and clipped to the box, is exact.  This
        runs vectorized over the batch when :func:`enumeration_size` is at
        most 20,000; otherwise each point is solved on its own by bounded
        least squares (:func:`scipy.optimize.lsq_linear`, method ``'bvls'``).

        Parameters
        ----------
        points : array_like, shape (..., d)
            Broadcast against the zonotope's batch shape.

        Returns
        -------
        nearest : numpy.ndarray, shape (..., d)
        distance : numpy.ndarray, shape (...)
        """
        p = np.asarray(points, dtype=float)
        shape = np.broadcast_shapes(p.shape[:-1], self.batch_shape)
        d = self.dimension
        p = np.broadcast_to(p, shape + (d,)).reshape(-1, d)
        c = np.broadcast_to(self.center, shape + (d,)).reshape(-1, d)
        g = np.broadcast_to(self.generators, shape + self.generators.shape[-2:]).reshape(-1, d, self.n_generators)
        nearest, done = _project_vertex(g, c, p)
        todo = np.flatnonzero(~done)
        if todo.size and enumeration_size(self.n_generators, d) <= _ENUMERATION_LIMIT:
            nearest[todo] = _project_enumerate(g[todo], c[todo], p[todo])
        elif todo.size:
            nearest[todo] = np.stack([_project_lsq(g[i], c[i], p[i]) for i in todo])
        dist = np.linalg.norm(p - nearest, axis=-1)
        return nearest.reshape(shape + (d,)), dist.reshape(shape)

    def signed_distance(self, points):
        """Signed Euclidean distance from points to the boundary (batched).

        Positive inside (the smallest facet slack, which for a polytope is
        the distance to its boundary), 0 on the boundary, and minus the
        distance to the nearest point of the zonotope outside.  For a
        zonotope without interior (rank < d) it is minus the distance to the
        set (0 for points in it).

        Parameters
        ----------
        points : array_like, shape (..., d)

        Returns
        -------
        numpy.ndarray, shape (...)
        """
        return self._signed(points, scaled=False)

    def _signed(self, points, scaled):
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (self.dimension,):
            raise ParameterError(f"points must have {self.dimension} coordinates ({', '.join(self.axes)}), "
                                 f"got shape {p.shape}")
        shape = np.broadcast_shapes(p.shape[:-1], self.batch_shape)
        normals, offsets, normals_s, offsets_s = self._facets()
        centre, gens = self.center, self.generators
        if scaled:
            row = _row_scale(gens)
            p = p * row
            centre, gens = centre * row, gens * row[..., :, None]
            normals, offsets = normals_s, offsets_s
        slack = offsets - np.matvec(normals, p)
        min_slack = np.broadcast_to(slack.min(axis=-1, initial=np.inf), shape)
        full = np.broadcast_to(self.full_dimensional(), shape)
        inside = full & (min_slack >= 0)
        out = np.where(inside, min_slack, 0.0).astype(float)
        need = ~inside
        if np.any(need):
            pb = np.broadcast_to(p, shape + (self.dimension,))[need]
            cb = np.broadcast_to(centre, shape + (self.dimension,))[need]
            gb = np.broadcast_to(gens, shape + gens.shape[-2:])[need]
            _, dist = Zonotope(cb, gb).project(pb)
            out[need] = -dist
        # Rounding-level values are the boundary.
        size = np.broadcast_to(np.abs(gens).sum(axis=(-2, -1)) + np.abs(centre).sum(axis=-1), shape)
        out = np.where(np.abs(out) <= 64 * _EPS * size, 0.0, out)
        return out if out.ndim else out[()]

    def relative_signed_distance(self, points):
        """Signed distance in row-equilibrated coordinates, divided by the set's size.

        Interior-ness is invariant under a scaling of the coordinates, but a
        tolerance is not: this measure rescales each axis so that its largest
        generator component is 1 (so yaw torques 10^-9 of the thrust count
        as much as the thrust) and divides by the largest per-axis half
        extent.  It is dimensionless, positive exactly where
        :meth:`signed_distance` is, and the quantity the controllability
        verdicts threshold.

        Parameters
        ----------
        points : array_like, shape (..., d)

        Returns
        -------
        numpy.ndarray, shape (...)
        """
        scale = _row_scale(self.generators)
        size = np.abs(self.generators * scale[..., :, None]).sum(axis=-1).max(axis=-1, initial=0.0)
        dist = self._signed(points, scaled=True)
        return dist / np.where(size > 0, size, 1.0)

    def contains(self, points, tol=1e-9):
        """True where points lie in the zonotope up to a relative tolerance.

        Parameters
        ----------
        points : array_like, shape (..., d)
        tol : float, optional
            Allowed relative distance (see :meth:`relative_signed_distance`).

        Returns
        -------
        numpy.ndarray of bool
        """
        return self.relative_signed_distance(points) >= -tol

    def _require_single(self, what):
        if self.batch_shape:
            raise ParameterError(f"{what} works on one zonotope; this is a batch of shape {self.batch_shape}")


# ---------------------------------------------------------------------- projection algorithms

def _project_vertex(g, c, p):
    """Nearest points that are the vertex ``c + G sign(G^T (p - c))``, where it is one (batched).

    That vertex is the projection exactly when it satisfies the optimality
    (KKT) conditions of ``min |c + G s - p|`` over ``-1 <= s <= 1``: with the
    residual ``e = p - c - G s``, ``g_j . e >= 0`` where ``s_j = 1`` and
    ``<= 0`` where ``s_j = -1`` (the problem is convex, so they are
    sufficient).  A point beyond the set's extreme in its own direction (a
    hover wrench above all thrusters' maximum) usually projects there.

    Returns
    -------
    nearest : numpy.ndarray, shape (b, d)
        The vertex where it is the projection (``c`` elsewhere).
    done : numpy.ndarray of bool, shape (b,)
        Where it is.
    """
    sign = np.sign(np.matvec(np.swapaxes(g, -1, -2), p - c))
    vertex = c + np.matvec(g, sign)
    slope = sign * np.matvec(np.swapaxes(g, -1, -2), p - vertex)
    done = np.all((sign != 0) & (slope >= 0), axis=-1) if g.shape[-1] else np.ones(p.shape[0], dtype=bool)
    return np.where(done[:, None], vertex, c), done


def _project_enumerate(g, c, p):
    """Exact projection by enumerating candidate faces (batched over the first axis)."""
    nb, d, n = g.shape
    r = p - c
    best = np.full(nb, np.inf)
    nearest = c.copy()
    for k in range(0, min(d, n) + 1):
        for free in _subsets(n, k):
            fixed = np.setdiff1d(np.arange(n), free)
            signs = _sign_patterns(fixed.size)                         # (P, nf)
            rhs = r[:, None, :] - np.einsum("bdf,pf->bpd", g[:, :, fixed], signs)
            if k:
                gf = g[:, :, free]                                     # (b, d, k)
                if k == 1:
                    sq = np.einsum("bdk,bdk->bk", gf, gf)[:, :, None]
                    pinv = np.swapaxes(gf, 1, 2) / np.where(sq > 0, sq, np.inf)
                else:
                    pinv = np.linalg.pinv(gf)
                coef = np.einsum("bkd,bpd->bpk", pinv, rhs)
                coef = np.clip(coef, -1.0, 1.0)
                resid = rhs - np.einsum("bdk,bpk->bpd", gf, coef)
            else:
                resid = rhs
            dist2 = np.einsum("bpd,bpd->bp", resid, resid)
            j = np.argmin(dist2, axis=1)
            cand = dist2[np.arange(nb), j]
            better = cand < best
            if np.any(better):
                best[better] = cand[better]
                nearest[better] = p[better] - resid[np.arange(nb), j][better]
    return nearest


def _project_lsq(g, c, p):
    """Nearest point of one zonotope: ``min |c + G s - p|`` over ``-1 <= s <= 1`` (bounded least squares).

    :func:`scipy.optimize.lsq_linear` with the active-set method ``'bvls'``
    (Stark and Parker 1995): finite, exact for this small dense problem up to
    rounding.
    """
    from scipy.optimize import lsq_linear

    s = lsq_linear(g, p - c, bounds=(-1.0, 1.0), method="bvls", tol=1e-15).x
    return c + g @ s


# ---------------------------------------------------------------------- constructors

def zonotope_from_limits(allocation, lower, upper, axes=None, units=None, weights=None):
    """The zonotope ``{W A u : lower <= u <= upper}`` (batched).

    Parameters
    ----------
    allocation : array_like, shape (..., d, N)
        Map from inputs to the space (for example rows of the allocation matrix).
    lower, upper : array_like, shape (..., N)
        Finite input limits, ``lower <= upper``.
    axes : sequence of str, optional
        Coordinate names.
    units : sequence of str, optional
        Coordinate units (after weighting).
    weights : array_like, shape (d,), optional
        Positive multiplier of each coordinate (default 1).

    Returns
    -------
    Zonotope

    Raises
    ------
    ParameterError
        For non-finite limits, ``lower > upper`` or mismatched shapes.
    """
    a = np.asarray(allocation, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if a.ndim < 2 or lo.shape[-1:] != a.shape[-1:] or hi.shape[-1:] != a.shape[-1:]:
        raise ParameterError(f"allocation {a.shape} and limits {lo.shape}, {hi.shape} do not match")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ParameterError("the attainable set needs finite thrust limits (a thruster has no max_thrust)")
    if np.any(lo > hi):
        raise ParameterError("a lower thrust limit is above the upper one")
    if weights is not None:
        w = np.asarray(weights, dtype=float)
        if w.shape != a.shape[-2:-1] or np.any(w <= 0) or not np.all(np.isfinite(w)):
            raise ParameterError(f"weights must be {a.shape[-2]} positive finite numbers, got {weights!r}")
        a = a * w[:, None]
    centre = np.einsum("...dn,...n->...d", a, (lo + hi) / 2)
    gens = a * ((hi - lo) / 2)[..., None, :]
    return Zonotope(center=centre, generators=gens, axes=tuple(axes or ()), units=tuple(units or ()))


def cleaned_allocation(vehicle):
    """The vehicle's 6 x N allocation matrix with rounding noise set to exact zeros.

    Entries below the rounding error of their formation (16 eps for a
    direction component, ``16 eps (|r| + |k|)`` for a torque of a thruster
    at distance ``|r|`` with reaction coefficient k) are structural zeros that
    trigonometry missed (``cos(pi/2) = 6e-17``); left in, they would give a
    flat attainable set a spurious thickness.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    numpy.ndarray, shape (6, N)
    """
    alloc = np.array(vehicle.allocation_matrix(), dtype=float)
    for j, t in enumerate(vehicle.thrusters):
        force = alloc[:3, j]
        force[np.abs(force) <= 16 * _EPS] = 0.0
        torque = alloc[3:, j]
        torque[np.abs(torque) <= 16 * _EPS * (float(np.linalg.norm(t.position)) + abs(t.reaction_torque))] = 0.0
    return alloc


def attainable_wrench_set(vehicle, axes=ACAI_AXES, weights=None):
    """The zonotope of body wrenches a vehicle's thrusters produce within their limits.

    Parameters
    ----------
    vehicle : Vehicle
        Use :func:`ionocraft.analysis.authority.apply_efficiency` first for degraded
        or failed thrusters.
    axes : sequence of str, optional
        Wrench axes (:data:`ionocraft.model.states.WRENCH_NAMES`), default
        :data:`ACAI_AXES` (thrust along body z, roll, pitch, yaw torque).
    weights : array_like, optional
        Positive multiplier per axis (for example ``1 / L`` on torques).

    Returns
    -------
    Zonotope
        In N and N m (unit strings say ``N m x w`` when weighted).

    Raises
    ------
    ParameterError
        Unknown axes or weights; VehicleError for a thruster without a finite max_thrust.

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> z = attainable_wrench_set(load_vehicle("paper-quadcopter"))
    >>> z.dimension, z.n_generators
    (4, 4)
    """
    idx = axis_indices(axes)
    limits = vehicle.thrust_limits
    if not np.all(np.isfinite(limits)):
        bad = [str(i + 1) for i in range(limits.shape[0]) if not np.all(np.isfinite(limits[i]))]
        raise VehicleError(f"{vehicle.name}: thruster {', '.join(bad)} has no finite max_thrust, so the "
                           "attainable wrench set is unbounded")
    units = [WRENCH_UNITS[i] for i in idx]
    if weights is not None:
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.size != len(idx):
            raise ParameterError(f"weights must have {len(idx)} entries (one per axis), got {w.size}")
        units = [u if wi == 1 else f"{u} x {wi:.6g}" for u, wi in zip(units, w)]
    return zonotope_from_limits(cleaned_allocation(vehicle)[idx], limits[:, 0], limits[:, 1],
                                axes=[WRENCH_NAMES[i] for i in idx], units=units, weights=weights)
