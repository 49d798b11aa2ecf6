"""``ionocraft analyze VEHICLE``: hover, A and B, rank and uncontrollable states."""

from __future__ import annotations

COMMAND = "analyze"
HELP = "hover trim, linearization and controllability of a vehicle"
ORDER = 20

from .common import add_json_argument, add_model_argument, add_vehicle_arguments, load_from_args, print_json


def add_arguments(parser):
    add_vehicle_arguments(parser)
    add_model_argument(parser)
    add_json_argument(parser)
    parser.add_argument("--no-symbolic", dest="symbolic", action="store_false",
                        help="skip the symbolic rank condition (faster)")


def run(args):
    from ..analysis.summary import analyze

    vehicle = load_from_args(args)
    result = analyze(vehicle, model=args.model, symbolic=args.symbolic)
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.text())
    return 0
