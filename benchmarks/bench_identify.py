"""One output-error fit of 6 parameters on a 2 s log at 1 kHz: the batched Jacobian against one run per column.

Ours: ``ionocraft.identify.identify`` on ``examples/identify/flight.csv``
(berkeley-2018, tilt, three inertias, roll and yaw damping, 12 measured
states, 2,001 rows): each Jacobian of the Levenberg-Marquardt fit is ONE
``simulate`` call of the 19 perturbed vehicles (6 parameters and the 12
initial states, plus the nominal).

Baseline, in the same run: the same fit with a plain Jacobian, one
``simulate`` run of one vehicle per column (what a finite-difference Jacobian
around a one-vehicle simulator does).  Both fits reach the same estimates;
the ratio says what batching the perturbations into one kernel call buys.
Prints each time and the ratio; the last line is one JSON object.

    python benchmarks/bench_identify.py
"""

from __future__ import annotations

import json
import pathlib
import time

import numpy as np

from ionocraft.identify import fit
from ionocraft.identify.log import read_log
from ionocraft.model.vehicle import load_vehicle

ROOT = pathlib.Path(__file__).resolve().parents[1]
NAMES = ["alpha", "inertia_roll", "inertia_pitch", "inertia_yaw", "damping_roll", "damping_yaw"]


def plain_jacobian(self, z, h=1e-6):
    """The Jacobian of :class:`ionocraft.identify.fit._Problem` by one one-vehicle run per column."""
    self.counts["jacobians"] += 1
    r0 = self.residual(z)
    jac = np.empty((r0.size, self.n_z))
    for c in range(self.n_z):
        dz = np.zeros(self.n_z)
        dz[c] = h
        self._cache = {}
        jac[:, c] = (self.residual(z + dz) - r0) / h
    self._cache = {z.tobytes(): (r0, jac)}
    return r0, jac


def timed(vehicle, log):
    start = time.perf_counter()
    result = fit.identify(vehicle, log, NAMES, bootstrap=0)
    return time.perf_counter() - start, result


def main():
    vehicle = load_vehicle("berkeley-2018", {"alpha": 0.2})
    log = read_log(ROOT / "examples" / "identify" / "flight.csv", 4)
    timed(vehicle, log)                                  # warm up: the kernel variants, SciPy's imports
    batched, ours = timed(vehicle, log)
    batched_jacobian = fit._Problem.jacobian
    fit._Problem.jacobian = plain_jacobian
    try:
        plain, theirs = timed(vehicle, log)
    finally:
        fit._Problem.jacobian = batched_jacobian
    same = float(np.max(np.abs(ours.estimate - theirs.estimate) / np.abs(ours.std_error)))
    # one Jacobian alone, each way, at the start (the median of 5)
    prob = fit._Problem(vehicle, log, ours.est, fit._initial_guess(log), "paper", 1, fit.noise_levels(log), 1)
    z = prob.z_start(prob.theta0)
    one = {}
    for name, fn in (("batched", batched_jacobian), ("plain", plain_jacobian)):
        times = []
        for _ in range(5):
            start = time.perf_counter()
            fn(prob, z)
            times.append(time.perf_counter() - start)
        one[name] = float(np.median(times))
    print(f"batched Jacobian (one simulate call of 19 vehicles each): {batched:.2f} s, "
          f"{ours.evaluations['jacobians']} Jacobians")
    print(f"plain Jacobian (one simulate run per column):            {plain:.2f} s, "
          f"{theirs.evaluations['jacobians']} Jacobians")
    print(f"ratio plain / batched: {plain / batched:.1f}; estimates agree to {same:.2g} standard errors")
    print(f"one Jacobian (19 columns): batched {one['batched'] * 1e3:.0f} ms, plain {one['plain'] * 1e3:.0f} ms, "
          f"ratio {one['plain'] / one['batched']:.1f}")
    print(json.dumps({"batched_s": batched, "plain_s": plain, "ratio": plain / batched, "jacobian_s": one,
                      "max_difference_in_std_errors": same, "parameters": len(NAMES), "samples": log.n_samples}))


if __name__ == "__main__":
    main()
