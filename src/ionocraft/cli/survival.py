"""``ionocraft survival VEHICLE --fault SPEC --n N``: the fraction of vehicles that keep their position under faults."""

from __future__ import annotations

COMMAND = "survival"
HELP = ("survival rate: the fraction of a Monte Carlo of vehicles that keep their position within a bound under "
        "thruster faults (random arcing events per vehicle), per arcing rate and controller")
ORDER = 48
EPILOG = ("each vehicle starts in a level hover at the origin and survives when it stays within --bound of it at\n"
          "every step and its run completes; --fault thruster=all,... gives the fault to every thruster;\n"
          "--rates R1,R2 replaces the rate of every arcing fault (one row each); --controller A,B one column each.\n"
          "exit status: 0, 2 for bad input; conventions of every command: ionocraft --help")

from .common import (
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    positive_float,
    positive_int,
    print_json,
    seed,
)


def _list(text):
    return [part.strip() for part in text.split(",") if part.strip()]


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="a fault as for simulate --fault (thruster=all: every thruster), e.g. "
                             "thruster=all,kind=arcing,rate=5,duration=0.005; repeatable")
    parser.add_argument("--fault-file", default=None, metavar="FILE.toml", help="faults as [[fault]] tables")
    parser.add_argument("--rates", default=None, metavar="R1,R2,...",
                        help="arcing rates (events/s, > 0) to tabulate: each replaces the rate of every arcing fault")
    parser.add_argument("--controller", default="lqr", metavar="NAME[,NAME...]",
                        help="controllers to compare (default lqr); ionocraft simulate --help lists them")
    parser.add_argument("--controllable-subsystem", action="store_true",
                        help="an LQR on the controllable part where the linearization is not controllable (a flat "
                             "ionocraft: yaw), for lqr and lqr-allocation")
    parser.add_argument("--n", dest="n_vehicles", type=positive_int, default=200, help="vehicles (default 200)")
    parser.add_argument("--duration", type=positive_float, default=2.0, help="simulated time (s; default 2)")
    parser.add_argument("--bound", type=positive_float, default=0.5,
                        help="largest distance from the hover point (m; default 0.5)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the random fault events")
    add_model_argument(parser, simulation=True)
    add_json_argument(parser)


def run(args):
    from ..control import registry
    from ..errors import ParameterError
    from ..model.faults import read_fault_file
    from ..sweep.survival import survival_table
    from .common import load_from_args

    if not args.fault and not args.fault_file:
        raise ParameterError("survival needs a --fault SPEC (or --fault-file), e.g. "
                             "thruster=all,kind=arcing,rate=5,duration=0.005")
    controllers = _list(args.controller)
    for c in controllers:
        if c not in registry.names():
            raise ParameterError(f"--controller {c!r} is unknown; controllers: {', '.join(registry.names())}")
    rates = None
    if args.rates is not None:
        try:
            rates = [float(r) for r in _list(args.rates)]
        except ValueError:
            raise ParameterError(f"--rates expects numbers R1,R2,... (events/s), got {args.rates!r}") from None
        bad = [r for r in rates if not r > 0 or r == float("inf")]
        if not rates or bad:
            raise ParameterError(f"--rates: an arcing rate must be a number > 0 (events/s), got {args.rates!r}")
    vehicle = load_from_args(args)
    faults = list(args.fault) + (read_fault_file(args.fault_file) if args.fault_file else [])
    options = dict(n_vehicles=args.n_vehicles, duration=args.duration, bound=args.bound, seed=args.seed,
                   model=args.model, controllable_subsystem=args.controllable_subsystem)
    if rates is None:
        from ..sweep.survival import survival_rate

        rows = [survival_rate(vehicle, faults, controller=c, **options) for c in controllers]
        rates_shown = [None]
    else:
        rows = survival_table(vehicle, faults, rates, controllers, **options)
        rates_shown = rates
    if args.json:
        out = {"vehicle": vehicle.name, "bound_m": args.bound, "duration_s": args.duration,
               "n_vehicles": args.n_vehicles, "seed": args.seed, "rates": rates,
               "controllers": controllers, "results": [dict(r.to_dict(), arcing_rate=rate)
                                                       for rate, r in zip([x for x in rates_shown
                                                                           for _ in controllers], rows)]}
        if len(rows) == 1:
            out["survival_rate"] = rows[0].rate
        from ..io.outputs import provenance

        out["provenance"] = provenance("survival", vehicle=vehicle, model=args.model, seed=args.seed,
                                       settings={"faults": rows[0].faults, "rates": rates, "controllers": controllers,
                                                 "bound_m": args.bound, "duration_s": args.duration,
                                                 "n_vehicles": args.n_vehicles,
                                                 "controllable_subsystem": args.controllable_subsystem},
                                       inputs={"fault_file": args.fault_file} if args.fault_file else None)
        print_json(out)
        return 0
    print(f"{vehicle.name}: survival (position within {args.bound:g} m for {args.duration:g} s) of "
          f"{args.n_vehicles} vehicles, seed {args.seed}")
    head = "  " + ("arcing rate (1/s)" if rates else "faults as given").ljust(18) + "".join(
        f"{c:>16}" for c in controllers)
    print(head)
    for i, rate in enumerate(rates_shown):
        cells = rows[i * len(controllers):(i + 1) * len(controllers)]
        label = f"{rate:g}" if rate is not None else "-"
        print("  " + label.ljust(18) + "".join(f"{100 * r.rate:>15.1f}%" for r in cells))
    return 0
