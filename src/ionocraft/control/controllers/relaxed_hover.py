"""``relaxed-hover``: hold position while spinning after a thruster is lost (Mueller and D'Andrea 2014, 2016).

Before a failure is detected the controller flies the level hover: the hover
LQR ``u = u_ff - K e`` of :func:`ionocraft.control.lqr.hover_lqr`, in NumPy
once per step (horizontal errors in the heading frame, as the compiled law).
When the simulator announces that thrusters are lost (``reconfigure``, after
the run's detection delay: :mod:`ionocraft.simulation.reconfigure`), it
switches to the spinning law designed at setup for that failure set:

1. the relaxed hover of the remaining thrusters
   (:func:`ionocraft.analysis.relaxed_hover.relaxed_hover`, with the damping
   the run flies): thrusts ``u_bar``, spin rate ``r`` about the body axis ``n``;
2. an outer position loop (world frame, critically damped at ``w_p``) asks an
   acceleration ``a``; the spin axis is to point along ``a + g e_z`` (tilt
   at most :data:`MAX_TILT`);
3. the reduced attitude: that direction in body axes, ``h = R^T n_des``, in
   the two coordinates ``E^T h`` of the plane normal to ``n`` (zero when the
   axis points where it should), and the body rates' deviation ``w - r n``;
   with the height error and the vertical velocity, seven states;
4. LQR on their linearization (:func:`~ionocraft.analysis.relaxed_hover.reduced_attitude_linearization`
   and ``z'' = n^T F(du) / m``), solved by the project's batched Riccati
   solver: ``u = u_bar - K x``; the thrusts go through the constrained
   allocator of the compiled law, the lost thrusters' limits at zero.

The level-hover law needs no rotation; the spinning law needs the gyroscopic
term ``w x J w``, so a failure detected in the paper model (small angles, no
gyroscopic torque) is refused.  Weights (Bryson): 0.1 rad of axis error,
``0.1 |r| + w_n`` of rate error (``w_n`` the natural rate
``sqrt(m g l / J)``), 1 cm and 5 cm/s vertically, each thruster's range.
The position loop is :data:`POSITION_FRACTION` of the slowest closed-loop
attitude pole.
"""

from __future__ import annotations

import math

import numpy as np

from ...analysis.relaxed_hover import plane_basis, reduced_attitude_linearization, relaxed_hover
from ...errors import ParameterError
from ..feedback import StepFeedback
from ..lqr import hover_lqr
from ..registry import ControllerSpec
from ..riccati import batch_lqr_gain

SPEC = ControllerSpec(
    name="relaxed-hover", order=70, law="feedback", allocate=True, needs_rotation=True, sampled=True,
    hold_step=True, own_design=True, step_seconds=4e-5,
    summary="the level-hover LQR until a lost thruster is detected, then the spinning relaxed hover of Mueller "
            "and D'Andrea (reduced-attitude LQR, position loop tilting the spin axis; needs a detection delay)")

__all__ = ["SpinDesign", "spin_design", "RelaxedHoverFeedback", "MAX_TILT", "POSITION_FRACTION"]

#: Largest tilt (rad) of the spin axis the position loop asks.
MAX_TILT = 0.3
#: Position loop frequency as a fraction of the slowest closed-loop attitude pole's real part.
POSITION_FRACTION = 0.1
#: The most position loop frequency (rad/s).
MAX_POSITION_FREQUENCY = 2.5
#: Bryson scales of the LQR: axis error (rad), rate error (fraction of ``|r|``, plus the natural rate times
#: RATE_NATURAL), height (m) and vertical speed (m/s).
AXIS_SCALE, RATE_FRACTION, RATE_NATURAL, HEIGHT_SCALE, CLIMB_SCALE = 0.03, 0.1, 1.0, 0.01, 0.05
#: Spin rates (evenly spaced from 0 to the relaxed hover's) the LQR is designed at; the gain is interpolated
#: at the measured rate about the axis (gain scheduling through the spin-up).
SCHEDULE_POINTS = 11
#: Starting points of the relaxed-hover search (:func:`~ionocraft.analysis.relaxed_hover.relaxed_hover`).
SEARCH_STARTS = 30
#: The fraction of the spin rate from which the thrusts blend from the spin-up's into the relaxed hover's.
BLEND_FROM = 0.5


class SpinDesign:
    """The spinning law of one failure set for N vehicles (arrays vehicle index first; G scheduled points).

    Point k of the schedule is the fraction ``k / (G - 1)`` of the relaxed hover's spin rate: its thrusts
    blend the spin-up thrusts (level, the most torque about the axis: :func:`spin_up_thrust`) into the
    relaxed hover's, its axis is their force's direction.

    Attributes
    ----------
    failed : tuple of int
        The lost thrusters (numbered from 1).
    thrust : numpy.ndarray, shape (N, G, M)
        Thrusts (N) at each point (the last: the relaxed hover's).
    rate : numpy.ndarray, shape (N,)
        The relaxed hover's spin rate r (rad/s).
    axis : numpy.ndarray, shape (N, G, 3)
        Spin axis n (body) at each point.
    basis : numpy.ndarray, shape (N, G, 3, 2)
        E: the plane normal to n.
    K : numpy.ndarray, shape (N, G, M, 7)
        Gains (N per unit of the seven states; zero rows for the lost thrusters).
    position_frequency : numpy.ndarray, shape (N,)
        w_p (rad/s).
    poles : numpy.ndarray, shape (N, 7)
        Closed-loop eigenvalues of the linearization at the relaxed hover (1/s).
    controllable : list of bool
        The analysis's verdict on the reduced attitude (per vehicle).
    """

    def __init__(self, failed, thrust, rate, axis, basis, K, position_frequency, poles, controllable):
        self.failed, self.thrust, self.rate, self.axis, self.basis = failed, thrust, rate, axis, basis
        self.K, self.position_frequency, self.poles, self.controllable = K, position_frequency, poles, controllable
        n, G, m = thrust.shape
        #: (N, G, M + 3 + 6 + 7 M): thrusts, axis, basis and gain of each point, side by side (one interpolation)
        self.table = np.concatenate([thrust, axis, basis.reshape(n, G, 6), K.reshape(n, G, 7 * m)], axis=2)

    def to_dict(self):
        """The design of the first vehicle, for the provenance."""
        return {"failed": list(self.failed), "thrust_n": self.thrust[0, -1].tolist(),
                "spin_up_thrust_n": self.thrust[0, 0].tolist(),
                "rate_rad_s": float(self.rate[0]), "axis_body": self.axis[0, -1].tolist(),
                "position_frequency_rad_per_s": float(self.position_frequency[0]),
                "slowest_pole_per_s": float(-np.max(self.poles[0].real)),
                "reduced_attitude_controllable_by_analysis": bool(self.controllable[0])}


def spin_up_thrust(W, lo, hi, weight, sign):
    """Level thrusts that spin a vehicle up: force ``weight`` along body z, no roll or pitch torque, the most yaw
    torque of the sign `sign` (a linear program; None when there are none within the limits).

    Parameters
    ----------
    W : array_like, shape (6, k)
        Allocation of the working thrusters.
    lo, hi : array_like, shape (k,)
        Their limits (N).
    weight : float
        m g (N).
    sign : float
        The sign of the yaw torque wanted.

    Returns
    -------
    numpy.ndarray, shape (k,), or None
    """
    from scipy.optimize import linprog

    W = np.asarray(W, dtype=float)
    res = linprog(-float(np.sign(sign)) * W[5], A_eq=W[[0, 1, 2, 3, 4]], b_eq=[0.0, 0.0, weight, 0.0, 0.0],
                  bounds=list(zip(lo, hi)), method="highs")
    return res.x if res.status == 0 else None


def _smooth(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def spin_design(vehicles, failed, damping, model="rigid_body"):
    """The spinning law of a failure set for vehicles (one relaxed hover and schedule per distinct vehicle, batched).

    Parameters
    ----------
    vehicles : sequence of Vehicle
        One per simulated vehicle (the nominal designs).
    failed : tuple of int
        The lost thrusters, numbered from 1.
    damping : array_like, shape (N, 6)
        The damping the controller designs with (the run's).
    model : str, optional
        The run's model; ``'paper'`` cannot spin (refused).

    Returns
    -------
    SpinDesign

    Raises
    ------
    ParameterError
        The paper model, no relaxed hover within the limits (the analysis's reason), or no stabilizing LQR.
    """
    if model == "paper":
        raise ParameterError("the relaxed hover spins, and the paper model's small-angle equations have no "
                             "gyroscopic torque: fly it with --model quaternion or rigid_body")
    n = len(vehicles)
    m = max(v.n_thrusters for v in vehicles)
    damping = np.broadcast_to(np.asarray(damping, dtype=float), (n, 6))
    keys = {}
    for i, v in enumerate(vehicles):
        keys.setdefault((id(v), tuple(damping[i])), []).append(i)
    G = SCHEDULE_POINTS
    fractions = np.linspace(0.0, 1.0, G)
    A7 = np.zeros((len(keys), G, 7, 7))
    B7 = np.zeros((len(keys), G, 7, m))
    Qs, Rs, rows = [], [], []
    thrust, rate, axis, basis = np.zeros((n, G, m)), np.zeros(n), np.zeros((n, G, 3)), np.zeros((n, G, 3, 2))
    controllable = [False] * n
    for g, ((_, d), idx) in enumerate(keys.items()):
        v = vehicles[idx[0]]
        res = relaxed_hover(v, failed=failed, damping=np.array(d), starts=SEARCH_STARTS)
        if not res.solutions:
            raise ParameterError(f"{v.name} without thruster {', '.join(map(str, failed))}: no relaxed hover to "
                                 f"fly ({res.reason}); see ionocraft relaxed-hover")
        working = [j for j in range(v.n_thrusters) if j + 1 not in failed]
        W = np.asarray(v.allocation_matrix(), dtype=float)[:, working]
        lo, hi = np.asarray(v.thrust_limits, dtype=float)[working].T
        weight = v.mass * v.gravity
        # spin up level with the most torque about body z; fly the relaxed hover of that rate's sign
        ups = {sg: spin_up_thrust(W, lo, hi, weight, sg) for sg in (1.0, -1.0)}
        torque = {sg: (sg * float(W[5] @ u) if u is not None else -np.inf) for sg, u in ups.items()}
        order = sorted(res.solutions, key=lambda sol: -torque[1.0 if sol.rate_rad_s >= 0 else -1.0])
        s = order[0]
        up = ups[1.0 if s.rate_rad_s >= 0 else -1.0]
        relaxed = s.thrust[working]
        up = relaxed if up is None else up
        for k, f in enumerate(fractions):
            b = _smooth((f - BLEND_FROM) / (1.0 - BLEND_FROM))
            u = (1.0 - b) * up + b * relaxed
            F = W[:3] @ u
            nk = F / np.linalg.norm(F)
            A5, B5 = reduced_attitude_linearization(W, v.inertia, np.asarray(d)[3:], nk, f * s.rate_rad_s)
            A7[g, k, :5, :5] = A5
            A7[g, k, 5, 6] = 1.0
            B7[g, k, :5, working] = B5.T
            B7[g, k, 6, working] = nk @ W[:3] / v.mass
            thrust[idx, k] = 0.0
            for i in idx:
                thrust[i, k, working] = u
            axis[idx, k], basis[idx, k] = nk, plane_basis(nk)
        length = max(float(np.max(np.linalg.norm(W[3:], axis=0))), 1e-12)
        natural = math.sqrt(weight * length / float(np.min(v.inertia)))
        scale = np.array([AXIS_SCALE] * 2 + [RATE_FRACTION * abs(s.rate_rad_s) + RATE_NATURAL * natural] * 3
                         + [HEIGHT_SCALE, CLIMB_SCALE])
        Qs.append(np.diag(1.0 / scale**2))
        span = np.ones(m)
        span[working] = np.maximum(hi, 1e-300)
        Rs.append(np.diag(1.0 / span**2))
        rows.append(idx)
        rate[idx] = s.rate_rad_s
        for i in idx:
            controllable[i] = s.controllable
    Q = np.repeat(np.array(Qs), G, axis=0)
    R = np.repeat(np.array(Rs), G, axis=0)
    K7 = batch_lqr_gain(A7.reshape(-1, 7, 7), B7.reshape(-1, 7, m), Q, R, on_failure="nan").reshape(
        len(keys), G, m, 7)
    for g in range(len(keys)):
        good = np.flatnonzero(~np.isnan(K7[g]).any(axis=(1, 2)))
        if good.size == 0 or good[-1] != G - 1:
            v = vehicles[rows[g][0]]
            raise ParameterError(f"{v.name} without thruster {', '.join(map(str, failed))}: the linearized reduced "
                                 "attitude about its relaxed hover is not stabilizable: no LQR")
        # slow rates without a solution (too few thrusters for the torques and the climb before the
        # gyroscopic coupling helps) take the gain of the nearest rate that has one
        for k in range(G):
            if np.isnan(K7[g, k]).any():
                K7[g, k] = K7[g, good[np.argmin(np.abs(good - k))]]
    K = np.zeros((n, G, m, 7))
    wp = np.zeros(n)
    poles = np.zeros((n, 7), dtype=complex)
    for g, idx in enumerate(rows):
        a, b, k7 = A7[g, -1], B7[g, -1], K7[g, -1]
        K[idx] = K7[g]
        poles[idx] = np.linalg.eigvals(a - b @ k7)
        wp[idx] = min(POSITION_FRACTION * _axis_pole(a[:5, :5] - b[:5] @ k7[:, :5], Qs[g][:5, :5]),
                      MAX_POSITION_FREQUENCY)
    return SpinDesign(tuple(failed), thrust, rate, axis, basis, K, wp, poles, controllable)


def _rotate_back(q, ax, ay, az):
    """``R^T a`` (N, 3) for unit quaternions q (N, 4), scalar first, and world vectors a (components (N,))."""
    qw, qx, qy, qz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    norm = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / norm, -qx / norm, -qy / norm, -qz / norm       # the conjugate
    # a + 2 qw (v x a) + 2 v x (v x a)
    cx, cy, cz = qy * az - qz * ay, qz * ax - qx * az, qx * ay - qy * ax
    out = np.empty((q.shape[0], 3))
    out[:, 0] = ax + 2 * (qw * cx + qy * cz - qz * cy)
    out[:, 1] = ay + 2 * (qw * cy + qz * cx - qx * cz)
    out[:, 2] = az + 2 * (qw * cz + qx * cy - qy * cx)
    return out


def _axis_pole(closed, Q):
    """The slowest decay rate (1/s) of the closed-loop modes in which the axis error takes part (scaled states)."""
    lam, V = np.linalg.eig(closed)
    V = V * np.sqrt(np.diag(Q))[:, None]             # in units of the Bryson scales
    share = np.linalg.norm(V[:2], axis=0) / np.linalg.norm(V, axis=0)
    rates = -lam.real[share > 0.3]
    return float(np.min(rates)) if rates.size else float(np.min(-lam.real))


class RelaxedHoverFeedback(StepFeedback):
    """The level-hover LQR, then (after :meth:`reconfigure`) the spinning law of the failure set announced."""

    def __init__(self, context):
        super().__init__(context)
        vehicles = context.vehicles
        n = len(vehicles)
        self.K = np.zeros((n, self.m, 12))
        self.u_ff = np.zeros((n, self.m))
        made = {}
        for i, v in enumerate(vehicles):
            if id(v) not in made:
                made[id(v)] = hover_lqr(v, Q=context.Q, R=context.R, model=context.model)
            self.K[i, :v.n_thrusters], self.u_ff[i, :v.n_thrusters] = made[id(v)].K, made[id(v)].hover_thrust
        self.mass = np.array([v.mass for v in vehicles])
        self.gravity = np.array([v.gravity for v in vehicles])
        damping = context.damping
        damping = np.array([v.damping for v in vehicles]) if damping is None else damping
        self.designs = {tuple(f): spin_design(vehicles, tuple(f), damping, context.model)
                        for f in context.failure_sets}
        self.spin = None
        self.switched = []

    def reconfigure(self, t, failed):
        """Switch to the spinning law of `failed` (thruster numbers) at time t (s): the simulator's detection."""
        self.spin = self.designs[tuple(failed)]
        self.switched.append({"time_s": float(t), "failed": list(failed), "law": "relaxed hover (spinning)"})

    def thrust(self, t, step, quaternion_states, paper_states):
        if self.spin is None:
            e = paper_states - self.reference
            e[:, 10] = (e[:, 10] + math.pi) % (2 * math.pi) - math.pi
            c, s = np.cos(paper_states[:, 10]), np.sin(paper_states[:, 10])
            for a, b in ((0, 2), (1, 3)):         # horizontal errors in the heading frame (the compiled law's)
                ex, ey = e[:, a].copy(), e[:, b].copy()
                e[:, a], e[:, b] = c * ex + s * ey, -s * ex + c * ey
            return self.u_ff - np.einsum("nmk,nk->nm", self.K, e)
        return self._spin_thrust(quaternion_states)

    def measure(self, states, step):
        """The measured states; while spinning without sensor noise the quaternion states only (no Euler angles)."""
        if self.spin is None or self.noise_std is not None or states.shape[0] != 13:
            return super().measure(states, step)
        return np.asarray(states, dtype=float).T, None

    def _spin_thrust(self, x):
        d = self.spin
        ref = self.reference
        wp = d.position_frequency
        ax = -wp**2 * (x[:, 0] - ref[:, 0]) - 2 * wp * (x[:, 3] - ref[:, 1])
        ay = -wp**2 * (x[:, 1] - ref[:, 2]) - 2 * wp * (x[:, 4] - ref[:, 3])
        horizontal = np.hypot(ax, ay)
        cut = np.minimum(horizontal, self.gravity * math.tan(MAX_TILT)) / np.maximum(horizontal, 1e-300)
        ax, ay, az = ax * cut, ay * cut, self.gravity
        size = np.sqrt(ax * ax + ay * ay + az * az)
        h = _rotate_back(x[:, 6:10], ax / size, ay / size, az / size)      # R^T n_des, (N, 3)
        w = x[:, 10:13]
        # the schedule's point at the measured rate about the relaxed hover's axis (linear between points):
        # one table of thrusts, axis, basis and gain per point, interpolated at once
        G = d.K.shape[1]
        m = d.thrust.shape[2]
        f = np.minimum(np.maximum((w * d.axis[:, -1]).sum(axis=1) / d.rate, 0.0), 1.0) * (G - 1)
        i0 = np.minimum(f.astype(np.int64), G - 2)
        rows = np.arange(x.shape[0])
        a0 = d.table[rows, i0]
        row = a0 + (f - i0)[:, None] * (d.table[rows, i0 + 1] - a0)
        axis = row[:, m:m + 3]
        axis = axis / np.sqrt((axis * axis).sum(axis=1))[:, None]
        state = np.empty((x.shape[0], 7))
        state[:, :2] = (row[:, m + 3:m + 9].reshape(-1, 3, 2) * h[:, :, None]).sum(axis=1)
        # the rate about the axis follows the spin-up; its error counts from the relaxed hover's rate on
        spin = np.where(f >= G - 1, d.rate, (w * axis).sum(axis=1))
        state[:, 2:5] = w - spin[:, None] * axis
        state[:, 5] = x[:, 2] - ref[:, 4]
        state[:, 6] = x[:, 5] - ref[:, 5]
        return row[:, :m] - (row[:, m + 9:].reshape(-1, m, 7) * state[:, None, :]).sum(axis=2)

    def settings(self):
        return {"relaxed_hover": {"designs": [d.to_dict() for d in self.designs.values()],
                                  "switched": self.switched}}


#: the spec's factory: ``make_feedback(context)`` (see :mod:`ionocraft.control.registry`)
make_feedback = RelaxedHoverFeedback
