"""``ionocraft authority VEHICLE``: ACAI, positive controllability, failures."""

from __future__ import annotations

COMMAND = "authority"
HELP = "control authority under thrust limits: ACAI, positive controllability (Brammer), failures"
ORDER = 50

EPILOG = ("exit status: 0 when the vehicle is positively controllable at hover (Brammer), 1 when it is\n"
          "not, or cannot hover (the result is still printed), 2 for bad input; conventions of every\n"
          "command: ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    load_from_args,
    positive_float,
    print_json,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    add_model_argument(parser)
    parser.add_argument("--efficiency", action="append", default=[], metavar="I=VALUE",
                        help="thruster I (1-based) works at efficiency VALUE in [0, 1]: 1 nominal, 0.5 half "
                             "max thrust, 0 failed (repeatable)")
    parser.add_argument("--failures", type=int, choices=(1, 2), default=None,
                        help="also enumerate every single (1) or single and double (2) thruster failure")
    parser.add_argument("--horizon", type=positive_float, default=1.0, metavar="T",
                        help="horizon of the controllability Gramian in s (default 1)")
    parser.add_argument("--reference-length", type=positive_float, default=None, metavar="L",
                        help="length in m dividing the torques in the normalized ACAI "
                             "(default: largest thruster distance from the centre of mass)")
    add_json_argument(parser)


def run(args):
    from ..analysis.authority import authority, failure_analysis, parse_efficiency

    vehicle = load_from_args(args)
    eff = parse_efficiency(args.efficiency, vehicle.n_thrusters)
    result = authority(vehicle, efficiency=eff, model=args.model, horizon=args.horizon,
                       reference_length=args.reference_length)
    cases = None
    if args.failures:
        cases = failure_analysis(vehicle, max_failures=args.failures, efficiency=eff, model=args.model,
                                 reference_length=args.reference_length)
    if args.json:
        out = result.to_dict()
        if cases is not None:
            out["failures"] = [c.to_dict() for c in cases]
        print_json(out)
        return _status(result)
    print(result.text())
    if cases is not None:
        print()
        print(f"failures (efficiency 0 on top of the above; ACAI in {result.acai.space}, "
              f"normalized by {result.acai_normalized.reference_length:.4g} m):")
        print(f"  {'failed':<10} {'ACAI':>12} {'ACAI norm':>12} {'hover':>6} {'rank':>4}  verdict")
        for c in cases:
            failed = ",".join(str(i) for i in c.failed)
            verdict = "positively controllable" if c.positively_controllable else "NOT controllable"
            print(f"  {failed:<10} {c.acai:>12.5g} {c.acai_normalized:>12.5g} "
                  f"{('yes' if c.hover_feasible else 'no'):>6} {c.controllability_rank:>4d}  {verdict}")
        ok = sum(c.positively_controllable for c in cases)
        print(f"  {ok} of {len(cases)} failure cases stay positively controllable")
    return _status(result)


def _status(result):
    """The check's answer: positively controllable at hover (0), or not / cannot hover (1)."""
    return 0 if result.positively_controllable and result.hover_feasible else EXIT_NEGATIVE
