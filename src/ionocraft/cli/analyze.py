"""``ionocraft analyze VEHICLE``: hover, A and B, rank and uncontrollable states."""

from __future__ import annotations

import math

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
                        help="also the hover closed loop of this controller: poles, gain K (N per state unit), Q "
                             "and R, gain/phase/delay margins per thruster loop (broken at its input), peak "
                             "sensitivity")
    parser.add_argument("--controllable-subsystem", action="store_true",
                        help="with --controller: if the linearization is uncontrollable, design on its "
                             "controllable part")
    parser.add_argument("--check", action="store_true",
                        help="a check: exit status 1 when the hover linearization is not controllable (without "
                             "it analyze is a report and exits 0 whatever the rank)")
    parser.add_argument("--bode", default=None, metavar="FILE.png",
                        help="with --controller: plot the singular values of the sensitivity S and complementary "
                             "sensitivity T at the plant input (loop broken at the thrust) against frequency "
                             "(rad/s, dB), with peak |S| = Ms (any format matplotlib writes)")
    parser.add_argument("--mat", default=None, metavar="FILE.mat",
                        help="also write A, B, the hover state and thrust, state and input names and units, the rank "
                             "and provenance as a MATLAB/Octave .mat file (scipy.io.savemat); with --controller "
                             "also K (its K_rows, K_columns, K_units), Q, R and the closed-loop poles")


def run(args):
    from ..analysis.summary import analyze
    from ..errors import ParameterError

    if args.controllable_subsystem and not args.controller:
        raise ParameterError("--controllable-subsystem goes with --controller (it designs the controller)")
    if args.bode and not args.controller:
        raise ParameterError("--bode goes with --controller (it plots that controller's loop)")
    if args.bode:
        from .common import check_figure

        check_figure(args.bode, "--bode")
    if args.mat:
        from ..io.outputs import check_output_path

        check_output_path(args.mat, "--mat", formats=("mat",))
    vehicle = load_from_args(args)
    result = analyze(vehicle, model=args.model, symbolic=args.symbolic)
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
    bode = None
    if args.bode:
        from ..io.outputs import provenance

        response = loops.sensitivity_response()
        record = provenance("sensitivity", vehicle=vehicle, model=args.model,
                            settings={"controller": args.controller, "loop": "broken at the plant input (thrust)"})
        from ..io.outputs import save_figure

        path = save_figure(loops.sensitivity_figure(response), args.bode, record, dpi=110, option="--bode")
        bode = {"path": path, "peak_S": response["peak_S"], "peak_S_rad_s": response["peak_S_rad_s"],
                "peak_T": response["peak_T"], "peak_T_rad_s": response["peak_T_rad_s"]}
    written = result.to_mat(args.mat, extra=None if loops is None else loops.mat_variables()) if args.mat else None
    if args.json:
        data = result.to_dict()
        if loops is not None:
            data["closed_loop"] = loops.to_dict()
            if bode is not None:
                data["closed_loop"]["bode"] = bode
        if written:
            data["mat"] = written
        print_json(data)
    else:
        print(result.text())
        if loops is not None:
            print(loops.text())
            print(_gain_text(loops))
        if bode is not None:
            at = ("as the frequency grows" if math.isinf(bode["peak_S_rad_s"]) else
                  f"at {bode['peak_S_rad_s']:.3g} rad/s")
            print(f"wrote {bode['path']}: singular values of S and T at the plant input (rad/s, dB); peak |S| = Ms = "
                  f"{bode['peak_S']:.4g} {at} (stability margin 1/Ms = {1 / bode['peak_S']:.3g}), peak |T| = "
                  f"{bode['peak_T']:.4g} at {bode['peak_T_rad_s']:.3g} rad/s")
        if written:
            print(f"wrote {written}")
    if args.check and not result.controllability.controllable:
        return EXIT_NEGATIVE
    return EXIT_OK


def _gain_text(loops):
    """The gain K as a table: thrusters by states, N per state unit."""
    from ..analysis.summary import format_matrix

    return (f"  gain K of {loops.controller} (thrust deviation = -K state error; N per unit of each state: N/m, "
            "N/(m/s), N/rad, N/(rad/s)" + (", N/(m s), N/(rad s) for the integrals" if len(loops.state_names) > 12
                                          else "") + "):\n"
            + format_matrix(loops.K, loops.input_names, list(loops.state_names)))
