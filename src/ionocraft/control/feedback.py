"""Controllers evaluated once per step outside the compiled law: what they see, and the table they give.

A ``law='feedback'`` controller (:mod:`ionocraft.control.registry`) is
evaluated by the simulator once per step for all vehicles at once (NumPy,
batched: N = 1 is the single case) from the kernel's states, which are paper
states (12 rows, the Euler models) or quaternion-model states (13 rows).
:class:`StepFeedback` turns them into what a controller reads, in both
forms, with the run's sensor noise added the way the compiled law adds it
(:func:`ionocraft.control.law.sensor_noise_array`, the same counter-based
normals of ``(seed, vehicle, step, channel)``); for a quaternion state the
angle channels (pitch 6, roll 8, yaw 10) rotate the measured attitude by
those small angles and the rate channels (7, 9, 11) add to the body rates
about y, x, z.  The controller's thrust command becomes the kernel's
open-loop row for the step (the law's gain is zero), so that the allocator,
the actuation, the actuator dynamics and the thrust mismatch are the law's.

A controller subclasses :class:`StepFeedback` and implements
``thrust(t, step, quaternion_states, paper_states)`` (shapes (N, 13) and
(N, 12); thrusts (N, M) out), and ``settings()`` for the provenance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.airframe import quaternion_from_euler
from ..model.dynamics import euler_state, quaternion_state
from .law import sensor_noise_array

__all__ = ["FeedbackContext", "StepFeedback"]

#: Rows of a quaternion-model state (position 3, velocity 3, quaternion 4, body rates 3).
_QUATERNION_ROWS = 13


@dataclass
class FeedbackContext:
    """What a feedback controller's factory gets from the simulator.

    Attributes
    ----------
    vehicles : list of Vehicle
        The nominal design of each simulated vehicle (what the controller knows).
    reference : numpy.ndarray, shape (N, 12)
        Paper-order references.
    dt : float
        The step (s).
    m : int
        Thrusters (columns of the thrust table).
    model : str
        The model of the linearizations (``paper`` or ``rigid_body``; ``rigid_body`` for the quaternion model).
    Q, R : array_like or None
        The LQR-style weights given to ``simulate``.
    yaw_frame : bool
        Horizontal errors in the heading frame.
    noise_std : numpy.ndarray, shape (N, 12)
        Sensor noise std per state (SI).
    seed : int
        Seed of the sensor noise.
    maneuver : object or None
        An attitude maneuver (:class:`ionocraft.simulation.quaternion.FlipManeuver`).
    options : dict
        The controller's own options (its spec's ``options``), given values only.
    failure_sets : tuple of tuple of int
        The sets of lost thrusters (numbered from 1) the run's detection will announce
        (:mod:`ionocraft.simulation.reconfigure`), for a controller that designs a law for each at setup.
    damping : numpy.ndarray, shape (N, 6), or None
        The plant's damping as the run flies it (the vehicle files', or the run's ``damping``).
    """

    vehicles: list
    reference: np.ndarray
    dt: float
    m: int
    model: str = "rigid_body"
    Q: object = None
    R: object = None
    yaw_frame: bool = True
    noise_std: np.ndarray | None = None
    seed: int = 0
    maneuver: object = None
    options: dict = field(default_factory=dict)
    failure_sets: tuple = ()
    damping: np.ndarray | None = None


class StepFeedback:
    """Base of the per-step controllers: the simulator's table protocol, measurement and noise.

    The simulator calls :meth:`state_table` once per step (``t = k dt``),
    and sets :attr:`reference` (N, 12) when waypoints move it.
    """

    breaks = ()
    #: an open-loop thrust table added to the command (``table(times) -> (T, M, 1 or N)``), or None
    excitation = None

    def __init__(self, context):
        self.context = context
        self.dt = float(context.dt)
        self.m = int(context.m)
        self.reference = np.asarray(context.reference, dtype=float)
        self.width = self.reference.shape[0]
        self.maneuver = context.maneuver
        noise = context.noise_std
        self.noise_std = None if noise is None or not np.any(np.asarray(noise) != 0) else np.asarray(noise, float)
        self.seed = int(context.seed)
        self.state_input = self          # evaluated per step from the state (the simulator's per-step path)

    # the protocol -------------------------------------------------------------------------------
    def state_table(self, t, states):
        """Rows (2, M, N) for one kernel step at time t (s) from the kernel's states (12 or 13, N)."""
        step = int(round(t / self.dt))
        quaternion, paper = self.measure(states, step)
        out = np.zeros((2, self.m, quaternion.shape[0]))
        out[0] = np.asarray(self.thrust(t, step, quaternion, paper)).T
        if self.excitation is not None:
            out[0] += self.excitation.table([t + 1e-9 * self.dt])[0]     # just inside the step, as the kernel's
        out[1] = out[0]
        return out

    def thrust(self, t, step, quaternion_states, paper_states):
        """Thrust commands (N, M) (N) at time t from the measured states (N, 13) and (N, 12)."""
        raise NotImplementedError

    def settings(self):
        """The controller's settings for the provenance (a dict)."""
        return {}

    # measurement ---------------------------------------------------------------------------------
    def measure(self, states, step):
        """The measured states of the kernel's states: (quaternion (N, 13), paper (N, 12)), noise added."""
        x = np.asarray(states, dtype=float).T
        if x.shape[1] == _QUATERNION_ROWS:
            q = x
            if self.noise_std is not None:
                q = self._noisy_quaternion(q, step)
            return q, euler_state(q)
        paper = x
        if self.noise_std is not None:
            paper = paper + self.noise_std * self._normals(paper.shape[0], step)
        return quaternion_state(paper), paper

    def _normals(self, n, step):
        return sensor_noise_array(self.seed, np.arange(n), step, range(12))

    def _noisy_quaternion(self, q, step):
        z = self.noise_std * self._normals(q.shape[0], step)          # (N, 12), paper channels
        out = q.copy()
        out[:, 0:3] += z[:, [0, 2, 4]]
        out[:, 3:6] += z[:, [1, 3, 5]]
        dq = quaternion_from_euler(z[:, 8], z[:, 6], z[:, 10])       # small rotation, body frame
        out[:, 6:10] = _quaternion_product(q[:, 6:10], dq)
        out[:, 10:13] += z[:, [9, 7, 11]]
        return out


def _quaternion_product(a, b):
    """Row-wise Hamilton products a b of (N, 4) quaternions, scalar first."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)
