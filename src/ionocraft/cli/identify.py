"""``ionocraft identify VEHICLE LOG.csv --estimate NAME,...``: system identification from a flight log.

Also ``--design-input`` (a D-optimal thrust schedule, written as a
``--thrust-file``) and ``--bench DATA.csv`` (thrust-stand data: force against
current, and the I-V curve of ``fit-iv``).

Exit status: 0 identified; 1 when the log cannot separate some of the named
parameters (one warning line each, no number printed for them, no vehicle
file written); 2 bad input.
"""

from __future__ import annotations

COMMAND = "identify"
HELP = "identify vehicle parameters (with uncertainty) from a flight log, or design the input that identifies them"
ORDER = 36

EPILOG = ("exit status: 0 identified, 1 some named parameters cannot be separated by this log (said in one line\n"
          "each), 2 bad input; see ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    EXIT_OK,
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    check_figure,
    check_output,
    print_json,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("log", metavar="LOG.csv", nargs="?",
                        help="flight log: time_s, measured states (the simulate --csv names and units, or "
                             "--mapping), thrust_k_N commands")
    parser.add_argument("--estimate", metavar="NAME,...",
                        help="what to estimate: vehicle parameters, inertia_roll/pitch/yaw, gain, gain_k, "
                             "offset_k, damping_x..damping_yaw, yaw_coupling, initial_<state>")
    add_json_argument(parser)
    add_model_argument(parser)
    parser.add_argument("--mapping", metavar="MAP.toml", help="mapping file of the log's column names and units")
    parser.add_argument("--segments", type=int, metavar="N",
                        help="multiple-shooting segments (default: 1, more when a single run diverges)")
    parser.add_argument("--bootstrap", type=int, default=200, metavar="N",
                        help="block-bootstrap replicates for the 95%% intervals (default 200; 0: none)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and of the input design")
    parser.add_argument("--iterations", type=int, default=30, metavar="N",
                        help="evaluations of the output-error fit at most (default 30; each Jacobian is one "
                             "batched simulation)")
    parser.add_argument("--validate", metavar="LOG2.csv", action="append", default=[],
                        help="a held-out log to replay the identified vehicle against (repeatable)")
    parser.add_argument("--plot", metavar="FILE.png", help="figure of measured against replayed outputs")
    parser.add_argument("--out", metavar="FILE",
                        help="the identified vehicle file (.toml); with --design-input the thrust file (.csv)")
    parser.add_argument("--design-input", action="store_true",
                        help="design a D-optimal thrust input for --estimate instead of fitting a log")
    parser.add_argument("--duration", type=float, default=2.0, metavar="S", help="designed input length (s)")
    parser.add_argument("--dt", type=float, default=1e-3, metavar="S", help="designed input row spacing (s)")
    parser.add_argument("--attitude-bound", type=float, default=0.1, metavar="RAD",
                        help="largest attitude amplitude of the designed input (rad, default 0.1)")
    parser.add_argument("--evaluations", type=int, default=40, metavar="N",
                        help="candidate inputs the design tries at most (default 40)")
    parser.add_argument("--bench", metavar="DATA.csv",
                        help="thrust-stand data (voltage_V, current_A, thrust_N): fit beta d / mu and Townsend's law")


def run(args):
    from ..errors import ParameterError
    from ..model.vehicle import load_vehicle, parse_assignments

    vehicle = load_vehicle(args.vehicle, parse_assignments(args.overrides))
    if args.bench:
        return _bench(args, vehicle)
    if not args.estimate:
        raise ParameterError("name what to estimate: --estimate NAME,... (for example alpha,inertia_yaw)")
    names = [n.strip() for n in args.estimate.split(",") if n.strip()]
    if args.design_input:
        return _design(args, vehicle, names)
    if args.log is None:
        raise ParameterError("give a flight log (LOG.csv), or --design-input to design one")
    if args.out is not None and not str(args.out).endswith(".toml"):
        raise ParameterError(f"--out {args.out!r}: the identified vehicle file is .toml")
    check_output(args.out, "--out", (".toml",))
    check_figure(args.plot)
    if args.bootstrap < 0:
        raise ParameterError(f"--bootstrap must be >= 0, got {args.bootstrap}")
    from ..identify.fit import identify
    from ..identify.log import read_log
    from ..identify.validate import plot_replay, validate, write_vehicle_file
    from ..model.thruster import electrics_arrays

    electrics = electrics_arrays(vehicle)
    log = read_log(args.log, vehicle.n_thrusters, args.mapping, electrics=electrics)
    held = [read_log(p, vehicle.n_thrusters, args.mapping, electrics=electrics) for p in args.validate]
    if args.iterations < 1:
        raise ParameterError(f"--iterations must be >= 1, got {args.iterations}")
    result = identify(vehicle, log, names, model=args.model, segments=args.segments, bootstrap=args.bootstrap,
                      seed=args.seed, max_iterations=args.iterations)
    good = all(result.identifiable)
    checks = [validate(result)] + [validate(result, h) for h in held] if good else []
    if args.plot and checks:
        plot_replay(checks[-1], args.plot)
    if args.out and good:
        write_vehicle_file(result, args.out)
    code = EXIT_OK if good else EXIT_NEGATIVE
    if args.json:
        out = result.to_dict()
        out["validation"] = [{k: c[k] for k in ("log", "held_out", "completed", "fit_percent", "nrmse")}
                             for c in checks]
        out["out"] = args.out if good else None
        out["plot"] = args.plot if checks else None
        print_json(out)
        return code
    print(result.text())
    for c in checks:
        what = "held-out log" if c["held_out"] else "fitted log"
        print(f"replay on the {what} {c['log']}: fit % " +
              ", ".join(f"{n} {v:.1f}" for n, v in c["fit_percent"].items()))
    if args.plot and checks:
        print(f"figure: {args.plot}")
    if args.out and good:
        print(f"vehicle file: {args.out}")
    if not good:
        print("not identified: no vehicle file written (fly an input that separates them: --design-input)")
    return code


def _design(args, vehicle, names):
    from ..errors import ParameterError
    from ..identify.design import design_input, write_thrust_file

    if args.out is None or not str(args.out).endswith(".csv"):
        raise ParameterError("--design-input writes the thrust file: give --out FILE.csv")
    check_output(args.out, "--out", (".csv",))
    design = design_input(vehicle, names, args.duration, dt=args.dt, attitude_bound=args.attitude_bound,
                          model=args.model, max_evaluations=args.evaluations, seed=args.seed)
    write_thrust_file(design, args.out)
    if args.json:
        print_json({"out": args.out, "cycles": design.cycles.tolist(), "amplitude_rad": design.amplitude.tolist(),
                    "log_det_fisher": design.log_det, "max_attitude_rad": design.max_attitude,
                    "rows": int(design.time.size), "provenance": design.provenance})
        return EXIT_OK
    print(design.text())
    sets = "".join(f" --set {item}" for item in args.overrides)
    print(f"thrust file: {args.out} (fly it: ionocraft simulate {args.vehicle}{sets} --thrust-file {args.out})")
    return EXIT_OK


def _bench(args, vehicle):
    from ..identify.bench import fit_thrust_stand

    fit = fit_thrust_stand(args.bench, gap=vehicle.thrusters[0].electrical.gap
                           if vehicle.thrusters[0].electrical is not None else None)
    if args.json:
        print_json(fit)
        return EXIT_OK
    print(fit["text"])
    return EXIT_OK
