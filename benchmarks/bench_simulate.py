"""Speed of the closed-loop simulator against baselines measured in the same run.

Scenario: hover recovery of paper-ehdav (12 states, LQR at hover, thrusts
clipped to [0, max], 1 ms step, 10 s).  Prints each figure and each ratio
on its own line; the last line is one JSON object.

    python benchmarks/bench_simulate.py            # full run (about a minute)
    python benchmarks/bench_simulate.py --quick    # smaller baselines, same figures
    python benchmarks/bench_simulate.py --memory   # peak memory of 100,000 vehicles (about a minute) only

Baselines (all written here in plain NumPy/SciPy):

* ``control.input_output_response`` of the closed loop as a ``control.nlsys``
  (continuous control law), output every 1 ms;
* ``scipy.integrate.solve_ivp`` (RK45) of the same closed loop, output every 1 ms;
* a NumPy RK4 vectorized over N = 10,000 vehicles, control held over each
  1 ms step: the same algorithm as ours, so it also checks agreement;
* a straightforward numba RK4 of the same closed loop for one vehicle
  (arrays and NumPy expressions inside ``numba.njit``; kernel time only,
  while ours is timed as the whole ``simulate`` call);
* for the quaternion model, the rigid_body model in the same run (N = 10,000,
  same loop; target: rigid_body at most 1.3 times as fast);
* for the constrained allocation (``controller="lqr-allocation"``), our own
  clipping LQR in the same run: N = 10,000 on the same hover recovery, and
  on a yaw step at thrust-to-weight 1.5 with 5 % thrust and mass errors,
  where the commands leave the limits (target: >= 50 % of the LQR's rate);
* for the compiled wrench laws (``geometric``, ``cascaded``), their own NumPy
  forms (once per step outside the kernel, the tests' reference) and the
  lqr-allocation law in the same run: quaternion model, N = 2,000.

``--memory`` runs ``ionocraft simulate`` of N = 100,000 vehicles for 10 s
(hover recovery, 5 % mass spread, records every 100 steps) as a process
of its own and reports its peak resident memory (the kernel's maximum
resident set size), against the 2 GB target and against the records the
result must hold (N x 101 samples x 20 float64: 1.6 GB), the baseline
nothing can go below.

Single-vehicle "steps" are output steps of 1 ms (10,000 for 10 s).  The
NumPy RK4 is timed on the first 2 s (``--quick``: 0.5 s) and its rate,
which does not depend on the horizon, is reported.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

from ionocraft.control.lqr import hover_lqr
from ionocraft.model.dynamics import state_derivative
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import get_scenario, simulate

DT = 1e-3
DURATION = 10.0
N_BATCH = 10_000


def closed_loop_numpy(vehicle, ctrl, x_ref):
    """The closed loop in straightforward NumPy: LQR in the heading frame, clip, dynamics."""
    alloc = vehicle.allocation_matrix()
    lo, hi = vehicle.thrust_limits.T
    K, u_ff = ctrl.K, ctrl.hover_thrust

    def thrust(x):
        err = x - x_ref
        err[..., 10] = (err[..., 10] + np.pi) % (2 * np.pi) - np.pi
        c, s = np.cos(x[..., 10]), np.sin(x[..., 10])
        ex, ey, vx, vy = err[..., 0].copy(), err[..., 2].copy(), err[..., 1].copy(), err[..., 3].copy()
        err[..., 0], err[..., 2] = c * ex + s * ey, -s * ex + c * ey
        err[..., 1], err[..., 3] = c * vx + s * vy, -s * vx + c * vy
        return np.clip(u_ff - err @ K.T, lo, hi)

    def rhs(x, u):
        return state_derivative(x, u @ alloc.T, vehicle.mass, vehicle.inertia, vehicle.damping, vehicle.gravity)

    return thrust, rhs


def closed_loop_numba(vehicle, ctrl, x_ref):
    """A straightforward numba RK4 of the same closed loop, one vehicle: ``run(x0, n_steps, dt) -> states``.

    The loop a user would write: the state as an array, NumPy expressions for
    the control law (heading-frame LQR, clip), one call of the model's
    equations (``paper_trig`` of :func:`ionocraft.model.dynamics._make_models`,
    compiled, with ``math.cos``/``math.sin`` of the angles) per RK4 stage,
    every state recorded.
    """
    import math

    import numba

    from ionocraft.model.dynamics import _make_models

    f = numba.njit(_make_models(math.sin, math.cos, jit=numba.njit)["paper_trig"])
    alloc = np.ascontiguousarray(vehicle.allocation_matrix())
    lo, hi = (np.ascontiguousarray(c) for c in vehicle.thrust_limits.T)
    K, u_ff = np.ascontiguousarray(ctrl.K), np.ascontiguousarray(ctrl.hover_thrust)
    p = np.array([vehicle.mass, *vehicle.inertia, *vehicle.damping, vehicle.gravity])
    ref = np.ascontiguousarray(x_ref, dtype=float)

    @numba.njit
    def rhs(x, w):
        a = f(x[1], x[3], x[5], x[7], x[9], x[11],
              math.cos(x[6]), math.sin(x[6]), math.cos(x[8]), math.sin(x[8]), math.cos(x[10]), math.sin(x[10]),
              w[0], w[1], w[2], w[3], w[4], w[5],
              p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10])
        return np.array([x[1], a[0], x[3], a[1], x[5], a[2], x[7], a[3], x[9], a[4], x[11], a[5]])

    @numba.njit
    def run(x0, n_steps, dt):
        out = np.empty((n_steps + 1, 12))
        x = x0.copy()
        for k in range(n_steps + 1):
            out[k] = x
            if k == n_steps:
                break
            err = x - ref
            err[10] = (err[10] + np.pi) % (2 * np.pi) - np.pi
            c, s = np.cos(x[10]), np.sin(x[10])
            ex, ey, vx, vy = err[0], err[2], err[1], err[3]
            err[0], err[2] = c * ex + s * ey, -s * ex + c * ey
            err[1], err[3] = c * vx + s * vy, -s * vx + c * vy
            u = np.minimum(np.maximum(u_ff - K @ err, lo), hi)
            w = alloc @ u
            k1 = rhs(x, w)
            k2 = rhs(x + 0.5 * dt * k1, w)
            k3 = rhs(x + 0.5 * dt * k2, w)
            k4 = rhs(x + dt * k3, w)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return out

    return run


def best_of(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


#: The peak-memory run of issue 12: vehicles, seconds, records every this many 1 ms steps, target (bytes).
MEMORY_RUN = (100_000, 10.0, 100, 2e9)


def peak_memory():
    """Peak resident memory of the large Monte Carlo (a process of its own) and the records it must keep."""
    n, seconds, every, target = MEMORY_RUN
    cmd = [sys.executable, "-m", "ionocraft", "simulate", "paper-ehdav", "--scenario", "hover-recovery", "--n", str(n),
           "--duration", str(seconds), "--record-every", str(every), "--mass-std", "0.05", "--json"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    out = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False,
                         env=dict(os.environ))
    elapsed = time.perf_counter() - t0
    if out.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr.strip()[-300:]}")
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss      # KiB on Linux
    if peak_kib <= before:
        raise SystemExit("the run's peak is not above an earlier child's: run --memory on its own")
    samples = int(round(seconds / DT)) // every + 1
    records = n * samples * (12 + 4 + 4) * 8
    peak = peak_kib * 1024
    print(f"peak memory of {n:,} vehicles x {seconds:g} s, records every {every} steps: {peak / 1e9:.3f} GB "
          f"({peak / 2**30:.3f} GiB; {elapsed:.0f} s)")
    print(f"the records the result holds ({samples} samples x 20 float64 per vehicle): {records / 1e9:.3f} GB; "
          f"ratio peak / records: {peak / records:.2f}")
    print(f"target <= {target / 1e9:g} GB: {'met' if peak <= target else 'NOT met'} (ratio {target / peak:.3f})")
    print(json.dumps({"benchmark": "simulate_memory", "vehicles": n, "seconds": seconds, "record_every": every,
                      "peak_bytes": peak, "records_bytes": records, "peak_over_records": peak / records,
                      "target_bytes": target, "target_met": bool(peak <= target), "elapsed_s": elapsed}))
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter baselines (for a smoke run)")
    parser.add_argument("--memory", action="store_true",
                        help="only the peak memory of 100,000 vehicles x 10 s (a process of its own, about a minute)")
    args = parser.parse_args(argv)
    if args.memory:
        return peak_memory()
    vehicle = load_vehicle("paper-ehdav")
    ctrl = hover_lqr(vehicle)
    scen = get_scenario("hover-recovery")
    x0, x_ref = scen.x0(), scen.x_ref()
    steps = int(round(DURATION / DT))
    thrust, rhs = closed_loop_numpy(vehicle, ctrl, x_ref)

    # warm up the compiled kernels (compilation is cached on disk after the first run)
    simulate(vehicle, scen, duration=0.1, controllers=ctrl)
    from ionocraft.simulation.kernel import prefer_batched

    with prefer_batched():                   # the batched variant too (a short run would fly one by one)
        simulate(vehicle, scen, duration=0.1, controllers=ctrl, n_vehicles=2)
        simulate(vehicle, scen, duration=0.1, controllers=ctrl, n_vehicles=2, controller="lqr-allocation")

    # ---------------------------------------------------------------- single vehicle
    t_ours, res = best_of(lambda: simulate(vehicle, scen, duration=DURATION, dt=DT, controllers=ctrl), 5)
    single = steps / t_ours
    print(f"ours, single vehicle: {single:,.0f} steps/s ({t_ours * 1e3:.1f} ms for {steps} steps, "
          "including setup)")

    plain = closed_loop_numba(vehicle, ctrl, x_ref)
    plain(x0, 10, DT)                                    # compile (not timed)
    t_plain, states_plain = best_of(lambda: plain(x0, steps, DT), 5)
    plain_rate = steps / t_plain
    plain_agreement = float(np.abs(res.states[0] - states_plain).max())
    print(f"plain numba RK4 of the same loop, single vehicle: {plain_rate:,.0f} steps/s "
          f"({t_plain * 1e3:.1f} ms, kernel only; max |dx| vs ours {plain_agreement:.1e})")
    print(f"ratio single ours (whole simulate call) / plain numba RK4: {single / plain_rate:.2f}")

    import control
    from scipy.integrate import solve_ivp

    def io_update(t, x, u, params):
        return rhs(x, thrust(x))

    sys_cl = control.nlsys(io_update, None, states=12, inputs=0, outputs=12, name="closed_loop")
    horizon = 2.0 if args.quick else DURATION
    t_eval = np.arange(int(round(horizon / DT)) + 1) * DT
    t_io, _ = best_of(lambda: control.input_output_response(sys_cl, t_eval, 0, x0), 1)
    io_rate = (t_eval.size - 1) / t_io
    print(f"control.input_output_response: {io_rate:,.0f} steps/s ({t_io:.2f} s for {t_eval.size - 1} steps)")

    t_ivp, sol = best_of(lambda: solve_ivp(lambda t, x: rhs(x, thrust(x)), (0, horizon), x0, t_eval=t_eval,
                                           rtol=1e-8, atol=1e-10), 1)
    ivp_rate = (t_eval.size - 1) / t_ivp
    print(f"scipy solve_ivp (RK45, NumPy closed loop): {ivp_rate:,.0f} steps/s ({t_ivp:.2f} s)")
    print(f"ratio single ours / input_output_response: {single / io_rate:,.0f}")
    print(f"ratio single ours / solve_ivp: {single / ivp_rate:,.0f}")

    # ---------------------------------------------------------------- batched
    def ours_batch():
        return simulate(vehicle, scen, duration=DURATION, dt=DT, controllers=ctrl, n_vehicles=N_BATCH,
                        record_every=100, progress=False)

    t_batch, res_b = best_of(ours_batch, 2)
    batched = N_BATCH * steps / t_batch
    print(f"ours, batched N = {N_BATCH}: {batched:,.0f} vehicle-steps/s ({t_batch:.2f} s)")

    np_steps = int(round((0.5 if args.quick else 2.0) / DT))
    x = np.tile(x0, (N_BATCH, 1))
    t0 = time.perf_counter()
    for _ in range(np_steps):
        u = thrust(x)
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * DT * k1, u)
        k3 = rhs(x + 0.5 * DT * k2, u)
        k4 = rhs(x + DT * k3, u)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    t_np = time.perf_counter() - t0
    np_rate = N_BATCH * np_steps / t_np
    print(f"plain NumPy RK4 vectorized over N = {N_BATCH}: {np_rate:,.0f} vehicle-steps/s "
          f"({t_np:.2f} s for {np_steps} steps)")
    print(f"ratio batched ours / NumPy RK4: {batched / np_rate:.1f}")
    record = np_steps // 100
    agreement = float(np.abs(res_b.states[:, record] - x).max())
    print(f"agreement, ours vs NumPy RK4 after {np_steps} steps: max |dx| = {agreement:.2e}")

    # ---------------------------------------------------------------- the three models of the one kernel
    model_rates = {}
    for model in ("rigid_body", "quaternion"):
        def model_batch(model=model):
            return simulate(vehicle, scen, duration=DURATION, dt=DT, controllers=ctrl, n_vehicles=N_BATCH,
                            record_every=100, progress=False, model=model)

        with prefer_batched():
            simulate(vehicle, scen, duration=0.1, controllers=ctrl, n_vehicles=2, model=model)   # compile
        t_model, _ = best_of(model_batch, 2)
        model_rates[model] = N_BATCH * steps / t_model
        print(f"ours, {model} model, batched N = {N_BATCH}: {model_rates[model]:,.0f} vehicle-steps/s "
              f"({t_model:.2f} s)")
    quaternion_ratio = model_rates["rigid_body"] / model_rates["quaternion"]
    print(f"ratio rigid_body / quaternion, batched: {quaternion_ratio:.2f} (target <= 1.3)")

    # ---------------------------------------------------------------- the compiled wrench laws, against their NumPy
    # forms (once per step outside the kernel) in the same run, quaternion model, 2,000 vehicles
    import dataclasses

    from ionocraft.control import registry

    n_wrench = 2_000
    wrench_rates = {}
    for name in ("lqr-allocation", *registry.wrench_laws()):
        for form in (("compiled", "numpy") if name in registry.wrench_laws() else ("compiled",)):
            seconds = 2.0 if form == "compiled" else (0.1 if args.quick else 0.3)
            saved = registry.specs()
            if form == "numpy":
                registry._SPECS = tuple(dataclasses.replace(sp, law="feedback") if sp.name == name else sp
                                        for sp in saved)
            try:
                def wrench_batch(name=name, seconds=seconds):
                    return simulate(vehicle, scen, duration=seconds, dt=DT, n_vehicles=n_wrench, record_every=100,
                                    progress=False, model="quaternion", controller=name)

                with prefer_batched():
                    simulate(vehicle, scen, duration=0.1, n_vehicles=2, model="quaternion", controller=name)
                t_w, _ = best_of(wrench_batch, 2 if form == "compiled" else 1)
            finally:
                registry._SPECS = saved
            wrench_rates[name, form] = n_wrench * round(seconds / DT) / t_w
            print(f"ours, {name} ({form}), quaternion model, N = {n_wrench}: "
                  f"{wrench_rates[name, form]:,.0f} vehicle-steps/s ({t_w:.2f} s for {seconds} s)")
    for name in registry.wrench_laws():
        print(f"ratio {name} compiled / its NumPy form: {wrench_rates[name, 'compiled'] / wrench_rates[name, 'numpy']:.1f}; "
              f"/ lqr-allocation: {wrench_rates[name, 'compiled'] / wrench_rates['lqr-allocation', 'compiled']:.2f}")

    # ---------------------------------------------------------------- constrained allocation
    def alloc_batch():
        return simulate(vehicle, scen, duration=DURATION, dt=DT, controllers=ctrl, n_vehicles=N_BATCH,
                        record_every=100, progress=False, controller="lqr-allocation")

    t_alloc, res_a = best_of(alloc_batch, 2)
    alloc_rate = N_BATCH * steps / t_alloc
    sat = float(np.mean(res_a.saturated_any_time / res_a.run_time))
    print(f"ours, lqr-allocation, batched N = {N_BATCH}: {alloc_rate:,.0f} vehicle-steps/s ({t_alloc:.2f} s; "
          f"{100 * sat:.2f} % of the steps saturated)")
    print(f"ratio lqr-allocation / lqr, hover recovery: {alloc_rate / batched:.2f} (target >= 0.5)")
    from ionocraft.simulation import Uncertainty

    weak = load_vehicle("paper-ehdav", {"max_thrust": repr(1.5 * vehicle.weight / 4)})
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    hard_steps = int(round(2.0 / DT))
    rates = {}
    for name in ("lqr", "lqr-allocation"):
        def run(name=name):
            return simulate(weak, "yaw-step", duration=2.0, dt=DT, n_vehicles=N_BATCH, uncertainty=unc, seed=1,
                            record_every=100, progress=False, controller=name)

        with prefer_batched():
            run()                            # compile (cached after the first benchmark)
        t_hard, res_h = best_of(run, 2)
        rates[name] = N_BATCH * hard_steps / t_hard
        hard_sat = float(np.mean(res_h.saturated_any_time / res_h.run_time))
        print(f"ours, {name}, yaw step at thrust-to-weight 1.5, N = {N_BATCH}: {rates[name]:,.0f} vehicle-steps/s "
              f"({t_hard:.2f} s; {100 * hard_sat:.2f} % of the steps saturated)")
    hard_ratio = rates["lqr-allocation"] / rates["lqr"]
    print(f"ratio lqr-allocation / lqr, saturating yaw step: {hard_ratio:.2f} (target >= 0.5)")

    targets = {"single_steps_per_s": 1_000_000, "batched_vehicle_steps_per_s": 10_000_000}
    figures = {
        "single_steps_per_s": single,
        "batched_vehicle_steps_per_s": batched,
        "input_output_response_steps_per_s": io_rate,
        "solve_ivp_steps_per_s": ivp_rate,
        "numpy_rk4_vehicle_steps_per_s": np_rate,
        "plain_numba_rk4_steps_per_s": plain_rate,
        "single_vs_plain_numba_rk4": single / plain_rate,
        "agreement_vs_plain_numba_rk4": plain_agreement,
        "single_vs_input_output_response": single / io_rate,
        "single_vs_solve_ivp": single / ivp_rate,
        "batched_vs_numpy_rk4": batched / np_rate,
        "agreement_vs_numpy_rk4": agreement,
        "allocation_vehicle_steps_per_s": alloc_rate,
        "allocation_vs_lqr": alloc_rate / batched,
        "allocation_saturating_vs_lqr": hard_ratio,
        "allocation_saturating_vehicle_steps_per_s": rates["lqr-allocation"],
        "allocation_target_met": bool(min(alloc_rate / batched, hard_ratio) >= 0.5),
        "rigid_body_vehicle_steps_per_s": model_rates["rigid_body"],
        "quaternion_vehicle_steps_per_s": model_rates["quaternion"],
        "rigid_body_vs_quaternion": quaternion_ratio,
        **{f"{name}_compiled_vs_numpy": wrench_rates[name, "compiled"] / wrench_rates[name, "numpy"]
           for name in registry.wrench_laws()},
        **{f"{name}_vs_lqr_allocation": wrench_rates[name, "compiled"] / wrench_rates["lqr-allocation", "compiled"]
           for name in registry.wrench_laws()},
        "targets_met": {k: bool(figures_v >= v) for (k, v), figures_v in
                        zip(targets.items(), (single, batched))},
    }
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
