"""Batched controllability rank against a loop over the single-design API.

The rank of a design sweep is decided by
:func:`ionocraft.analysis.linear_controllability.batch_controllability_rank`:
the power-of-two Ruiz scaling and the orthogonal staircase, run over the
whole stack of hover linearizations with NumPy's stacked SVD (LAPACK per
matrix).  The baseline, timed in the same run, is the loop a user would write:
``controllability(A, B, pbh=False).rank`` per design (the same code on a stack
of one), timed on an evenly spread subset and extrapolated.  Two families:

* ``undamped``: the paper's EHDAV over tilt (alpha = 0 included) x arm x mass;
  the hover A is nilpotent, so most designs take the PBH shortcut;
* ``damped``: the same with aerodynamic damping; A is not nilpotent and every
  design goes through the scaling and the staircase.

The batched call is timed best of three.  The ranks of the subset are
checked against the loop's.  Each figure and
ratio is printed on its own line; the last line is a JSON object.

Run: ``python benchmarks/bench_rank.py [--designs N] [--baseline K]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

DAMPING = {"x": 1e-5, "y": 1e-5, "z": 2e-5, "roll": 1e-9, "pitch": 1e-9, "yaw": 3e-9}


def _linearizations(n_designs, damped):
    """Hover A (n, 12, 12) and B (n, 12, 4) of paper-ehdav designs on a grid (alpha = 0 in it)."""
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.model.trim import batch_hover_trim
    from ionocraft.model.vehicle import batch_vehicles, load_vehicle, vehicle_from_spec

    vehicle = load_vehicle("paper-ehdav")
    if damped:
        spec = dict(vehicle.spec)
        spec["damping"] = DAMPING
        vehicle = vehicle_from_spec(spec)
    n_alpha = 41                                  # odd: alpha = 0 is on the grid
    rest = max(1, int(round(np.sqrt(n_designs / n_alpha))))
    alpha, arm, mass = np.meshgrid(np.linspace(-0.6, 0.6, n_alpha), np.linspace(0.005, 0.02, rest),
                                   np.linspace(40e-6, 120e-6, rest), indexing="ij")
    values = {"alpha": alpha.ravel(), "arm": arm.ravel(), "mass": mass.ravel()}
    bv = batch_vehicles(vehicle, values)
    trim = batch_hover_trim(bv)
    ok = np.flatnonzero(trim.feasible)
    return batch_jacobians(bv.subset(ok), trim.thrust[ok])


def _family(name, n_designs, n_baseline):
    from ionocraft.analysis.linear_controllability import batch_controllability_rank, controllability

    a, b = _linearizations(n_designs, damped=name == "damped")
    n = a.shape[0]
    batch_controllability_rank(a[:10], b[:10])                     # warm-up
    batched_s = np.inf
    for _ in range(3):                                              # best of three
        start = time.perf_counter()
        rank = batch_controllability_rank(a, b)
        batched_s = min(batched_s, time.perf_counter() - start)
    ids = np.unique(np.r_[np.linspace(0, n - 1, min(n_baseline, n)).astype(np.int64),
                          np.flatnonzero(rank < 12)[:5]])            # the subset includes rank-10 designs
    start = time.perf_counter()
    loop = [controllability(a[i], b[i], pbh=False).rank for i in ids]
    loop_s = time.perf_counter() - start
    agree = int(np.sum(rank[ids] == np.array(loop)))
    rate, loop_rate = n / batched_s, len(ids) / loop_s
    print(f"{name}: {n} paper-ehdav designs, ranks {dict(zip(*map(np.ndarray.tolist, np.unique(rank, return_counts=True))))}")
    print(f"{name}: batched rank {rate:,.0f} designs/s ({1e6 / rate:.1f} us per design, {batched_s:.2f} s)")
    print(f"{name}: loop of controllability() {loop_rate:,.0f} designs/s (timed on {len(ids)} designs, {loop_s:.2f} s)")
    print(f"{name}: ratio batched / loop: {rate / loop_rate:.1f}")
    print(f"{name}: agreement with the loop: {agree}/{len(ids)}")
    return {f"{name}_designs": n, f"{name}_batched_designs_per_s": rate, f"{name}_loop_designs_per_s": loop_rate,
            f"{name}_ratio": rate / loop_rate, f"{name}_agreement": f"{agree}/{len(ids)}"}, agree == len(ids)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--designs", type=int, default=20_000, help="designs per family (about)")
    parser.add_argument("--baseline", type=int, default=200, help="designs timed in the loop, per family")
    args = parser.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores, load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    summary = {"benchmark": "controllability_rank"}
    ok = True
    for name in ("undamped", "damped"):
        figures, agreed = _family(name, args.designs, args.baseline)
        summary.update(figures)
        ok &= agreed
    summary["load_average"] = list(os.getloadavg())
    print(json.dumps(summary))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
