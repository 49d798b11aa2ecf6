"""``geometric``: the SO(3) controller of Lee et al. 2010 (:mod:`ionocraft.control.geometric`), compiled.

It acts on the attitude as a rotation, so it flies any attitude (recovery
from any tilt short of upside down, flips) on every model whose attitude is
a rotation: ``quaternion`` and ``rigid_body`` (whose Euler angles are
singular only at pitch +-90 deg, where that run stops); on ``paper`` it
flies the paper's small-angle plant.  Its wrench becomes thrusts by the
least-norm inverse of the allocation rows, then the constrained allocator.

The kernel compiles its law (:func:`make_kernel_law`, the equations of
:func:`ionocraft.control.geometric.geometric_wrench` over the vehicles of a
block, :mod:`ionocraft.control.wrench`); :class:`GeometricFeedback` is the
same law in NumPy, once per step, the reference it is tested against.
"""

from ..feedback import StepFeedback
from ..geometric import geometric_controller, geometric_thrust
from ..registry import ControllerSpec
from ..wrench import WRENCH_ROWS, gain_rows, make_helpers

SPEC = ControllerSpec(
    name="geometric", order=50, law="wrench", allocate=True, needs_linearization=False, needs_rotation=True,
    maneuvers=True, own_design=True, step_seconds=2e-5,
    summary="the SO(3) controller of Lee et al. 2010 (any attitude, flips; through the allocator)")


__all__ = ["SPEC", "GeometricFeedback", "kernel_gains", "make_kernel_law", "make_feedback"]


def kernel_gains(context):
    """The law's rows of :attr:`ionocraft.control.law.Controller.options` and its settings for the provenance.

    Parameters
    ----------
    context : ionocraft.control.feedback.FeedbackContext
        The simulated vehicles (their nominal designs).

    Returns
    -------
    rows : numpy.ndarray, shape (N, WRENCH_ROWS + 4 M)
        :func:`ionocraft.control.wrench.gain_rows`.
    settings : dict
    """
    g = geometric_controller(context.vehicles)
    rows = gain_rows(g.wrench_inverse, mass=g.mass, gravity=g.gravity, inertia=g.inertia, damping=g.damping,
                     k_position=g.k_position, k_velocity=g.k_velocity, k_attitude=g.k_attitude, k_rate=g.k_rate)
    return rows, {"geometric": g.to_dict()}


def make_kernel_law(jit, scalar):
    """``law(c, schedule, row, step, vehicles, xm, nb)``: the thrusts of the wrench, into ``c.feed_forward``.

    Parameters
    ----------
    jit, scalar : callable
        Decorators of the array function and of the scalar helpers (numba's inlining and njit).

    Returns
    -------
    callable
        For columns 0 .. nb-1: `c` the block's Controller (its wrench part of the options,
        the references ``c.x_ref``), `schedule` the table of :class:`ionocraft.control.wrench.WrenchSchedule`
        at `row`, `xm` (13, nb) the measured ``quaternion``-model states.
    """
    h = make_helpers(scalar)
    rotation = h["rotation"]
    desired_attitude = h["desired_attitude"]
    maneuver_at, relative, times, thrusts = h["maneuver_at"], h["relative"], h["times"], h["thrusts"]

    @jit
    def law(c, schedule, row, step, vehicles, xm, nb):
        opt = c.options
        x_ref = c.x_ref
        u = c.feed_forward
        m = u.shape[0]
        w0 = opt.shape[0] - WRENCH_ROWS - 4 * m
        n_rows = schedule.shape[0]
        r = row if row < n_rows else n_rows - 1
        maneuvers = n_rows > 0 and schedule.shape[1] > m
        per_vehicle = schedule.shape[2] > 1
        for b in range(nb):
            mass = opt[w0, b]
            gravity = opt[w0 + 1, b]
            jx = opt[w0 + 2, b]
            jy = opt[w0 + 3, b]
            jz = opt[w0 + 4, b]
            wx = xm[10, b]
            wy = xm[11, b]
            wz = xm[12, b]
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation(xm[6, b], xm[7, b], xm[8, b], xm[9, b])
            col = vehicles[b] if per_vehicle else 0
            if maneuvers and schedule[r, m, col] > 0.5:          # attitude mode: the maneuver's references
                (d00, d01, d02, d10, d11, d12, d20, d21, d22, wdx, wdy, wdz, adx, ady, adz,
                 f) = maneuver_at(schedule, r, m, col)
                f *= mass * gravity
            else:                                                 # position mode
                vx = xm[3, b]
                vy = xm[4, b]
                vz = xm[5, b]
                kx = opt[w0 + 11, b]
                kv = opt[w0 + 12, b]
                fx = -kx * (xm[0, b] - x_ref[0, b]) - kv * (vx - x_ref[1, b]) + opt[w0 + 5, b] * vx
                fy = -kx * (xm[1, b] - x_ref[2, b]) - kv * (vy - x_ref[3, b]) + opt[w0 + 6, b] * vy
                fz = -kx * (xm[2, b] - x_ref[4, b]) - kv * (vz - x_ref[5, b]) + opt[w0 + 7, b] * vz + mass * gravity
                f = fx * r02 + fy * r12 + fz * r22
                d00, d01, d02, d10, d11, d12, d20, d21, d22 = desired_attitude(fx, fy, fz, x_ref[10, b], r01, r11, r21)
                wdx = wdy = wdz = adx = ady = adz = 0.0
            # rel = R^T R_d
            e00, e01, e02, e10, e11, e12, e20, e21, e22 = relative(r00, r01, r02, r10, r11, r12, r20, r21, r22,
                                                                   d00, d01, d02, d10, d11, d12, d20, d21, d22)
            erx = 0.5 * (e12 - e21)
            ery = 0.5 * (e20 - e02)
            erz = 0.5 * (e01 - e10)
            bx, by, bz = times(e00, e01, e02, e10, e11, e12, e20, e21, e22, wdx, wdy, wdz)   # desired rates in the body frame
            ax, ay, az = times(e00, e01, e02, e10, e11, e12, e20, e21, e22, adx, ady, adz)
            mx = (-opt[w0 + 14, b] * erx - opt[w0 + 17, b] * (wx - bx) + (wy * jz * wz - wz * jy * wy)
                  + opt[w0 + 8, b] * wx + jx * (ax - (wy * bz - wz * by)))
            my = (-opt[w0 + 15, b] * ery - opt[w0 + 18, b] * (wy - by) + (wz * jx * wx - wx * jz * wz)
                  + opt[w0 + 9, b] * wy + jy * (ay - (wz * bx - wx * bz)))
            mz = (-opt[w0 + 16, b] * erz - opt[w0 + 19, b] * (wz - bz) + (wx * jy * wy - wy * jx * wx)
                  + opt[w0 + 10, b] * wz + jz * (az - (wx * by - wy * bx)))
            thrusts(opt, w0, m, f, mx, my, mz, u, b)

    return law


class GeometricFeedback(StepFeedback):
    """The geometric controller, evaluated once per step; in attitude mode while a maneuver is active."""

    def __init__(self, context):
        super().__init__(context)
        self.ctrl = geometric_controller(context.vehicles)

    def thrust(self, t, step, quaternion_states, paper_states):
        maneuver = self.maneuver
        attitude = (maneuver.attitude(t, self.ctrl.mass, self.ctrl.gravity)
                    if maneuver is not None and maneuver.active(t) else None)
        return geometric_thrust(self.ctrl, quaternion_states, self.reference, attitude)

    def settings(self):
        return {"geometric": self.ctrl.to_dict()}


#: the spec's factory: ``make_feedback(context)`` (see :mod:`ionocraft.control.registry`)
make_feedback = GeometricFeedback
