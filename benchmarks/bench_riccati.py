"""Batched LQR gains against a loop of SciPy's Riccati solver, on the sweep's hover linearizations.

The designs are the paper's EHDAV over the sweep's grid, alpha in [0.1, 0.8]
(141 values) x arm in [6, 15] mm (70 values): 9,870 hover linearizations
(12 states, 4 thrusters) with Bryson's-rule weights (Q diagonal 0.0025 to
400, R diagonal 1e7 to 1e9: :func:`ionocraft.control.lqr.default_weights`,
computed for all designs at once and checked against it on a few).
``--designs N`` takes N of them, evenly spread.

Timed in the same run:

* batched: :func:`ionocraft.control.riccati.batch_lqr_gain` on all designs
  (best of ``--repeat``);
* loop: :func:`scipy.linalg.solve_continuous_are` plus ``K = R^-1 B^T P``
  per design (what python-control's ``lqr(..., method='scipy')`` does), on
  ``--loop`` designs evenly spread (default: all), timed once.

Printed, one per line: designs/s and microseconds per design of each, the
ratio, the largest relative gain difference from the loop
(``max |K - K_loop| / max |K_loop|`` per design), the worst relative
Riccati residual ``|A^T P + P A - P G P + Q|_F / (2 |A^T P|_F + |P G P|_F +
|Q|_F)`` of the batched solutions, and, on ``--control`` designs, the
largest difference from python-control's default ``lqr`` (slycot's
``sb02md`` where installed, which is less accurate than SciPy on these
designs).  The last line is one JSON object.

SciPy's loop is sensitive to OpenBLAS threading (its small triangular
solves): with ``OPENBLAS_NUM_THREADS=1`` it is several times faster on a
busy two-core machine; the thread setting is printed.

Run: ``python benchmarks/bench_riccati.py [--designs N] [--loop N] [--control N] [--repeat K]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

N_ALPHA, N_ARM = 141, 70


def _designs(n_designs):
    """A (n, 12, 12), B (n, 12, 4), Q (12, 12), R (n, 4, 4) of the sweep's paper-ehdav grid."""
    from ionocraft.control.lqr import DEFAULT_EXCURSIONS, _bryson_input_weights, default_weights
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.model.states import STATE_NAMES
    from ionocraft.model.trim import batch_hover_trim
    from ionocraft.model.vehicle import batch_vehicles, load_vehicle

    alpha, arm = np.meshgrid(np.linspace(0.1, 0.8, N_ALPHA), np.linspace(0.006, 0.015, N_ARM))
    alpha, arm = alpha.ravel(), arm.ravel()
    if n_designs < alpha.size:
        pick = np.unique(np.linspace(0, alpha.size - 1, n_designs).round().astype(np.int64))
        alpha, arm = alpha[pick], arm[pick]
    bv = batch_vehicles(load_vehicle("paper-ehdav"), {"alpha": alpha, "arm": arm})
    trim = batch_hover_trim(bv)
    if not trim.feasible.all():
        raise SystemExit(f"{np.sum(~trim.feasible)} designs cannot hover")
    a, b = batch_jacobians(bv, trim.thrust)
    q = np.diag([1.0 / DEFAULT_EXCURSIONS[name] ** 2 for name in STATE_NAMES])
    # R of default_weights for all designs at once
    thrust = trim.thrust
    r_diag = _bryson_input_weights(thrust, bv.min_thrust, bv.max_thrust, bv.weight)
    r = r_diag[:, :, None] * np.eye(thrust.shape[1])

    class _Trim:
        def __init__(self, thrust):
            self.thrust = thrust

    for j in np.unique([0, bv.n_designs // 3, bv.n_designs - 1]):      # the same weights as default_weights
        q_j, r_j = default_weights(bv.vehicle(j), _Trim(thrust[j]))
        if not (np.array_equal(q_j, q) and np.allclose(r_j, r[j], rtol=1e-15, atol=0)):
            raise SystemExit(f"design {j}: the batched weights differ from default_weights")
    return a, b, q, r


def _rel_diff(k, k_ref):
    return np.abs(k - k_ref).max(axis=(-2, -1)) / np.abs(k_ref).max(axis=(-2, -1))


def _rel_residual(a, b, q, r, p):
    g = b @ np.linalg.solve(r, np.swapaxes(b, 1, 2))
    pa = p @ a
    pgp = p @ g @ p
    res = pa + np.swapaxes(pa, 1, 2) - pgp + q
    norm = np.linalg.norm
    return norm(res, axis=(1, 2)) / (2 * norm(pa, axis=(1, 2)) + norm(pgp, axis=(1, 2)) + norm(q))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=N_ALPHA * N_ARM,
                        help=f"designs of the alpha x arm grid, evenly spread (default all {N_ALPHA * N_ARM})")
    parser.add_argument("--loop", type=int, default=None,
                        help="designs in the SciPy loop, evenly spread (default: all of --designs)")
    parser.add_argument("--control", type=int, default=100,
                        help="designs compared with python-control's default lqr (0: skip; default 100)")
    parser.add_argument("--repeat", type=int, default=3, help="batched runs, best reported (default 3)")
    args = parser.parse_args(argv)
    if args.designs < 1 or args.repeat < 1 or (args.loop is not None and args.loop < 1) or args.control < 0:
        parser.error("--designs, --loop and --repeat must be positive, --control non-negative")

    import scipy.linalg

    from ionocraft.control.riccati import batch_lqr_gain

    a, b, q, r = _designs(args.designs)
    n = a.shape[0]
    print(f"{n} paper-ehdav hover designs (alpha x arm grid), {a.shape[1]} states, {b.shape[2]} thrusters; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, {os.cpu_count()} CPUs")

    batch_lqr_gain(a[:8], b[:8], q, r[:8])                          # warm-up
    batched_s = np.inf
    for _ in range(args.repeat):
        start = time.perf_counter()
        k, p = batch_lqr_gain(a, b, q, r, return_P=True)
        batched_s = min(batched_s, time.perf_counter() - start)

    n_loop = n if args.loop is None else min(args.loop, n)
    ids = np.unique(np.linspace(0, n - 1, n_loop).round().astype(np.int64))
    k_loop = np.empty((ids.size,) + k.shape[1:])
    start = time.perf_counter()
    for j, i in enumerate(ids):
        p_i = scipy.linalg.solve_continuous_are(a[i], b[i], q, r[i])
        k_loop[j] = np.linalg.solve(r[i], b[i].T @ p_i)
    loop_s = time.perf_counter() - start

    rate, loop_rate = n / batched_s, ids.size / loop_s
    diff = _rel_diff(k[ids], k_loop)
    residual = _rel_residual(a, b, q, r, p)
    print(f"batched batch_lqr_gain: {rate:,.0f} designs/s ({1e6 / rate:.1f} us per design, {batched_s:.3f} s, "
          f"best of {args.repeat})")
    print(f"loop of scipy.linalg.solve_continuous_are: {loop_rate:,.0f} designs/s ({1e6 / loop_rate:.0f} us per "
          f"design, {loop_s:.2f} s for {ids.size} designs)")
    print(f"ratio batched / loop: {rate / loop_rate:.1f}")
    print(f"max relative gain difference from the loop: {diff.max():.2e} (median {np.median(diff):.1e}, "
          f"{np.sum(diff > 1e-9)} of {ids.size} designs above 1e-9)")
    print(f"worst relative Riccati residual of the batched solutions: {residual.max():.1e}")
    record = {"benchmark": "riccati", "n": n, "states": a.shape[1], "inputs": b.shape[2],
              "batched_s": batched_s, "batched_designs_per_s": rate, "batched_us_per_design": 1e6 / rate,
              "loop_designs": int(ids.size), "loop_s": loop_s, "loop_designs_per_s": loop_rate,
              "ratio": rate / loop_rate, "max_rel_gain_diff": float(diff.max()),
              "worst_rel_residual": float(residual.max()),
              "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if args.control:
        import control

        ids_c = np.unique(np.linspace(0, n - 1, min(args.control, n)).round().astype(np.int64))
        diff_c = np.array([_rel_diff(k[i], control.lqr(a[i], b[i], q, r[i])[0]) for i in ids_c])
        print(f"max relative gain difference from control.lqr (default method, slycot sb02md if installed) on "
              f"{ids_c.size} designs: {diff_c.max():.2e} ({np.sum(diff_c > 1e-9)} above 1e-9)")
        record.update(control_lqr_designs=int(ids_c.size), control_lqr_max_rel_gain_diff=float(diff_c.max()))
    print(json.dumps(record))


if __name__ == "__main__":
    main()
