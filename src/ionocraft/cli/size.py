"""``ionocraft size VEHICLE``: hover thrust, current, voltage and power; thrust margins."""

from __future__ import annotations

COMMAND = "size"
HELP = "hover thrust, current, voltage and power per thruster; thrust-to-weight and max tilt"
ORDER = 30

EPILOG = ("exit status: 0 when the vehicle can hover, 1 when it cannot (the report and its verdict are\n"
          "still printed), 2 for bad input; conventions of every command: ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_tilt_parameter_argument,
    add_vehicle_arguments,
    load_from_args,
    print_json,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    add_json_argument(parser)
    add_tilt_parameter_argument(parser)


def run(args):
    from ..analysis.sizing import size_vehicle
    from ..analysis.tilt import check_tilt_parameter

    vehicle = load_from_args(args)
    tilt = args.tilt_parameter
    if tilt is not None:
        check_tilt_parameter(vehicle, tilt)
    report = size_vehicle(vehicle, tilt_parameter=tilt or "alpha")
    if args.json:
        print_json(report.to_dict())
    else:
        print(report.text())
    return 0 if report.can_hover else EXIT_NEGATIVE
