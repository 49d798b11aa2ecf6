"""The analysis sweep on a local Dask cluster against the local process pool, in one run (issue 31 item 5).

The sweep of ``bench_sweep.py`` (paper-ehdav over tilt, arm, thrust limit
and mass; hover feasibility, controllability rank, ACAI, 1 s Gramian),
streamed to Parquet, runs alternately

* on the local process pool (``workers=2``: the engine's worker server), and
* on a Dask cluster this script starts: a scheduler and two worker
  processes (``distributed.LocalCluster(processes=True)``, one thread
  each), the engine connecting to the scheduler's address as ``--scheduler``
  does.

Each rate is the median of ``--repeat`` runs of each (A B A B ...); the
ratio is the median of the runs' ratios, cluster over pool (target >= 0.8).  Then the
measurements behind ``docs/scale.md``: one worker's rate (one process,
the chunk evaluated in it), the cost per chunk on Dask and the scheduler's
part of it (the sweep cut into ``--small-chunk`` chunks on both, against
the default chunks), and the chunk size the engine chooses on Dask.  The last line is a JSON object.

Run: ``python benchmarks/bench_cluster.py [--designs N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_sweep import _spec  # noqa: E402


def _metrics():
    return ["hover_feasible", "controllability_rank", "acai", "gramian"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--designs", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (pool, cluster), alternated")
    parser.add_argument("--small-chunk", type=int, default=500,
                        help="chunk size of the run that measures the scheduler's overhead per chunk")
    args = parser.parse_args(argv)

    import distributed

    from ionocraft.model.vehicle import load_vehicle
    from ionocraft.sweep import run_sweep
    from ionocraft.sweep.engine import dask_chunk_size, default_chunk_size
    from ionocraft.sweep.executors import evaluate_chunk, pack_sweep

    vehicle = load_vehicle("paper-ehdav")
    spec = _spec(args.designs)
    n = spec.n_designs
    metrics = _metrics()
    print(f"designs: {n} paper-ehdav designs ({spec.describe()}); metrics: {', '.join(metrics)}")
    print(f"machine: {os.cpu_count()} cores, load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")

    # one worker's rate: a chunk of the default size evaluated in this process (after a warm-up chunk)
    from ionocraft.sweep.metrics import resolve_metrics

    payload = pack_sweep(vehicle, spec, resolve_metrics(metrics), "paper")
    size = default_chunk_size(n, 2)
    evaluate_chunk(payload, np.arange(min(256, n)))
    ids = np.arange(min(size, n))
    t = time.perf_counter()
    evaluate_chunk(payload, ids)
    one = ids.size / (time.perf_counter() - t)
    print(f"one worker (this process, a chunk of {ids.size} designs): {one:,.0f} designs/s")

    pool_rates, dask_rates = [], []
    with tempfile.TemporaryDirectory() as folder, \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                     silence_logs=40) as cluster:
        address = cluster.scheduler_address
        with distributed.Client(address) as client:
            client.wait_for_workers(2)
            # warm-up of both (the pool's server boots, the Dask workers import and load the compiled code)
            run_sweep(vehicle, spec, metrics, os.path.join(folder, "w-pool.parquet"), overwrite=True, workers=2)
            run_sweep(vehicle, spec, metrics, os.path.join(folder, "w-dask.parquet"), overwrite=True,
                      scheduler=address)
        for k in range(args.repeat):
            res = run_sweep(vehicle, spec, metrics, os.path.join(folder, "pool.parquet"), overwrite=True, workers=2)
            pool_rates.append(res.n_computed / res.elapsed)
            res_d = run_sweep(vehicle, spec, metrics, os.path.join(folder, "dask.parquet"), overwrite=True,
                              scheduler=address)
            dask_rates.append(res_d.n_computed / res_d.elapsed)
            print(f"run {k + 1}: {res.backend} {pool_rates[-1]:,.0f} designs/s, {res_d.backend} "
                  f"{dask_rates[-1]:,.0f} designs/s", flush=True)
        # the scheduler's overhead per chunk: the same sweep in chunks of --small-chunk designs on both (the
        # pool's own cost per chunk, a pipe and the batch's fixed cost, subtracted)
        small = {}
        for name, kw in (("pool", {"workers": 2}), ("dask", {"scheduler": address})):
            res_s = run_sweep(vehicle, spec, metrics, os.path.join(folder, f"small-{name}.parquet"), overwrite=True,
                              chunk_size=args.small_chunk, **kw)
            small[name] = res_s.elapsed
        n_small = -(-n // args.small_chunk)
    pairs = [d / p for p, d in zip(pool_rates, dask_rates)]
    pool_rate, dask_rate, ratio = (statistics.median(x) for x in (pool_rates, dask_rates, pairs))
    size = dask_chunk_size(n, 2, 1.0 / one)
    # 2 workers share the chunks: a chunk's overhead costs a worker twice the wall time it adds
    overhead = 2 * {k: max(0.0, (v - n / (pool_rate if k == "pool" else dask_rate)) / n_small)
                    for k, v in small.items()}["dask"]
    scheduler = 2 * max(0.0, (small["dask"] - small["pool"]) / n_small)
    print(f"local process pool (2 workers): {pool_rate:,.0f} designs/s (median of {len(pool_rates)})")
    print(f"Dask cluster (scheduler + 2 worker processes): {dask_rate:,.0f} designs/s (median of "
          f"{len(dask_rates)})")
    print(f"ratio Dask / pool: {ratio:.2f}, the median of the runs' ratios {', '.join(f'{r:.2f}' for r in pairs)} "
          f"(target >= 0.8: {'met' if ratio >= 0.8 else 'NOT met'})")
    print(f"Dask chunk size chosen: {size} designs (about {-(-n // size)} chunks; the pool's: "
          f"{default_chunk_size(n, 2)})")
    print(f"per chunk on Dask: {1e3 * overhead:.1f} ms of a worker's time, of which the scheduler's (beyond the "
          f"pool's per chunk): {1e3 * scheduler:.1f} ms (chunks of {args.small_chunk}: {n_small} chunks, Dask "
          f"{small['dask']:.2f} s, pool {small['pool']:.2f} s)")
    summary = {"benchmark": "cluster", "n_designs": n, "metrics": metrics, "one_worker_designs_per_s": one,
               "pool_designs_per_s": pool_rate, "dask_designs_per_s": dask_rate, "ratio": ratio,
               "pool_runs": pool_rates, "dask_runs": dask_rates, "run_ratios": pairs, "dask_chunk_size": size,
               "small_chunk": args.small_chunk, "small_chunk_seconds": small,
               "dask_overhead_per_chunk_s": overhead, "scheduler_overhead_per_chunk_s": scheduler,
               "load_average": list(os.getloadavg())}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
