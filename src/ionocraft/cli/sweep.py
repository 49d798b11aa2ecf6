"""``ionocraft sweep VEHICLE``: metrics over grids and Monte Carlo samples of vehicle parameters."""

from __future__ import annotations

COMMAND = "sweep"
HELP = "design sweep / Monte Carlo over vehicle parameters, metrics per design to CSV or Parquet"
ORDER = 70
#: batched analysis in this process too (the probes, small sweeps): ionocraft.io.allocator
TUNE_ALLOCATOR = True

import sys

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_model_argument,
    add_progress_arguments,
    add_vehicle_arguments,
    add_yes_argument,
    check_figure,
    check_output,
    interrupted_status,
    load_from_args,
    print_json,
    seed,
)


def add_arguments(parser):
    from ..sweep.spec import DEFAULT_METRICS

    add_vehicle_arguments(parser)
    add_model_argument(parser)
    parser.add_argument("--grid", action="append", default=[], metavar="NAME=START:STOP:COUNT",
                        help="grid axis over a vehicle parameter (repeatable; axes multiply): COUNT evenly "
                             "spaced values from START to STOP inclusive, or NAME=V1,V2,...")
    parser.add_argument("--sample", action="append", default=[], metavar="NAME=DIST(...)",
                        help="sampled parameter (repeatable): uniform(lo, hi), normal(mean, std), "
                             "truncnormal(mean, std, lo, hi) (bounded: a mass that stays positive) or "
                             "lognormal(median, sigma); each grid point is combined with the same --samples draws")
    parser.add_argument("--samples", type=int, default=None, metavar="N", help="number of Monte Carlo draws")
    parser.add_argument("--seed", type=seed, default=0, metavar="S", help="seed of the draws (default 0)")
    parser.add_argument("--sampling", choices=("random", "lhs", "sobol", "saltelli"), default="random",
                        help="how the --samples draws are made: independent random draws (default), a Latin "
                             "hypercube, a scrambled Sobol sequence (N a power of 2), through each "
                             "distribution's inverse CDF, or Saltelli's design for Sobol' indices (N (d + 2) "
                             "draws for a base N)")
    parser.add_argument("--metrics", default=",".join(DEFAULT_METRICS), metavar="A,B,...",
                        help=f"metrics to compute (default {','.join(DEFAULT_METRICS)}; "
                             "see --list-metrics)")
    parser.add_argument("--out", metavar="FILE",
                        help="output file, .csv or .parquet (one row per design; its first line or metadata "
                             "records what produced it)")
    parser.add_argument("--resume", action="store_true",
                        help="complete an interrupted sweep in FILE: compute only the missing designs (refused "
                             "if FILE comes from a different run)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing FILE")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on a Dask cluster (scheduler address, e.g. tcp://host:8786)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local worker processes (default: every core; 1 = this process)")
    parser.add_argument("--chunk-size", type=int, default=None, metavar="K",
                        help="designs per chunk (default: about 8 chunks per worker, at most 10000)")
    parser.add_argument("--plot", metavar="FILE",
                        help="figure (.png, .pdf, .svg, ...): a map over the first two grid axes with the "
                             "controllability and hover boundaries, else the metric against one "
                             "parameter with its Monte Carlo spread")
    parser.add_argument("--plot-metric", metavar="NAME", help="metric column shown by --plot")
    add_progress_arguments(parser)
    add_yes_argument(parser)
    parser.add_argument("--list-metrics", action="store_true", help="list the metrics and exit")
    add_json_argument(parser)


def _list_metrics(args):
    from ..sweep.metrics import list_metrics

    rows = list_metrics()
    if args.json:
        print_json({"metrics": rows})
        return 0
    for r in rows:
        state = "" if r["available"] else f"  [unavailable: {r['reason'].split(': ', 1)[-1]}]"
        print(f"{r['name']:<22} columns {', '.join(r['columns'])}{state}")
        if r["description"]:
            print(f"{'':<22} {r['description']}")
    return 0


def run(args):
    from ..errors import ParameterError

    if args.list_metrics:
        return _list_metrics(args)
    from ..model.vehicle import parse_assignments
    from ..sweep.engine import SweepInterrupted, run_sweep
    from ..sweep.figures import plot_sweep
    from ..sweep.metrics import resolve_metrics
    from ..sweep.spec import SweepSpec
    from ..sweep.storage import output_format

    if not args.out:
        raise ParameterError("--out FILE is required (.csv or .parquet)")
    if args.resume and args.overwrite:
        raise ParameterError("--resume and --overwrite exclude each other: --resume completes FILE, "
                             "--overwrite replaces it")
    output_format(args.out)
    check_output(args.out, "--out")
    check_figure(args.plot)
    if not args.grid and not args.sample:
        raise ParameterError("nothing to sweep: give at least one --grid NAME=START:STOP:COUNT or "
                             "--sample NAME=DIST(...) with --samples N (one vehicle's numbers: ionocraft "
                             "analyze, authority, size)")
    base = parse_assignments(args.overrides)
    spec = SweepSpec.from_strings(grids=args.grid, samples=args.sample, n_samples=args.samples, seed=args.seed,
                                  sampling=args.sampling)
    clash = [n for n in spec.parameter_names if n in base]
    if clash:
        raise ParameterError(f"parameter {clash[0]!r} is given by --set and swept; drop one of them")
    vehicle = load_from_args(args)
    unknown = [n for n in spec.parameter_names if n not in vehicle.parameters]
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; this vehicle's parameters are: "
                             f"{', '.join(vehicle.parameters) or '(none)'}")
    metrics = resolve_metrics(args.metrics)
    if args.plot and len([g for g in spec.grids if len(g.values) > 1]) >= 2:
        # the map draws these boundaries: compute them too
        metrics += [m for m in resolve_metrics(["hover_feasible", "controllability_rank"]) if m not in metrics]
    if args.plot_metric:
        columns = [c for m in metrics for c in m.column_names]
        if args.plot_metric not in columns:
            raise ParameterError(f"--plot-metric {args.plot_metric!r} is not computed; columns are: "
                                 f"{', '.join(columns)}")
    if not args.json:
        print(f"sweep {vehicle.name}: {spec.describe()}")
        print(f"metrics: {', '.join(m.name for m in metrics)}")
        sys.stdout.flush()
    from ..io.signals import report, reporter

    try:
        with reporter(_interrupted_line):    # the line of a stop while compiled code runs (ionocraft.io.signals)
            result = run_sweep(vehicle, spec, metrics, args.out, resume=args.resume, overwrite=args.overwrite,
                               workers=args.workers, scheduler=args.scheduler, chunk_size=args.chunk_size,
                               model=args.model, progress=args.progress, allow_long=args.yes)
    except SweepInterrupted as exc:      # Ctrl-C, SIGTERM or SIGHUP
        report(_interrupted_line(exc))
        return interrupted_status(exc)
    summary = result.to_dict()
    figure = None
    if args.plot and result.complete:
        kind = plot_sweep(result.data(), args.plot, spec, metric=args.plot_metric,
                          units=result.provenance.get("settings", {}).get("units"), provenance=result.provenance)
        figure = {"path": args.plot, "kind": kind}
    summary["figure"] = figure
    summary["spec"] = spec.to_dict()
    if args.json:
        print_json(summary)
    else:
        held = result.n_designs - result.n_missing
        of = "" if result.complete else f" of {result.n_designs}"
        print(f"wrote {result.path}: {held}{of} designs ({result.n_computed} computed now, "
              f"{result.n_resumed} already there, {result.n_failed} failed"
              + ("" if result.complete else f", {result.n_missing} missing")
              + f") in {result.elapsed:.2f} s"
              + (f" ({result.rate:,.0f} designs/s, {result.backend})" if result.n_computed else ""))
        if figure:
            print(f"figure: {args.plot} ({kind})")
        elif args.plot and not result.complete:
            print(f"figure: not drawn ({result.n_missing} designs missing)")
    if not result.complete:
        print(f"ionocraft sweep: {result.n_missing} designs were not computed ({'; '.join(result.errors[:1])}); "
              "run the same command with --resume to compute them", file=sys.stderr)
        return EXIT_NEGATIVE
    if result.n_designs and result.n_failed == result.n_designs:
        print(f"ionocraft sweep: every design failed (first: {_first_failure(result)}); see the status column",
              file=sys.stderr)
        return EXIT_NEGATIVE
    return 0


def _interrupted_line(exc):
    """The one line of an interrupted sweep: what is saved, how to resume."""
    if getattr(exc, "n_saved", 0) == 0 or getattr(exc, "path", None) is None:
        return "ionocraft sweep: interrupted before any design was saved; nothing was written"
    return (f"ionocraft sweep: interrupted: {exc.n_saved} of {exc.n_designs} designs are saved in "
            f"{exc.path}; run the same command with --resume to compute only the rest")


def _first_failure(result):
    status = result.data()["status"]
    return next((str(s) for s in status if s != "ok"), "?")
