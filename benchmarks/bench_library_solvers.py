"""Library solvers against the hand-written ones they replaced (issue 11).

Two comparisons, each timed in this run against the baseline, the function
as it was at commit e146098 (read with ``git show``; the benchmark needs the
repository's history):

1. The best-tilt refinement (:mod:`ionocraft.analysis.tilt`):
   :func:`scipy.optimize.minimize_scalar` (bounded Brent) against the
   golden-section search, maximizing the EHDAV's ACAI between the grid
   points around the optimum, for three thrust limits.  Printed: time,
   ACAI evaluations and the optimum of each.
2. The projection of a point onto a zonotope with many generators
   (:meth:`ionocraft.analysis.wrench_set.Zonotope.project` beyond the
   enumeration limit): :func:`scipy.optimize.lsq_linear` (``'bvls'``)
   against Wolfe's minimum-norm-point algorithm, 200 points outside a
   4 x 12 and a 6 x 16 zonotope.  Printed: time per point and the largest
   distance difference.

A ratio is baseline time / library time (above 1: the library is faster).
The last line is one JSON object.

Run: ``python benchmarks/bench_library_solvers.py [--repeat K]``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import time

import numpy as np

BASE_COMMIT = "e146098"


def _old_function(path, name):
    """The source of one top-level function at BASE_COMMIT, compiled with numpy and math."""
    text = subprocess.run(["git", "show", f"{BASE_COMMIT}:{path}"], check=True, capture_output=True,
                          text=True).stdout
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"def {name}("))
    end = next((i for i in range(start + 1, len(lines)) if lines[i] and not lines[i][0].isspace()), len(lines))
    namespace = {"np": np, "math": math}
    exec("\n".join(lines[start:end]), namespace)
    return namespace[name]


def _best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def bench_tilt(repeat):
    from ionocraft.analysis.authority import reference_length
    from ionocraft.analysis.tilt import _acai_of, _bounded_max
    from ionocraft.model.vehicle import load_vehicle

    golden = _old_function("src/ionocraft/tilt.py", "_golden_max")
    rows = []
    step = math.radians(1.0)
    for k in (0.3e-3, 0.5e-3, 0.75e-3):
        v = load_vehicle("paper-ehdav", {"max_thrust": k})
        length = reference_length(v)
        calls = [0]

        def f(t):
            calls[0] += 1
            return _acai_of(v, "alpha", t, False, length)

        grid = np.arange(0.0, math.radians(80.0) + step / 2, step)
        values = np.array([f(a) for a in grid])
        i = int(np.argmax(values))
        lo, hi = float(grid[i - 1]), float(grid[i + 1])
        calls[0] = 0
        t_lib, (x_lib, f_lib) = _best(lambda: _bounded_max(f, lo, hi), repeat)
        n_lib = calls[0] // repeat
        calls[0] = 0
        t_old, (x_old, f_old) = _best(lambda: golden(f, lo, hi), repeat)
        n_old = calls[0] // repeat
        rows.append({"max_thrust": k, "library_s": t_lib, "baseline_s": t_old, "ratio": t_old / t_lib,
                     "library_evaluations": n_lib, "baseline_evaluations": n_old, "library_alpha": x_lib,
                     "baseline_alpha": x_old, "library_acai": f_lib, "baseline_acai": f_old})
        print(f"tilt refine, max_thrust {k:.2g} N: minimize_scalar {1e3 * t_lib:.1f} ms ({n_lib} ACAIs, alpha "
              f"{x_lib:.9f}), golden section {1e3 * t_old:.1f} ms ({n_old} ACAIs, alpha {x_old:.9f}): "
              f"ratio {t_old / t_lib:.2f}")
    return rows


def bench_projection(repeat):
    from ionocraft.analysis.wrench_set import _project_lsq

    wolfe = _old_function("src/ionocraft/wrench_set.py", "_project_wolfe")
    rng = np.random.default_rng(0)
    rows = []
    for d, n in ((4, 12), (6, 16)):
        g = rng.normal(size=(d, n))
        c = rng.normal(size=d)
        points = c + 10 * rng.normal(size=(200, d))
        t_lib, near_lib = _best(lambda: np.array([_project_lsq(g, c, p) for p in points]), repeat)
        t_old, near_old = _best(lambda: np.array([wolfe(g, c, p) for p in points]), repeat)
        diff = float(np.max(np.abs(np.linalg.norm(points - near_lib, axis=1)
                                   - np.linalg.norm(points - near_old, axis=1))))
        rows.append({"shape": [d, n], "points": len(points), "library_s_per_point": t_lib / len(points),
                     "baseline_s_per_point": t_old / len(points), "ratio": t_old / t_lib,
                     "max_distance_difference": diff})
        print(f"projection {d} x {n}: lsq_linear {1e3 * t_lib / len(points):.3f} ms/point, Wolfe "
              f"{1e3 * t_old / len(points):.3f} ms/point: ratio {t_old / t_lib:.2f}; distances agree to {diff:.1e}")
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="best of K runs (default 3)")
    args = parser.parse_args(argv)
    tilt = bench_tilt(args.repeat)
    projection = bench_projection(args.repeat)
    print(json.dumps({"tilt_refine": tilt, "projection": projection,
                      "min_ratio": min(r["ratio"] for r in tilt + projection)}))


if __name__ == "__main__":
    main()
