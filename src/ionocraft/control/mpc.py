"""Linear MPC at hover with the thrust limits as hard constraints (OSQP, warm-started).

At every control step the controller solves, from the measured state error
``e_0`` (the control law's: reference subtracted, yaw wrapped, horizontal
errors in the heading frame),

    min  sum_{k<H} (e_k^T Q e_k + du_k^T R du_k) dt + e_H^T P e_H
    s.t. e_{k+1} = A_d e_k + B_d du_k,   min_thrust - u_hover <= du_k <= max_thrust - u_hover,

on the hover linearization discretized by a zero-order hold at the step
``dt`` (the simulator holds each command over a step, so the prediction is
exact for the linear plant), with the LQR's Bryson weights ``Q``, ``R``
and the terminal cost ``P`` of the discrete Riccati equation: without
active limits the MPC is the discrete LQR of the same weights, and its
first move ``du_0`` is applied.  The QP is OSQP's sparse formulation
(states and inputs as variables, the dynamics as equality rows), set up
once per vehicle; each step only the initial-state rows change and the
solver starts from the previous solution (``warm_starting``) and polishes
its answer (one solve of the active set's KKT system: the moves to 1e-9
relative, against 2e-3 at OSQP's tolerance alone, 1e-5).

One :class:`HoverMPC` per simulated vehicle (its own warm start) evaluates
``thrust(t, state)`` for :func:`~ionocraft.simulation.core.simulate` with
``controller="mpc"``; the kernel then applies the actuation as for any
command.

Ctrl-C during a solve: OSQP takes SIGINT for itself while it solves (its
own handler, which ends the solve with the status "interrupted" and prints
"Solver interrupted"), so the signal never reaches Python.  An interrupted
solve gives the signal back (:func:`signal.raise_signal`): the handler in
place answers it as it would have, a :class:`KeyboardInterrupt` by default,
the stop of :mod:`ionocraft.io.signals` in the command line; OSQP's line is
left out, and the interrupted iterate is never used (the QP is solved again
if the signal is ignored).

>>> from ionocraft.model.vehicle import load_vehicle
>>> mpc = HoverMPC(load_vehicle("paper-ehdav"), horizon=10)
>>> u = mpc.thrust(0.0, [0.01, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
>>> bool((u >= 0).all() and (u <= 5e-4).all())
True
"""

from __future__ import annotations

import math
import signal
import sys

import numpy as np

from ..errors import ParameterError
from ..model.states import N_STATES
from .law import LAW, controller
from .lqr import full_state_lqr

__all__ = ["DEFAULT_HORIZON", "HoverMPC", "MPCError"]

#: Prediction horizon (steps) by default.
DEFAULT_HORIZON = 20
#: OSQP's absolute and relative tolerances.  The answer is then polished (the active set's KKT system
#: solved): the same moves as at 1e-7, in 28 iterations per solve instead of 144 (bench_mpc.py).
TOLERANCE = 1e-5


class MPCError(ParameterError):
    """The MPC's QP could not be solved (infeasible limits, or the solver failed)."""


def _zoh(a, b, dt):
    """Zero-order-hold discretization of (A, B) at dt (matrix exponential of the block matrix)."""
    from scipy.linalg import expm  # scipy.linalg only for the MPC

    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    e = expm(block * dt)
    return e[:n, :n], e[:n, n:]


class HoverMPC:
    """Linear MPC of one vehicle at hover (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The design model (the controller's nominal vehicle).
    horizon : int, optional
        Prediction steps (default :data:`DEFAULT_HORIZON`).
    dt : float, optional
        Control step (s), the simulator's (default 1e-3).
    Q, R : optional
        Weights as in :func:`~ionocraft.control.lqr.hover_lqr` (default Bryson's rule).
    model : {'paper', 'rigid_body'}, optional
    reference : array_like, shape (12,), optional
        The hover reference (default the origin).
    yaw_frame : bool, optional
        Horizontal errors in the heading frame, as the LQR law (default True).

    Attributes
    ----------
    hover_thrust : numpy.ndarray
    A_d, B_d, P : numpy.ndarray
        Discretized hover linearization and terminal cost.
    solves, iterations, inaccurate, unpolished : int
        QPs solved, OSQP iterations in all, solves that ended without
        reaching the tolerance (their last iterate was used, clipped), and
        solves whose polishing failed (the answer is then OSQP's, to its
        tolerance).
    """

    def __init__(self, vehicle, horizon=DEFAULT_HORIZON, dt=1e-3, Q=None, R=None, model="paper", reference=None,
                 yaw_frame=True):
        if isinstance(horizon, bool) or int(horizon) != horizon or int(horizon) < 1:
            raise ParameterError(f"MPC horizon must be a whole number of steps >= 1, got {horizon!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ParameterError(f"MPC step must be > 0 s, got {dt}")
        import osqp  # the QP solver, only for MPC runs
        import scipy.sparse as sparse
        from scipy.linalg import solve_discrete_are

        lqr = full_state_lqr(vehicle, "the MPC", Q=Q, R=R, model=model)
        self.horizon = h = int(horizon)
        self.dt = float(dt)
        self.hover_thrust = np.asarray(lqr.hover_thrust, dtype=float)
        a_d, b_d = _zoh(lqr.A, lqr.B, self.dt)
        n, m = b_d.shape
        q, r = lqr.Q * self.dt, lqr.R * self.dt
        p = solve_discrete_are(a_d, b_d, q, r)
        self.A_d, self.B_d, self.P = a_d, b_d, p
        lo, hi = vehicle.thrust_limits.T
        if np.any(lo > hi):
            raise MPCError(f"{vehicle.name}: the MPC's thrust limits are empty (min_thrust > max_thrust)")
        self.du_lo, self.du_hi = lo - self.hover_thrust, hi - self.hover_thrust
        # the moves in units of the hover thrust (v = du / scale, of order 1): OSQP's absolute tolerance
        # then means the same for the moves as for the state errors (m, rad)
        self._scale = scale = float(np.max(np.abs(self.hover_thrust))) or 1.0
        # variables z = (e_0 .. e_H, v_0 .. v_{H-1})
        cost = sparse.block_diag([sparse.kron(sparse.eye(h), q), p, sparse.kron(sparse.eye(h), r * scale ** 2)],
                                 format="csc")
        dyn_x = sparse.kron(sparse.eye(h + 1), -sparse.eye(n)) + sparse.kron(sparse.eye(h + 1, k=-1), a_d)
        dyn_u = sparse.kron(sparse.vstack([sparse.csc_matrix((1, h)), sparse.eye(h)]), b_d * scale)
        a_eq = sparse.hstack([dyn_x, dyn_u])
        a_in = sparse.hstack([sparse.csc_matrix((h * m, (h + 1) * n)), sparse.eye(h * m)])
        self._n, self._m = n, m
        self._neq = (h + 1) * n
        v_lo = np.where(np.isfinite(self.du_lo), self.du_lo / scale, -1e30)
        v_hi = np.where(np.isfinite(self.du_hi), self.du_hi / scale, 1e30)
        self._l = np.concatenate([np.zeros(self._neq), np.tile(v_lo, h)])
        self._u = np.concatenate([np.zeros(self._neq), np.tile(v_hi, h)])
        self._solver = osqp.OSQP()
        self._solver.setup(2.0 * cost, np.zeros(cost.shape[0]), sparse.vstack([a_eq, a_in], format="csc"), self._l,
                           self._u, verbose=False, warm_starting=True, eps_abs=TOLERANCE, eps_rel=TOLERANCE,
                           polishing=True, max_iter=20000)
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._interrupted = osqp.SolverStatus.OSQP_SIGINT
        ref = np.zeros(N_STATES) if reference is None else np.asarray(reference, dtype=float).reshape(-1)
        if ref.shape != (N_STATES,) or not np.all(np.isfinite(ref)):
            raise ParameterError(f"the MPC's reference must be {N_STATES} finite numbers (SI, paper order)")
        self._law = controller(np.zeros((m, N_STATES)), np.zeros(m), np.zeros(m), np.zeros(m), reference=ref,
                               yaw_frame=yaw_frame)
        self.solves = self.iterations = self.inaccurate = self.unpolished = 0
        self.name = vehicle.name

    def set_reference(self, reference):
        """Move the hover reference (12 values, SI, paper order), e.g. to the next waypoint."""
        ref = np.asarray(reference, dtype=float).reshape(-1)
        if ref.size != N_STATES or not np.all(np.isfinite(ref)):
            raise ParameterError(f"the MPC's reference must be {N_STATES} finite numbers (SI, paper order)")
        self._law.x_ref[:, 0] = ref

    def error(self, state):
        """The state error the MPC sees (the control law's; 12 values)."""
        x = np.asarray(state, dtype=float).reshape(N_STATES, 1)
        trig = np.zeros((6, 1))
        trig[4, 0], trig[5, 0] = math.cos(x[10, 0]), math.sin(x[10, 0])
        err = np.empty((N_STATES, 1))
        LAW.state_error(self._law, x, trig, 0, [0], 1, err)
        return err[:, 0]

    def thrust(self, t, state):
        """The thrust command (N) at a state: hover thrust plus the first move of the QP's solution.

        Parameters
        ----------
        t : float
            Time (s) (unused: the MPC is time-invariant).
        state : array_like, shape (12,)

        Returns
        -------
        numpy.ndarray, shape (M,)

        Raises
        ------
        MPCError
            The QP is infeasible, or OSQP failed without an iterate.
        """
        try:
            x = np.asarray(state, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError("the MPC's state must be 12 numbers (SI, paper order)") from None
        if x.size != N_STATES or not np.all(np.isfinite(x)):
            raise ParameterError(f"the MPC's state must be {N_STATES} finite numbers (SI, paper order), got "
                                 f"{x.size} values{'' if np.all(np.isfinite(x)) else ', not all finite'}")
        e0 = self.error(x)
        self._l[:self._n] = -e0
        self._u[:self._n] = -e0
        self._solver.update(l=self._l, u=self._u)
        res = self._solve()
        self.solves += 1
        self.iterations += int(res.info.iter)
        if res.info.status_val != self._solved:
            if res.x is None or not np.all(np.isfinite(res.x)) or "infeasible" in str(res.info.status):
                raise MPCError(f"{self.name}: the MPC's QP failed at t = {t:.4g} s ({res.info.status})")
            self.inaccurate += 1
        elif res.info.status_polish != 1:
            self.unpolished += 1
        start = (self.horizon + 1) * self._n
        du = np.clip(res.x[start:start + self._m] * self._scale, self.du_lo, self.du_hi)
        return self.hover_thrust + du

    def _solve(self):
        """OSQP's solve (a failure is judged by the caller); a Ctrl-C it took is given back to Python.

        OSQP replaces the SIGINT handler while it solves and, on a Ctrl-C,
        stops with the status "interrupted", prints "Solver interrupted"
        (through ``sys.stdout``) and restores the handler: the signal is
        raised again here, where Python's handler answers it (a
        :class:`KeyboardInterrupt` by default).  If that handler lets the
        program go on (an ignored SIGINT, a signal taken by another thread
        first), the QP is solved again: an interrupted iterate is never used.
        """
        while True:
            out = sys.stdout
            sys.stdout = _Without(out, _OSQP_INTERRUPTED)
            try:
                res = self._solver.solve(raise_error=False)
            finally:
                sys.stdout = out
            if res.info.status_val != self._interrupted:
                return res
            signal.raise_signal(signal.SIGINT)


#: What OSQP prints when a Ctrl-C stops its solve (the command's own line says it instead).
_OSQP_INTERRUPTED = "Solver interrupted\n"


class _Without:
    """A text stream that writes everything to `stream` but the one text `dropped` (OSQP's line)."""

    def __init__(self, stream, dropped):
        self._stream = stream
        self._dropped = dropped

    def write(self, text):
        if text == self._dropped or self._stream is None:
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)
