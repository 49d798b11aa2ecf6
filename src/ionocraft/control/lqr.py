"""LQR at hover: thrust-deviation feedback from the hover linearization.

:func:`hover_lqr` designs ``du = -K (x - x_ref)`` from the Riccati solver of
:mod:`ionocraft.control.riccati` (vectorized over designs: one design is
n = 1, a sweep's thousands are one call, :func:`batch_hover_lqr`; its gains
equal python-control's :func:`control.lqr` to 1e-9 relative, which are
SciPy's :func:`scipy.linalg.solve_continuous_are`'s; importing
python-control itself costs a second) on the exact hover linearization, inputs being thrust
deviations (N) from the hover trim.  Default weights follow Bryson's rule:
each state weighted by one over the square of an acceptable excursion, each
thrust deviation by one over the square of its headroom to the nearest limit.

A linearization that is not controllable (alpha = 0, C = 0) is refused with
:class:`~ionocraft.errors.UncontrollableError` naming the uncontrollable
states, unless ``controllable_subsystem=True`` is asked for explicitly: then
the LQR is designed on the controllable part of the Kalman decomposition and
the uncontrollable states get no feedback.

>>> from ionocraft.model.vehicle import load_vehicle
>>> ctrl = hover_lqr(load_vehicle("paper-ehdav"))
>>> ctrl.K.shape, bool(np.all(ctrl.closed_loop_eigenvalues.real < 0))
((4, 12), True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..analysis.linear_controllability import (
    batch_controllability_rank,
    controllability,
    kalman_decomposition,
)
from ..errors import ParameterError, UncontrollableError
from ..io.reprs import short_repr
from ..model.linearization import jacobians
from ..model.states import N_STATES, STATE_NAMES, state_index
from ..model.trim import hover_trim
from ..model.vehicle import BatchVehicles
from .law import LAW, controller
from .riccati import batch_lqr_gain

__all__ = ["HoverLQR", "hover_lqr", "integral_hover_lqr", "batch_hover_lqr", "lqr_gain", "default_weights",
           "DEFAULT_EXCURSIONS", "INTEGRATED_STATES", "DEFAULT_INTEGRAL_EXCURSIONS"]

#: States whose error the integral action integrates (the hover equilibria are free in them).
INTEGRATED_STATES = ("x", "y", "z", "yaw")
#: Bryson's-rule excursions of the integrals (m s, rad s): each state's excursion times 1 s.
DEFAULT_INTEGRAL_EXCURSIONS = {"x": 0.05, "y": 0.05, "z": 0.05, "yaw": 0.2}


def _augment(a, b):
    """A, B of the hover linearization with the integrators of :data:`INTEGRATED_STATES` appended."""
    n, m = b.shape
    k = len(INTEGRATED_STATES)
    c = np.zeros((k, n))
    for i, name in enumerate(INTEGRATED_STATES):
        c[i, state_index(name)] = 1.0
    a_aug = np.zeros((n + k, n + k))
    a_aug[:n, :n] = a
    a_aug[n:, :n] = c
    return a_aug, np.vstack([b, np.zeros((k, m))])

#: Bryson's-rule excursions (SI) per state for the default Q.
DEFAULT_EXCURSIONS = {
    "x": 0.05, "x_dot": 0.5, "y": 0.05, "y_dot": 0.5, "z": 0.05, "z_dot": 0.5,
    "pitch": 0.2, "pitch_dot": 20.0, "roll": 0.2, "roll_dot": 20.0, "yaw": 0.2, "yaw_dot": 20.0,
}


@dataclass(frozen=True, eq=False)
class HoverLQR:
    """An LQR hover controller: ``thrust = hover_thrust - K (x - x_ref)``, limited (see :meth:`thrust`).

    Attributes
    ----------
    K : numpy.ndarray, shape (N, 12)
        Gain from state error (paper order, SI units) to thrust deviation (N).
    hover_thrust : numpy.ndarray, shape (N,)
        Feed-forward thrust (N).
    Q, R : numpy.ndarray
        The weights used.
    A, B : numpy.ndarray
        The hover linearization the design used.
    closed_loop_eigenvalues : numpy.ndarray
        Eigenvalues of ``A - B K`` (1/s).
    uncontrolled_states : list of str
        States left without feedback (non-empty only for a controllable-subsystem design).
    model : str
    thrust_limits : numpy.ndarray, shape (N, 2), optional
        [min_thrust, max_thrust] per thruster (N) of the design vehicle; None: unlimited.
    K_integral : numpy.ndarray, shape (N, 4), optional
        Integral action (:func:`integral_hover_lqr`): gain from the integrals
        of the x, y, z (m s) and yaw (rad s) errors (:data:`INTEGRATED_STATES`)
        to thrust deviation; None: none.  ``closed_loop_eigenvalues`` are then
        those of the 16-state augmented loop.
    """

    K: np.ndarray
    hover_thrust: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    A: np.ndarray
    B: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    uncontrolled_states: list
    model: str
    thrust_limits: np.ndarray = None
    K_integral: np.ndarray = None

    def __repr__(self):
        """One line: thrusters x states, model, integral action, closed-loop poles (``K``, ``Q``, ``R``: the
        arrays)."""
        poles = np.abs(np.asarray(self.closed_loop_eigenvalues))
        m, n = np.shape(self.K)
        extra = "integral action (x, y, z, yaw)" if self.K_integral is not None else ""
        free = f"uncontrolled {', '.join(self.uncontrolled_states)}" if self.uncontrolled_states else ""
        span = f"poles |s| {poles.min():.3g} to {poles.max():.3g} rad/s" if poles.size else ""
        return short_repr(self, f"K {m} thrusters x {n} states", f"model {self.model}", extra, free, span)

    def augmented(self):
        """``(A, B, K)`` of the loop with the integrators (16 states: the 12, then the integrals of
        :data:`INTEGRATED_STATES`), or the 12-state loop without integral action."""
        if self.K_integral is None:
            return self.A, self.B, np.asarray(self.K, dtype=float)
        return (*_augment(self.A, self.B), np.hstack([self.K, self.K_integral]))

    def thrust(self, state, reference=None, yaw_frame=True, clip=True):
        """The thrust (N) the simulator flies at a state (batched): the law of :mod:`ionocraft.control.law`.

        ``u = hover_thrust - K e`` with the state error ``e = state -
        reference``, its yaw wrapped to ``[-pi, pi)`` and, with `yaw_frame`,
        its horizontal position and velocity rotated into the heading frame;
        then clipped to :attr:`thrust_limits`.  This is the thrust that
        :func:`~ionocraft.simulation.core.simulate` records for the thrust
        actuation without sensor noise or thrust mismatch.  Interpreted
        Python, one state at a time: for a few states.

        Parameters
        ----------
        state : array_like, shape (..., 12)
            States (SI, paper order).
        reference : array_like, shape (..., 12), optional
            Hover reference (default the origin).
        yaw_frame : bool, optional
            Rotate horizontal errors into the heading frame (default True, as
            the simulator).
        clip : bool, optional
            Clip to the thrust limits (default True); False gives the command.

        Returns
        -------
        numpy.ndarray, shape (..., N)
        """
        state = np.asarray(state, dtype=float)
        ref = np.zeros(N_STATES) if reference is None else np.asarray(reference, dtype=float)
        shape = np.broadcast_shapes(state.shape, ref.shape)
        states = np.broadcast_to(state, shape).reshape(-1, N_STATES)
        refs = np.broadcast_to(ref, shape).reshape(-1, N_STATES)
        m = self.K.shape[0]
        limits = np.tile([-np.inf, np.inf], (m, 1)) if self.thrust_limits is None else self.thrust_limits
        c = controller(self.K, self.hover_thrust, limits[:, 0], limits[:, 1], yaw_frame=yaw_frame)
        out = np.empty((states.shape[0], m))
        err = np.empty((N_STATES, 1))
        commanded, applied = np.empty((m, 1)), np.empty((m, 1))
        limited = np.zeros((m, 1), dtype=np.int64)
        trig = np.zeros((6, 1))                  # cos/sin of pitch, roll, yaw: the law reads yaw's
        no_schedule = np.zeros((0, m, 1))
        for i, (x, r) in enumerate(zip(states, refs)):
            trig[4, 0], trig[5, 0] = math.cos(x[10]), math.sin(x[10])
            LAW.control(c._replace(x_ref=r[:, None]), no_schedule, x[:, None], trig, 0, 0, [0], 1, err, commanded,
                        applied, limited)
            out[i] = (applied if clip else commanded)[:, 0]
        return out.reshape(shape[:-1] + (m,))


def lqr_gain(A, B, Q, R):
    """The infinite-horizon LQR gain ``K = R^-1 B^T P``, ``P`` solving the continuous algebraic Riccati equation.

    One design of :func:`ionocraft.control.riccati.batch_lqr_gain` (n = 1).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n)
        State weight (symmetric positive semidefinite).
    R : array_like, shape (m, m)
        Input weight (symmetric positive definite).

    Returns
    -------
    numpy.ndarray, shape (m, n)

    Raises
    ------
    ParameterError
        If the Riccati equation has no stabilizing solution (an unstabilizable pair).

    >>> lqr_gain([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), [[1.0]]).round(6).tolist()
    [[1.0, 1.732051]]
    """
    a, b = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    q, r = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    if a.ndim != 2 or b.ndim != 2:
        raise ParameterError(f"A and B must be matrices, got shapes {a.shape} and {b.shape}")
    k = batch_lqr_gain(a[None], b[None], q, r, on_failure="nan")[0]
    if not np.all(np.isfinite(k)):
        raise ParameterError("the LQR Riccati equation has no stabilizing solution (an unstabilizable pair, "
                             "an undetectable mode of (Q, A) on the imaginary axis, or R not positive definite)")
    return k


def default_weights(vehicle, trim=None):
    """Bryson's-rule Q (12 x 12) and R (N x N) for a vehicle.

    Parameters
    ----------
    vehicle : Vehicle
    trim : HoverTrim, optional
        Hover trim (computed when omitted).

    Returns
    -------
    Q, R : numpy.ndarray
        ``Q = diag(1 / excursion^2)`` from :data:`DEFAULT_EXCURSIONS`;
        ``R = diag(1 / headroom^2)`` with the headroom of each thruster the
        distance from its hover thrust to its nearest finite limit (or its
        hover thrust where the limits are infinite).
    """
    trim = hover_trim(vehicle) if trim is None else trim
    lo, hi = vehicle.thrust_limits.T
    r = _bryson_input_weights(np.asarray(trim.thrust, dtype=float)[None], lo[None], hi[None],
                              np.array([vehicle.weight]))
    return _bryson_state_weights(), np.diag(r[0])


def _bryson_state_weights():
    """Bryson's-rule Q (12 x 12): ``diag(1 / excursion^2)`` from :data:`DEFAULT_EXCURSIONS`."""
    return np.diag([1.0 / DEFAULT_EXCURSIONS[n] ** 2 for n in STATE_NAMES])


def _bryson_input_weights(thrust, min_thrust, max_thrust, weight):
    """Diagonals of Bryson's-rule R, shape (n, N), for n designs (see :func:`default_weights`).

    Parameters
    ----------
    thrust, min_thrust, max_thrust : numpy.ndarray, shape (n, N)
        Hover thrust and limits (N).
    weight : numpy.ndarray, shape (n,)
        Weights (N).
    """
    hi, lo = max_thrust, min_thrust
    headroom = np.minimum(np.where(np.isfinite(hi), hi - thrust, np.inf),
                          np.where(np.isfinite(lo), thrust - lo, np.inf))
    headroom = np.where(np.isfinite(headroom) & (headroom > 0), headroom,
                        np.maximum(np.abs(thrust), weight[:, None] / thrust.shape[1]))
    return 1.0 / headroom ** 2


def _weights(vehicle, trim, Q, R):
    q_def, r_def = default_weights(vehicle, trim)
    if Q is None:
        q = q_def
    elif isinstance(Q, dict):
        q = q_def.copy()
        for name, w in Q.items():
            q[state_index(name), state_index(name)] = float(w)
    else:
        q = np.asarray(Q, dtype=float)
        if q.ndim == 1:
            q = np.diag(q)
    if R is None:
        r = r_def
    else:
        r = np.asarray(R, dtype=float)
        r = r * np.eye(vehicle.n_thrusters) if r.ndim == 0 else (np.diag(r) if r.ndim == 1 else r)
    n = vehicle.n_thrusters
    if q.shape != (N_STATES, N_STATES):
        raise ParameterError(f"Q must be 12 x 12 (or 12 weights, or a dict of state weights), got {q.shape}")
    if r.shape != (n, n):
        raise ParameterError(f"R must be {n} x {n} (or {n} weights, or one number), got {r.shape}")
    if not np.allclose(q, q.T) or np.linalg.eigvalsh(q).min() < 0:
        raise ParameterError("Q must be symmetric positive semidefinite")
    if not np.allclose(r, r.T) or np.linalg.eigvalsh(r).min() <= 0:
        raise ParameterError("R must be symmetric positive definite")
    return q, r


def batch_hover_lqr(vehicles, thrust, A, B, model="paper"):
    """Hover LQR controllers of many controllable designs with the default weights, in one batched solve.

    The gains of :func:`hover_lqr` with ``Q``, ``R`` defaulted
    (:func:`default_weights`), from the batched Riccati solver
    :func:`ionocraft.control.riccati.batch_lqr_gain` instead of one SciPy
    solve per design (sweeps and Monte Carlo over designs).

    Parameters
    ----------
    vehicles : sequence of Vehicle, or BatchVehicles
        The n designs (a :class:`~ionocraft.model.vehicle.BatchVehicles` as
        it is: its limits and weights are read as arrays).
    thrust : array_like, shape (n, N)
        Their hover thrusts (N).
    A, B : array_like, shapes (n, 12, 12) and (n, 12, N)
        Their hover linearizations (see :func:`ionocraft.model.linearization.batch_jacobians`).
    model : {'paper', 'rigid_body'}, optional
        The model the linearizations are of (recorded in each controller).

    Returns
    -------
    list of HoverLQR

    Raises
    ------
    UncontrollableError
        If a linearization is not controllable (names the first such design).
    ParameterError
        If a Riccati equation has no stabilizing solution.

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> from ionocraft.model.linearization import jacobians
    >>> from ionocraft.model.trim import hover_trim
    >>> v = load_vehicle("paper-ehdav")
    >>> trim = hover_trim(v)
    >>> a, b = jacobians(v, trim.state, trim.thrust)
    >>> [ctrl] = batch_hover_lqr([v], trim.thrust[None], a[None], b[None])
    >>> ref = hover_lqr(v).K                                  # one SciPy Riccati solve
    >>> bool(np.abs(ctrl.K - ref).max() <= 1e-9 * np.abs(ref).max())
    True
    """
    batch = vehicles if isinstance(vehicles, BatchVehicles) else None
    if batch is None:
        vehicles = list(vehicles)
    a, b = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    thrust = np.asarray(thrust, dtype=float)
    n = batch.n_designs if batch is not None else len(vehicles)
    if a.shape[:1] != (n,) or b.shape[:1] != (n,) or thrust.shape != (n, b.shape[-1]):
        raise ParameterError(f"batch_hover_lqr: {n} vehicles need thrust ({n}, N), A ({n}, 12, 12) and "
                             f"B ({n}, 12, N); got {thrust.shape}, {a.shape}, {b.shape}")
    if n == 0:
        return []
    rank = batch_controllability_rank(a, b)
    bad = np.flatnonzero(rank != a.shape[1])
    if bad.size:
        j = int(bad[0])
        ctrb = controllability(a[j], b[j], pbh=False)
        raise UncontrollableError(
            f"{batch.name if batch is not None else vehicles[j].name} (design {j}): the hover linearization is not controllable (rank {ctrb.rank} of 12; "
            f"uncontrollable: {', '.join(ctrb.uncontrollable_states)}); no LQR can stabilize it",
            uncontrollable_states=ctrb.uncontrollable_states)
    if batch is not None:
        limits, weights = batch.thrust_limits, batch.weight
    else:
        limits = np.array([v.thrust_limits for v in vehicles])
        weights = np.array([v.weight for v in vehicles])
    r_diag = _bryson_input_weights(thrust, limits[..., 0], limits[..., 1], weights)
    r = r_diag[:, :, None] * np.eye(r_diag.shape[1])
    q = _bryson_state_weights()
    k = batch_lqr_gain(a, b, q, r)
    eig = np.linalg.eigvals(a - b @ k)
    return [HoverLQR(K=k[j], hover_thrust=thrust[j], Q=q, R=r[j], A=a[j], B=b[j], closed_loop_eigenvalues=eig[j],
                     uncontrolled_states=[], model=model, thrust_limits=limits[j]) for j in range(n)]


def hover_lqr(vehicle, Q=None, R=None, model="paper", controllable_subsystem=False, linearization=None):
    """Design an LQR hover controller for a vehicle.

    Parameters
    ----------
    vehicle : Vehicle
    Q : array_like or dict, optional
        State weight: a 12 x 12 matrix, 12 diagonal weights, or a dict
        {state name: weight} that overrides the defaults
        (:func:`default_weights`).
    R : array_like or float, optional
        Thrust-deviation weight (1/N^2): an N x N matrix, N weights or one number.
    model : {'paper', 'rigid_body'}, optional
        Model to linearize (both give the same A and B at hover).
    controllable_subsystem : bool, optional
        If the linearization is uncontrollable, design on its controllable
        part instead of refusing (default False: refuse).
    linearization : tuple, optional
        ``(hover_thrust, A, B)`` already computed for this vehicle and model
        (thrust (N,) and the hover Jacobians), to skip recomputing them
        (sweeps).

    Returns
    -------
    HoverLQR

    Raises
    ------
    UncontrollableError
        If the linearization is not controllable and `controllable_subsystem`
        is False; the message names the uncontrollable states.
    HoverInfeasibleError
        If the vehicle cannot hover.
    """
    if linearization is None:
        trim = hover_trim(vehicle)
        a, b = jacobians(vehicle, trim.state, trim.thrust, model)
    else:
        thrust, a, b = linearization
        trim = SimpleNamespace(thrust=np.asarray(thrust, dtype=float))
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    q, r = _weights(vehicle, trim, Q, R)
    # fast rank first (PBH shortcut for the nilpotent hover A); names only when needed
    controllable = int(batch_controllability_rank(a[None], b[None])[0]) == a.shape[0]
    ctrb = None if controllable else controllability(a, b, pbh=False)
    uncontrolled = []
    if controllable:
        k = lqr_gain(a, b, q, r)
    else:
        names = ", ".join(ctrb.uncontrollable_states)
        if not controllable_subsystem:
            raise UncontrollableError(
                f"{vehicle.name}: the hover linearization is not controllable (rank {ctrb.rank} of 12; "
                f"uncontrollable: {names}); no LQR can stabilize it. Design on the controllable "
                "subsystem only with controllable_subsystem=True (CLI: --controllable-subsystem)",
                uncontrollable_states=ctrb.uncontrollable_states)
        dec = kalman_decomposition(a, b)
        rank = dec.rank
        t_c = dec.T[:, :rank]
        q_c = t_c.T @ q @ t_c
        q_c = 0.5 * (q_c + q_c.T)
        k_c = lqr_gain(dec.A_c, dec.B_c, q_c, r)
        t_inv = np.linalg.inv(dec.T)
        k = np.asarray(k_c) @ t_inv[:rank]
        # The gain must not act on the uncontrollable states' own coordinates.
        uncontrolled = list(ctrb.uncontrollable_states)
    eig = np.linalg.eigvals(a - b @ k)
    return HoverLQR(K=k, hover_thrust=trim.thrust, Q=q, R=r, A=a, B=b, closed_loop_eigenvalues=eig,
                    uncontrolled_states=uncontrolled, model=model, thrust_limits=vehicle.thrust_limits)


def integral_hover_lqr(vehicle, Q=None, R=None, model="paper", Q_integral=None):
    """An LQR hover controller with integral action on x, y, z and yaw (no steady offset).

    The hover linearization is augmented with the integrals of the errors of
    :data:`INTEGRATED_STATES` (``xi' = C e``) and one LQR designed for the 16
    states: ``du = -K e - K_integral xi``.  A constant thrust error, mass
    error or disturbance force then leaves no steady position or yaw error,
    where the plain LQR keeps one (the gain needed to hold it).  The simulator
    integrates the errors once per step (forward Euler, in the heading frame
    the gain sees) and stops integrating while a thruster's command is at a
    limit (anti-windup).

    Parameters
    ----------
    vehicle : Vehicle
    Q, R : optional
        As in :func:`hover_lqr` (the 12 states' weights and the thrust weight).
    model : {'paper', 'rigid_body'}, optional
    Q_integral : dict, optional
        Weights {state name: weight} of the integrals (1/(m s)^2, 1/(rad s)^2);
        default Bryson's rule from :data:`DEFAULT_INTEGRAL_EXCURSIONS`.

    Returns
    -------
    HoverLQR
        With ``K_integral`` set.

    Raises
    ------
    UncontrollableError
        If the hover linearization is not controllable (the integrals of
        uncontrollable states cannot be driven either).

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> ctrl = integral_hover_lqr(load_vehicle("paper-ehdav"))
    >>> ctrl.K_integral.shape, bool(np.all(ctrl.closed_loop_eigenvalues.real < 0))
    ((4, 4), True)
    """
    base = full_state_lqr(vehicle, "integral action", Q=Q, R=R, model=model)
    weights = dict(DEFAULT_INTEGRAL_EXCURSIONS)
    qi = np.array([1.0 / weights[n] ** 2 for n in INTEGRATED_STATES])
    for name, w in (Q_integral or {}).items():
        if name not in INTEGRATED_STATES:
            raise ParameterError(f"Q_integral: {name!r} is not integrated; integrated states: "
                                 f"{', '.join(INTEGRATED_STATES)}")
        if not (float(w) >= 0 and math.isfinite(float(w))):
            raise ParameterError(f"Q_integral {name}: must be a finite number >= 0, got {w}")
        qi[INTEGRATED_STATES.index(name)] = float(w)
    a_aug, b_aug = _augment(base.A, base.B)
    q_aug = np.zeros((a_aug.shape[0],) * 2)
    q_aug[:N_STATES, :N_STATES] = base.Q
    q_aug[N_STATES:, N_STATES:] = np.diag(qi)
    k_aug = lqr_gain(a_aug, b_aug, q_aug, base.R)
    eig = np.linalg.eigvals(a_aug - b_aug @ k_aug)
    return HoverLQR(K=k_aug[:, :N_STATES], hover_thrust=base.hover_thrust, Q=q_aug, R=base.R, A=base.A, B=base.B,
                    closed_loop_eigenvalues=eig, uncontrolled_states=[], model=model,
                    thrust_limits=base.thrust_limits, K_integral=k_aug[:, N_STATES:])


def full_state_lqr(vehicle, what, **kwargs):
    """:func:`hover_lqr` for a design that needs every state controllable (`what` names it in the refusal).

    Parameters
    ----------
    vehicle : Vehicle
    what : str
        The design that needs it ("integral action", "the MPC").
    **kwargs
        Passed to :func:`hover_lqr` (Q, R, model).

    Returns
    -------
    HoverLQR

    Raises
    ------
    UncontrollableError
        Naming the uncontrollable states, without the controllable-subsystem
        way out (it does not apply to `what`).
    """
    try:
        return hover_lqr(vehicle, **kwargs)
    except UncontrollableError as exc:
        raise needs_full_state(vehicle.name, exc, what) from None


def needs_full_state(name, exc, what):
    """The UncontrollableError of a design (`what`) that needs every state controllable, from hover_lqr's.

    Parameters
    ----------
    name : str
        The vehicle's name.
    exc : UncontrollableError
        hover_lqr's refusal (its states are kept).
    what : str

    Returns
    -------
    UncontrollableError
    """
    return UncontrollableError(f"{name}: the hover linearization is not controllable (uncontrollable: "
                               f"{', '.join(exc.uncontrollable_states)}); {what} needs every state controllable",
                               uncontrollable_states=exc.uncontrollable_states)
