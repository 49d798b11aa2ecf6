"""Before and after in one run: the benchmarks of an older revision against the working tree, interleaved.

For each round, each benchmark script runs twice as its own process: once as
it stood at REV, on REV's code (a temporary ``git worktree``), and once as it
is now, on the working tree; each side has its own numba cache (warmed by a
first run that is not counted unless ``--cold``).  Interleaving the two sides
round by round keeps a drifting machine load from favouring one.  Prints, per
benchmark and number, every round's value for both sides and the median
ratio now / REV; the last line is one JSON object.

    python benchmarks/compare_revision.py e146098 --rounds 2
    python benchmarks/compare_revision.py HEAD~3 --bench bench_sweep.py --rounds 3

Needs the git history (a clone, not an unpacked sdist).  Time it when nothing
else runs: the machine has 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BENCHES = ("bench_simulate.py", "bench_sweep.py")
#: the numbers compared (higher is better for each)
KEYS = ("single_steps_per_s", "batched_vehicle_steps_per_s", "batched_vs_numpy_rk4", "engine_designs_per_s",
        "ratio", "simulation_engine_designs_per_s", "simulation_ratio")


def _run(tree, bench, cache, args):
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), NUMBA_CACHE_DIR=str(cache))
    script = tree / "benchmarks" / bench
    if not script.exists():
        return None
    out = subprocess.run([sys.executable, str(script), *args], cwd=tree, env=env, capture_output=True, text=True)
    lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
    if out.returncode != 0 or not lines:
        raise SystemExit(f"{script} failed ({out.returncode}): {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(lines[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the older revision (anything git accepts)")
    parser.add_argument("--bench", action="append", help=f"benchmark script (default: {', '.join(DEFAULT_BENCHES)})")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--cold", action="store_true", help="count the first run (empty compile caches) too")
    parser.add_argument("--bench-args", default="", help="arguments passed to every benchmark script")
    args = parser.parse_args(argv)
    benches = args.bench or list(DEFAULT_BENCHES)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old_tree = tmp / "rev"
        subprocess.run(["git", "worktree", "add", "--detach", str(old_tree), args.rev], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            sides = {"rev": old_tree, "now": ROOT}
            caches = {side: tmp / f"numba-{side}" for side in sides}
            if not args.cold:
                for bench in benches:
                    for side, tree in sides.items():
                        print(f"warm-up: {bench} at {side}", file=sys.stderr)
                        _run(tree, bench, caches[side], args.bench_args.split())
            results = {bench: {side: [] for side in sides} for bench in benches}
            for r in range(args.rounds):
                for bench in benches:
                    for side, tree in sides.items():
                        print(f"round {r + 1}: {bench} at {side}", file=sys.stderr)
                        results[bench][side].append(_run(tree, bench, caches[side], args.bench_args.split()))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT, capture_output=True)
    summary = {"rev": args.rev, "rounds": args.rounds, "benchmarks": {}}
    for bench, by_side in results.items():
        print(f"\n{bench}: {args.rev} -> working tree")
        rows = {}
        for key in KEYS:
            old = [d[key] for d in by_side["rev"] if d and key in d]
            new = [d[key] for d in by_side["now"] if d and key in d]
            if not old or not new:
                continue
            ratio = statistics.median(new) / statistics.median(old)
            rows[key] = {"rev": old, "now": new, "median_ratio_now_over_rev": ratio}
            fmt = lambda values: " / ".join(f"{v:,.4g}" for v in values)   # noqa: E731
            print(f"  {key:34s} {fmt(old):>32s}  ->  {fmt(new):<32s} ratio {ratio:.3f}")
        summary["benchmarks"][bench] = rows
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
