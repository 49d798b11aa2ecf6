"""STLC and nonlinear observability of the paper's vehicles, timed against the accessibility and linear tests.

For each vehicle of the issue (tilted alpha = 0.3, flat with J1 = J2, flat
with J1 != J2; paper and rigid-body models) at depth 4, the accessibility
rank alone (``accessibility(..., stlc=False)``, the baseline, timed in the
same run) and with the verdict (``stlc=True``: the linearization, the
structural invariants, Sussmann's conditions with the theta search and the
symmetrizations over the four thrusters); then the nonlinear observability
test to order 4 (``observability(..., nonlinear=True)``) against the linear
one, for the IMU with and without drag and the full sensor set.  Target:
under 10 s each on 2 cores.  Each figure on its own line; the last line is
one JSON object.

    python benchmarks/bench_stlc.py
"""

from __future__ import annotations

import json
import sys
import time

CASES = [("tilted alpha = 0.3", {"alpha": 0.3}), ("flat, J1 = J2", {"alpha": 0.0}),
         ("flat, J1 = 8e-10 != J2", {"alpha": 0.0, "J1": 8e-10})]
TARGET_S = 10.0


def _best(fn, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    from ionocraft.analysis.lie import accessibility
    from ionocraft.model.vehicle import load_vehicle

    accessibility(load_vehicle("paper-ehdav"), depth=1)          # imports and caches, not timed
    rows = []
    for label, overrides in CASES:
        vehicle = load_vehicle("paper-ehdav", overrides)
        for model in ("paper", "rigid_body"):
            base_s, _ = _best(lambda: accessibility(vehicle, model=model, depth=4))
            stlc_s, res = _best(lambda: accessibility(vehicle, model=model, depth=4, stlc=True))
            rows.append({"vehicle": label, "model": model, "rank": res.rank, "stlc": res.stlc,
                         "reason": res.stlc_reason, "accessibility_s": base_s, "stlc_s": stlc_s,
                         "ratio": stlc_s / base_s, "target_met": stlc_s < TARGET_S})
            print(f"{label:24s} {model:10s} rank {res.rank:2d}  STLC {res.stlc:9s} {stlc_s:6.2f} s "
                  f"(accessibility alone {base_s:.2f} s, ratio {stlc_s / base_s:.1f})  {res.stlc_reason}")
    from ionocraft.analysis.observability import observability

    observe = []
    for label, path, overrides, sensors in (
            ("IMU, no drag", "examples/paper-ehdav-drag.toml", {"drag": 0.0}, ["gyro", "accelerometer"]),
            ("IMU, drag", "examples/paper-ehdav-drag.toml", {}, ["gyro", "accelerometer"]),
            ("IMU + position + magnetometer", "paper-ehdav", {}, ["gyro", "accelerometer", "position",
                                                                  "magnetometer"])):
        vehicle = load_vehicle(path, overrides)
        base_s, _ = _best(lambda: observability(vehicle, sensors))
        nl_s, res = _best(lambda: observability(vehicle, sensors, nonlinear=True, order=4))
        observe.append({"case": label, "rank": res.rank, "nonlinear_rank": res.nonlinear_rank,
                        "linear_s": base_s, "nonlinear_s": nl_s, "ratio": nl_s / base_s,
                        "target_met": nl_s < TARGET_S})
        print(f"observability {label:30s} rank {res.rank:2d}, nonlinear (order 4) {res.nonlinear_rank:2d}: "
              f"{nl_s:.2f} s (linear alone {base_s:.3f} s, ratio {nl_s / base_s:.0f})")
    print(json.dumps({"benchmark": "stlc", "depth": 4, "target_s": TARGET_S, "cases": rows,
                      "observability": observe,
                      "all_targets_met": all(r["target_met"] for r in rows + observe)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
