"""The simulation kernel's per-step phases, each written once: trigonometry, derivatives, observation, metrics.

What the block loop of :mod:`ionocraft.simulation.loop` does per step and
vehicle, as loops over the block's vehicles (vehicle index last) that the
compiler vectorizes: the cos/sin of the Euler angles (exact, or by angle
addition), the air's velocity (wind and gust), the derivative of each
model (paper, rigid_body: 12 rows; quaternion: 13), the paper state the law
sees of a quaternion state, the per-step metrics, and the control (the law
of :mod:`ionocraft.control.law`, the plant's faults, the body wrench).  The
model codes, state rows and the kernel's record types live here too.
"""

from __future__ import annotations

import math
from collections import namedtuple

from ..control.law import ACTUATION_CODES
from ..model.airframe import atan2_arithmetic, make_euler_from_quaternion, make_kinematics
from ..model.dynamics import PARAMETER_ARGS, _make_models
from ..model.environment import gust_factor
from .jit import _inline, _scalar
from .metrics import METRIC_ACC_INITIAL, METRIC_ACC_ROWS  # noqa: F401 (re-exported by kernel)

_MODELS = _make_models(math.sin, math.cos, jit=_inline)
# the derivatives below pass the plant's rows p[0] .. p[10] to the model in PARAMETER_ARGS order, the layout
# of model.dynamics.parameter_matrix (the one place it is written)
assert len(PARAMETER_ARGS) == 11
_gust_factor = _inline(gust_factor)
_TWO_PI = 2.0 * math.pi

#: The kernel's code of each dynamic model (a compile-time constant of a variant).  ``paper`` and
#: ``rigid_body`` carry the 12 paper states; ``quaternion`` carries 13 (:data:`STATE_ROWS`): position,
#: velocity (world), the attitude quaternion (w, x, y, z, body to world) and the body rates, and the
#: control law sees its paper state (:func:`_observe_quaternion`).
MODEL_CODES = {"paper": 0, "rigid_body": 1, "quaternion": 2}
#: Rows of the kernel's state per model code.
STATE_ROWS = {0: 12, 1: 12, 2: 13}
_ACTUATION_NAMES = {code: name for name, code in ACTUATION_CODES.items()}
STOP_COMPLETED, STOP_NONFINITE, STOP_ATTITUDE = 0, 1, 2

#: The plant of N vehicles: model code (:data:`MODEL_CODES`), parameters (11, N) in the order of
#: :data:`ionocraft.model.dynamics.PARAMETER_ARGS`, allocation (6, M, N) from thrust (N) to body wrench,
#: wind (3, N): the air's steady velocity (m/s, world frame), on which the drag (damping) terms act;
#: gust (5, N): a 1-cosine gust's peak velocity x, y, z (m/s, world), start and duration (s; 0: none),
#: added to the wind at each RK4 stage's time (:func:`ionocraft.model.environment.gust_factor`).
#: fault (2, M, N): per thruster the gain and the offset (N) of its thrust, ``gain x applied + offset``, after
#: the controller (:mod:`ionocraft.model.faults`; 1 and 0 when healthy), set between kernel calls.
Plant = namedtuple("Plant", ["model", "params", "alloc", "wind", "gust", "fault"])

#: Outputs of :func:`simulate_kernel` (vehicle index first): recorded paper states (N, R, 12), commanded
#: and applied thrust (N, R, M), steps with a limit acting per thruster (N, M) and on any thruster (N,),
#: steps done (N,), stop code (N,), and the ``quaternion`` model's recorded attitude (N, R, 7: quaternion
#: w, x, y, z and body rates; (N, 0, 7) for the Euler models, which do not write it).
Records = namedtuple("Records", ["states", "thrust_commanded", "thrust_applied", "saturated_steps",
                                 "saturated_any_steps", "steps_done", "stop_code", "attitude", "metric_spec",
                                 "metric_acc"])
# The last two: the per-vehicle metrics taken at every step, whatever is recorded.  ``metric_spec`` (N, S)
# is what they measure (see :data:`METRIC_ACC_ROWS` and ionocraft.simulation.metrics.metric_spec): the
# reference state (12), each state's settling band (12; inf: none), then per band on a norm of states its
# membership (12, 0 or 1) and its band (1); ``metric_acc`` (N, 8) accumulates them in place.


#: Vehicles per block (the length of the vectorized loops).
BLOCK = 64
#: Largest angle increment (rad) carried by the series (truncation error < 3e-17).
SMALL_ANGLE = 0.1
#: Global-step period of the exact cos/sin re-evaluation.
EXACT_TRIG_EVERY = 64

# --------------------------------------------------------------------------- block phases

@_inline
def _trig(x, t, nb):
    """t[2a], t[2a+1] = cos, sin of angle a (pitch x[6], roll x[8], yaw x[10])."""
    for a in range(3):
        for b in range(nb):
            t[2 * a, b] = math.cos(x[6 + 2 * a, b])
            t[2 * a + 1, b] = math.sin(x[6 + 2 * a, b])


_C2, _C4, _C6, _C8 = 1.0 / 2.0, 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0
_S3, _S5, _S7, _S9 = 1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0


@_inline
def _trig_shifted(x0, t0, x1, t1, nb):
    """cos/sin of x1's angles from x0's (t0) by angle addition; exact fallback for big increments.

    cos d = 1 - d^2/2 (1 - d^2/12 (1 - d^2/30 (1 - d^2/56))) and
    sin d = d (1 - d^2/6 (1 - d^2/20 (1 - d^2/42 (1 - d^2/72)))): the Taylor
    series to d^8 and d^9, truncation below 3e-17 for |d| <= SMALL_ANGLE.
    """
    big = 0                 # increments beyond the series' range (an integer count, not a max: the loop vectorizes)
    for a in range(3):
        idx = 6 + 2 * a
        for b in range(nb):
            d = x1[idx, b] - x0[idx, b]
            d2 = d * d
            cd = 1.0 - _C2 * d2 * (1.0 - _C4 * d2 * (1.0 - _C6 * d2 * (1.0 - _C8 * d2)))
            sd = d * (1.0 - _S3 * d2 * (1.0 - _S5 * d2 * (1.0 - _S7 * d2 * (1.0 - _S9 * d2))))
            c0 = t0[2 * a, b]
            s0 = t0[2 * a + 1, b]
            t1[2 * a, b] = c0 * cd - s0 * sd
            t1[2 * a + 1, b] = s0 * cd + c0 * sd
            big += 0 if d2 <= SMALL_ANGLE * SMALL_ANGLE else 1
    if big > 0:
        for a in range(3):
            idx = 6 + 2 * a
            for b in range(nb):
                if not (abs(x1[idx, b] - x0[idx, b]) <= SMALL_ANGLE):
                    t1[2 * a, b] = math.cos(x1[idx, b])
                    t1[2 * a + 1, b] = math.sin(x1[idx, b])


@_inline
def _air_at(air, gust, t, out, nb):
    """out = the air's velocity at time t: the steady wind plus the gust's share (columns 0 .. nb-1)."""
    for b in range(nb):
        g = _gust_factor(t, gust[3, b], gust[4, b])
        for j in range(3):
            out[j, b] = air[j, b] + g * gust[j, b]


def _make_derivative(rhs):
    """``derivative(x, t, w, p, out, nb)``: out = f(x) for the block with the model core `rhs` (a ``*_trig``).

    `t` holds the cos/sin of the angles, `w` the body wrench, `p` the parameters.
    """

    def derivative(x, t, w, p, air, out, nb):
        for b in range(nb):
            # the drag acts on the airspeed: ground velocity minus the wind's (air, world frame, m/s)
            r = rhs(x[1, b] - air[0, b], x[3, b] - air[1, b], x[5, b] - air[2, b], x[7, b], x[9, b], x[11, b],
                    t[0, b], t[1, b], t[2, b], t[3, b], t[4, b], t[5, b],
                    w[0, b], w[1, b], w[2, b], w[3, b], w[4, b], w[5, b],
                    p[0, b], p[1, b], p[2, b], p[3, b], p[4, b], p[5, b], p[6, b], p[7, b],
                    p[8, b], p[9, b], p[10, b])
            out[1, b] = r[0]
            out[3, b] = r[1]
            out[5, b] = r[2]
            out[7, b] = r[3]
            out[9, b] = r[4]
            out[11, b] = r[5]
        for b in range(nb):
            out[0, b] = x[1, b]
            out[2, b] = x[3, b]
            out[4, b] = x[5, b]
            out[6, b] = x[7, b]
            out[8, b] = x[9, b]
            out[10, b] = x[11, b]

    return _inline(derivative)


def _make_quaternion_derivative(rhs):
    """``derivative(x, t, w, p, air, out, nb)`` of the ``quaternion`` model (13 rows; `t` unused).

    `rhs` is the model's one source (:func:`ionocraft.model.dynamics._make_models`, ``quaternion``);
    the drag acts on the airspeed, the position moves with the ground velocity
    (as :func:`ionocraft.model.dynamics.quaternion_rhs`).
    """

    def derivative(x, t, w, p, air, out, nb):
        for b in range(nb):
            r = rhs(x[0, b], x[1, b], x[2, b], x[3, b] - air[0, b], x[4, b] - air[1, b], x[5, b] - air[2, b],
                    x[6, b], x[7, b], x[8, b], x[9, b], x[10, b], x[11, b], x[12, b],
                    w[0, b], w[1, b], w[2, b], w[3, b], w[4, b], w[5, b],
                    p[0, b], p[1, b], p[2, b], p[3, b], p[4, b], p[5, b], p[6, b], p[7, b],
                    p[8, b], p[9, b], p[10, b])
            for j in range(3, 13):
                out[j, b] = r[j]
        for b in range(nb):
            out[0, b] = x[3, b]
            out[1, b] = x[4, b]
            out[2, b] = x[5, b]

    return _inline(derivative)


#: derivative per model code (:data:`MODEL_CODES`)
_DERIVATIVES = {code: _make_derivative(_scalar(_MODELS[f"{name}_trig"])) for name, code in MODEL_CODES.items()
                if name != "quaternion"}
_DERIVATIVES[MODEL_CODES["quaternion"]] = _make_quaternion_derivative(_scalar(_MODELS["quaternion"]))
_derivative_quaternion = _DERIVATIVES[MODEL_CODES["quaternion"]]


@_scalar
def _select(condition, a, b):
    """a where the condition holds, else b (the scalar ``select`` of the Euler-angle conversion)."""
    return a if condition else b


#: z-y-x Euler angles of a quaternion's components (the one source, airframe.make_euler_from_quaternion)
# (its arc tangents by arithmetic, atan2_arithmetic: the loop over vehicles vectorizes, 1.8x of math.atan2's rate)
_euler_of_quaternion = _scalar(make_euler_from_quaternion(math.sqrt, _scalar(atan2_arithmetic), _select))
_euler_rates = make_kinematics(_scalar)["euler_rates"]


@_inline
def _observe_quaternion(xq, xp, t, nb):
    """The paper state xp (12, nb) and its angles' cos/sin t (6, nb) of quaternion-model states xq (13, nb).

    What the control law sees: position and velocity, the z-y-x Euler angles of the quaternion
    (the one conversion, :func:`ionocraft.model.airframe.make_euler_from_quaternion`) and their rates
    from the body rates (as :func:`ionocraft.model.dynamics.euler_state`; infinite at pitch = +-90
    deg, where only the Euler angles are singular).  The cosines and sines come from the rotation's
    entries (``cos pitch = |(R00, R10)|``, ``R21, R22`` and ``R10, R00`` over it), in a loop with no
    transcendental call that vectorizes, except within 1e-9 of the gimbal lock, where they are
    taken of the angles.
    """
    for b in range(nb):
        qw = xq[6, b]
        qx = xq[7, b]
        qy = xq[8, b]
        qz = xq[9, b]
        inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w = qw * inv
        x = qx * inv
        y = qy * inv
        z = qz * inv
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r10 = 2.0 * (x * y + w * z)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        cp = math.sqrt(r00 * r00 + r10 * r10)
        sp = -2.0 * (x * z - w * y)
        sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
        inv_cp = 1.0 / cp if cp > 1e-9 else 0.0
        t[0, b] = cp
        t[1, b] = sp
        t[2, b] = r22 * inv_cp
        t[3, b] = r21 * inv_cp
        t[4, b] = r00 * inv_cp
        t[5, b] = r10 * inv_cp
    locked = 0              # vehicles at the gimbal lock (a count, not a branch: the loop vectorizes)
    for b in range(nb):
        roll, pitch, yaw = _euler_of_quaternion(xq[6, b], xq[7, b], xq[8, b], xq[9, b])
        xp[6, b] = pitch
        xp[8, b] = roll
        xp[10, b] = yaw
        locked += 0 if t[0, b] > 1e-9 else 1
    # (a loop of its own: a call of cos in the loop above, even one never taken, keeps it scalar: 1.2x)
    for b in range(nb if locked > 0 else 0):
        if not t[0, b] > 1e-9:               # at the gimbal lock: the angles' own cosines and sines
            t[0, b] = math.cos(xp[6, b])
            t[2, b] = math.cos(xp[8, b])
            t[3, b] = math.sin(xp[8, b])
            t[4, b] = math.cos(xp[10, b])
            t[5, b] = math.sin(xp[10, b])
    for b in range(nb):
        pitch_dot, roll_dot, yaw_dot = _euler_rates(t[0, b], t[1, b], t[2, b], t[3, b], xq[10, b], xq[11, b],
                                                    xq[12, b])
        xp[0, b] = xq[0, b]
        xp[1, b] = xq[3, b]
        xp[2, b] = xq[1, b]
        xp[3, b] = xq[4, b]
        xp[4, b] = xq[2, b]
        xp[5, b] = xq[5, b]
        xp[7, b] = pitch_dot
        xp[9, b] = roll_dot
        xp[11, b] = yaw_dot


@_inline
def _normalize_quaternion(x, nb):
    """Rows 6..9 of quaternion-model states scaled to a unit quaternion (after each step)."""
    for b in range(nb):
        inv = 1.0 / math.sqrt(x[6, b] * x[6, b] + x[7, b] * x[7, b] + x[8, b] * x[8, b] + x[9, b] * x[9, b])
        for j in range(6, 10):
            x[j, b] = x[j, b] * inv


@_scalar
def _wrapped(angle):
    """An angle wrapped to [-pi, pi) as NumPy's ``(a + pi) % (2 pi) - pi`` gives it (the records' metrics), by
    floor (which vectorizes): equal for |a| < 3 pi, where the floored difference is exact as fmod's."""
    a = angle + math.pi
    return (a - _TWO_PI * math.floor(a / _TWO_PI)) - math.pi


@_inline
def _accumulate_metrics(xs, spec, acc, active, k, nb):
    """The metrics of :data:`METRIC_ACC_ROWS` at step k of the block's paper states xs (12, nb), in acc (8, nb).

    `spec` (S, nb) is the block's ``Records.metric_spec`` (reference, bands).  Loops with no call but
    floor and sqrt, so that they vectorize; inactive vehicles are left as they are.
    """
    n_norm = (spec.shape[0] - 24) // 13
    for b in range(nb):
        if active[b]:
            e_yaw = abs(_wrapped(xs[10, b] - spec[10, b]))
            attitude = max(abs(xs[6, b]), abs(xs[8, b]))
            acc[0, b] = max(acc[0, b], attitude)
            acc[1, b] = max(acc[1, b], e_yaw)
            outside = 1 if e_yaw > spec[22, b] else 0
            for j in range(10):
                outside += 1 if abs(xs[j, b] - spec[j, b]) > spec[12 + j, b] else 0
            outside += 1 if abs(xs[11, b] - spec[11, b]) > spec[23, b] else 0
            ex = xs[0, b] - spec[0, b]
            ey = xs[2, b] - spec[2, b]
            ez = xs[4, b] - spec[4, b]
            acc[3, b] = ex * ex + ey * ey + ez * ez
            acc[4, b] = e_yaw
            acc[7, b] = k
            acc[5, b] = 1.0 if outside == 0 else 0.0
            acc[2, b] = k if outside > 0 else acc[2, b]
    for g in range(n_norm):
        row = 24 + 13 * g
        for b in range(nb):
            if active[b]:
                total = 0.0
                for j in range(12):
                    e = xs[j, b] - spec[j, b]
                    if j == 10:
                        e = _wrapped(e)
                    total += spec[row + j, b] * e * e
                if math.sqrt(total) > spec[row + 12, b]:
                    acc[5, b] = 0.0
                    acc[2, b] = k


_derivative_paper = _DERIVATIVES[MODEL_CODES["paper"]]
_derivative_rigid = _DERIVATIVES[MODEL_CODES["rigid_body"]]


@_inline
def _derivative(model, x, t, w, p, air, out, nb):
    """out = f(x) for the block with the model chosen at run time (the adaptive path)."""
    if model == 0:
        _derivative_paper(x, t, w, p, air, out, nb)
    else:
        _derivative_rigid(x, t, w, p, air, out, nb)


def _make_control(law):
    """``control(c, schedule, x, t, step, s_row, vid, nb, alloc, fault, err, u_cmd, u_app, lim, w)`` with the law.

    The control law (:mod:`ionocraft.control.law`) for every vehicle of the
    block, then the body wrench.  `c` is the block's
    :class:`~ionocraft.control.law.Controller`, `t` the cos/sin of the angles
    of `x`; `vid` holds the block's global vehicle indices (noise stream, and
    column of a per-vehicle schedule); `step` is the global step (noise
    stream), `s_row` the row of the schedule table.
    """

    def control(c, schedule, x, t, step, s_row, vid, nb, alloc, fault, err, u_cmd, u_app, lim, w):
        law(c, schedule, x, t, step, s_row, vid, nb, err, u_cmd, u_app, lim)
        m = u_app.shape[0]
        for j in range(m):                  # the plant's faults (a thruster off, stuck, weakened)
            for b in range(nb):
                u_app[j, b] = fault[0, j, b] * u_app[j, b] + fault[1, j, b]
        for r in range(6):
            for b in range(nb):
                w[r, b] = 0.0
            for j in range(m):
                for b in range(nb):
                    w[r, b] += alloc[r, j, b] * u_app[j, b]

    return _inline(control)
