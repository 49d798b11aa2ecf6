"""The runners of a simulation: the kernel's layout, the fixed-step RK4 in chunks (or step by step under a
feedback evaluated outside the kernel), the adaptive solver, the stop texts.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.law import FEATURE_ALLOCATE, FEATURE_WRENCH, PER_VEHICLE_FIELDS
from ..control.law import controller as make_controller
from ..io.progress import (
    AUTO_SECONDS,
    progress_bar,
)
from ..model.dynamics import euler_state, quaternion_state
from ..model.environment import air_velocity
from ..model.states import (
    N_STATES,
    QUATERNION_STATE_NAMES,
)
from .metrics import accumulate_metrics
from .options import _SCHEDULE_BYTES, ADAPTIVE_EVERY_STEP_LIMIT, adaptive_record_seconds
from .reconfigure import apply_detection


def _set_fault(plant, change):
    """The plant's fault gains and offsets at a change of :func:`ionocraft.model.faults.fault_changes`."""
    vehicles, thrusters, gains, offsets = change
    plant.fault[0, thrusters, vehicles] = gains
    plant.fault[1, thrusters, vehicles] = offsets


def _stop_text(code, t, limits, model="paper"):
    """The stop reason in words; `limits` (pitch, roll) in rad."""
    from .kernel import STOP_ATTITUDE, STOP_NONFINITE

    pitch, roll = limits
    if code == STOP_NONFINITE:
        return f"diverged: non-finite state at t = {t:.4g} s"
    if code == STOP_ATTITUDE:
        if pitch == roll:
            return f"diverged: pitch or roll beyond {math.degrees(pitch):.0f} deg at t = {t:.4g} s"
        if math.isinf(roll) and model == "rigid_body" and pitch == math.pi / 2:
            return f"stopped: pitch reached +-90 deg, where the Euler angles are singular, at t = {t:.4g} s"
        return (f"stopped: pitch beyond {math.degrees(pitch):.0f} deg or roll beyond {math.degrees(roll):.0f} deg "
                f"at t = {t:.4g} s")
    return "completed"


# --------------------------------------------------------------------------- work estimate


#: Arrays of a run's setup that only the kernel layout reads: :func:`_kernel_layout` takes them out of the
#: setup (the result keeps its own copies of what it reports: the plant dict, the reference, the limits),
#: so that their vehicle-first copies do not stay beside the layout's during the run (about 1.2 kB per vehicle:
#: 114 MB of the peak memory of 100,000 vehicles).
_LAID_OUT = ("K", "u_ff", "gain", "act", "noise", "params", "alloc", "alloc_H", "K_integral", "actuator",
             "wrench_gains")


def _kernel_layout(setup, seed, yaw_frame, actuation, model, dt=0.0):
    """The kernel's controller and plant, structure-of-arrays layout (vehicle index last).

    The arrays of :data:`_LAID_OUT` leave `setup` (they are in the layout now).
    """
    from .kernel import MODEL_CODES, Plant

    def last(arr):
        return np.ascontiguousarray(np.moveaxis(arr, 0, -1))

    ctrl = make_controller(setup["K"], setup["u_ff"], setup["lo"], setup["hi"], reference=setup["x_ref"],
                           thrust_gain=setup["gain"], electrics=setup["act"], noise_std=setup["noise"],
                           actuation=actuation, yaw_frame=yaw_frame, seed=seed,
                           allocation_metric=setup.get("alloc_H"), integral_gain=setup.get("K_integral"), dt=dt,
                           actuator=setup.get("actuator"), wrench_gains=setup.get("wrench_gains"),
                           wrench_law=setup.get("wrench_law", 0))
    n, m = setup["lo"].shape
    fault = np.zeros((2, m, n))
    fault[0] = 1.0                          # healthy: gain 1, offset 0 (the faults' changes set it per chunk)
    plant = Plant(model=MODEL_CODES[model], params=last(setup["params"]), alloc=last(setup["alloc"]),
                  wind=last(setup["wind"]), gust=last(setup["gust"]), fault=fault)
    for key in _LAID_OUT:
        setup.pop(key, None)
    return ctrl, plant


#: Open-loop schedules are evaluated this fraction of dt inside each step (start and end stages), so a
#: schedule that jumps at a step boundary (the end of a maneuver) is seen from the correct side.
_INSIDE = 1e-9


def _stage_times(a, b, dt, rows_per_step):
    """Times of the schedule rows of steps a..b: per step its start (1 row), or start, middle, end (3 rows).

    The start of a step is taken just after its time and the end just before
    the next step's, by ``_INSIDE * dt``; the last row is the start of step b.
    """
    k = np.arange(a, b + 1, dtype=float)
    eps = _INSIDE * dt
    if rows_per_step == 1:
        return k * dt + eps
    out = np.empty(3 * (b - a) + 1)
    out[0::3] = k * dt + eps
    out[1::3] = (k[:-1] + 0.5) * dt
    out[2::3] = k[1:] * dt - eps
    return out


def _kernel_state(x0, model):
    """The kernel's initial states (rows, N) of paper states (N, 12): a copy, which the kernel advances in place."""
    return np.array((quaternion_state(x0) if model == "quaternion" else x0).T, order="C")


def _run_rk4(setup, n, m, total, dt, model, hold, seed, yaw_frame, actuation, record_every,
             limits, out_x, out_ucmd, out_uapp, progress, expected, out_attitude=None, metric_acc=None):
    """The run in kernel calls (progress chunks, waypoints' segments, or step by step under a feedback).

    `metric_acc` (N, 8) receives the metrics taken at every step (``Records.metric_acc``), measured
    against ``setup["metric_spec"]``.
    """
    from .kernel import EXACT_TRIG_EVERY, METRIC_ACC_INITIAL, Records, simulate_kernel

    ctrl, plant = _kernel_layout(setup, seed, yaw_frame, actuation, model, dt)
    no_schedule = np.zeros((0, m, 1))
    state = _kernel_state(setup["x0"], model)
    out = Records(states=out_x, thrust_commanded=out_ucmd, thrust_applied=out_uapp,
                  saturated_steps=np.zeros((n, m), dtype=np.int64), saturated_any_steps=np.zeros(n, dtype=np.int64),
                  steps_done=np.zeros(n, dtype=np.int64), stop_code=np.zeros(n, dtype=np.int64),
                  attitude=np.zeros((n, 0, 7)) if out_attitude is None else out_attitude,
                  metric_spec=setup["metric_spec"],
                  metric_acc=np.tile(np.array(METRIC_ACC_INITIAL), (n, 1)) if metric_acc is None else metric_acc)
    show = progress if progress is not None else expected > AUTO_SECONDS
    schedule = setup["schedule"]
    # chunks (for the progress bar, and to bound the schedule tables) start at multiples of the
    # exact-trig period, so results do not depend on the chunking
    chunk = max(EXACT_TRIG_EVERY, -(-total // 50 // EXACT_TRIG_EVERY) * EXACT_TRIG_EVERY) if show else total
    rows_per_step = 3 if hold == 1 else 1
    pitch_limit, roll_limit = limits
    state_input = None if schedule is None else schedule.state_input
    waypoints = setup.get("waypoints")
    # the faults' changes by step: the plant's gains and offsets switch between kernel calls
    fault_at = {change[0]: change[1:] for change in setup.get("fault_changes", ())}
    # and the detections of lost thrusters: the controller switches between kernel calls too
    detect_at = {d.step: d for d in setup.get("detections", ())}
    if state_input is not None:
        # a thrust function of the state: one kernel step at a time, its row from the step's starting state
        with progress_bar(total, "simulating", unit="step", show=show) as bar:
            for a in range(total + 1):
                if a in fault_at:
                    _set_fault(plant, fault_at[a])
                if a in detect_at:
                    apply_detection(ctrl, schedule, detect_at[a], actuation)
                if waypoints is not None:
                    ref = waypoints.reference_at(a * dt + _INSIDE * dt)
                    ctrl.x_ref[:] = ref[:, None]
                    if hasattr(schedule, "reference"):      # a feedback controller's own reference
                        schedule.reference = np.broadcast_to(ref, (n, N_STATES))
                table = schedule.state_table(a * dt, state)
                simulate_kernel(state, ctrl, table, plant, out, step0=a, n_steps=1 if a < total else 0,
                                total_steps=total, dt=dt, hold=hold, record_every=record_every,
                                pitch_limit=pitch_limit, roll_limit=roll_limit, stepped=True)
                if a < total:
                    bar.update(1)
        return out.saturated_steps, out.saturated_any_steps, out.steps_done, out.stop_code
    if schedule is not None:
        max_rows = _SCHEDULE_BYTES / (8 * m * schedule.width)
        chunk = min(chunk, max(EXACT_TRIG_EVERY, int(max_rows / rows_per_step) // EXACT_TRIG_EVERY * EXACT_TRIG_EVERY))
    chunk = max(int(chunk), 1)
    starts = set(range(0, total, chunk))
    if waypoints is not None:
        starts.update(waypoints.steps(dt, total))      # the reference changes between kernel calls
    starts.update(a for a in [*fault_at, *detect_at] if a < total)    # so does a fault, and its detection
    starts = sorted(starts)
    with progress_bar(total, "simulating", unit="step", show=show) as bar:
        for a, b in zip(starts, starts[1:] + [total]):
            if waypoints is not None:
                ctrl.x_ref[:] = waypoints.reference_at(a * dt + _INSIDE * dt)[:, None]
            if a in fault_at:
                _set_fault(plant, fault_at[a])
            if a in detect_at:
                apply_detection(ctrl, schedule, detect_at[a], actuation)
            table = no_schedule if schedule is None else schedule.table(_stage_times(a, b, dt, rows_per_step))
            simulate_kernel(state, ctrl, table, plant, out, step0=a, n_steps=b - a, total_steps=total, dt=dt,
                            hold=hold, record_every=record_every, pitch_limit=pitch_limit, roll_limit=roll_limit)
            bar.update(b - a)
    return out.saturated_steps, out.saturated_any_steps, out.steps_done, out.stop_code


#: Steps of dt sampled from the adaptive method's dense output at once (arrays of steps x vehicles x states).
_SAMPLE_STEPS = 256


def _run_adaptive(setup, n, m, total, dt, model, seed, yaw_frame, actuation, record_every,
                  limits, out_x, out_ucmd, out_uapp, rtol, atol, progress, expected, out_attitude=None,
                  metric_acc=None):
    """One solve_ivp over the whole horizon (restarted only when a vehicle diverges).

    The quaternion model's states (13 per vehicle) are recorded as paper states in `out_x` and as
    quaternion and body rates in `out_attitude`.  The solver's dense output is sampled at every step
    of dt, whatever is recorded: the metrics (into `metric_acc`, measured against
    ``setup["metric_spec"]``) and the saturated steps are taken there.
    """
    from scipy.integrate import solve_ivp

    from .kernel import STOP_ATTITUDE, STOP_NONFINITE, adaptive_functions

    quaternion = model == "quaternion"
    ns = len(QUATERNION_STATE_NAMES) if quaternion else N_STATES
    ctrl, plant = _kernel_layout(setup, seed, yaw_frame, actuation, model)
    closed_loop_rhs, closed_loop_thrust = adaptive_functions(bool(ctrl.features & FEATURE_ALLOCATE), actuation,
                                                             bool(ctrl.has_noise), quaternion,
                                                             wrench=bool(ctrl.features & FEATURE_WRENCH))

    def paper(x):
        """Paper states (..., 12) of the solver's states (..., ns)."""
        return euler_state(x) if quaternion else x
    no_schedule = np.zeros((0, m, 1))
    schedule = setup["schedule"]
    stop_code = np.zeros(n, dtype=np.int64)
    run_time = np.full(n, total * dt)
    t_end = total * dt
    rec_times = np.arange(total // record_every + 1) * record_every * dt
    show = progress if progress is not None else expected > AUTO_SECONDS

    def subset(idx):
        """The controller and plant of vehicles idx (contiguous copies)."""
        pick = {name: np.ascontiguousarray(getattr(ctrl, name)[..., idx]) for name in PER_VEHICLE_FIELDS}
        return (ctrl._replace(**pick),
                plant._replace(params=np.ascontiguousarray(plant.params[:, idx]),
                               wind=np.ascontiguousarray(plant.wind[:, idx]),
                               gust=np.ascontiguousarray(plant.gust[:, idx]),
                               fault=np.ascontiguousarray(plant.fault[..., idx]),
                               alloc=np.ascontiguousarray(plant.alloc[..., idx])))

    gusty = bool(np.any(plant.gust[4] > 0))
    # where the gust starts and ends (its second derivative jumps there): segment edges too
    gust_edges = [e for s_, d_ in zip(plant.gust[3], plant.gust[4]) if d_ > 0 for e in (s_, s_ + d_)]
    breaks = sorted({b for b in [*(schedule.breaks if schedule is not None else []), *gust_edges]
                     if 0 < b < t_end})
    edges = [0.0, *breaks, t_end]

    def schedule_at(t, lo=0.0, hi=t_end):
        """The schedule at t, taken inside the segment [lo, hi] (a jump at its ends is seen from inside)."""
        if schedule is None:
            return no_schedule
        eps = _INSIDE * (hi - lo)
        return schedule.table([min(max(t, lo + eps), hi - eps)])

    bound = np.array(limits, dtype=float)           # |pitch|, |roll| limits (rad)
    checked = np.isfinite(bound)

    def margin(x):
        """Per vehicle: the smallest distance (rad) of |pitch|, |roll| below their limits."""
        return np.min(bound[checked] - np.abs(paper(x)[:, [6, 8]][:, checked]), axis=1)

    active = np.arange(n)
    x_start = np.ascontiguousarray(_kernel_state(setup["x0"], model).T)
    t_start = 0.0
    sat_count = np.zeros((n, m))
    sat_any = np.zeros(n)
    spec = setup["metric_spec"]
    next_step = [0]                 # the first step of dt not yet sampled
    # every step of dt (metrics, saturated steps), unless there are too many: then the records' steps
    stride = 1 if total <= ADAPTIVE_EVERY_STEP_LIMIT else record_every

    def sample(sol, idx, sub_ctrl, t_hi):
        """The dense output at every step of dt up to t_hi: metrics, and the limits acting (steps < total)."""
        k_lo = -(-next_step[0] // stride) * stride
        k_hi = min(total, int(math.floor(t_hi / dt * (1 + 1e-12) + 1e-9)))
        for a in range(k_lo, k_hi + 1, _SAMPLE_STEPS * stride):
            ks = np.arange(a, min(a + _SAMPLE_STEPS * stride, k_hi + 1), stride)
            if not ks.size:
                continue
            ys = sol.sol(np.minimum(ks * dt, t_hi)).T.reshape(ks.size, idx.size, ns)
            xs = paper(ys)
            if metric_acc is not None:
                sub = metric_acc[idx]
                accumulate_metrics(sub, xs, ks, spec[idx], ys[..., 6:10] if quaternion else None)
                metric_acc[idx] = sub
            if stride > 1:
                continue                # the saturated steps come from the records then
            ucmd = np.empty((m, idx.size))
            uapp = np.empty((m, idx.size))
            for i, k in enumerate(ks):
                lim = np.zeros((m, idx.size), dtype=np.int64)
                closed_loop_thrust(np.ascontiguousarray(xs[i].T), int(k), 0, sub_ctrl, schedule_at(k * dt),
                                   idx.astype(np.int64), ucmd, uapp, lim)
                if k % record_every == 0:           # the records' thrusts too
                    out_ucmd[idx, k // record_every] = ucmd.T
                    out_uapp[idx, k // record_every] = uapp.T
                if k < total:
                    sat_count[idx] += lim.T
                    sat_any[idx] += lim.sum(axis=0) > 0
        next_step[0] = k_hi + 1
    with progress_bar(total, "simulating (adaptive)", unit="step", show=show) as bar:
        while active.size and t_start < t_end:
            idx = active
            sub_ctrl, sub_plant = subset(idx)
            seg_lo = max(e for e in edges if e <= t_start)
            seg_hi = min(e for e in edges if e > t_start)

            def rhs(t, y, idx=idx, sub_ctrl=sub_ctrl, sub_plant=sub_plant, seg=(seg_lo, seg_hi)):
                out = np.empty((ns, idx.size))
                at_t = sub_plant if not gusty else sub_plant._replace(
                    wind=np.ascontiguousarray(air_velocity(sub_plant.wind, sub_plant.gust, t)))
                closed_loop_rhs(np.ascontiguousarray(y.reshape(idx.size, ns).T), min(int(t / dt), total), 0,
                                sub_ctrl, schedule_at(t, *seg), at_t, idx.astype(np.int64),
                                out)
                done = min(int(t / dt), total)
                if done > bar.n:
                    bar.update(done - bar.n)
                return out.T.ravel()

            def attitude(t, y, idx=idx):
                return float(np.min(margin(y.reshape(idx.size, ns))))

            attitude.terminal = True
            slack = 1e-9 * record_every * dt
            in_seg = np.flatnonzero((rec_times >= t_start - slack) & (rec_times <= seg_hi + slack))
            t_eval = np.unique(np.clip(np.append(rec_times[in_seg], seg_hi), t_start, seg_hi))
            sol = solve_ivp(rhs, (t_start, seg_hi), x_start[idx].ravel(), method="DOP853", t_eval=t_eval,
                            rtol=rtol, atol=atol, events=attitude if checked.any() else None, dense_output=True)
            if sol.status >= 0:
                t_reached = float(sol.t_events[0][0]) if sol.status == 1 and sol.t_events[0].size else seg_hi
                sample(sol, idx, subset(idx)[0], t_reached)
            ys = sol.y.T.reshape(-1, idx.size, ns)
            rec_index = np.round(sol.t / (record_every * dt)).astype(int)
            is_record = np.abs(sol.t - rec_times[np.minimum(rec_index, rec_times.size - 1)]) <= slack
            out_x[np.ix_(idx, rec_index[is_record])] = np.transpose(paper(ys[is_record]), (1, 0, 2))
            if quaternion:
                att = np.array(ys[is_record][..., 6:13])
                att[..., :4] /= np.linalg.norm(att[..., :4], axis=-1, keepdims=True)
                out_attitude[np.ix_(idx, rec_index[is_record])] = np.transpose(att, (1, 0, 2))
            if sol.status == 1 and sol.t_events[0].size:
                t_hit = float(sol.t_events[0][0])
                x_hit = sol.y_events[0][0].reshape(idx.size, ns)
                left = margin(x_hit)
                bad = left <= 1e-9 * bound[checked].min()
                if not bad.any():
                    bad = left == left.min()
                stop_code[idx[bad]] = STOP_ATTITUDE
                run_time[idx[bad]] = t_hit
                x_start[idx] = x_hit
                t_start = t_hit
                active = idx[~bad]
                continue
            if sol.status < 0:
                stop_code[idx] = STOP_NONFINITE
                run_time[idx] = float(sol.t[-1]) if sol.t.size else t_start
                break
            x_start[idx] = sol.y[:, -1].reshape(idx.size, ns)
            t_start = seg_hi
        if total > bar.n:
            bar.update(total - bar.n)
    # Thrusts at the record times, from the recorded states (same law; schedule at the record time), when the
    # steps were not all sampled (a run of more than ADAPTIVE_EVERY_STEP_LIMIT steps)
    finite = np.all(np.isfinite(out_x), axis=2)         # (vehicles, records)
    every = np.arange(n)
    whole = subset(every)[0]                            # the usual case: made once, not once per record
    # a law call per record, in Python: the records' own bar when they take a while (estimate_work counts them)
    show_records = progress if progress is not None else adaptive_record_seconds(n, rec_times.size) > AUTO_SECONDS
    with progress_bar(rec_times.size, "thrusts at the records (adaptive)", unit="record",
                      show=show_records and stride > 1) as bar:
        for r, t in enumerate(rec_times if stride > 1 else ()):
            if r % 1000 == 999:
                bar.update(1000)
            ids = every if finite[:, r].all() else np.flatnonzero(finite[:, r])
            if not ids.size:
                continue
            sub_ctrl = whole if ids is every else subset(ids)[0]
            ucmd = np.empty((m, ids.size))
            uapp = np.empty((m, ids.size))
            lim = np.zeros((m, ids.size), dtype=np.int64)
            closed_loop_thrust(np.ascontiguousarray(out_x[ids, r].T), min(int(round(t / dt)), total), 0,
                               sub_ctrl, schedule_at(t), ids.astype(np.int64), ucmd, uapp, lim)
            out_ucmd[ids, r] = ucmd.T
            out_uapp[ids, r] = uapp.T
            if r < len(rec_times) - 1 and stride > 1:        # a run too long to sample every step
                sat_count[ids] += lim.T * record_every
                sat_any[ids] += (lim.sum(axis=0) > 0) * record_every
        bar.update(rec_times.size - bar.n)
    return sat_count, sat_any, run_time, stop_code, stride
