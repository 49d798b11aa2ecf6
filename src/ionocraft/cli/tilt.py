"""``ionocraft tilt VEHICLE``: sweep the tilt angle, report ACAI and the best tilt."""

from __future__ import annotations

COMMAND = "tilt"
HELP = "sweep the thruster tilt alpha: ACAI, Gramian, yaw authority, hover power and the best tilt"
ORDER = 55
EPILOG = ("exit status: 0 when some tilt of the grid hovers, 1 when none does (the table is still printed),\n"
          "2 for bad input; conventions of every command: ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_model_argument,
    add_progress_arguments,
    add_tilt_parameter_argument,
    add_vehicle_arguments,
    add_yes_argument,
    check_figure,
    load_from_args,
    positive_float,
    print_json,
)


def add_arguments(parser):
    import argparse

    add_vehicle_arguments(parser)
    add_model_argument(parser)
    parser.add_argument("--range", dest="grid", default=None, metavar="START:STOP:COUNT",
                        help="tilt grid in rad, COUNT points from START to STOP; START and STOP may be "
                             "expressions such as 80*deg (default 0:80*deg:81)")
    add_tilt_parameter_argument(parser, default="alpha")
    parser.add_argument("--parameter", dest="tilt_parameter", help=argparse.SUPPRESS)   # ionocraft 0.1 name
    parser.add_argument("--horizon", type=positive_float, default=1.0, metavar="T",
                        help="horizon of the controllability Gramian in s (default 1)")
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="figure of the sweep (.png, .pdf, .svg, ...: the format follows the extension)")
    add_progress_arguments(parser)
    add_yes_argument(parser)
    add_json_argument(parser)


def run(args):
    from ..analysis.tilt import check_tilt_parameter, parse_range, plot_tilt_sweep, tilt_sweep

    grid = parse_range(args.grid) if args.grid is not None else None
    check_figure(args.plot)                     # fail before the sweep, not after it
    vehicle = load_from_args(args)
    check_tilt_parameter(vehicle, args.tilt_parameter)
    sweep = tilt_sweep(vehicle, grid, parameter=args.tilt_parameter, model=args.model, horizon=args.horizon,
                       progress=args.progress, allow_long=args.yes)
    written = plot_tilt_sweep(sweep, args.plot, provenance=sweep.provenance) if args.plot else None
    if args.json:
        out = sweep.to_dict()
        out["plot"] = written
        print_json(out)
    else:
        print(sweep.text())
        if written:
            print(f"figure: {written}")
    return 0 if sweep.hover_feasible.any() else EXIT_NEGATIVE
