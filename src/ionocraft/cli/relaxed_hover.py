"""``ionocraft relaxed-hover VEHICLE --failed N``: hover in place while spinning, with thrusters lost."""

from __future__ import annotations

COMMAND = "relaxed-hover"
HELP = ("relaxed hover (Mueller and D'Andrea): constant thrusts and a constant spin about a vertical axis that "
        "hold the vehicle in place with thrusters lost")
ORDER = 47
EPILOG = ("exit status: 0 when a relaxed hover exists, 1 when none does (the reason is printed), 2 for bad input;\n"
          "conventions of every command: ionocraft --help")

from .common import EXIT_NEGATIVE, add_json_argument, add_vehicle_arguments, load_from_args, positive_int, print_json


def _thrusters(text):
    """``1`` or ``1,3``: thruster numbers (from 1)."""
    import argparse

    try:
        out = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a thruster number (1, 2, ... or a list such as 1,3)")
    if not out:
        raise argparse.ArgumentTypeError("give a thruster number (1, 2, ...)")
    return out


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("--failed", action="append", type=_thrusters, default=[], metavar="N[,N...]",
                        help="a thruster (numbered from 1) that gives no thrust; repeat or list several "
                             "(default: none, the healthy vehicle, whose level hover is a solution)")
    parser.add_argument("--damping", action="append", default=[], metavar="AXIS=VALUE",
                        help="damping instead of the vehicle's (roll, pitch, yaw in N m s/rad act on a vehicle "
                             "at rest; x, y, z in N s/m do not), e.g. yaw=1e-4; repeatable")
    parser.add_argument("--starts", type=positive_int, default=60, metavar="N",
                        help="starting points of the multistart search (default 60)")
    parser.add_argument("--seed", type=positive_int, default=None, metavar="S",
                        help="seed of the starting points (default 0)")
    add_json_argument(parser)


def run(args):
    from ..analysis.relaxed_hover import relaxed_hover
    from ..model.states import DAMPING_NAMES
    from .simulate import damping_overrides

    vehicle = load_from_args(args)
    failed = [i for group in args.failed for i in group]
    damping = damping_overrides(vehicle, args.damping)
    result = relaxed_hover(vehicle, failed=failed, damping=damping, starts=args.starts,
                           seed=0 if args.seed is None else args.seed)
    if args.json:
        out = result.to_dict()
        out["damping"] = None if damping is None else dict(zip(DAMPING_NAMES, map(float, damping)))
        print_json(out)
    else:
        print(result.text())
    return 0 if result.solutions else EXIT_NEGATIVE
