"""``ionocraft observe VEHICLE --sensors LIST``: which states the sensors see at hover (linear, nonlinear)."""

from __future__ import annotations

COMMAND = "observe"
HELP = "observability from the vehicle's sensors: rank at hover, unobservable states and directions"
ORDER = 62

EPILOG = ("sensors: gyro (body rates), accelerometer (specific force R^T (a + g e_z)), magnetometer (heading),\n"
          "altimeter (z), position (x, y, z), attitude (pitch, roll, yaw from a tracker), flow (body-frame\n"
          "horizontal velocity).  exit status: 0 observable, 1 not (the report is still printed), 2 bad input")

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    load_from_args,
    print_json,
)

_MAX_ORDER = 5          # = ionocraft.analysis.observability.MAX_ORDER (not imported: keep the parser cheap)
_DEFAULT_ORDER = 4


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("--sensors", required=True, metavar="LIST",
                        help="comma-separated sensors, e.g. gyro,accelerometer,position")
    add_model_argument(parser)
    parser.add_argument("--nonlinear", action="store_true",
                        help="also the observability rank condition from the Lie derivatives L_f^j h of the "
                             "outputs along the dynamics at the hover thrust")
    parser.add_argument("--order", type=int, default=_DEFAULT_ORDER, metavar="K",
                        help=f"largest Lie-derivative order of --nonlinear, 1 to {_MAX_ORDER} "
                             f"(default {_DEFAULT_ORDER})")
    parser.add_argument("--rtol", type=float, default=None, help="relative rank tolerance")
    add_json_argument(parser)


def run(args):
    from ..analysis.observability import observability
    from ..errors import ParameterError

    if not 1 <= args.order <= _MAX_ORDER:
        raise ParameterError(f"--order must be from 1 to {_MAX_ORDER}, got {args.order}")
    if args.rtol is not None and not 0 < args.rtol < 1:
        raise ParameterError(f"--rtol must be between 0 and 1, got {args.rtol}")
    vehicle = load_from_args(args)
    result = observability(vehicle, args.sensors, model=args.model, nonlinear=args.nonlinear, order=args.order,
                           rtol=args.rtol)
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.summary())
    full = result.observable if not args.nonlinear else result.nonlinear_rank == result.n_states
    return 0 if full else EXIT_NEGATIVE
