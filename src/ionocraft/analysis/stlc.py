"""Small-time local controllability (STLC) at an equilibrium, from Lie brackets.

The Lie-algebra rank condition of :mod:`ionocraft.analysis.lie` proves
*accessibility*: the reachable set has interior.  With a drift that is weaker
than controllability: for ``x1' = u, x2' = x1^2`` the rank condition holds at
the origin, but ``x2`` never decreases.  A system ``x' = f(x) + sum_i g_i(x)
u_i`` with ``f(x0) = 0`` is *STLC* at ``x0`` when, for every time T > 0, the
states it reaches from ``x0`` within T (inputs in a box around 0) contain a
neighbourhood of ``x0``.  :func:`stlc_verdict` answers ``"yes"``, ``"no"`` or
``"undecided"``, with the condition that decided and the bracket behind it:

sufficient (``"yes"``)
    1. the linearization ``(A, B) = (df/dx, G)(x0)`` is controllable (Kalman
       rank n);
    2. driftless systems (``f = 0``): the rank condition itself (Chow 1939,
       Rashevskii 1938);
    3. Sussmann's general condition (Sussmann 1987, "A general theorem on
       local controllability", SIAM J. Control Optim. 25(1), 158-194,
       Theorem 7.3): with ``delta_0(B)`` the number of ``f`` in a bracket B
       and ``delta_i(B)`` the number of ``g_i``, B is *bad* if ``delta_0``
       is odd and every ``delta_i`` is even, *good* otherwise.  If, for some
       theta in [0, 1], the symmetrization ``beta(B) = sum over permutations
       s of the inputs of s(B)`` of every bad bracket is, at ``x0``, a
       combination of good brackets of lower degree ``theta delta_0 +
       sum_i delta_i``, and the brackets span R^n, the system is STLC.  theta
       is searched over one value per interval between the degrees' break
       points.

necessary (``"no"``)
    1. not accessible: a quantity that no input changes is conserved (the
       vehicles' structural invariants, :mod:`ionocraft.analysis.conserved`;
       a system's, :func:`ionocraft.analysis.systems.system_invariants`);
    2. one input: ``[g, [f, g]](x0)`` must lie in ``S1 = span{ad_f^k
       g(x0)}`` (Sussmann 1983, "Lie brackets and local controllability: a
       sufficient condition for scalar-input systems", SIAM J. Control
       Optim. 21(5), 686-713, Proposition 6.3; Hermes 1982).  At an
       equilibrium ``ad_f^k g(x0) = (-A)^k b``, so ``S1`` is the Krylov
       space of the linearization.

A finite depth decides only what its brackets show: Sussmann's condition is
certified when the good brackets of theta-degree at most D span R^n and
every bad bracket of theta-degree at most D has at most ``depth + 1``
fields (deeper bad brackets are then combinations of good ones of lower
degree by the span).  Otherwise the verdict is ``"undecided"`` and the
reason says what is missing (a deeper ``--depth`` may decide).

The vectors are compared after a row scaling (states span decades of
units) and normalization, with the rank tolerance of the accessibility test.

>>> import sympy as sp
>>> from ionocraft.analysis.systems import control_affine_system, system_accessibility
>>> x1, x2 = sp.symbols("x1 x2")
>>> res = system_accessibility(control_affine_system([x1, x2], [0, x1**2], [[1, 0]]), depth=3, stlc=True)
>>> res.rank, res.stlc
(2, 'no')
>>> res = system_accessibility(control_affine_system([x1, x2], [0, x1**3], [[1, 0]]), depth=3, stlc=True)
>>> res.stlc, res.stlc_condition
('yes', 'sussmann')
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["StlcVerdict", "stlc_verdict", "bracket_counts", "is_bad", "BracketTrees"]


@dataclass(frozen=True)
class StlcVerdict:
    """The answer of :func:`stlc_verdict`.

    Attributes
    ----------
    verdict : {'yes', 'no', 'undecided'}
    reason : str
        One sentence: the condition and the bracket that decided, or what is
        missing.
    condition : str
        ``'linear'``, ``'chow'``, ``'sussmann'``, ``'not_accessible'``,
        ``'sussmann_1983'`` (the one-input obstruction), ``'not_equilibrium'``
        or ``'depth'`` (undecided at this depth).
    bracket : str or None
        The bracket named in the reason.
    theta : float or None
        The theta of Sussmann's condition that certified ``'yes'``.
    depth : int
        Largest bracket depth used.
    symmetrization : dict or None
        Sussmann's condition: how the symmetrized bad brackets were told
        zero at the theta tried last (the one that certified ``'yes'``).  A
        sum of terms that cancel is not exactly zero in floating point, so a
        sum is zero when its largest entry is at most ``tolerance`` (the
        rank tolerance) times the largest entry of its terms:
        ``tolerance``, ``theta``, ``n_zero`` (bad brackets whose sum was told
        zero), ``leftover`` (the largest such ratio, largest entry of a sum
        over largest entry of its terms), ``leftover_bracket``,
        ``leftover_abs`` and ``largest_term`` (row-scaled values of that
        bracket).  None when Sussmann's condition was not reached.
    """

    verdict: str
    reason: str
    condition: str
    bracket: str | None
    theta: float | None
    depth: int
    symmetrization: dict | None = None

    def to_dict(self):
        return {"stlc": self.verdict, "stlc_reason": self.reason, "stlc_condition": self.condition,
                "stlc_bracket": self.bracket, "stlc_theta": self.theta,
                "stlc_symmetrization": self.symmetrization}


def bracket_counts(word, n_inputs):
    """``(delta_0, delta_1, ..., delta_m)``: how many times the drift (letter 0) and each input is in `word`.

    Parameters
    ----------
    word : tuple of int
        Letters of a bracket (0 the drift, 1 .. m the inputs).
    n_inputs : int
        m.

    Returns
    -------
    tuple of int
    """
    counts = [0] * (n_inputs + 1)
    for letter in word:
        counts[letter] += 1
    return tuple(counts)


def is_bad(counts):
    """Sussmann's bad brackets: the drift an odd number of times, every input an even number of times.

    Parameters
    ----------
    counts : tuple of int
        :func:`bracket_counts` of the bracket.

    Returns
    -------
    bool
    """
    return counts[0] % 2 == 1 and all(c % 2 == 0 for c in counts[1:])


class BracketTrees:
    """Values at the point of any bracket tree of the fields, computed once each.

    A tree is a letter (int: 0 the drift, 1 .. m the inputs) or a pair
    ``(left, right)`` meaning ``[left, right]``.

    Parameters
    ----------
    base : dict
        Letter to field.
    bracket : callable
        ``bracket(X, Y, order)``: the field ``[X, Y]`` kept to `order` (the
        Taylor order a bracket of ``len`` fields needs is ``max_length -
        len``; exact backends ignore it).
    value : callable
        ``value(field)``: its value at the point, a float array (n,).
    max_length : int
        The most fields in a bracket (the depth + 1).
    is_zero : callable, optional
        ``is_zero(field)``: identically zero (then so is every bracket on it).
    """

    def __init__(self, base, bracket, value, max_length, is_zero=None):
        self._fields = dict(base)
        self._bracket = bracket
        self._value = value
        self.max_length = int(max_length)
        self._is_zero = is_zero or (lambda fld: False)
        self._values = {}

    def seed(self, tree, fld):
        """Give the field of `tree` when it is known already (None: identically zero)."""
        self._fields[tree] = fld

    @staticmethod
    def length(tree):
        return 1 if isinstance(tree, int) else BracketTrees.length(tree[0]) + BracketTrees.length(tree[1])

    def field(self, tree):
        """The field of `tree` (None when identically zero)."""
        if tree in self._fields:
            return self._fields[tree]
        left, right = self.field(tree[0]), self.field(tree[1])
        if left is None or right is None:
            fld = None
        else:
            fld = self._bracket(left, right, self.max_length - self.length(tree))
            if self._is_zero(fld):
                fld = None
        self._fields[tree] = fld
        return fld

    def value(self, tree, n):
        """The value of `tree` at the point (zeros when identically zero)."""
        if tree not in self._values:
            fld = self.field(tree)
            self._values[tree] = np.zeros(n) if fld is None else np.asarray(self._value(fld), dtype=float)
        return self._values[tree]


def word_tree(word, factors):
    """The bracket tree of a Lyndon word from its standard factorizations (``factors``: word -> (left, right))."""
    if len(word) == 1:
        return word[0]
    left, right = factors[word]
    return (word_tree(left, factors), word_tree(right, factors))


def _renamed(tree, mapping):
    if isinstance(tree, int):
        return mapping[tree]
    return (_renamed(tree[0], mapping), _renamed(tree[1], mapping))


def _unit(v):
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0 else v


def accept(q, v, rtol):
    """Gram-Schmidt step of the rank tests: (q extended by `v` if its unit vector is farther than `rtol` from
    the span of the orthonormal columns `q`, that distance)."""
    s = _unit(v)
    if not np.any(s):
        return q, 0.0
    r = s - q @ (q.T @ s)
    r = r - q @ (q.T @ r)
    dist = float(np.linalg.norm(r))
    if dist > rtol and q.shape[1] < q.shape[0]:
        q = np.hstack([q, (r / dist)[:, None]])
    return q, dist


def _span(vectors, n, rtol):
    """Orthonormal basis (n, r) of the span of the unit-normalized `vectors` (distance test with `rtol`)."""
    q = np.zeros((n, 0))
    for v in vectors:
        q, _ = accept(q, v, rtol)
    return q


def _distance(v, q):
    """Distance of the unit vector of `v` to the span of the orthonormal columns `q` (0 for v = 0)."""
    s = _unit(v)
    if not np.any(s):
        return 0.0
    r = s - q @ (q.T @ s)
    r = r - q @ (q.T @ r)
    return float(np.linalg.norm(r))


def _krylov_rank(A, B, rows, rtol):
    n = A.shape[0]
    blocks, current = [], B
    for _ in range(n):
        blocks.append(current)
        current = A @ current
    cols = np.hstack(blocks) * rows[:, None]
    return _span(cols.T, n, rtol).shape[1]


def _thetas(degrees):
    """One theta per interval of [0, 1] between break points of the degrees (1 first; theta > 0)."""
    points = {0.0, 1.0}
    for (a0, s0), (a1, s1) in itertools.combinations(set(degrees), 2):
        if a0 != a1:
            t = (s1 - s0) / (a0 - a1)
            if 0.0 < t < 1.0:
                points.add(t)
    points = sorted(points)
    mids = [0.5 * (a + b) for a, b in zip(points[:-1], points[1:])]
    return [1.0] + sorted((t for t in mids if t != 1.0), reverse=True)


def stlc_verdict(*, n, n_inputs, brackets, trees, A, B, rows=None, rtol=1e-9, depth, accessibility_rank,
                 names=("f",), drift_identically_zero=False, drift_at_point=None, invariant=None):
    """Small-time local controllability at a point from the bracket values there.

    Parameters
    ----------
    n, n_inputs : int
        States and inputs.
    brackets : list of (word, tree, text)
        The Lyndon basis up to the depth (letter 0 the drift).
    trees : BracketTrees
        Values of any bracket tree at the point (for the symmetrizations).
    A, B : numpy.ndarray, shapes (n, n), (n, m)
        The linearization at the point.
    rows : numpy.ndarray, shape (n,), optional
        Row scaling applied to every vector before the rank tests.
    rtol : float, optional
        Rank tolerance (distance of a unit vector to a span).
    depth : int
        Largest bracket depth used (fields - 1).
    accessibility_rank : int
        Rank of all brackets at the point.
    names : sequence of str, optional
        Field names for the reasons (``f``, ``g1`` ...).
    drift_identically_zero : bool, optional
        A driftless system.
    drift_at_point : numpy.ndarray, optional
        ``f(x0)``: a nonzero drift means the point is not an equilibrium.
    invariant : str, optional
        A conserved quantity that no input changes (proof of non-accessibility).

    Returns
    -------
    StlcVerdict
    """
    rows = np.ones(n) if rows is None else np.asarray(rows, dtype=float)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(n, n_inputs)

    def verdict(answer, reason, condition, bracket=None, theta=None, symmetrization=None):
        return StlcVerdict(answer, reason, condition, bracket, theta, int(depth), symmetrization)

    if drift_at_point is not None and np.any(np.abs(np.asarray(drift_at_point) * rows) > rtol *
                                             max(1.0, float(np.abs(B * rows[:, None]).max(initial=0.0)))):
        return verdict("undecided", "the point is not an equilibrium (the drift f is not zero there); small-time "
                       "local controllability is decided at equilibria", "not_equilibrium")
    if _krylov_rank(A, B, rows, rtol) == n:
        return verdict("yes", f"the linearization is controllable (Kalman rank {n})", "linear")
    if invariant:
        return verdict("no", f"not accessible: {invariant}", "not_accessible")
    if drift_identically_zero and accessibility_rank == n:
        return verdict("yes", f"driftless and the brackets span all {n} directions (Chow-Rashevskii)", "chow")
    counts = {word: bracket_counts(word, n_inputs) for word, _, _ in brackets}
    tree_of = {word: tree for word, tree, _ in brackets}
    values = {word: trees.value(tree, n) * rows for word, tree, _ in brackets}
    text = {word: t for word, _, t in brackets}
    # one input: Sussmann's (1983) obstruction [g, [f, g]] outside S1 = span{(-A)^k b}
    if n_inputs == 1 and (0, 1, 1) in values:
        s1 = _span(np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)]).T * rows, n, rtol)
        if _distance(values[(0, 1, 1)], s1) > rtol:
            g = names[1] if len(names) > 1 else "g"
            f = names[0]
            return verdict("no", f"the bad bracket [{g}, [{f}, {g}]] is not in span{{ad_{f}^k {g}}} at the point "
                           "(Sussmann 1983)", "sussmann_1983", bracket=f"[{g}, [{f}, {g}]]")
    if accessibility_rank < n:
        return verdict("undecided", f"accessibility rank {accessibility_rank} < {n} with brackets up to depth "
                       f"{depth}: deeper brackets may add directions", "depth")
    if drift_identically_zero:           # rank n handled above
        return verdict("undecided", "driftless but the rank test failed", "depth")
    # Sussmann's condition, theta searched
    max_length = depth + 1
    live = [w for w in counts if np.any(values[w])]
    degrees = [(counts[w][0], sum(counts[w][1:])) for w in live]
    perms = list(itertools.permutations(range(1, n_inputs + 1)))
    failure = None
    symmetrization = None
    for theta in _thetas(degrees):
        symmetrization = {"tolerance": float(rtol), "theta": float(theta), "n_zero": 0, "leftover": 0.0,
                          "leftover_bracket": None, "leftover_abs": 0.0, "largest_term": 0.0}
        def deg(w):
            return theta * counts[w][0] + sum(counts[w][1:])

        good = sorted((w for w in live if not is_bad(counts[w])), key=deg)
        # smallest degree at which the good brackets span R^n
        q = np.zeros((n, 0))
        spanned_at = None
        for w in good:
            q, _ = accept(q, values[w], rtol)
            if q.shape[1] == n:
                spanned_at = deg(w)
                break
        if spanned_at is None:
            failure = failure or ("undecided", f"the good brackets up to depth {depth} span only {q.shape[1]} of "
                                  f"{n} directions (Sussmann's condition needs them to span)", None)
            continue
        # every bad bracket of degree <= spanned_at must have been generated (at most max_length fields)
        longest = max((s + int(np.floor((spanned_at - s) / theta + 1e-9)) for s in range(2, int(spanned_at) + 1, 2)),
                      default=0)
        if longest > max_length:
            failure = failure or ("undecided", f"Sussmann's condition with theta = {theta:.3g} needs bad brackets "
                                  f"of up to {longest} fields (depth {longest - 1}); raise --depth", None)
            continue
        ok = True
        for w in counts:
            if not is_bad(counts[w]) or len(w) == 1 or deg(w) > spanned_at + 1e-12:
                continue
            terms = [trees.value(_renamed(tree_of[w], {0: 0, **dict(zip(range(1, n_inputs + 1), p))}), n) * rows
                     for p in perms]
            beta = np.sum(terms, axis=0)
            # zero up to the rounding of terms that cancel: relative to the largest term, not exactly
            largest = max(float(np.abs(t).max(initial=0.0)) for t in terms)
            left = float(np.abs(beta).max(initial=0.0))
            if left <= rtol * largest:
                symmetrization["n_zero"] += 1
                ratio = left / largest if largest > 0 else 0.0
                if symmetrization["leftover_bracket"] is None or ratio > symmetrization["leftover"]:
                    symmetrization.update(leftover=ratio, leftover_bracket=text[w], leftover_abs=left,
                                          largest_term=largest)
                continue
            lower = [values[g] for g in good if deg(g) < deg(w) - 1e-12]
            if _distance(beta, _span(lower, n, rtol)) > rtol:
                failure = failure or ("undecided", f"the bad bracket {text[w]} (symmetrized over the inputs) is not "
                                      f"a combination of good brackets of lower degree (theta = {theta:.3g}); "
                                      "Sussmann's sufficient condition fails, which does not prove the "
                                      "contrary", text[w])
                ok = False
                break
        if ok:
            return verdict("yes", f"Sussmann's condition (theta = {theta:.3g}): every bad bracket up to degree "
                           f"{spanned_at:.3g} is a combination of good brackets of lower degree, and the good "
                           f"brackets span all {n} directions", "sussmann", theta=float(theta),
                           symmetrization=symmetrization)
    answer, reason, bracket = failure
    return verdict(answer, reason, "depth", bracket=bracket, symmetrization=symmetrization)

