"""Linear controllability: Kalman rank, PBH test, Kalman decomposition, rank conditions.

The paper judges controllability by the rank of the Kalman matrix
``W_c = [B, AB, ..., A^(n-1) B]`` (eq. 22).  For a micro vehicle the entries
span many decades (``l/J ~ 1e7`` next to ``sin(alpha)/m``) and, for general
systems, the powers of A make W_c ill-conditioned, so this module:

1. **scales** the states (a diagonal similarity, powers of two) and inputs
   by equilibrating the magnitudes ``|A|^k |B|`` of the Kalman blocks
   (Ruiz scaling, :func:`batch_state_scaling`), so every state's row is O(1);
2. decides the **rank** with the orthogonal controllability staircase
   (the algorithm behind SLICOT AB01ND and MATLAB ``ctrbf``) on the scaled
   system, with tolerance ``rtol * ||[A_s, B_s]||_1``, default
   ``rtol = 1000 n eps``; the smallest singular value kept and the largest
   dropped at each step are reported as the rank margin;
3. also reports the **Kalman matrix SVD** of the scaled system (singular
   values and its own rank at the same relative tolerance), which for the
   paper's vehicles agrees with the staircase.

The scaling and the staircase are written once, for stacks of systems
(A of shape (n, k, k), B of shape (n, k, m)): :func:`batch_controllability_rank`
runs them over a whole design sweep, and the single-system functions
(:func:`controllability`, :func:`pbh_test`, :func:`kalman_decomposition`)
run them on a stack of one.  Over a sweep, a nilpotent A (the undamped
hover) needs only the PBH test at 0, whose full row rank a Cholesky factor
proves where the singular values are far above the tolerance (the SVD
decides the others, exactly as before).

This is why a tilt of 1e-6 rad is still judged rank 12 while alpha = 0 is 10.
The orthogonal complement of the controllable subspace (in scaled states)
gives the uncontrollable directions: covectors whose value no input can
change, named by the states that carry them.

>>> from ionocraft.model.vehicle import load_vehicle
>>> from ionocraft.model.linearization import jacobians
>>> A, B = jacobians(load_vehicle("paper-ehdav", {"alpha": 0}))
>>> result = controllability(A, B)
>>> result.rank, result.uncontrollable_states
(10, ['yaw', 'yaw_dot'])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.display import RichDisplay
from ..io.reprs import compact_repr, short_repr
from ..model.states import STATE_NAMES
from ..model.vehicle import distinct_rows

__all__ = [
    "kalman_matrix",
    "controllability",
    "default_rtol",
    "ControllabilityResult",
    "PBHResult",
    "pbh_test",
    "kalman_decomposition",
    "KalmanDecomposition",
    "batch_state_scaling",
    "batch_controllability_rank",
    "batch_cholesky",
    "rank_conditions",
    "RankConditions",
]

_EPS = np.finfo(float).eps


def kalman_matrix(A, B=None):
    """Kalman controllability matrix ``[B, AB, ..., A^(n-1) B]`` (eq. 22).

    Parameters
    ----------
    A : array_like, shape (n, n), or a system
        With `B` left out: a system with ``A`` and ``B`` (a python-control
        ``StateSpace``), as :func:`controllability` takes.
    B : array_like, shape (n, m), optional

    Returns
    -------
    numpy.ndarray, shape (n, n m)

    Examples
    --------
    >>> kalman_matrix([[0, 1], [0, 0]], [[0], [1]])
    array([[0., 1.],
           [1., 0.]])
    """
    a, b = _check_ab(A, B)
    blocks = [b]
    for _ in range(a.shape[0] - 1):
        blocks.append(a @ blocks[-1])
    return np.hstack(blocks)


def _system_ab(A, B):
    """``(A, B, state labels or None)`` of the arguments: two arrays, or a system in A and B None.

    The system is anything with ``A`` and ``B`` attributes (a python-control
    ``StateSpace``, a :class:`~ionocraft.control.lqr.HoverLQR`, an
    :class:`~ionocraft.analysis.summary.Analysis`) or an ``(A, B)`` pair; its
    state labels (``state_labels`` of python-control) come along unless they
    are python-control's defaults ``x[i]``.
    """
    if B is not None:
        return A, B, None
    if hasattr(A, "A") and hasattr(A, "B"):
        labels = [str(s) for s in getattr(A, "state_labels", None) or ()]
        if labels and all(s == f"x[{i}]" for i, s in enumerate(labels)):
            labels = []
        return A.A, A.B, labels or None
    if isinstance(A, (tuple, list)) and len(A) == 2 and np.ndim(A[0]) == 2:
        return A[0], A[1], None
    raise ParameterError(f"give A and B (arrays), or one system with A and B (a python-control StateSpace); got "
                         f"{type(A).__name__} and no B")


def _check_ab(A, B=None):
    A, B, _ = _system_ab(A, B)
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ParameterError(f"A must be square, got shape {a.shape}")
    if b.ndim == 1:
        b = b[:, None]
    if b.ndim != 2 or b.shape[0] != a.shape[0]:
        raise ParameterError(f"B must have {a.shape[0]} rows, got shape {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ParameterError("A and B must be finite")
    return a, b


def _check_stack(A, B):
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2] or b.ndim != 3 or b.shape[:2] != a.shape[:2]:
        raise ParameterError(f"A must have shape (n, k, k) and B (n, k, m), got {a.shape} and {b.shape}")
    return a, b


def _cleaned_kalman(a, b):
    """Kalman matrix with entries below their rounding-error bound set to exactly 0."""
    n = a.shape[0]
    k = kalman_matrix(a, b)
    bound = kalman_matrix(np.abs(a), np.abs(b))
    k[np.abs(k) <= 4 * n * _EPS * bound] = 0.0
    return k


def _ruiz(matrix, iterations=40):
    """Row and column scale factors (powers of two) that equilibrate `matrix`.

    `matrix` has shape (..., r, c): one matrix or a stack; the factors have
    shapes (..., r) and (..., c).  Each matrix of a stack iterates until its
    own factors settle, exactly as it would alone.  (The stack is held with
    the matrices along the last axis, so that the row and column maxima are
    reductions over whole slices rather than many short ones.)
    """
    m = np.abs(np.asarray(matrix, dtype=float))
    lead, (n_rows, n_cols) = m.shape[:-2], m.shape[-2:]
    m = m.reshape(int(np.prod(lead)), n_rows, n_cols).transpose(1, 2, 0).copy()       # (r, c, count)
    count = m.shape[2]
    rows = np.ones((n_rows, count))
    cols = np.ones((n_cols, count))
    active = np.arange(count)
    m_act, r_act, c_act = m, rows, cols
    for _ in range(iterations):
        scaled = m_act * r_act[:, None, :] * c_act[None, :, :]
        rmax = scaled.max(axis=1, initial=0.0)
        cmax = scaled.max(axis=0, initial=0.0)
        r = 1 / np.sqrt(np.where(rmax > 0, rmax, 1.0))          # 1 for an empty row or column
        c = 1 / np.sqrt(np.where(cmax > 0, cmax, 1.0))
        r_act = r_act * r
        c_act = c_act * c
        done = (np.abs(np.log2(r)) < 0.5).all(axis=0) & (np.abs(np.log2(c)) < 0.5).all(axis=0)
        if done.all():
            break
        if done.any():
            rows[:, active[done]] = r_act[:, done]
            cols[:, active[done]] = c_act[:, done]
            keep = ~done
            active, m_act, r_act, c_act = active[keep], m_act[:, :, keep], r_act[:, keep], c_act[:, keep]
    rows[:, active] = r_act
    cols[:, active] = c_act
    rows = (2.0 ** np.round(np.log2(rows))).T.reshape(*lead, n_rows)
    cols = (2.0 ** np.round(np.log2(cols))).T.reshape(*lead, n_cols)
    return rows, cols


@dataclass(frozen=True, eq=False)
class PBHResult:
    """PBH (Popov-Belevitch-Hautus) test at one eigenvalue of A.

    Attributes
    ----------
    eigenvalue : complex
    multiplicity : int
        Algebraic multiplicity (size of the eigenvalue cluster).
    rank : int
        Rank of ``[A - lambda I, B]``.
    tolerance : float
        Singular-value threshold used (on the scaled matrix).
    controllable : bool
        True when the rank is n (the mode is controllable).
    """

    __repr__ = compact_repr

    eigenvalue: complex
    multiplicity: int
    rank: int
    tolerance: float
    controllable: bool


@dataclass(frozen=True, eq=False)
class ControllabilityResult(RichDisplay):
    """Result of :func:`controllability`.

    Attributes
    ----------
    rank : int
        Rank of the Kalman matrix.
    n_states : int
    controllable : bool
        ``rank == n_states``.
    tolerance : float
        Absolute singular-value threshold of the staircase on the scaled system.
    rtol : float
        The relative tolerance: ``tolerance / ||[A_s, B_s]||_1``.
    singular_values : numpy.ndarray
        Singular values of the scaled Kalman matrix (columns equilibrated), descending.
    kalman_rank : int
        Rank of the scaled Kalman matrix at relative tolerance `rtol`.
    smallest_kept, largest_dropped : float
        Relative to ``||[A_s, B_s]||_1``: the smallest singular value judged
        nonzero and the largest judged zero in the staircase (the rank margin).
    state_names : list of str
    uncontrollable_states : list of str
        States that carry the uncontrollable subspace (empty if controllable).
    uncontrollable_directions : list of dict
        Each left-null-space direction as {state name: coefficient} (unit
        norm in the scaled coordinates, original units).
    controllable_basis : numpy.ndarray, shape (n, rank)
        Basis of the controllable subspace (range of the Kalman matrix).
    pbh : list of PBHResult
        The PBH test per distinct eigenvalue of A.
    state_scale : numpy.ndarray, shape (n,)
        The state scaling used (scaled state = state_scale * state).
    """

    rank: int
    n_states: int
    controllable: bool
    tolerance: float
    rtol: float
    singular_values: np.ndarray
    kalman_rank: int
    smallest_kept: float
    largest_dropped: float
    state_names: list
    uncontrollable_states: list
    uncontrollable_directions: list
    controllable_basis: np.ndarray
    pbh: list = field(default_factory=list)
    state_scale: np.ndarray | None = None

    def __repr__(self):
        """One line: rank, verdict, the states carrying the uncontrollable part (``summary()``: in full)."""
        return short_repr(self, f"rank {self.rank} of {self.n_states}", "controllable" if self.controllable
                          else "uncontrollable: " + ", ".join(self.uncontrollable_states),
                          f"tolerance {self.tolerance:.3g}")

    def _display_title(self):
        return "linear controllability (Kalman rank)"

    def _display_rows(self):
        return [("rank", f"{self.rank} of {self.n_states}", ""), ("controllable", self.controllable, ""),
                ("uncontrollable states", list(self.uncontrollable_states), ""),
                ("smallest singular value kept", self.smallest_kept, "scaled"),
                ("largest singular value dropped", self.largest_dropped, "scaled"),
                ("rank tolerance", self.tolerance, "scaled")]

    @property
    def controllable_dimension(self):
        """Dimension of the controllable subspace (= rank)."""
        return self.rank

    def summary(self):
        """Readable multi-line summary."""
        lines = [f"Kalman rank {self.rank} of {self.n_states} "
                 f"({'controllable' if self.controllable else 'NOT controllable'}); "
                 f"relative rank tolerance {self.rtol:.2g} on the scaled system "
                 f"(smallest kept {self.smallest_kept:.2g}, largest dropped {self.largest_dropped:.2g})"]
        sv = self.singular_values
        lines.append(f"  scaled Kalman matrix (eq. 22) SVD rank {self.kalman_rank}, singular values: "
                     + " ".join(f"{s:.3g}" for s in sv))
        if self.uncontrollable_states:
            lines.append("  uncontrollable states: " + ", ".join(self.uncontrollable_states))
            for d in self.uncontrollable_directions:
                lines.append("    direction: " + " + ".join(f"{c:+.3g} {n}" for n, c in d.items()))
        for p in self.pbh:
            lam = p.eigenvalue
            lam_text = f"{lam.real:.4g}" if abs(lam.imag) == 0 else f"{lam.real:.4g}{lam.imag:+.4g}j"
            lines.append(f"  PBH at lambda = {lam_text} (multiplicity {p.multiplicity}): "
                         f"rank [A - lambda I, B] = {p.rank}"
                         + ("" if p.controllable else "  <- uncontrollable mode"))
        return "\n".join(lines)

    def to_dict(self):
        """JSON-ready dictionary."""
        return {
            "controllability_rank": self.rank,
            "n_states": self.n_states,
            "controllable": self.controllable,
            "rank_tolerance": self.tolerance,
            "rank_tolerance_relative": self.rtol,
            "rank_margin": {"smallest_kept": self.smallest_kept, "largest_dropped": self.largest_dropped},
            "kalman_rank": self.kalman_rank,
            "singular_values": [float(s) for s in self.singular_values],
            "uncontrollable_states": list(self.uncontrollable_states),
            "uncontrollable_directions": [{k: float(v) for k, v in d.items()}
                                          for d in self.uncontrollable_directions],
            "controllable_dimension": self.rank,
            "pbh": [{"eigenvalue_real": float(p.eigenvalue.real), "eigenvalue_imag": float(p.eigenvalue.imag),
                     "multiplicity": p.multiplicity, "rank": p.rank, "controllable": p.controllable}
                    for p in self.pbh],
        }


def batch_state_scaling(A, B):
    """Power-of-two state and input scales of many systems at once.

    The scaling every rank decision of this module applies first (it is a
    diagonal similarity, so it changes no rank): Ruiz equilibration of the
    blocks ``|A|^k |B|`` of the Kalman matrix, each normalized to unit
    maximum, gives the state scale; Ruiz equilibration of ``rows * B`` then
    gives the input scale.  Each system is scaled as it would be alone.

    Parameters
    ----------
    A : array_like, shape (n, k, k)
        State matrices of n systems with k states.
    B : array_like, shape (n, k, m)
        Their input matrices (m inputs).

    Returns
    -------
    rows : numpy.ndarray, shape (n, k)
        State scale (scaled state = rows * state).
    cols : numpy.ndarray, shape (n, m)
        Input scale (scaled input = input / cols).

    Examples
    --------
    Two decoupled states, the first driven a million times more weakly (in
    its units): its scale is 2^20, so both rows of the scaled B are O(1).

    >>> rows, cols = batch_state_scaling([[[0.0, 0.0], [0.0, 0.0]]], [[[1e-6], [1.0]]])
    >>> rows.tolist(), cols.tolist()
    ([[1048576.0, 1.0]], [[1.0]])
    """
    a, b = _check_stack(A, B)
    abs_a, block = np.abs(a), np.abs(b)
    blocks = []
    for _ in range(a.shape[1]):
        top = block.max(axis=(1, 2), initial=0.0)
        # keep |A|^k |B| in range (x / 1 is exact); Ruiz rescales the columns anyway
        block = block / np.where(top > 0, top, 1.0)[:, None, None]
        blocks.append(block)
        if not top.any():        # every later block is zero too (zero columns change no scale)
            break
        block = abs_a @ block
    rows, _ = _ruiz(np.concatenate(blocks, axis=2))
    _, cols = _ruiz(rows[:, :, None] * b)
    return rows, cols


def default_rtol(n):
    """Default relative rank tolerance ``1000 n eps`` for an n-state system.

    Parameters
    ----------
    n : int
        Number of states.

    Returns
    -------
    float

    Examples
    --------
    >>> f"{default_rtol(12):.2g}"
    '2.7e-12'
    """
    return 1000.0 * n * _EPS


def _staircase(a_s, b_s, tol, basis=True):
    """Orthogonal controllability staircase of each (scaled) system of a stack.

    Step by step, the SVD ``U S V^T`` of the block the previous step brought
    in (first B) keeps the singular values above `tol`; the similarity
    ``diag(I, U)`` moves the new controllable directions to the front of the
    remaining states.  The systems go through each step together, in one
    stacked SVD, until their ranks part; then each group goes on alone.

    Parameters
    ----------
    a_s : numpy.ndarray, shape (n, k, k)
    b_s : numpy.ndarray, shape (n, k, m)
    tol : numpy.ndarray, shape (n,)
        Absolute singular-value threshold per system.
    basis : bool, optional
        Accumulate Z (default True); without it only the rank and margins.

    Returns
    -------
    rank : numpy.ndarray of int, shape (n,)
        Controllable dimension.
    z : numpy.ndarray, shape (n, k, k), or None without `basis`
        Orthogonal; its first `rank` columns span the controllable subspace.
    kept, dropped : numpy.ndarray, shape (n,)
        Smallest singular value judged nonzero (0 if none) and largest judged
        zero (0 if none), over all steps.
    """
    count, k, _ = b_s.shape
    rank = np.zeros(count, dtype=int)
    z = np.empty((count, k, k)) if basis else None
    kept = np.zeros(count)
    dropped = np.zeros(count)
    eye = np.eye(k)[None]
    signed = bool((tol < 0).any())           # a negative tolerance keeps zero singular values
    # groups still going: (systems, A and Z so far, the block the last step brought in, dimension
    # reached, smallest kept and largest dropped singular values so far)
    todo = [(np.arange(count), a_s.copy(), eye.repeat(count, axis=0) if basis else None, b_s, 0,
             np.full(count, np.inf), np.zeros(count))]
    while todo:
        idx, a, zz, block, r, low, high = todo.pop()
        sub = block[:, r:, :]
        if r == k or sub.size == 0:         # done: every state reached, or no input at all
            rank[idx], kept[idx], dropped[idx] = r, np.where(np.isinf(low), 0.0, low), high
            if basis:
                z[idx] = zz
            continue
        u, sv, _ = np.linalg.svd(sub)
        rho = (sv > tol[idx, None]).sum(axis=1)
        parts = [slice(None)] if rho.min() == rho.max() else [rho == p for p in np.unique(rho)]
        for part in parts:
            p = int(rho[part][0])
            s_p, low_p, high_p = sv[part], low[part], high[part]
            if p:                            # s[p - 1] > tol >= 0 unless the tolerance is negative
                smallest = s_p[:, p - 1]
                low_p = np.minimum(low_p, np.where(smallest > 0, smallest, np.inf) if signed else smallest)
            if p < s_p.shape[1]:
                high_p = np.maximum(high_p, s_p[:, p])
            if p == 0:                       # done: nothing new is reached
                i = idx[part]
                rank[i], kept[i], dropped[i] = r, np.where(np.isinf(low_p), 0.0, low_p), high_p
                if basis:
                    z[i] = zz[part]
                continue
            q = eye.repeat(s_p.shape[0], axis=0)
            q[:, r:, r:] = u[part]
            a_p = q.transpose(0, 2, 1) @ a[part] @ q
            todo.append((idx[part], a_p, zz[part] @ q if basis else None, a_p[:, :, r:r + p], r + p, low_p, high_p))
    return rank, z, kept, dropped


def _scaled(a, b):
    """State scale and the scaled stacks ``A_s = D A D^-1``, ``B_s = D B E`` (D = diag(rows), E = diag(cols))."""
    rows, cols = batch_state_scaling(a, b)
    a_s = rows[:, :, None] * a / rows[:, None, :]
    b_s = rows[:, :, None] * b * cols[:, None, :]
    return rows, a_s, b_s


def _analysis(a, b, rtol, basis=True):
    """Scaling, tolerance and staircase of a stack of finite systems (n, k, k), (n, k, m)."""
    k = a.shape[1]
    rows, a_s, b_s = _scaled(a, b)
    norm = np.maximum(np.maximum(np.linalg.norm(a_s, 1, axis=(1, 2)), np.linalg.norm(b_s, 1, axis=(1, 2))),
                      1e-300)
    rtol = default_rtol(k) if rtol is None else float(rtol)
    tol = rtol * norm
    rank, z, kept, dropped = _staircase(a_s, b_s, tol, basis)
    return rank, z, kept, dropped, rows, a_s, b_s, tol, rtol


def controllability(A, B=None, state_names=None, pbh=True, rtol=None):
    """Decide controllability of ``dx/dt = A x + B u`` on the scaled system.

    Parameters
    ----------
    A : array_like, shape (n, n), or a system
        The state matrix; or, with `B` left out, a system that has ``A``
        and ``B``: a python-control ``StateSpace`` (its state labels name
        the states unless `state_names` is given or they are
        python-control's default ``x[i]``), a hover LQR, an analysis, or a
        pair ``(A, B)``.
    B : array_like, shape (n, m), optional
        The input matrix (not with a system).
    state_names : sequence of str, optional
        Names of the states; default the paper's 12 names when n = 12, else
        ``x1 ... xn``.
    pbh : bool, optional
        Also run the PBH test per eigenvalue (default True).
    rtol : float, optional
        Relative rank tolerance (default ``1000 n eps``, see
        :func:`default_rtol`).

    Returns
    -------
    ControllabilityResult

    Raises
    ------
    ParameterError
        A not square, B of another number of rows, a non-finite entry, or
        one argument that is not a system.

    Examples
    --------
    Two arrays, or one python-control system (a double integrator, then
    a second state that nothing moves):

    >>> controllability([[0, 1], [0, 0]], [[0], [1]]).rank
    2
    >>> import control
    >>> sys = control.ss([[0, 0], [0, -1]], [[1], [0]], [[1, 0]], 0, states=["p", "q"])
    >>> result = controllability(sys)
    >>> result.rank, result.uncontrollable_states
    (1, ['q'])
    """
    A, B, labels = _system_ab(A, B)
    a, b = _check_ab(A, B)
    n = a.shape[0]
    names = _names(labels if state_names is None else state_names, n)
    *stacks, rtol = _analysis(a[None], b[None], rtol)
    rank, z, kept, dropped, rows, a_s, b_s, tol = (x[0] for x in stacks)
    rank = int(rank)
    # Kalman matrix of the scaled system (eq. 22), columns equilibrated.
    k = _cleaned_kalman(a_s, b_s)
    _, kcols = _ruiz(k)
    sv = np.linalg.svd(k * kcols[None, :], compute_uv=False)
    kalman_rank = int(np.sum(sv > rtol * max(sv[0] if sv.size else 0.0, 1e-300)))
    null = z[:, rank:]
    directions, carriers = [], []
    if null.shape[1]:
        weight = np.linalg.norm(null, axis=1)
        carriers = [names[i] for i in range(n) if weight[i] > 1e-8]
        # Each covector w (scaled states) is v = rows * w in original units.
        for j in range(null.shape[1]):
            w = null[:, j]
            v = w * rows
            v = v / np.abs(v).max()
            # drop components that are rounding noise in the scaled (O(1)) coordinates
            directions.append({names[i]: float(v[i]) for i in range(n) if abs(w[i]) > 1e-13})
    return ControllabilityResult(
        rank=rank, n_states=n, controllable=rank == n, tolerance=float(tol), rtol=rtol,
        singular_values=sv, kalman_rank=kalman_rank, smallest_kept=float(kept) / (tol / rtol),
        largest_dropped=float(dropped) / (tol / rtol),
        state_names=names, uncontrollable_states=carriers, uncontrollable_directions=directions,
        controllable_basis=z[:, :rank] / rows[:, None], pbh=pbh_test(a, b, rtol=rtol) if pbh else [],
        state_scale=rows,
    )


def _names(state_names, n):
    if state_names is None:
        return list(STATE_NAMES) if n == len(STATE_NAMES) else [f"x{i + 1}" for i in range(n)]
    names = [str(s) for s in state_names]
    if len(names) != n:
        raise ParameterError(f"state_names has {len(names)} names for {n} states")
    return names


def _cluster_eigenvalues(a):
    """Distinct eigenvalues of A (clustered), with multiplicities and error radius."""
    n = a.shape[0]
    lam = np.linalg.eigvals(a)
    norm = max(np.linalg.norm(a, 1), 1e-300)
    # Eigenvalues of a nilpotent block of size k are perturbed by ~ eps^(1/k) |A|.
    zero_tol = 10 * _EPS ** (1.0 / n) * norm
    clusters = []
    is_zero = np.abs(lam) <= zero_tol
    if np.any(is_zero):
        clusters.append((0j, int(is_zero.sum()), 0.0))
    rest = list(lam[~is_zero])
    while rest:
        seed = rest[0]
        near = [abs(x - seed) <= 1e-6 * max(abs(seed), norm * 1e-3) for x in rest]
        close = [x for x, c in zip(rest, near) if c]
        rest = [x for x, c in zip(rest, near) if not c]
        centre = complex(np.mean(close))
        radius = max(abs(c - centre) for c in close)
        if abs(centre.imag) <= 1e-9 * max(abs(centre), 1e-300):
            centre = complex(centre.real, 0.0)
        if centre.imag < 0:
            continue  # reported with its conjugate
        clusters.append((centre, len(close), radius))
    return clusters


def pbh_test(A, B=None, rtol=None):
    """PBH rank test ``rank [A - lambda I, B] = n`` at each distinct eigenvalue of A.

    Eigenvalues are clustered (a nilpotent Jordan block's computed eigenvalues
    scatter by ``eps^(1/k)``); the cluster at zero is tested at exactly 0.
    The test runs on the scaled system used by :func:`controllability`.

    Parameters
    ----------
    A : array_like, shape (n, n), or a system
        With `B` left out: a system with ``A`` and ``B`` (a python-control
        ``StateSpace``), as :func:`controllability` takes.
    B : array_like, shape (n, m), optional
    rtol : float, optional
        Relative rank tolerance (default ``1000 n eps``).

    Returns
    -------
    list of PBHResult
        One per distinct eigenvalue (complex pairs reported once, with
        non-negative imaginary part).
    """
    a, b = _check_ab(A, B)
    n = a.shape[0]
    _, a_s, b_s = (x[0] for x in _scaled(a[None], b[None]))
    rtol = default_rtol(n) if rtol is None else float(rtol)
    results = []
    for lam, mult, radius in _cluster_eigenvalues(a_s):
        m = np.hstack([a_s - lam * np.eye(n), b_s])
        s = np.linalg.svd(m, compute_uv=False)
        tol = max(rtol * np.linalg.norm(m, 1), 10 * radius)
        rank = int(np.sum(s > tol))
        results.append(PBHResult(eigenvalue=complex(lam), multiplicity=mult, rank=rank,
                                 tolerance=float(tol), controllable=rank == n))
    return results


@dataclass(frozen=True, eq=False)
class KalmanDecomposition:
    """Controllable / uncontrollable decomposition ``x = T z``.

    In the new coordinates ``A_bar = T^-1 A T = [[A_c, A_12], [0, A_u]]`` and
    ``B_bar = T^-1 B = [[B_c], [0]]``; the first `rank` coordinates are
    controllable.

    Attributes
    ----------
    T : numpy.ndarray, shape (n, n)
    A_bar, B_bar : numpy.ndarray
    rank : int
    A_c, B_c, A_u : numpy.ndarray
        Controllable subsystem and uncontrollable block.
    uncontrollable_eigenvalues : numpy.ndarray
    """

    T: np.ndarray
    A_bar: np.ndarray
    B_bar: np.ndarray
    rank: int

    def __repr__(self):
        """One line: the controllable dimension of the state space."""
        return short_repr(self, f"{self.rank} controllable of {self.T.shape[0]} states",
                          f"{self.B_bar.shape[1]} inputs")

    @property
    def A_c(self):
        return self.A_bar[: self.rank, : self.rank]

    @property
    def B_c(self):
        return self.B_bar[: self.rank]

    @property
    def A_u(self):
        return self.A_bar[self.rank:, self.rank:]

    @property
    def uncontrollable_eigenvalues(self):
        return np.linalg.eigvals(self.A_u) if self.A_u.size else np.zeros(0)


def kalman_decomposition(A, B=None, rtol=None):
    """Kalman controllability decomposition with an orthogonal basis in scaled states.

    Parameters
    ----------
    A : array_like, shape (n, n), or a system
        With `B` left out: a system with ``A`` and ``B`` (a python-control
        ``StateSpace``), as :func:`controllability` takes.
    B : array_like, shape (n, m), optional
    rtol : float, optional
        Relative rank tolerance (default ``1000 n eps``).

    Returns
    -------
    KalmanDecomposition
    """
    a, b = _check_ab(A, B)
    rank, z, _, _, rows, *_ = (x[0] for x in _analysis(a[None], b[None], rtol)[:-1])
    rank = int(rank)
    t = z / rows[:, None]
    t_inv = z.T * rows[None, :]
    a_bar = t_inv @ a @ t
    b_bar = t_inv @ b
    # The blocks below the controllable part vanish up to rounding; make them exact.
    a_bar[rank:, :rank] = 0.0
    b_bar[rank:] = 0.0
    return KalmanDecomposition(T=t, A_bar=a_bar, B_bar=b_bar, rank=rank)


def _nilpotent(a):
    """Boolean (n,): ``A^p = 0`` exactly for some p <= k, per system of a stack (n, k, k)."""
    n, k, _ = a.shape
    result = np.zeros(n, dtype=bool)
    candidates = np.flatnonzero(np.trace(a, axis1=1, axis2=2) == 0)    # a nilpotent matrix has trace 0
    if candidates.size == 0:
        return result
    base = a if candidates.size == n else a[candidates]
    power = base
    alive = np.arange(candidates.size)
    for _ in range(k):
        zero = ~power.reshape(alive.size, k * k).any(axis=1)
        result[candidates[alive[zero]]] = True
        if zero.all():
            break
        if zero.any():
            alive, power = alive[~zero], power[~zero]
        power = power @ (base if alive.size == base.shape[0] else base[alive])
    return result


def _max_last(m):
    """``m.max(axis=-1)`` of a non-negative array by pairwise halving (faster for short last axes)."""
    while m.shape[-1] > 1:
        half = m.shape[-1] // 2
        top = np.maximum(m[..., :half], m[..., half:2 * half])
        m = np.concatenate([top, m[..., 2 * half:]], axis=-1) if m.shape[-1] % 2 else top
    return m[..., 0]


def _inverse_power_of_two(top):
    """``2^-round(log2(top))`` where top > 0, else 1 (exact powers of two)."""
    positive = top > 0
    exponent = np.round(np.log2(np.where(positive, top, 1.0)))
    return np.where(positive, np.ldexp(1.0, (-exponent).astype(int)), 1.0)


def _equilibrate(mat):
    """Power-of-two row and column scales (n, r), (n, c) for a stack of matrices (n, r, c).

    Rows to unit max, then columns, then rows again: enough to bring every
    nonzero row and column to O(1) for a rank decision (rank is invariant
    under any row and column scaling).
    """
    m = np.abs(mat)
    rows = _inverse_power_of_two(_max_last(m))
    m = m * rows[:, :, None]
    cols = _inverse_power_of_two(m.max(axis=1))
    rows = rows * _inverse_power_of_two(_max_last(m * cols[:, None, :]))
    return rows, cols


#: Where the Cholesky factor of ``M M^T - (2^-16 ||M||_1)^2 I`` exists, M has full row rank with a
#: singular value gap far beyond any rank tolerance (see :func:`_full_row_rank`).
_CERTIFIED_GAP = 2.0 ** -16


def _full_row_rank(m, tol, norm):
    """Per matrix of a stack (count, k, c): more than `tol` (count,) for each of its k singular values.

    The decision of ``numpy.linalg.svd`` (``sum(s > tol) == k``), made without
    the SVD where a Cholesky factor of ``M M^T - tau^2 I`` with
    ``tau = 2^-16 ||M||_1`` exists: then ``s_k >= tau`` up to rounding
    (forming and factoring the Gram matrix errs by well under ``1e-11 ||M||_1^2``),
    so ``s_k`` and its computed value are far above any tolerance below
    ``1e-6 ||M||_1`` (the default rank tolerance is ``2.7e-12`` of it).  The
    other matrices get the SVD.
    """
    k = m.shape[1]
    full = np.zeros(m.shape[0], dtype=bool)
    sure = tol < 1e-6 * norm
    if sure.any():
        idx = np.flatnonzero(sure)
        gram = m[idx] @ np.swapaxes(m[idx], -1, -2)
        diag = np.arange(k)
        gram[:, diag, diag] -= ((_CERTIFIED_GAP * norm[idx]) ** 2)[:, None]
        full[idx] = batch_cholesky(gram)[1]
    rest = np.flatnonzero(~full)
    if rest.size:
        sv = np.linalg.svd(m[rest], compute_uv=False)
        full[rest] = np.sum(sv > tol[rest, None], axis=1) == k
    return full


def batch_cholesky(m):
    """Cholesky factors of a stack of matrices (count, n, n), and where each exists.

    ``numpy.linalg.cholesky`` fails a whole stack for one matrix that is not
    positive definite; here the stack is halved until the failures are
    isolated, so each matrix is decided on its own (one call when all succeed).

    Parameters
    ----------
    m : numpy.ndarray, shape (count, n, n)
        Symmetric matrices (the lower triangle is read).

    Returns
    -------
    factor : numpy.ndarray, shape (count, n, n)
        Lower-triangular L with ``L L^T = M`` (zeros where it does not exist).
    ok : numpy.ndarray of bool, shape (count,)
        True where M is positive definite to working precision.
    """
    count = m.shape[0]
    ok = np.ones(count, dtype=bool)
    try:
        return np.linalg.cholesky(m), ok
    except np.linalg.LinAlgError:
        pass
    out = np.zeros_like(m)
    if count == 1:
        ok[0] = False
        return out, ok
    half = count // 2
    for part in (slice(0, half), slice(half, count)):
        out[part], ok[part] = batch_cholesky(m[part])
    return out, ok


def batch_controllability_rank(A, B, rtol=None):
    """Kalman rank of many systems, decided as :func:`controllability` decides it.

    Each system is scaled by :func:`batch_state_scaling` and its rank is the
    dimension the orthogonal controllability staircase reaches at tolerance
    ``rtol * max(||A_s||_1, ||B_s||_1)``: the same code as
    :func:`controllability`, run over the stack.  Shortcut (PBH at the one
    eigenvalue 0): a nilpotent A (every undamped hover) is controllable iff
    ``[A, B]`` has full row rank, which no row or column scaling changes; such
    a system whose equilibrated ``[A, B]`` (powers of two) keeps k singular
    values above the tolerance is rank k without the staircase (proved by a
    Cholesky factor where the gap is wide, :func:`_full_row_rank`).  Each
    distinct system is decided once (:func:`~ionocraft.model.vehicle.distinct_rows`).

    Parameters
    ----------
    A : array_like, shape (n, k, k)
        State matrices of n systems with k states.
    B : array_like, shape (n, k, m)
        Their input matrices.
    rtol : float, optional
        Relative tolerance; default ``1000 k eps`` (:func:`default_rtol`).

    Returns
    -------
    numpy.ndarray of int, shape (n,)
        The rank; -1 for a system with non-finite entries.

    Examples
    --------
    >>> A = np.array([[[0.0, 1.0], [0.0, 0.0]]] * 2)
    >>> B = np.array([[[0.0], [1.0]], [[1.0], [0.0]]])
    >>> batch_controllability_rank(A, B).tolist()
    [2, 1]
    """
    a, b = _check_stack(A, B)
    n, k, _ = a.shape
    # systems that repeat (designs that differ only where A and B do not depend) are decided once
    first, inverse = distinct_rows(np.concatenate([a.reshape(n, k * k), b.reshape(n, k * b.shape[2])], axis=1))
    if first.size < n:
        return batch_controllability_rank(a[first], b[first], rtol)[inverse]
    finite = np.all(np.isfinite(a), axis=(1, 2)) & np.all(np.isfinite(b), axis=(1, 2))
    rank = np.full(n, -1, dtype=int)
    idx = np.flatnonzero(finite)
    if idx.size < n:
        a, b = a[idx], b[idx]
    rtol = default_rtol(k) if rtol is None else float(rtol)
    nilpotent = np.flatnonzero(_nilpotent(a))
    if nilpotent.size:
        every = nilpotent.size == idx.size
        pbh = np.concatenate([a, b] if every else [a[nilpotent], b[nilpotent]], axis=2)
        r_s, c_s = _equilibrate(pbh)
        pbh = pbh * r_s[:, :, None] * c_s[:, None, :]
        norm = np.maximum(np.abs(pbh).sum(axis=1).max(axis=1), 1e-300)       # ||.||_1
        full = np.zeros(idx.size, dtype=bool)
        full[nilpotent] = _full_row_rank(pbh, rtol * norm, norm)
        rank[idx[full]] = k
        idx, a, b = idx[~full], a[~full], b[~full]
    if idx.size:
        rank[idx] = _analysis(a, b, rtol, basis=False)[0]
    return rank


# --------------------------------------------------------------------------- symbolic

@dataclass(frozen=True, eq=False)
class RankConditions:
    """Parameter values at which the Kalman rank drops, derived symbolically.

    Attributes
    ----------
    generic_rank_full : bool
        True when the system is controllable for generic parameter values.
    conditions : list of sympy.Eq
        Each equation whose solutions (inside the parameters' allowed ranges)
        make the system uncontrollable.  Empty when no admissible parameter
        value drops the rank.
    factors : list of sympy.Expr
        The factors of the PBH Gram determinants ``det(M M^T)`` with
        ``M = [A - lambda I, B]``; the rank drops iff one of them vanishes.
    discarded : list of sympy.Expr
        Factors that cannot vanish under the parameters' assumptions.
    eigenvalues : list of sympy.Expr
        The eigenvalues of A at which the PBH test was done.
    """

    __repr__ = compact_repr

    generic_rank_full: bool
    conditions: list
    factors: list
    discarded: list
    eigenvalues: list

    def describe(self):
        """One line: "rank < n iff ..." in words."""
        if not self.generic_rank_full:
            return "not controllable for any parameter values"
        if not self.conditions:
            return "controllable for every admissible parameter value"
        return "rank drops iff " + " or ".join(_relation_text(c) for c in self.conditions)


def _relation_text(eq):
    import sympy

    return f"{sympy.sstr(eq.lhs)} = {sympy.sstr(eq.rhs)}"


def _domain(symbol, assumptions, names_by_symbol):
    import sympy

    name = names_by_symbol.get(symbol)
    lower, upper = assumptions.get(name, (None, None)) if name else (None, None)
    lo = -sympy.oo if lower is None else sympy.nsimplify(lower, [sympy.pi], tolerance=1e-12)
    hi = sympy.oo if upper is None else sympy.nsimplify(upper, [sympy.pi], tolerance=1e-12)
    if symbol.is_positive:
        lo = sympy.Max(lo, 0)
    return sympy.Interval.open(lo, hi)


def rank_conditions(A, B, assumptions=None, symbols=None):
    """Derive the parameter conditions under which ``rank [B, AB, ...] < n``.

    The PBH test is exact: (A, B) is controllable iff ``[A - lambda I, B]``
    has full row rank at every eigenvalue lambda of A.  A real matrix M has
    full row rank iff ``det(M M^T) != 0`` (Cauchy-Binet: the sum of squares of
    its maximal minors), so the rank drops exactly where a factor of one of
    these determinants vanishes.  Factors that the symbols' assumptions
    (positive mass, inertia, arm, ...) make nonzero are discarded; the others
    are solved inside the parameters' allowed ranges.

    Parameters
    ----------
    A, B : sympy.Matrix
        Symbolic system matrices (for example from
        :func:`ionocraft.model.linearization.symbolic_linearization`).
    assumptions : dict, optional
        Parameter name to the open interval (lower, upper) it must lie in.
    symbols : dict, optional
        Parameter name to SymPy symbol, to connect `assumptions` to symbols.

    Returns
    -------
    RankConditions
    """
    import sympy

    a = sympy.Matrix(A)
    b = sympy.Matrix(B)
    n = a.shape[0]
    assumptions = assumptions or {}
    names_by_symbol = {s: n_ for n_, s in (symbols or {}).items()}
    eigen = list(a.eigenvals().keys())
    factors, discarded, conditions = [], [], []
    generic = True
    for lam in eigen:
        m = (a - lam * sympy.eye(n)).row_join(b)
        gram = sympy.factor(sympy.simplify((m * m.T).det(method="berkowitz")))
        if gram == 0:
            generic = False
            continue
        num, _ = sympy.fraction(sympy.together(gram))
        _, fac_list = sympy.factor_list(num)
        for fac, _mult in fac_list:
            if not fac.free_symbols:
                continue
            factors.append(fac)
            if fac.is_nonzero or fac.is_positive or fac.is_negative:
                discarded.append(fac)
                continue
            found = _solve_factor(fac, assumptions, names_by_symbol)
            if found is None:
                discarded.append(fac)
            else:
                conditions.extend(c for c in found if c not in conditions)
    return RankConditions(generic_rank_full=generic, conditions=conditions, factors=factors,
                          discarded=discarded, eigenvalues=eigen)


def _solve_factor(fac, assumptions, names_by_symbol):
    """Equations (inside the allowed ranges) that make a factor vanish, or None if none."""
    import sympy

    free = sorted(fac.free_symbols, key=lambda s: s.name)
    if len(free) == 1:
        (sym,) = free
        domain = _domain(sym, assumptions, names_by_symbol)
        base = sympy.S.Reals if not sym.is_positive else sympy.Interval.open(0, sympy.oo)
        try:
            sol = sympy.solveset(fac, sym, domain=domain.intersect(base))
        except (NotImplementedError, ValueError):
            return [sympy.Eq(fac, 0)]
        if sol is sympy.S.EmptySet:
            return None
        if isinstance(sol, sympy.FiniteSet):
            return [sympy.Eq(sym, v) for v in sorted(sol, key=lambda v: float(v))]
        return [sympy.Eq(fac, 0)]
    return [sympy.Eq(fac, 0)]
