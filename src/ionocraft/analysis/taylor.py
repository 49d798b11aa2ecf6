"""Truncated multivariate Taylor arithmetic: forward-mode automatic differentiation to any order.

A :class:`TaylorField` is a vector field given by its Taylor polynomial at a
point, truncated at some total degree, over the graded monomial basis of the
deviations of some variables from the point.  Scalars of that ring
(``TaylorSeries``) support ``+ - * /`` with numbers and each other and
``numpy.sin`` / ``numpy.cos``, which is all the model source of
:mod:`ionocraft.model.dynamics` uses, so the model functions run on them
unchanged (:func:`ionocraft.analysis.lie.taylor_fields`).

Every coefficient carries a bound on the magnitude of the terms that formed
it; coefficients below ``1000 eps`` times that bound are rounding noise and
are set to exactly zero (:data:`CLEAN`), so that a structural zero computed
as ``a - a`` stays zero.

>>> ring = taylor_ring(1, 3)
>>> x = TaylorSeries(ring, np.array([0.5, 1.0, 0.0, 0.0]), np.array([0.5, 1.0, 0.0, 0.0]))
>>> [round(float(c), 12) for c in np.sin(x).coef]       # sin(0.5 + h) to h^3
[0.479425538604, 0.87758256189, -0.239712769302, -0.146263760315]
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..errors import ParameterError

__all__ = ["CLEAN", "TaylorRing", "taylor_ring", "TaylorSeries", "TaylorField", "clean_field"]

#: Relative size below which a computed coefficient counts as rounding noise of its terms.
CLEAN = 1000.0 * np.finfo(float).eps


class TaylorRing:
    """Truncated polynomials in `nv` variables up to total degree `order` (graded monomial basis)."""

    def __init__(self, nv, order):
        self.nv, self.order = nv, order
        exps = []
        for d in range(order + 1):
            for combo in itertools.combinations_with_replacement(range(nv), d):
                e = [0] * nv
                for j in combo:
                    e[j] += 1
                exps.append(e)
        self.exps = np.array(exps, dtype=np.int64).reshape(-1, nv)
        self.degree = self.exps.sum(axis=1)
        #: size[k] = number of monomials of degree <= k (a prefix of the basis)
        self.size = [int(np.sum(self.degree <= k)) for k in range(order + 1)]
        base = order + 1
        codes = self.exps @ (base ** np.arange(nv, dtype=np.int64))
        sorter = np.argsort(codes)
        sorted_codes = codes[sorter]

        def index(c):
            return sorter[np.searchsorted(sorted_codes, c)]

        pa, pb = [], []
        for da in range(order + 1):
            ia = np.flatnonzero(self.degree == da)
            for db in range(order + 1 - da):
                ib = np.flatnonzero(self.degree == db)
                a, b = np.meshgrid(ia, ib, indexing="ij")
                pa.append(a.ravel())
                pb.append(b.ravel())
        pa, pb = np.concatenate(pa), np.concatenate(pb)
        pc = index(codes[pa] + codes[pb])      # no carries: exponents of a product stay <= order
        by_degree = np.argsort(self.degree[pc], kind="stable")
        self.pa, self.pb, self.pc = pa[by_degree], pb[by_degree], pc[by_degree]
        self.pairs = [int(np.sum(self.degree[self.pc] <= k)) for k in range(order + 1)]
        # d/dx_j: monomial alpha (alpha_j >= 1) -> alpha - e_j with factor alpha_j
        self.dsrc, self.ddst, self.dfac, self.dcount = [], [], [], []
        for j in range(nv):
            src = np.flatnonzero(self.exps[:, j] > 0)
            src = src[np.argsort(self.degree[src], kind="stable")]
            self.dsrc.append(src)
            self.ddst.append(index(codes[src] - base ** j))
            self.dfac.append(self.exps[src, j].astype(float))
            self.dcount.append([int(np.sum(self.degree[src] <= k + 1)) for k in range(order + 1)])

        # grad as one gather: output column j * size[k] + ddst (per k) <- input column dsrc times dfac
        self._grad_index = []
        for k in range(order + 1):
            m = self.size[k]
            cnt = [self.dcount[j][k] for j in range(nv)]
            self._grad_index.append((
                np.concatenate([j * m + self.ddst[j][:c] for j, c in enumerate(cnt)]).astype(np.intp),
                np.concatenate([self.dsrc[j][:c] for j, c in enumerate(cnt)]).astype(np.intp),
                np.concatenate([self.dfac[j][:c] for j, c in enumerate(cnt)])))
        self._pair_index = [(self.pa[:p].copy(), self.pb[:p].copy()) for p in self.pairs]
        self._offsets = {}

    def _offsets_for(self, rows, k):
        """Flat bincount targets of `rows` rows of pair products of degree <= k (cached)."""
        key = (rows, k)
        found = self._offsets.get(key)
        if found is None:
            m, p = self.size[k], self.pairs[k]
            found = (np.arange(rows)[:, None] * m + self.pc[None, :p]).ravel()
            if len(self._offsets) < 64:
                self._offsets[key] = found
        return found

    def accumulate(self, values, k):
        """Sum pair products `values` (..., pairs[k]) into coefficients (..., size[k])."""
        m, p = self.size[k], self.pairs[k]
        lead = values.shape[:-1]
        flat = values.reshape(-1, p)
        rows = flat.shape[0]
        return np.bincount(self._offsets_for(rows, k), weights=flat.ravel(),
                           minlength=rows * m).reshape(lead + (m,))

    def mul(self, a, b, k):
        """Product of coefficient arrays (broadcast over leading dims), truncated to degree k."""
        pa, pb = self._pair_index[k]
        return self.accumulate(a[..., pa] * b[..., pb], k)

    def grad(self, coef, k):
        """All first derivatives of `coef` (..., >= size[k+1]): array (nv, ..., size[k])."""
        dst, src, fac = self._grad_index[k]
        lead = coef.shape[:-1]
        flat = coef.reshape(-1, coef.shape[-1])
        out = np.zeros((flat.shape[0], self.nv * self.size[k]))
        out[:, dst] = flat[:, src] * fac
        out = out.reshape((flat.shape[0], self.nv, self.size[k]))
        return np.moveaxis(out, 1, 0).reshape((self.nv,) + lead + (self.size[k],))


@lru_cache(maxsize=32)
def taylor_ring(nv, order):
    """The (cached) :class:`TaylorRing` of `nv` variables truncated at total degree `order`.

    Parameters
    ----------
    nv : int
        Number of variables.
    order : int
        Truncation order (largest total degree kept).

    Returns
    -------
    TaylorRing
    """
    return TaylorRing(nv, order)


class TaylorSeries:
    """A scalar truncated Taylor polynomial with a coefficient-wise magnitude bound.

    Supports ``+ - * /`` with numbers and other series and ``numpy.sin`` /
    ``numpy.cos`` (through ``__array_ufunc__``), which is all the model
    source uses, so the model functions of :mod:`ionocraft.model.dynamics` run on
    it unchanged.
    """

    __slots__ = ("ring", "coef", "mag")

    def __init__(self, ring, coef, mag):
        self.ring, self.coef, self.mag = ring, coef, mag

    @classmethod
    def constant(cls, ring, value):
        coef = np.zeros(ring.size[-1])
        coef[0] = value
        return cls(ring, coef, np.abs(coef))

    def _lift(self, other):
        if isinstance(other, TaylorSeries):
            return other
        return TaylorSeries.constant(self.ring, float(other))

    def __add__(self, other):
        if not isinstance(other, TaylorSeries):
            coef = self.coef.copy()
            coef[0] += float(other)
            mag = self.mag.copy()
            mag[0] += abs(float(other))
            return TaylorSeries(self.ring, coef, mag)
        return TaylorSeries(self.ring, self.coef + other.coef, self.mag + other.mag)

    __radd__ = __add__

    def __neg__(self):
        return TaylorSeries(self.ring, -self.coef, self.mag)

    def __pos__(self):
        return self

    def __sub__(self, other):
        return self + (-self._lift(other))

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if not isinstance(other, TaylorSeries):
            s = float(other)
            return TaylorSeries(self.ring, self.coef * s, self.mag * abs(s))
        ring = self.ring
        k = ring.order
        pa, pb = ring._pair_index[k]
        both = np.stack((self.coef[pa] * other.coef[pb], self.mag[pa] * other.mag[pb]))
        coef, mag = ring.accumulate(both, k)      # one bincount for the value and its bound
        return TaylorSeries(ring, coef, mag)

    __rmul__ = __mul__

    def _power_series(self, weights):
        """sum_k weights[k] h^k for h = self - self(0) (nilpotent), with magnitude bound."""
        h = TaylorSeries(self.ring, self.coef.copy(), self.mag.copy())
        h.coef[0] = 0.0
        h.mag[0] = 0.0
        coef = np.zeros_like(self.coef)
        mag = np.zeros_like(self.mag)
        coef[0] = weights[0]
        mag[0] = abs(weights[0])
        power = TaylorSeries.constant(self.ring, 1.0)
        for w in weights[1:]:
            power = power * h
            coef = coef + w * power.coef
            mag = mag + abs(w) * power.mag
        return TaylorSeries(self.ring, coef, mag)

    def reciprocal(self):
        a0 = self.coef[0]
        if a0 == 0:
            raise ParameterError("the model divides by zero at this state (pitch = +-90 deg?)")
        k = self.ring.order
        # 1/a = (1/a0) * sum_k (-(a - a0)/a0)^k
        h = self * (1.0 / a0)
        series = h._power_series([(-1.0) ** n for n in range(k + 1)])
        return series * (1.0 / a0)

    def __truediv__(self, other):
        if not isinstance(other, TaylorSeries):
            return self * (1.0 / float(other))
        return self * other.reciprocal()

    def __rtruediv__(self, other):
        return self.reciprocal() * float(other)

    def _sin_cos(self):
        k = self.ring.order
        a0 = self.coef[0]
        s0, c0 = math.sin(a0), math.cos(a0)
        sin_w = [0.0 if n % 2 == 0 else (-1.0) ** (n // 2) / math.factorial(n) for n in range(k + 1)]
        cos_w = [0.0 if n % 2 else (-1.0) ** (n // 2) / math.factorial(n) for n in range(k + 1)]
        sin_h = self._power_series(sin_w)
        cos_h = self._power_series(cos_w)
        # sin(a0 + h) = s0 cos h + c0 sin h;  cos(a0 + h) = c0 cos h - s0 sin h
        return cos_h * s0 + sin_h * c0, cos_h * c0 - sin_h * s0

    def sin(self):
        return self._sin_cos()[0]

    def cos(self):
        return self._sin_cos()[1]

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        if ufunc is np.sin:
            return inputs[0].sin()
        if ufunc is np.cos:
            return inputs[0].cos()
        ops = {np.add: lambda a, b: a + b, np.subtract: lambda a, b: a - b,
               np.multiply: lambda a, b: a * b, np.true_divide: lambda a, b: a / b}
        if ufunc in ops and len(inputs) == 2:
            a, b = inputs
            if not isinstance(a, TaylorSeries):
                a = TaylorSeries.constant(b.ring, float(a))
            return ops[ufunc](a, b)
        if ufunc is np.negative:
            return -inputs[0]
        return NotImplemented


@dataclass(frozen=True, eq=False)
class TaylorField:
    """A vector field as its Taylor polynomial at a point, truncated at some order.

    Attributes
    ----------
    coef : numpy.ndarray, shape (12, M)
        Coefficients per state component over the graded monomial basis of
        the deviations of the ring variables (the states the model depends
        on) from the point; column 0 is the value at the point.
    mag : numpy.ndarray, shape (12, M)
        Bound on the magnitude of the terms that formed each coefficient
        (rounding errors are a small multiple of ``eps * mag``).
    order : int
        Truncation order (exact up to this total degree).
    variables : tuple of int
        State indices of the ring variables.
    """

    coef: np.ndarray
    mag: np.ndarray
    order: int
    variables: tuple
    ring: object = field(repr=False, default=None)

    @property
    def value(self):
        """The field at the point (12,)."""
        return self.coef[:, 0].copy()

    @property
    def bound(self):
        """Magnitude bound of the value at the point (12,)."""
        return self.mag[:, 0].copy()

    def truncated(self, order):
        """The same field truncated to a lower order."""
        if order > self.order:
            raise ParameterError(f"cannot raise a field of order {self.order} to order {order}")
        m = self.ring.size[order]
        return TaylorField(self.coef[:, :m], self.mag[:, :m], order, self.variables, self.ring)

    def is_zero(self):
        """True when every coefficient is exactly zero (after rounding cleanup)."""
        return not np.any(self.coef)


def clean_field(fld):
    """`fld` with coefficients at or below ``CLEAN`` times their magnitude bound set to exactly zero.

    Parameters
    ----------
    fld : TaylorField

    Returns
    -------
    TaylorField
    """
    coef = np.where(np.abs(fld.coef) <= CLEAN * fld.mag, 0.0, fld.coef)
    return TaylorField(coef, fld.mag, fld.order, fld.variables, fld.ring)

