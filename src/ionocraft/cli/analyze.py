"""``ionocraft analyze VEHICLE``: hover, A and B, rank and uncontrollable states."""

from __future__ import annotations

COMMAND = "analyze"
HELP = "hover trim, linearization and controllability of a vehicle"
ORDER = 20

EPILOG = ("exit status: analyze is a report (the trim, A, B and the rank, in --json and --mat for scripts):\n"
          "0 whatever the rank; with --check it is a check of controllability at hover: 0 when the\n"
          "linearization is controllable (Kalman rank n), 1 when it is not (the report is still printed);\n"
          "2 bad input or a vehicle that cannot hover (no trim to linearize at); see ionocraft --help")

from .common import (
    EXIT_NEGATIVE,
    EXIT_OK,
    add_json_argument,
    add_model_argument,
    add_vehicle_arguments,
    load_from_args,
    print_json,
)


def add_arguments(parser):
    add_vehicle_arguments(parser)
    add_model_argument(parser)
    add_json_argument(parser)
    parser.add_argument("--no-symbolic", dest="symbolic", action="store_false",
                        help="skip the symbolic rank condition (faster)")
    parser.add_argument("--controller", choices=("lqr", "lqr-allocation", "lqr-integral"),
                        help="also the hover closed loop of this controller: poles, gain/phase/delay margins per "
                             "thruster loop (broken at its input), peak sensitivity")
    parser.add_argument("--controllable-subsystem", action="store_true",
                        help="with --controller: if the linearization is uncontrollable, design on its "
                             "controllable part")
    parser.add_argument("--check", action="store_true",
                        help="a check: exit status 1 when the hover linearization is not controllable (without "
                             "it analyze is a report and exits 0 whatever the rank)")
    parser.add_argument("--mat", default=None, metavar="FILE.mat",
                        help="also write A, B, the hover state and thrust, state and input names and units, the rank "
                             "and provenance as a MATLAB/Octave .mat file (scipy.io.savemat)")


def run(args):
    from ..analysis.summary import analyze
    from ..errors import ParameterError

    if args.controllable_subsystem and not args.controller:
        raise ParameterError("--controllable-subsystem goes with --controller (it designs the controller)")
    if args.mat:
        from ..io.outputs import check_output_path

        check_output_path(args.mat, "--mat", formats=("mat",))
    vehicle = load_from_args(args)
    result = analyze(vehicle, model=args.model, symbolic=args.symbolic)
    written = result.to_mat(args.mat) if args.mat else None
    loops = None
    if args.controller:
        from ..control.loops import loop_analysis
        from ..control.lqr import hover_lqr

        design = None
        if args.controller != "lqr-integral":
            design = hover_lqr(vehicle, model=args.model, controllable_subsystem=args.controllable_subsystem)
        elif args.controllable_subsystem:
            raise ParameterError("--controllable-subsystem does not apply to lqr-integral (its integrals need "
                                 "every state controllable)")
        loops = loop_analysis(vehicle, args.controller, model=args.model, design=design)
    if args.json:
        data = result.to_dict()
        if loops is not None:
            data["closed_loop"] = loops.to_dict()
        if written:
            data["mat"] = written
        print_json(data)
    else:
        print(result.text())
        if loops is not None:
            print(loops.text())
        if written:
            print(f"wrote {written}")
    if args.check and not result.controllability.controllable:
        return EXIT_NEGATIVE
    return EXIT_OK
