"""The simulation kernel's math: the block time loop of N vehicles, written once, and its variants.

Per step and vehicle the control law of :mod:`ionocraft.control.law` gives
the applied thrust, the allocation the body wrench, and RK4 advances the
state of the vehicle's model (paper, rigid_body: 12 rows; quaternion: 13,
the law seeing its paper state), all as loops over the block's vehicles
(vehicle index last) that the compiler vectorizes.  :func:`_make_block_runner`
makes a variant (block size, model, actuation, noise, allocation, integral
action, actuator dynamics fixed at compile time), :func:`_runner` caches
them; :func:`adaptive_functions` gives the closed-loop right-hand side of
the adaptive path.  How they are compiled is :mod:`ionocraft.simulation.jit`,
when and how a run calls them :mod:`ionocraft.simulation.kernel`.
"""

from __future__ import annotations

import math
import types
from collections import namedtuple

import numba
import numpy as np

from ..control.law import (
    ACTUATION_CODES,
    Controller,
    make_law,
)
from ..model.airframe import atan2_arithmetic, make_euler_from_quaternion, make_kinematics
from ..model.dynamics import PARAMETER_ARGS, _make_models
from ..model.environment import gust_factor
from .jit import _inline, _named, _rebuilt, _scalar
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



# --------------------------------------------------------------------------- kernels

@_inline
def _columns2(src, v0, nb):
    """A contiguous copy of columns v0 .. v0+nb-1 of a 2-d array (explicit loops: no NumPy call to compile)."""
    out = np.empty((src.shape[0], nb))
    for i in range(src.shape[0]):
        for b in range(nb):
            out[i, b] = src[i, v0 + b]
    return out


@_inline
def _columns3(src, v0, nb):
    """A contiguous copy of the last-axis entries v0 .. v0+nb-1 of a 3-d array."""
    out = np.empty((src.shape[0], src.shape[1], nb))
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            for b in range(nb):
                out[i, j, b] = src[i, j, v0 + b]
    return out


#: Whether a variant's blocks copy (and write back) the controller's options (allocation, integral action,
#: actuator dynamics): a global of each variant's own namespace (a compile-time constant; a variant without
#: them passes the caller's arrays, which its law never reads, and compiles no copy loops).
_COPY_OPTIONS = False


@_inline
def _block_controller(c, v0, nb):
    """Contiguous copies of vehicles v0 .. v0+nb-1 of the controller (unit stride over vehicles)."""
    options = c.options
    memory_step = c.memory_step
    if _COPY_OPTIONS:
        options = _columns2(c.options, v0, nb)
        memory_step = np.empty((2, nb), dtype=np.int64)
        for i in range(2):
            for b in range(nb):
                memory_step[i, b] = c.memory_step[i, v0 + b]
    return Controller(
        x_ref=_columns2(c.x_ref, v0, nb), K=_columns3(c.K, v0, nb), feed_forward=_columns2(c.feed_forward, v0, nb),
        min_thrust=_columns2(c.min_thrust, v0, nb), max_thrust=_columns2(c.max_thrust, v0, nb),
        thrust_gain=_columns2(c.thrust_gain, v0, nb), electrics=_columns3(c.electrics, v0, nb),
        noise_std=_columns2(c.noise_std, v0, nb), actuation=c.actuation, yaw_frame=c.yaw_frame,
        has_noise=c.has_noise, seed=c.seed, options=options, memory_step=memory_step, features=c.features,
        integral_dt=c.integral_dt)


@_inline
def _write_back(c, ctrl, v0, nb):
    """The block's controller memory (integrals, actuator states: all its options) back into the caller's."""
    if _COPY_OPTIONS:
        opt = c.options
        opt_all = ctrl.options
        steps = c.memory_step
        steps_all = ctrl.memory_step
        for i in range(opt.shape[0]):
            for b in range(nb):
                opt_all[i, v0 + b] = opt[i, b]
        for i in range(2):
            for b in range(nb):
                steps_all[i, v0 + b] = steps[i, b]


#: (law, control) by (actuation, noise, allocate, integrate, lag), shared by the kernel variants and the
#: adaptive path's functions
_LAWS = {}


def _law_and_control(actuation, noise, allocate, integrate, lag):
    """The law (:func:`ionocraft.control.law.make_law`) with these options fixed, and its control (cached)."""
    key = (actuation, bool(noise), bool(allocate), bool(integrate), bool(lag))
    if key not in _LAWS:
        law = make_law(jit=_inline, scalar_jit=_scalar, actuation=actuation, noise=bool(noise),
                       allocate=bool(allocate), integrate=bool(integrate), lag=bool(lag)).control
        _LAWS[key] = (law, _make_control(law))
    return _LAWS[key]


#: what a variant of the block loop calls: bound in each variant's own globals (see _make_block_runner)
_variant_control = _variant_derivative = None
#: the variant's state rows and whether its model is the quaternion one (compile-time constants of each
#: variant's own globals; these are the defaults' values)
_NS = 12
_QUAT = False



def _make_block_runner(fixed_nb, model, actuation, noise, allocate=False, integrate=False, lag=False):
    """The block time loop of one variant: block size, model code, actuation name, noise drawn or not.

    `fixed_nb` = 0 compiles for blocks of up to :data:`BLOCK` vehicles; a
    fixed block size (1: one vehicle, the whole of a one-vehicle run) is a
    compile-time constant, so the loops over the block vanish.  The model,
    the actuation, the noise and the allocation are compile-time constants too, so a variant
    compiles only the code it runs (the first simulation after install
    compiles one variant, not all of them).  One source for all variants.
    """
    key = (actuation, bool(noise), bool(allocate), bool(integrate), bool(lag))
    block = fixed_nb if fixed_nb > 0 else BLOCK

    def run_blocks(first, stride, vehicle_offset, state, ctrl, schedule, plant, out, step0, n_steps, total_steps,
                   dt, hold, record_every, pitch_limit, roll_limit):
        """The time loop of blocks first, first + stride, ... (see :func:`simulate_kernel`).

        `vehicle_offset` is added to the vehicle indices that select the noise
        stream and the schedule column (the global index of vehicle 0 here).
        """
        n_vehicles = state.shape[1]
        for blk in range(first, (n_vehicles + block - 1) // block, stride):
            v0 = blk * block
            v1 = min(n_vehicles, v0 + block)
            nb = fixed_nb if fixed_nb > 0 else v1 - v0
            m = ctrl.feed_forward.shape[0]
            # fields read once (a tuple field read inside a compiled loop counts references per iteration)
            out_x = out.states
            out_att = out.attitude
            out_ucmd = out.thrust_commanded
            out_uapp = out.thrust_applied
            sat_count = out.saturated_steps
            sat_any = out.saturated_any_steps
            steps_done = out.steps_done
            stop_code = out.stop_code
            active = np.empty(nb, dtype=np.bool_)
            n_active = 0
            for b in range(nb):
                active[b] = stop_code[v0 + b] == 0
                n_active += 1 if active[b] else 0
            if n_active == 0:
                continue
            # contiguous copies of the block (unit stride over vehicles: vectorizable loops)
            if fixed_nb == 1:
                c = ctrl                    # one vehicle, the caller's contiguous arrays
            else:
                c = _block_controller(ctrl, v0, nb)
            xr = c.x_ref
            if fixed_nb == 1:
                p = plant.params
                al = plant.alloc
                air = plant.wind
                gu = plant.gust
                fa = plant.fault
            else:
                p = _columns2(plant.params, v0, nb)
                al = _columns3(plant.alloc, v0, nb)
                air = _columns2(plant.wind, v0, nb)
                gu = _columns2(plant.gust, v0, nb)
                fa = _columns3(plant.fault, v0, nb)
            spec_all = out.metric_spec
            acc_all = out.metric_acc
            spec = np.empty((spec_all.shape[1], nb))
            for i in range(spec_all.shape[1]):
                for b in range(nb):
                    spec[i, b] = spec_all[v0 + b, i]
            acc = np.empty((8, nb))
            for i in range(8):
                for b in range(nb):
                    acc[i, b] = acc_all[v0 + b, i]
            gusty = False
            for b in range(nb):
                if gu[4, b] > 0.0:
                    gusty = True
            # the air's velocity at the stage's time: the steady wind, plus the gust's share when there is one
            # (one call of the derivative below, so numba inlines the model's code once per variant)
            air_t = np.empty((3, nb))
            for j in range(3):
                for b in range(nb):
                    air_t[j, b] = air[j, b]
            # explicit loops, not NumPy calls: each NumPy function is one more compilation on first use
            ns = _NS
            x = np.empty((ns, nb))
            for j in range(ns):
                for b in range(nb):
                    x[j, b] = state[j, v0 + b]
            vid = np.empty(nb, dtype=np.int64)
            for b in range(nb):
                vid[b] = v0 + b + vehicle_offset
            x_prev = np.empty((ns, nb))
            xt = np.empty((ns, nb))
            xp = np.empty((12, nb))          # the paper state the law sees (quaternion model)
            t0 = np.empty((6, nb))
            t_prev = np.empty((6, nb))
            tt = np.empty((6, nb))
            kk = np.empty((4, ns, nb))
            err = np.empty((12, nb))
            u_cmd = np.empty((m, nb))
            u_app = np.empty((m, nb))
            lim = np.empty((m, nb), dtype=np.int64)
            for j in range(m):
                for b in range(nb):
                    lim[j, b] = 0
            w = np.empty((6, nb))
            half = 0.5 * dt
            sixth = dt / 6.0
            if not _QUAT:
                _trig(x, t0, nb)
            checking = pitch_limit < math.inf or roll_limit < math.inf
            last = min(step0 + n_steps, total_steps)
            for k in range(step0, last + 1):
                # RK4 stages; the control is evaluated at stage 0 (and held over the step)
                # or at every stage (hold == 1).  One copy of each phase in the compiled code.
                finished = False
                for stage in range(4):
                    if hold == 1:
                        s_row = 3 * (k - step0) + (stage + 1) // 2      # stages 0, 1, 2, 3 -> +0, +1, +1, +2
                    else:
                        s_row = k - step0
                    if stage == 0:
                        sx = x
                        st = t0
                    else:
                        h = dt if stage == 3 else half
                        prev = kk[stage - 1]
                        for j in range(ns):
                            for b in range(nb):
                                xt[j, b] = x[j, b] + h * prev[j, b]
                        if not _QUAT:
                            _trig_shifted(x, t0, xt, tt, nb)
                        sx = xt
                        st = tt
                    if stage == 0 or hold == 1:
                        if _QUAT:
                            _observe_quaternion(sx, xp, st, nb)
                            _variant_control(c, schedule, xp, st, k, s_row, vid, nb, al, fa, err, u_cmd, u_app, lim, w)
                        else:
                            _variant_control(c, schedule, sx, st, k, s_row, vid, nb, al, fa, err, u_cmd, u_app, lim, w)
                    if stage == 0:
                        if _QUAT:
                            _accumulate_metrics(xp, spec, acc, active, k, nb)
                            for b in range(nb):
                                if active[b]:
                                    qw = x[6, b]
                                    qx = x[7, b]
                                    qy = x[8, b]
                                    qz = x[9, b]
                                    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy) / (qw * qw + qx * qx + qy * qy + qz * qz)
                                    acc[6, b] = min(acc[6, b], cos_tilt)
                        else:
                            _accumulate_metrics(x, spec, acc, active, k, nb)
                        if k % record_every == 0:
                            r = k // record_every
                            for b in range(nb):
                                if active[b]:
                                    if _QUAT:
                                        for j in range(12):
                                            out_x[v0 + b, r, j] = xp[j, b]
                                        for j in range(7):
                                            out_att[v0 + b, r, j] = x[6 + j, b]
                                    else:
                                        for j in range(12):
                                            out_x[v0 + b, r, j] = x[j, b]
                                    for j in range(m):
                                        out_ucmd[v0 + b, r, j] = u_cmd[j, b]
                                        out_uapp[v0 + b, r, j] = u_app[j, b]
                        if k == last:
                            finished = True
                            break
                        for b in range(nb):
                            if active[b]:
                                any_lim = 0
                                for j in range(m):
                                    sat_count[v0 + b, j] += lim[j, b]
                                    any_lim += lim[j, b]
                                if any_lim > 0:
                                    sat_any[v0 + b] += 1
                    if gusty:
                        _air_at(air, gu, k * dt + (0.0 if stage == 0 else (dt if stage == 3 else half)), air_t, nb)
                    _variant_derivative(sx, st, w, p, air_t, kk[stage], nb)
                if finished:
                    break
                k1 = kk[0]
                k2 = kk[1]
                k3 = kk[2]
                k4 = kk[3]
                for j in range(ns):
                    for b in range(nb):
                        x_prev[j, b] = x[j, b]
                        x[j, b] = x[j, b] + sixth * (k1[j, b] + 2.0 * k2[j, b] + 2.0 * k3[j, b] + k4[j, b])
                if _QUAT:
                    _normalize_quaternion(x, nb)
                elif (k + 1) % EXACT_TRIG_EVERY == 0:
                    _trig(x, t0, nb)
                else:
                    for j in range(6):
                        for b in range(nb):
                            t_prev[j, b] = t0[j, b]
                    _trig_shifted(x_prev, t_prev, x, t0, nb)
                # divergence: stop the vehicle, keep its last finite state, park it at its reference
                for b in range(nb):
                    if not active[b]:
                        continue
                    steps_done[v0 + b] = k + 1
                    finite = True
                    for j in range(ns):
                        if not math.isfinite(x[j, b]):
                            finite = False
                    code = 0
                    if not finite:
                        code = STOP_NONFINITE
                    elif _QUAT:
                        if checking:
                            roll_b, pitch_b, _ = _euler_of_quaternion(x[6, b], x[7, b], x[8, b], x[9, b])
                            if abs(pitch_b) > pitch_limit or abs(roll_b) > roll_limit:
                                code = STOP_ATTITUDE
                    elif abs(x[6, b]) > pitch_limit or abs(x[8, b]) > roll_limit:
                        code = STOP_ATTITUDE
                    if code != 0:
                        stop_code[v0 + b] = code
                        active[b] = False
                        n_active -= 1
                        for j in range(ns):
                            state[j, v0 + b] = x_prev[j, b] if not finite else x[j, b]
                        if _QUAT:
                            # parked at the reference position, level at the reference yaw, at rest
                            for j in range(3):
                                x[j, b] = xr[2 * j, b]
                                x[3 + j, b] = 0.0
                                x[10 + j, b] = 0.0
                            x[6, b] = math.cos(0.5 * xr[10, b])
                            x[7, b] = 0.0
                            x[8, b] = 0.0
                            x[9, b] = math.sin(0.5 * xr[10, b])
                        else:
                            for j in range(12):
                                x[j, b] = xr[j, b]
                            for j in range(6):
                                t0[j, b] = 1.0 if j % 2 == 0 else 0.0
                            t0[4, b] = math.cos(x[10, b])
                            t0[5, b] = math.sin(x[10, b])
                if n_active == 0:
                    break
            for b in range(nb):
                if active[b]:
                    for j in range(ns):
                        state[j, v0 + b] = x[j, b]
            for i in range(8):
                for b in range(nb):
                    acc_all[v0 + b, i] = acc[i, b]
            if fixed_nb != 1:
                _write_back(c, ctrl, v0, nb)      # (one vehicle: c is the caller's controller itself)

    model_name = {v: k for k, v in MODEL_CODES.items()}[model]
    # a name per variant: numba's cache keeps one index file per name
    name = (f"run_blocks_{fixed_nb or 'n'}_{model_name}_{actuation}{'_noise' if noise else ''}"
            f"{'_allocation' if allocate else ''}{'_integral' if integrate else ''}{'_lag' if lag else ''}")
    # The variant's law and model are globals of its own namespace, not closure cells: numba's cache
    # keys a closure by the pickles of its cells, and a compiled function pickles differently in every
    # process (the cache would never hit).  The cells left are the integers fixed_nb and block.
    # the block copy and write-back of this variant, with its own compile-time flags
    helpers = {"_COPY_OPTIONS": bool(allocate or integrate or lag), "_NS": STATE_ROWS[model],
               "_QUAT": model == MODEL_CODES["quaternion"]}
    helper_ns = dict(globals(), **helpers)

    def variant_of(fn):
        py = fn.py_func
        copy = types.FunctionType(py.__code__, helper_ns, py.__name__, py.__defaults__, py.__closure__)
        return _inline(copy)

    namespace = dict(globals(), _variant_control=_law_and_control(*key)[1], _variant_derivative=_DERIVATIVES[model],
                     _block_controller=variant_of(_block_controller), _write_back=variant_of(_write_back), **helpers)
    fn = types.FunctionType(run_blocks.__code__, namespace, name, run_blocks.__defaults__, run_blocks.__closure__)
    fn.__doc__ = run_blocks.__doc__
    if fixed_nb == 1:
        # One vehicle: the helpers compiled as functions of their own that LLVM inlines, instead of
        # numba's inlining of their IR (which copies it per call): the first simulation after install
        # compiles in 5.1 s instead of 6.2 here, and runs as fast (3.4 M steps/s).  The blocks keep
        # numba's inlining, under which their loops vectorize (22 M vehicle-steps/s; 14 M with LLVM's).
        fn = _rebuilt(fn, _scalar, _FORCEINLINE_MEMO)
    # error_model="numpy": a float division by zero gives inf/nan instead of raising; Python's check is
    # an early exit of every loop that divides (the model's / mass, / inertia), which keeps it scalar
    return numba.njit(cache=True, nogil=True, error_model="numpy")(_named(fn, name))


_RUNNERS = {}
#: the one-vehicle variants' helpers made so far (:func:`_scalar`, shared by the variants of this process:
#: see _rebuilt)
_FORCEINLINE_MEMO = {}


def _runner(fixed_nb, model, actuation, noise, allocate=False, integrate=False, lag=False):
    """The compiled block loop of a variant (made on first use; see :func:`_make_block_runner`)."""
    key = (fixed_nb, int(model), actuation, bool(noise), bool(allocate), bool(integrate), bool(lag))
    if key not in _RUNNERS:
        _RUNNERS[key] = _make_block_runner(*key)
    return _RUNNERS[key]
