"""Command-line latency: whole ``ionocraft`` processes against their targets and the interpreter's own start.

Each command of issue 12's table runs as its own process, ``--runs`` times
(median reported) with warm caches, and the first-run commands once more
each with an empty numba cache (a fresh ``NUMBA_CACHE_DIR``: what a new user
meets after installing), and the first simulation once with the ionocraft
results cache empty too (``IONOCRAFT_CACHE_DIR``: the SymPy derivation of the
Jacobians as well).  The baseline, timed in the same run, is a process
that only starts Python and imports NumPy: no command can be faster.  Prints
one line per command (median, target, target / median: >= 1 meets it) and
a last line with one JSON object.

    python benchmarks/bench_cli.py            # 5 warm runs per command
    python benchmarks/bench_cli.py --runs 3 --skip-cold

Time it when nothing else runs (the machine has 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

#: (name, arguments, target seconds, cold): the commands a researcher waits for (issue 12); cold is False
#: (warm caches), "numba" (an empty numba cache: the issue's "first run after install") or "all" (empty
#: numba and ionocraft caches: also the SymPy derivation of the Jacobians, a truly fresh machine)
COMMANDS = [
    ("analyze", ["analyze", "paper-ehdav", "--json"], 0.4, False),
    ("paper", ["paper"], 2.0, False),
    ("authority", ["authority", "paper-ehdav", "--json"], 0.5, False),
    ("lie", ["lie", "paper-ehdav", "--json"], 0.5, False),
    ("tilt", ["tilt", "paper-ehdav", "--json"], 0.5, False),
    ("size", ["size", "paper-ehdav", "--json"], 0.5, False),
    ("simulate", ["simulate", "paper-ehdav", "--scenario", "yaw-step", "--json"], None, False),
    ("first simulate (empty numba cache)", ["simulate", "paper-ehdav", "--scenario", "yaw-step", "--json"], 5.0,
     "numba"),
    ("first Monte Carlo (empty numba cache)",
     ["simulate", "paper-ehdav", "--scenario", "yaw-step", "--n", "1000", "--thrust-gain-std", "0.05",
      "--mass-std", "0.05", "--json"], 8.0, "numba"),
    ("first simulate (empty numba + ionocraft caches)", ["simulate", "paper-ehdav", "--scenario", "yaw-step",
                                                         "--json"], None, "all"),
]


def _time(argv, env, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = subprocess.run(argv, check=False, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
        times.append(time.perf_counter() - t0)
        if out.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(argv)} failed ({out.returncode}): {out.stderr.strip()[-300:]}")
    return times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="warm runs per command (median reported)")
    parser.add_argument("--skip-cold", action="store_true", help="leave out the empty-compile-cache runs")
    args = parser.parse_args(argv)
    exe = [sys.executable, "-m", "ionocraft"]
    env = dict(os.environ)
    baseline = statistics.median(_time([sys.executable, "-c", "import numpy"], env, args.runs))
    print(f"baseline (python -c 'import numpy'): {baseline:.3f} s")
    results = {}
    for name, cmd, target, cold in COMMANDS:
        if cold and args.skip_cold:
            continue
        if cold:
            cache = tempfile.mkdtemp(prefix="ionocraft-numba-")
            fresh = dict(env, NUMBA_CACHE_DIR=cache)
            if cold == "all":
                fresh["IONOCRAFT_CACHE_DIR"] = os.path.join(cache, "ionocraft")
            try:
                seconds = _time(exe + cmd, fresh, 1)
            finally:
                shutil.rmtree(cache, ignore_errors=True)
        else:
            _time(exe + cmd, env, 1)        # fill the caches this command uses
            seconds = _time(exe + cmd, env, args.runs)
        median = statistics.median(seconds)
        row = {"median_s": median, "runs_s": seconds, "target_s": target, "over_baseline": median / baseline}
        if target is not None:
            row["target_over_median"] = target / median
            row["target_met"] = median <= target
        results[name] = row
        verdict = "" if target is None else f"  target {target:g} s, ratio {target / median:.2f}"
        print(f"{name:48s} {median:7.3f} s  ({median / baseline:5.1f}x baseline){verdict}")
    print(json.dumps({"benchmark": "cli", "baseline_s": baseline, "runs": args.runs, "commands": results}))


if __name__ == "__main__":
    main()
