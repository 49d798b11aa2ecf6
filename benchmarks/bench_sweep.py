"""Analysis-sweep speed: the batched sweep engine against a plain loop over the single-design API.

100,000 designs of the paper's EHDAV (a grid over tilt, arm, mass and
thrust limit) with the analysis metrics that exist: hover feasibility,
controllability rank, ACAI (ionocraft.analysis.authority) and the 1 s Gramian
(ionocraft.analysis.gramian).  The engine runs them batched, on 2 local worker
processes, streaming to Parquet.  The baseline is the loop a user would
write with the single-design API (``with_parameters``, ``hover_trim``,
``jacobians``, ``controllability(A, B, pbh=False)``, ``acai``, ``gramian``):
it is timed on an evenly spread subset and extrapolated to 100,000 designs
(said on its line).  The subset's results are also checked against the
engine's.  Each figure and ratio is printed on its own line; the last line
is a JSON object.

The second part is a simulation sweep: ``--sim-designs`` (default 10,000)
designs x 2 s of closed-loop hover recovery (metric ``closed_loop``: one
hover LQR per design, then the batched compiled simulator) against the
plain loop ``simulate(vehicle, "hover-recovery", duration=2.0)`` per design,
timed on ``--sim-baseline`` designs and extrapolated.

Run: ``python benchmarks/bench_sweep.py [--designs N] [--baseline K] [--workers W]
[--sim-designs N] [--sim-baseline K]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time

import numpy as np


def _spec(n_designs):
    from ionocraft.sweep import SweepSpec

    # alpha x arm x max_thrust x mass = 50 x 20 x 10 x 10 = 100,000 (scaled down for smaller N)
    k = max(1.0, (100_000 / n_designs) ** 0.25)
    counts = [max(2, int(round(c / k))) for c in (50, 20, 10, 10)]
    return SweepSpec.from_strings(grids=[f"alpha=-0.6:0.6:{counts[0]}", f"arm=0.005:0.02:{counts[1]}",
                                         f"max_thrust=0.15e-3:0.75e-3:{counts[2]}",
                                         f"mass=40e-6:120e-6:{counts[3]}"])


def _plain_loop(vehicle, spec, ids, metrics):
    """The single-design API, one design at a time; returns per-id results and the time."""
    from ionocraft.analysis.linear_controllability import controllability
    from ionocraft.errors import IonocraftError
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.trim import hover_trim

    acai = gramian = None
    if "acai" in metrics:
        from ionocraft.analysis.authority import acai
    if "gramian" in metrics:
        from ionocraft.analysis.gramian import gramian
    values = spec.design_values(ids)
    out = {}
    start = time.perf_counter()
    for i, row in zip(ids, values):
        res = {}
        try:
            v = vehicle.with_parameters(dict(zip(spec.parameter_names, row)))
        except IonocraftError:
            out[int(i)] = res
            continue
        if acai is not None:
            res["acai"] = acai(v).value
        try:
            trim = hover_trim(v)
        except IonocraftError:
            res["hover_feasible"] = False
            out[int(i)] = res
            continue
        res["hover_feasible"] = True
        a, b = jacobians(v, trim.state, trim.thrust)
        res["controllability_rank"] = controllability(a, b, pbh=False).rank
        if gramian is not None:
            res["gramian_trace"] = float(gramian(a, b, 1.0).trace)
        out[int(i)] = res
    return out, time.perf_counter() - start


def _engine(vehicle, spec, metrics, workers, folder, name):
    from ionocraft.sweep import run_sweep

    out = os.path.join(folder, f"{name}.parquet")
    res = run_sweep(vehicle, spec, metrics, out, overwrite=True, workers=workers)
    return res, out


def _cores(vehicle, spec, metrics, n):
    """Microseconds per design of each batched core, one process, no I/O."""
    from ionocraft.analysis.linear_controllability import batch_controllability_rank
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.model.trim import batch_hover_trim
    from ionocraft.model.vehicle import batch_vehicles

    ids = np.linspace(0, spec.n_designs - 1, n).astype(np.int64)
    values = spec.design_values(ids)
    params = {p: values[:, j] for j, p in enumerate(spec.parameter_names)}
    times = {}

    def clock(name, fn):
        t = time.perf_counter()
        result = fn()
        times[name] = 1e6 * (time.perf_counter() - t) / n
        return result

    bv = clock("vehicles", lambda: batch_vehicles(vehicle, params))
    trim = clock("hover_trim", lambda: batch_hover_trim(bv))
    ok = trim.feasible
    a, b = clock("jacobians", lambda: batch_jacobians(bv.subset(np.flatnonzero(ok)), trim.thrust[ok]))
    clock("controllability_rank", lambda: batch_controllability_rank(a, b))
    if "acai" in metrics:
        from ionocraft.analysis.authority import acai_from_allocation

        clock("acai", lambda: acai_from_allocation(bv.allocation_matrix(), bv.min_thrust, bv.max_thrust, bv.weight))
    if "gramian" in metrics:
        from ionocraft.analysis.gramian import gramian

        clock("gramian", lambda: gramian(a, b, 1.0))
    return times


def _simulation_spec(n_designs):
    from ionocraft.sweep import SweepSpec

    # controllable, hover-feasible tilts x arm lengths
    counts = (max(2, int(round(np.sqrt(n_designs * 2)))), 0)
    n_alpha = counts[0]
    n_arm = max(1, n_designs // n_alpha)
    return SweepSpec.from_strings(grids=[f"alpha=0.1:0.8:{n_alpha}", f"arm=0.006:0.015:{n_arm}"])


def _simulation_sweep(vehicle, n_designs, n_baseline, workers):
    """Closed-loop sweep (2 s hover recovery per design) against one simulate() call per design."""
    from ionocraft.simulation import simulate

    spec = _simulation_spec(n_designs)
    n = spec.n_designs
    ids = np.linspace(0, n - 1, min(n_baseline, n)).astype(np.int64)
    values = spec.design_values(ids)
    designs = [vehicle.with_parameters(dict(zip(spec.parameter_names, row))) for row in values]
    from ionocraft.simulation.kernel import prefer_batched

    simulate(designs[0], "hover-recovery", duration=2.0)            # warm-up: compiled kernels,
    with prefer_batched():                                          # the batched one too (numba's disk cache)
        simulate(designs[:2], "hover-recovery", duration=2.0)
    start = time.perf_counter()
    plain = [simulate(v, "hover-recovery", duration=2.0).summary() for v in designs]
    loop_s = time.perf_counter() - start
    loop_rate = len(ids) / loop_s
    print(f"simulation sweep: {n} paper-ehdav designs x 2 s hover recovery ({spec.describe()})")
    print(f"plain loop of simulate() per design: {loop_rate:,.1f} designs/s (timed on {len(ids)} designs, "
          f"{loop_s:.2f} s; extrapolated to {n} designs: {n / loop_rate:,.0f} s)")
    with tempfile.TemporaryDirectory() as folder:
        from ionocraft.sweep import read_results, run_sweep

        out = os.path.join(folder, "sim.parquet")
        res = run_sweep(vehicle, spec, ["closed_loop"], out, overwrite=True, workers=workers)
        data = read_results(out)
    rate = res.n_computed / res.elapsed
    print(f"simulation sweep engine ({res.backend}): {rate:,.0f} designs/s ({res.elapsed:.2f} s, "
          f"{n * 2000 / res.elapsed / 1e6:.2f} M vehicle-steps/s including one LQR design per design)")
    print(f"ratio simulation engine / plain loop: {rate / loop_rate:.1f}")
    row = {int(i): k for k, i in enumerate(data["design_id"])}
    agree = sum(bool(np.isclose(data["saturation_fraction"][row[int(i)]], p["saturated_fraction"], atol=1e-12)
                     and np.isclose(data["max_attitude"][row[int(i)]], p["max_abs_attitude"], rtol=1e-9))
                for i, p in zip(ids, plain))
    print(f"agreement of the simulation sweep with the plain loop: {agree}/{len(ids)}")
    return {"simulation_designs": n, "simulation_engine_designs_per_s": rate,
            "simulation_plain_loop_designs_per_s": loop_rate, "simulation_ratio": rate / loop_rate,
            "simulation_agreement": f"{agree}/{len(ids)}"}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--designs", type=int, default=100_000)
    parser.add_argument("--baseline", type=int, default=400, help="designs timed in the plain loop")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sim-designs", type=int, default=10_000, help="designs of the simulation sweep (0: skip)")
    parser.add_argument("--sim-baseline", type=int, default=200,
                        help="designs timed in the plain simulation loop (200: about 1 s; 40 varied by +-8%%)")
    args = parser.parse_args(argv)

    from ionocraft.model.vehicle import load_vehicle

    vehicle = load_vehicle("paper-ehdav")
    spec = _spec(args.designs)
    n = spec.n_designs
    metrics = ["hover_feasible", "controllability_rank"]
    for name, module in (("acai", "ionocraft.analysis.authority"), ("gramian", "ionocraft.analysis.gramian")):
        if importlib.util.find_spec(module) is not None:
            metrics.append(name)
    print(f"designs: {n} paper-ehdav designs ({spec.describe()})")
    print(f"metrics: {', '.join(metrics)}; machine: {os.cpu_count()} cores, load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}")

    # warm-up (compiled Jacobians, imports) in this process, excluded from every timing
    _plain_loop(vehicle, spec, np.array([0, n // 2]), metrics)

    ids = np.linspace(0, n - 1, min(args.baseline, n)).astype(np.int64)
    loop, loop_s = _plain_loop(vehicle, spec, ids, metrics)
    loop_rate = len(ids) / loop_s
    print(f"plain loop over the single-design API: {loop_rate:,.0f} designs/s "
          f"(timed on {len(ids)} designs spread over the sweep, {loop_s:.2f} s; extrapolated to {n} designs: "
          f"{n / loop_rate:,.0f} s)")

    with tempfile.TemporaryDirectory() as folder:
        res, out = _engine(vehicle, spec, metrics, args.workers, folder, "all")
        from ionocraft.sweep import read_results

        data = read_results(out)
        reduced = None
        if len(metrics) > 3:
            reduced, _ = _engine(vehicle, spec, metrics[:3], args.workers, folder, "reduced")
        # the same sweep again: the worker server this process booted for the first one is running now
        # (the first sweep of a process, as a CLI sweep is, pays for booting it; the target is judged on it)
        warm, _ = _engine(vehicle, spec, metrics, args.workers, folder, "warm")
    rate = res.n_computed / res.elapsed
    print(f"sweep engine ({res.backend}, Parquet output): {rate:,.0f} designs/s ({res.elapsed:.2f} s for "
          f"{res.n_computed} designs, {res.n_failed} failed: hover infeasible)")
    ratio = rate / loop_rate
    print(f"ratio engine / plain loop: {ratio:.1f}")
    target = 100_000                # issue 12: 100,000 designs/s through the engine on 2 cores
    print(f"target >= {target:,} designs/s on 2 cores: {'met' if rate >= target else 'NOT met'}")
    warm_rate = warm.n_computed / warm.elapsed
    print(f"the same sweep again, worker server already running: {warm_rate:,.0f} designs/s ({warm.elapsed:.2f} s)")
    if reduced is not None:
        print(f"sweep engine without the Gramian ({', '.join(metrics[:3])}): "
              f"{reduced.n_computed / reduced.elapsed:,.0f} designs/s")
    cores = _cores(vehicle, spec, metrics, min(10_000, n))
    print("batched cores, one process, microseconds per design: "
          + ", ".join(f"{k} {v:.1f}" for k, v in cores.items()))

    # the engine's answers on the timed subset equal the plain loop's
    row = {int(i): k for k, i in enumerate(data["design_id"])}
    agree = 0
    for i, want in loop.items():
        k = row[i]
        same = all((bool(data[c][k]) == v) if c == "hover_feasible" else
                   (np.isclose(data[c][k], v, rtol=1e-8, atol=1e-14) if c != "controllability_rank"
                    else data[c][k] == v)
                   for c, v in want.items())
        agree += bool(same)
    print(f"agreement with the plain loop on the timed designs: {agree}/{len(loop)}")
    sim = _simulation_sweep(vehicle, args.sim_designs, args.sim_baseline, args.workers) if args.sim_designs else {}
    summary = {"benchmark": "analysis_sweep", "n_designs": n, "metrics": metrics, "workers": args.workers,
               "engine_designs_per_s": rate, "engine_seconds": res.elapsed,
               "plain_loop_designs_per_s": loop_rate, "plain_loop_timed_designs": len(ids),
               "plain_loop_extrapolated_seconds": n / loop_rate, "ratio": ratio,
               "target_designs_per_s": target, "target_met": rate >= target,
               "engine_warm_server_designs_per_s": warm_rate,
               "engine_without_gramian_designs_per_s":
                   None if reduced is None else reduced.n_computed / reduced.elapsed,
               "core_microseconds_per_design": cores, "agreement": f"{agree}/{len(loop)}",
               "load_average": list(os.getloadavg()), **sim}
    print(json.dumps(summary))
    return 0 if agree == len(loop) else 1


if __name__ == "__main__":
    sys.exit(main())
