"""The simulation kernel's math: the block time loop of N vehicles, written once, and its variants.

Per step and vehicle (the phases of :mod:`ionocraft.simulation.phases`) the
control law of :mod:`ionocraft.control.law` gives the applied thrust, the
allocation the body wrench, and RK4 advances the state of the vehicle's model (paper, rigid_body: 12 rows; quaternion: 13,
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

import numba
import numpy as np

from ..control import registry
from ..control.law import FEATURE_WRENCH, WRENCH_SHIFT, Controller, make_law
from ..control.wrench import make_measure
from .jit import _called, _inline, _named, _rebuilt, _scalar
from .phases import (  # noqa: F401 (the block loop's globals; re-exported to the kernel and the adaptive path)
    _ACTUATION_NAMES,
    _DERIVATIVES,
    BLOCK,
    EXACT_TRIG_EVERY,
    METRIC_ACC_INITIAL,
    METRIC_ACC_ROWS,
    MODEL_CODES,
    STATE_ROWS,
    STOP_ATTITUDE,
    STOP_COMPLETED,
    STOP_NONFINITE,
    Plant,
    Records,
    _accumulate_metrics,
    _air_at,
    _derivative,
    _derivative_quaternion,
    _euler_of_quaternion,
    _make_control,
    _normalize_quaternion,
    _observe_quaternion,
    _trig,
    _trig_shifted,
)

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


#: (law, control, the law's namespace) by (actuation, noise, allocate, integrate, lag), shared by the kernel
#: variants and the adaptive path's functions
_LAWS = {}


def _law_and_control(actuation, noise, allocate, integrate, lag):
    """The law (:func:`ionocraft.control.law.make_law`) with these options fixed, and its control (cached).

    An option given as None is read from the Controller at run time (the general variants).
    """
    key = (actuation, *(None if v is None else bool(v) for v in (noise, allocate, integrate, lag)))
    if key not in _LAWS:
        made = make_law(jit=_inline, scalar_jit=_scalar, actuation=key[0], noise=key[1], allocate=key[2],
                        integrate=key[3], lag=key[4])
        _LAWS[key] = (made.control, _make_control(made.control), made)
    return _LAWS[key]


#: the wrench steps made so far, by (model code, noise)
_WRENCH_STEPS = {}


def _wrench_step(model, noise, sensor_noise):
    """``step(c, schedule, x, k, row, vehicles, nb, xm)`` of the compiled wrench laws, the law chosen at run time.

    The measured state (:func:`ionocraft.control.wrench.make_measure`) of the kernel's states `x` into
    xm (13, nb), then the law whose number (:func:`ionocraft.control.registry.wrench_laws`, from 1) the
    controller's features hold: its module's ``make_kernel_law``, which writes the thrusts of its wrench
    into the block controller's feed-forward row (the compiled law's gain is zero).  Every wrench law is
    in the one variant (a branch on the number): one compilation per model serves them all.
    """
    key = (int(model), None if noise is None else bool(noise))
    if key not in _WRENCH_STEPS:
        laws = [registry.get(name).kernel_law()[0](_called, _scalar) for name in registry.wrench_laws()]
        measure = make_measure(_called, _scalar, sensor_noise, model == MODEL_CODES["quaternion"], key[1])
        dispatch = _law_chain(laws, 1)

        def step(c, schedule, x, k, row, vehicles, nb, xm):
            if (c.features & FEATURE_WRENCH) != 0:           # (always, but in a general variant)
                measure(c, x, k, vehicles, nb, xm)
                dispatch(c.features >> WRENCH_SHIFT, c, schedule, row, k, vehicles, xm, nb)

        _WRENCH_STEPS[key] = _called(step)
    return _WRENCH_STEPS[key]


def _law_chain(laws, number):
    """``dispatch(code, ...)``: laws[0] when code is `number`, else the chain of the rest (the last: else)."""
    first = laws[0]
    if len(laws) == 1:
        def dispatch(code, c, schedule, row, k, vehicles, xm, nb):
            first(c, schedule, row, k, vehicles, xm, nb)
        return _scalar(dispatch)
    rest = _law_chain(laws[1:], number + 1)

    def dispatch(code, c, schedule, row, k, vehicles, xm, nb):
        if code == number:
            first(c, schedule, row, k, vehicles, xm, nb)
        else:
            rest(code, c, schedule, row, k, vehicles, xm, nb)
    return _scalar(dispatch)


#: what a variant of the block loop calls: bound in each variant's own globals (see _make_block_runner)
_variant_control = _variant_derivative = _variant_wrench = None
#: whether the variant flies a compiled wrench law (a compile-time constant of each variant's globals)
_WRENCH = False
#: the variant's state rows and whether its model is the quaternion one (compile-time constants of each
#: variant's own globals; these are the defaults' values)
_NS = 12
_QUAT = False



def _make_block_runner(fixed_nb, model, actuation, noise, allocate=False, integrate=False, lag=False, wrench=False):
    """The block time loop of one variant: block size, model code, actuation name, noise drawn or not.

    `fixed_nb` = 0 compiles for blocks of up to :data:`BLOCK` vehicles; a
    fixed block size (1: one vehicle, the whole of a one-vehicle run) is a
    compile-time constant, so the loops over the block vanish.  The model,
    the actuation, the noise and the allocation are compile-time constants too, so a variant
    compiles only the code it runs (the first simulation after install
    compiles one variant, not all of them).  `wrench`: a compiled wrench law gives the thrust
    command (:func:`_wrench_step`; the law chosen at run time).  `actuation` None makes the model's
    *general* variant: the actuation, noise, allocation, integral action, actuator dynamics and a
    wrench law all read from the Controller at run time (the one-vehicle runs with options,
    :func:`ionocraft.simulation.kernel._single_variant`).
    One source for all variants.
    """
    general = actuation is None
    key = (actuation, noise, allocate, integrate, lag)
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
            xm = np.empty((13, nb))          # the measured state a wrench law sees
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
                        if _WRENCH:
                            _variant_wrench(c, schedule, sx, k, s_row, vid, nb, xm)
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
    name = (f"run_blocks_{fixed_nb or 'n'}_{model_name}_any" if general else
            f"run_blocks_{fixed_nb or 'n'}_{model_name}_{actuation}{'_noise' if noise else ''}"
            f"{'_allocation' if allocate else ''}{'_integral' if integrate else ''}{'_lag' if lag else ''}"
            f"{'_wrench' if wrench else ''}")
    # The variant's law and model are globals of its own namespace, not closure cells: numba's cache
    # keys a closure by the pickles of its cells, and a compiled function pickles differently in every
    # process (the cache would never hit).  The cells left are the integers fixed_nb and block.
    # the block copy and write-back of this variant, with its own compile-time flags
    helpers = {"_COPY_OPTIONS": general or bool(allocate or integrate or lag or wrench), "_NS": STATE_ROWS[model],
               "_QUAT": model == MODEL_CODES["quaternion"], "_WRENCH": general or bool(wrench)}
    helper_ns = dict(globals(), **helpers)

    def variant_of(fn):
        py = fn.py_func
        copy = types.FunctionType(py.__code__, helper_ns, py.__name__, py.__defaults__, py.__closure__)
        return _inline(copy)

    made = _law_and_control(*key)
    wrench_step = _wrench_step(model, noise, made[2].sensor_noise) if (wrench or general) else None
    namespace = dict(globals(), _variant_control=made[1], _variant_derivative=_DERIVATIVES[model],
                     _variant_wrench=wrench_step,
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


def _runner(fixed_nb, model, actuation, noise, allocate=False, integrate=False, lag=False, wrench=False):
    """The compiled block loop of a variant (made on first use; see :func:`_make_block_runner`).

    `actuation` None: the general variant of the model, every option read from the Controller at run time.
    """
    if actuation is None:
        key = (fixed_nb, int(model), None, None, None, None, None, None)
    else:
        key = (fixed_nb, int(model), actuation, bool(noise), bool(allocate), bool(integrate), bool(lag), bool(wrench))
    if key not in _RUNNERS:
        _RUNNERS[key] = _make_block_runner(*key)
    return _RUNNERS[key]
