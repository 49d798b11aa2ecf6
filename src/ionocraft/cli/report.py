"""``ionocraft report VEHICLE --out DIR``: one self-contained HTML report of a vehicle."""

from __future__ import annotations

COMMAND = "report"
HELP = "write one self-contained HTML report: analysis, sizing, authority, tilt, accessibility, simulations"
ORDER = 80
EPILOG = ("exit status: 0 when the report is written; 1 when it is written but the vehicle cannot hover\n"
          "(the sections say why) or a section hit an internal error (the page names it); 2 for bad input\n"
          "(nothing written); conventions of every command: ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    add_json_argument,
    add_model_argument,
    add_progress_arguments,
    add_vehicle_arguments,
    load_from_args,
    print_json,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    add_model_argument(parser)
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder of the report (created with its parents if missing); the page is "
                             "DIR/report.html")
    parser.add_argument("--no-symbolic", dest="symbolic", action="store_false",
                        help="leave out the symbolic A, B and rank condition (about 1.5 s faster)")
    add_progress_arguments(parser)
    add_json_argument(parser)


def run(args):
    import sys

    from ..report import build_report, check_out_dir

    check_out_dir(args.out, "report.html")          # fail before loading or computing anything
    vehicle = load_from_args(args)
    report = build_report(vehicle, args.out, model=args.model, symbolic=args.symbolic, progress=args.progress)
    if args.json:
        print_json(report.to_dict())
    else:
        print(report.path)
    sys.stdout.flush()
    status = 0
    if not report.hover_feasible:
        print(f"ionocraft report: {vehicle.name} cannot hover within its thrust limits (the report says why)",
              file=sys.stderr)
        status = EXIT_NEGATIVE
    if not report.ok:
        bad = [s.title for s in report.sections if s.status == "error"]
        print(f"ionocraft report: internal error in {', '.join(bad)} (details in the report and above)",
              file=sys.stderr)
        status = EXIT_NEGATIVE
    return status
