"""``mpc``: linear MPC at hover, the thrust limits as hard constraints (OSQP), evaluated once per step.

One :class:`ionocraft.control.mpc.HoverMPC` per simulated vehicle (its own
warm start) solves a QP per step on the hover linearization; it sees the
measured state (sensor noise included) and follows a moving reference
(waypoints).

During an attitude maneuver (the ``flip`` scenario) it is an error-state MPC
about the maneuver's trajectory: the QP sees the attitude error
``R_d^T R`` as small Euler angles and the body-rate error
``w - R^T R_d w_d`` as their rates (position and velocity errors held at
zero: the turn is the geometric controller's attitude mode, not a
translation), and the maneuver's feed-forward torque
``J (R^T R_d w_d' - w x R^T R_d w_d) + w x J w`` is added through the
least-norm inverse of the allocation rows.  The QP's model is the hover
linearization, which the error stays near while the tracking holds.
"""

import numpy as np

from ...model.airframe import euler_from_quaternion
from ..feedback import StepFeedback
from ..geometric import cross, geometric_controller, rotation_of_quaternions
from ..mpc import DEFAULT_HORIZON, HoverMPC
from ..registry import ControllerSpec

SPEC = ControllerSpec(
    name="mpc", order=40, law="feedback", sampled=True, hold_step=True, own_design=True, maneuvers=True,
    options=("mpc_horizon",), step_seconds=2e-3,
    summary="linear MPC at hover, thrust limits as hard constraints (OSQP; one QP per vehicle and step, about "
            "1 ms each)")




class MPCFeedback(StepFeedback):
    """One HoverMPC per simulated vehicle, evaluated once per step from the measured paper states."""

    def __init__(self, context):
        super().__init__(context)
        horizon = context.options.get("mpc_horizon") or DEFAULT_HORIZON
        self.bank = [HoverMPC(v, horizon=horizon, dt=context.dt, Q=context.Q, R=context.R, model=context.model,
                              reference=context.reference[i], yaw_frame=context.yaw_frame)
                     for i, v in enumerate(context.vehicles)]
        self.horizon = self.bank[0].horizon
        self._reference = None
        # the maneuver's feed-forward: inertia and the least-norm wrench inverse (the geometric controller's)
        self._plant = geometric_controller(context.vehicles) if self.maneuver is not None else None

    def thrust(self, t, step, quaternion_states, paper_states):
        if self._reference is not self.reference:           # waypoints moved the reference
            for i, c in enumerate(self.bank):
                c.set_reference(self.reference[i])
            self._reference = self.reference
        maneuver = self.maneuver
        if maneuver is not None and maneuver.active(t):
            seen, feed = self._maneuver_error(t, quaternion_states)
        else:
            seen, feed = paper_states, None
        out = np.zeros((paper_states.shape[0], self.m))
        for i, c in enumerate(self.bank):
            u = c.thrust(t, seen[i])
            out[i, :u.shape[0]] = u
        return out if feed is None else out + feed

    def _maneuver_error(self, t, x):
        """The error state the QP sees during a maneuver (N, 12), and the feed-forward thrusts (N, M)."""
        plant = self._plant
        Rd, w_d, w_d_dot, _ = (np.asarray(a, dtype=float) for a in self.maneuver.attitude(t, plant.mass,
                                                                                           plant.gravity))
        R = rotation_of_quaternions(x[:, 6:10])
        w = x[:, 10:13]
        error = np.swapaxes(Rd, 1, 2) @ R                    # actual relative to desired
        roll, pitch, yaw = euler_from_quaternion(_quaternions(error))
        rel = np.swapaxes(R, 1, 2) @ Rd
        w_ff = np.einsum("nij,nj->ni", rel, w_d)
        e_w = w - w_ff
        seen = np.array(self.reference, dtype=float)        # position and velocity errors zero
        seen[:, 6] += pitch
        seen[:, 7] += e_w[:, 1]
        seen[:, 8] += roll
        seen[:, 9] += e_w[:, 0]
        seen[:, 10] += yaw
        seen[:, 11] += e_w[:, 2]
        J = plant.inertia
        torque = J * (np.einsum("nij,nj->ni", rel, w_d_dot) - cross(w, w_ff)) + cross(w, J * w)
        wrench = np.concatenate([np.zeros((x.shape[0], 1)), torque], axis=1)
        feed = np.einsum("nmk,nk->nm", plant.wrench_inverse, wrench)
        out = np.zeros((x.shape[0], self.m))
        out[:, :feed.shape[1]] = feed
        return seen, out

    def settings(self):
        bank = self.bank
        return {"mpc": {"horizon": self.horizon, "solver": "OSQP", "qp_solves": sum(c.solves for c in bank),
                        "osqp_iterations": sum(c.iterations for c in bank),
                        "inaccurate_solves": sum(c.inaccurate for c in bank),
                        "unpolished_solves": sum(c.unpolished for c in bank)}}


def _quaternions(R):
    """Unit quaternions (N, 4), scalar first, of rotation matrices (N, 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()                    # x, y, z, w
    return q[:, [3, 0, 1, 2]]


#: the spec's factory: ``make_feedback(context)`` (see :mod:`ionocraft.control.registry`)
make_feedback = MPCFeedback
