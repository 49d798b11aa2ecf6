"""``ionocraft fit-iv DATA.csv``: fit Townsend's law (and beta) to measured current and thrust, judge the fit.

Exit status: 0 for a good fit, 1 when the fit is computed (and printed) but
judged poor (``fit_quality`` starts with ``"poor"``), 2 for bad input.
"""

from __future__ import annotations

COMMAND = "fit-iv"
HELP = "fit Townsend's corona law I = C V (V - V0) (and the loss factor beta) to measured data"
ORDER = 35

EPILOG = ("exit status (a check): 0 for a good fit, 1 when the fit is computed (and printed) but judged poor\n"
          "(fit_quality starts with 'poor'), 2 bad input; see ionocraft --help")

from .common import EXIT_NEGATIVE, EXIT_OK, add_json_argument, check_figure, print_json


def add_arguments(parser):
    parser.add_argument("data", metavar="DATA.csv",
                        help="CSV with a header naming voltage (V) and current (A), optionally thrust (N)")
    add_json_argument(parser)
    parser.add_argument("--plot", metavar="FILE.png",
                        help="write a plot of the data and the fit (any format matplotlib writes, by extension)")
    parser.add_argument("--gap", type=float, metavar="METRES",
                        help="electrode gap d (m); with a thrust column, gives beta = k mu / d")
    parser.add_argument("--mobility", type=float, default=2e-4, metavar="M2_PER_VS",
                        help="ion mobility mu (m^2/(V s)), default 2e-4")
    parser.add_argument("--noise", choices=("auto", "absolute", "relative"), default="auto",
                        help="current noise model var(I) = sigma_abs^2 + (sigma_rel I)^2: both estimated "
                             "(auto, default), sigma_rel = 0 (absolute: ordinary least squares) or "
                             "sigma_abs ~ 0 (relative: the points below onset must read zero)")


def run(args):
    import os

    from ..analysis.fitting import fit_townsend, plot_fit, read_iv_csv
    from ..errors import ParameterError

    if args.gap is not None and not args.gap > 0:
        raise ParameterError(f"--gap must be > 0 m, got {args.gap:g}")
    if not args.mobility > 0:
        raise ParameterError(f"--mobility must be > 0 m^2/(V s), got {args.mobility:g}")
    check_figure(args.plot)
    data = read_iv_csv(args.data)
    fit = fit_townsend(data.voltage, data.current, thrust=data.thrust, gap=args.gap,
                       mobility=args.mobility, noise=args.noise, source=data.source)
    if args.plot:
        plot_fit(fit, args.plot, title=os.path.basename(data.source))
    code = EXIT_OK if fit.good else EXIT_NEGATIVE
    if args.json:
        out = fit.to_dict()
        out["data"] = data.source
        if args.plot:
            out["plot"] = args.plot
        print_json(out)
        return code
    print(f"data: {data.source}")
    print(fit.text())
    if args.gap is not None and data.thrust is None:
        print("(--gap is used only with a thrust column; this file has none)")
    if args.plot:
        print(f"figure: {args.plot}")
    return code
