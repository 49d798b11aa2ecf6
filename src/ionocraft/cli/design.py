"""``ionocraft design VEHICLE --vary NAME=LO:HI --maximize METRIC``: the best design, or a Pareto front."""

from __future__ import annotations

COMMAND = "design"
HELP = ("which design to build: optimize vehicle parameters for a metric under constraints (robustly under "
        "spread), a Pareto front, Sobol' sensitivity indices, or a design's robustness")
ORDER = 57
#: batched analysis in this process (the optimizer's generations): ionocraft.io.allocator
TUNE_ALLOCATOR = True
EPILOG = ("objectives and constraints are sweep metric columns (ionocraft sweep --list-metrics); one --maximize or\n"
          "--minimize optimizes (SciPy differential evolution on the batched metrics, then a Brent or COBYQA polish),\n"
          "two give the Pareto front (epsilon-constraint method).  The result ends with the --set line of the\n"
          "optimum.  --out FILE.jsonl runs each generation through the sweep engine (--workers, --scheduler) and\n"
          "keeps the evaluated designs; --resume replays them and goes on.\n"
          "exit status: 0 found, 2 bad input or no design that satisfies the constraints;\n"
          "conventions of every command: ionocraft --help")


from .common import (
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    check_figure,
    interrupted_status,
    load_from_args,
    print_json,
    seed,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI",
                        help="a parameter to optimize within [LO, HI] (numbers or expressions such as 80*deg; "
                             "NAME alone: the vehicle file's range), repeatable")
    parser.add_argument("--maximize", action="append", default=[], metavar="COLUMN",
                        help="objective to maximize (a metric column: acai, acai_relative, thrust_to_weight, ...)")
    parser.add_argument("--minimize", action="append", default=[], metavar="COLUMN",
                        help="objective to minimize (hover_power, hover_power_factor, settling_time, ...)")
    parser.add_argument("--constraint", action="append", default=[], metavar="EXPR",
                        help="COLUMN>=VALUE, COLUMN<=VALUE, COLUMN==VALUE (> and < as >= and <=; e.g. "
                             "controllability_rank>=12, "
                             "hover_voltage<=2000), or a yes/no column (hover_feasible), repeatable")
    parser.add_argument("--sensitivity", default=None, metavar="COLUMN",
                        help="instead of optimizing: Sobol' first- and total-order indices of this metric column "
                             "to the --uncertain parameters (scipy.stats.sobol_indices)")
    parser.add_argument("--uncertain", action="append", default=[], metavar="NAME=DIST(...)",
                        help="an uncertain parameter for --sensitivity: uniform(lo, hi), normal(mean, std), "
                             "truncnormal(mean, std, lo, hi) or lognormal(median, sigma), repeatable")
    parser.add_argument("--samples", type=int, default=1024, metavar="N",
                        help="base sample size of --sensitivity, a power of 2 (N (d + 2) designs; default 1024)")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="evaluate the designs through the sweep engine and keep them in FILE, with "
                             "provenance: an optimization's evaluated designs (.jsonl; --resume replays them and goes "
                             "on), --sensitivity's sample (.csv or .parquet; --resume completes it); --workers / "
                             "--scheduler as for ionocraft sweep")
    parser.add_argument("--resume", action="store_true",
                        help="reuse what --out holds: an optimization's designs evaluated before (a file of the same "
                             "vehicle and model: another objective or a Pareto front may share it), "
                             "--sensitivity's unfinished sample")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local worker processes of the sweep engine (default every core); an optimization "
                             "given it (or --out, --scheduler) runs its generations through the engine")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the sweep engine's chunks on this Dask scheduler")
    parser.add_argument("--spread", action="append", default=[], metavar="NAME+=DIST|NAME*=DIST",
                        help="manufacturing spread: an error added to a parameter (alpha+=normal(0, 0.02)) or a "
                             "factor (mass*=normal(1, 0.03)), repeatable; alone (no --vary): the probability "
                             "that the design hovers and stays positively controllable; with --quantile: a "
                             "robust optimization")
    parser.add_argument("--quantile", type=float, default=None, metavar="Q",
                        help="optimize the Q-quantile of the objective over the --spread (0.05: what 95 %% of "
                             "the vehicles reach) instead of its nominal value")
    parser.add_argument("--spread-samples", type=int, default=256, metavar="N",
                        help="perturbed vehicles per design (common random numbers, a power of 2; default 256; "
                             "alone: 1024)")
    parser.add_argument("--metric", default=None, metavar="COLUMN",
                        help="with --spread alone: also the 5 %% and 50 %% quantiles of this metric column")
    parser.add_argument("--points", type=int, default=12, metavar="N",
                        help="levels of the second objective for a Pareto front (default 12)")
    parser.add_argument("--seed", type=seed, default=0, metavar="S", help="seed of the optimizer (default 0)")
    parser.add_argument("--popsize", type=int, default=15, metavar="K",
                        help="population per varied parameter (default 15)")
    parser.add_argument("--maxiter", type=int, default=200, metavar="G", help="generations at most (default 200)")
    add_model_argument(parser)
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="figure: slices through the optimum and convergence, or the Pareto front")
    add_json_argument(parser)


def run(args):
    from ..errors import ParameterError
    from ..sweep.optimize import optimize_design, pareto_front, parse_bounds

    objectives = [(c, "max") for c in args.maximize] + [(c, "min") for c in args.minimize]
    if args.sensitivity is not None or args.uncertain:
        return _sensitivity(args, objectives)
    engine = args.out or args.resume or args.overwrite or args.workers is not None or args.scheduler
    if args.spread and not args.vary and not objectives:
        if engine:
            raise ParameterError("--spread alone runs in this process: --out, --resume, --overwrite, --workers and "
                                 "--scheduler go with an optimization or --sensitivity")
        return _robustness(args)
    if not objectives:
        raise ParameterError("design needs an objective: --maximize COLUMN or --minimize COLUMN")
    if len(objectives) > 2:
        raise ParameterError("design takes one objective (the optimum) or two (the Pareto front), not "
                             f"{len(objectives)}")
    if args.plot:
        check_figure(args.plot)
    vehicle = load_from_args(args)
    bounds = parse_bounds(vehicle, args.vary)
    if len(objectives) == 2 and (args.spread or args.quantile is not None):
        raise ParameterError("a Pareto front takes no --spread or --quantile (optimize one objective for robustness)")
    evaluator = None
    if engine:
        if (args.resume or args.overwrite) and not args.out:
            raise ParameterError("--resume and --overwrite go with --out FILE.jsonl (the file of evaluated designs)")
        from ..sweep.evaluations import EngineEvaluator

        evaluator = EngineEvaluator(vehicle, model=args.model, out=args.out, resume=args.resume,
                                    overwrite=args.overwrite, workers=args.workers, scheduler=args.scheduler)
    from ..io.signals import report, reporter

    try:
        with reporter(lambda exc: _interrupted_line(evaluator, args.out)):     # a stop in compiled code
            if len(objectives) == 1:
                (objective, sense), = objectives
                result = optimize_design(vehicle, bounds, objective, sense, args.constraint, model=args.model,
                                         seed=args.seed, popsize=args.popsize, maxiter=args.maxiter,
                                         spread=args.spread or None, quantile=args.quantile,
                                         spread_samples=args.spread_samples, evaluator=evaluator)
            else:
                result = pareto_front(vehicle, bounds, objectives, args.constraint, model=args.model,
                                      seed=args.seed, n_points=args.points, popsize=args.popsize,
                                      maxiter=args.maxiter, evaluator=evaluator)
    except KeyboardInterrupt as exc:         # Ctrl-C, SIGTERM, SIGHUP
        if evaluator is None or evaluator.store is None:
            raise
        evaluator.close()
        report(_interrupted_line(evaluator, args.out))
        return interrupted_status(exc)
    finally:
        if evaluator is not None:
            evaluator.close()
    if len(objectives) == 1:
        return _finish(args, result, lambda path: _figures().plot_design(result, vehicle, path, model=args.model),
                       lambda written: _optimum_text(vehicle, result, written))
    return _finish(args, result,
                   lambda path: _figures().plot_pareto(result, path, units=_figures().column_units(vehicle)),
                   lambda written: _front_text(vehicle, result, written))


def _interrupted_line(evaluator, out):
    """The one line of an interrupted optimization: what is saved, how to resume."""
    if evaluator is None or evaluator.store is None:
        return "ionocraft design: interrupted"
    saved = len(evaluator.store.rows)
    if saved == 0:
        return "ionocraft design: interrupted before any design was evaluated; nothing was written"
    return (f"ionocraft design: interrupted: {saved} evaluated designs are saved in {out}; run the same "
            "command with --resume to replay them and go on")


def _figures():
    from ..sweep import figures

    return figures


def _finish(args, result, plot, text):
    """Write --plot with ``plot(path)``, then print --json (the result's dict and the figure) or ``text(written)``."""
    written = None
    if args.plot:
        plot(args.plot)
        written = args.plot
    if args.json:
        out = result.to_dict()
        out["plot"] = written
        print_json(out)
    else:
        print(text(written))
    return 0


def _optimum_text(vehicle, best, written):
    from ..sweep.metrics import metric_units
    from ..sweep.optimize import engine_text

    lines = [f"{vehicle.name}: {'maximize' if best.sense == 'max' else 'minimize'} {best.objective} over "
             + ", ".join(f"{k} in [{lo:.6g}, {hi:.6g}]" for k, (lo, hi) in best.bounds.items())]
    units = metric_units()
    for name, value in best.parameters.items():
        unit = getattr(vehicle.parameters.get(name), "unit", None)
        lines.append(f"  {name} = {value:.8g}" + (f" {unit}" if unit and unit != "-" else ""))
    robust = best.provenance.get("settings", {}).get("robust")
    what = (f"{best.objective} ({100 * robust['quantile']:g} % quantile over {robust['spread_samples']} perturbed "
            f"vehicles: {', '.join(robust['spreads'])})" if robust else best.objective)
    unit = units.get(best.objective)
    lines.append(f"  {what} = {best.value:.8g}" + (f"  (unit: {unit})" if unit else ""))
    for c in best.constraints:
        lines.append(f"  constraint {c['text']}: {c['value']:.6g} ({'holds' if c['satisfied'] else 'FAILS'})"
                     if c["value"] is not None else f"  constraint {c['text']}: no value")
    lines.append(f"  ({best.evaluations} designs evaluated; {best.message})")
    engine = engine_text(best.provenance, best.evaluations)
    if engine:
        lines.append(f"  ({engine})")
    if written:
        lines.append(f"  wrote {written}")
    lines.append(best.set_line())
    return "\n".join(lines)


def _front_text(vehicle, front, written):
    from ..sweep.optimize import engine_text

    (f1, _), (f2, _) = front.objectives
    names = list(front.points[0].parameters) if front.points else []
    header = names + [f1, f2]
    lines = [f"{vehicle.name}: Pareto front of {f1} and {f2} ({len(front.points)} non-dominated designs)",
             "  " + "  ".join(f"{h:>14}" for h in header)]
    for p in front.points:
        row = [p.parameters[n] for n in names] + [p.metrics[f1], p.metrics[f2]]
        lines.append("  " + "  ".join(f"{v:>14.6g}" for v in row))
    engine = engine_text(front.provenance)
    if engine:
        lines.append(f"  ({engine})")
    if written:
        lines.append(f"  wrote {written}")
    return "\n".join(lines)


def _sensitivity(args, objectives):
    from ..errors import ParameterError
    from ..sweep.sensitivity import sobol_sensitivity

    if args.sensitivity is None:
        raise ParameterError("--uncertain goes with --sensitivity COLUMN")
    if objectives or args.vary or args.constraint:
        raise ParameterError("--sensitivity takes --uncertain parameters, not --vary, --maximize, --minimize or "
                             "--constraint")
    if args.plot:
        check_figure(args.plot)
    vehicle = load_from_args(args)
    result = sobol_sensitivity(vehicle, args.uncertain, args.sensitivity, n=args.samples, seed=args.seed,
                               model=args.model, out=args.out, resume=args.resume, overwrite=args.overwrite,
                               workers=args.workers, scheduler=args.scheduler)
    return _finish(args, result, lambda path: _figures().plot_sensitivity(result, path),
                   lambda written: result.text() + (f"\n  wrote {written}" if written else ""))


def _robustness(args):
    from ..errors import ParameterError
    from ..sweep.robust import robustness

    if args.quantile is not None or args.constraint:
        raise ParameterError("--spread alone reports the design's robustness: --quantile and --constraint go with "
                             "--vary and --maximize/--minimize")
    if args.plot:
        raise ParameterError("--spread alone prints the design's robustness and draws no figure: drop --plot")
    vehicle = load_from_args(args)
    n = args.spread_samples if args.spread_samples != 256 else 1024
    result = robustness(vehicle, args.spread, n=n, seed=args.seed, metric=args.metric, model=args.model)
    if args.json:
        print_json(result.to_dict())
    else:
        print(f"{vehicle.name} " + result.text())
    return 0
