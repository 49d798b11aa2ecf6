"""``ionocraft lie VEHICLE``: Lie-algebra accessibility, missing directions, conserved quantities."""

from __future__ import annotations

COMMAND = "lie"
HELP = "nonlinear accessibility: Lie-bracket rank, directions never reached, conserved quantities"
ORDER = 60

EPILOG = ("exit status (a check): 0 when the answer is yes: accessible (the brackets span every direction) or,\n"
          "with --stlc, small-time locally controllable; 1 when it is not: not accessible up to --depth, or\n"
          "the STLC verdict is no or undecided (the report and --json are still printed, and say which);\n"
          "2 bad input (a vehicle that cannot hover, a malformed system file); see ionocraft --help")

from ..io.progress import progress_bar
from .common import (
    EXIT_NEGATIVE,
    EXIT_OK,
    add_json_argument,
    add_model_argument,
    add_progress_arguments,
    add_vehicle_arguments,
    add_yes_argument,
    load_from_args,
    print_json,
)

_MAX_DEPTH = 5          # = ionocraft.analysis.lie.MAX_DEPTH (not imported here: keep the parser cheap)
_DEFAULT_DEPTH = 4      # = ionocraft.analysis.lie.DEFAULT_DEPTH


def add_arguments(parser):
    add_vehicle_arguments(parser, optional=True)
    parser.add_argument("--system", metavar="FILE", default=None,
                        help="a control-affine system file (TOML: states, drift, inputs, optional point and "
                             "parameters; examples/systems/) instead of a vehicle; --set overrides its "
                             "parameters and --state its point")
    parser.add_argument("--stlc", action="store_true",
                        help="also decide small-time local controllability at the point (yes / no / undecided, "
                             "with the condition and bracket that decided)")
    add_model_argument(parser)
    add_json_argument(parser)
    parser.add_argument("--depth", type=int, default=_DEFAULT_DEPTH, metavar="K",
                        help=f"largest bracket depth = number of bracket operations, 0 to {_MAX_DEPTH} "
                             f"(default {_DEFAULT_DEPTH}; depth 0 = the fields f, g_i themselves, "
                             "1 = [f, g_i], 3 = ad_f^3 g_i or [[f, g1], [f, g2]])")
    parser.add_argument("--state", dest="state", action="append", default=[], metavar="NAME=VALUE",
                        help="evaluate at a state other than hover (repeatable; NAME a state such as "
                             "roll or yaw_dot, VALUE in SI units, may be an expression like 10*deg)")
    parser.add_argument("--rtol", type=float, default=None,
                        help="relative rank tolerance (default 1e-9)")
    parser.add_argument("--strong", action="store_true",
                        help="strong accessibility: leave the drift f itself out of the distribution")
    add_progress_arguments(parser)
    add_yes_argument(parser)


def _state_from_args(items):
    import numpy as np

    from ..errors import ParameterError
    from ..model.expressions import evaluate
    from ..model.states import STATE_NAMES
    from ..model.trim import hover_state

    state = hover_state()
    for item in items:
        if "=" not in item:
            raise ParameterError(f"--state expects NAME=VALUE, got {item!r}")
        name, value = (s.strip() for s in item.split("=", 1))
        if name not in STATE_NAMES:
            raise ParameterError(f"unknown state {name!r}; states are {', '.join(STATE_NAMES)}")
        if not value:
            raise ParameterError(f"--state expects NAME=VALUE, got {item!r}")
        state[STATE_NAMES.index(name)] = evaluate(value, {})
    if abs(np.cos(state[6])) < 1e-6:
        raise ParameterError("pitch = +-90 deg is a singularity of the Euler-angle models")
    return state


class _Progress:
    """Brackets evaluated, on stderr (:func:`ionocraft.io.progress.progress_bar`); automatic: 5000 brackets or more."""

    def __init__(self, show=None):
        self.show = show
        self.bar = None

    def __call__(self, done, total):
        if self.bar is None:
            self.bar = progress_bar(total, "Lie brackets", unit="bracket",
                                    show=self.show if self.show is not None else total >= 5000)
        self.bar.update(done - self.bar.n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run(args):
    from ..analysis.lie import accessibility
    from ..errors import ParameterError

    if not 0 <= args.depth <= _MAX_DEPTH:
        raise ParameterError(f"--depth must be from 0 to {_MAX_DEPTH} (number of bracket operations), "
                             f"got {args.depth}")
    if args.rtol is not None and not 0 < args.rtol < 1:
        raise ParameterError(f"--rtol must be between 0 and 1, got {args.rtol}")
    if args.system is not None:
        return _run_system(args)
    if args.vehicle is None:
        raise ParameterError("give a VEHICLE (preset name or .toml file) or --system FILE")
    vehicle = load_from_args(args)
    state = _state_from_args(args.state)
    progress = _Progress(args.progress)
    try:
        result = accessibility(vehicle, model=args.model, depth=args.depth, state=state, rtol=args.rtol,
                               strong=args.strong, progress=progress, allow_long=args.yes, stlc=args.stlc)
    finally:
        progress.close()
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.summary())
    return check_status(result.accessible, result.stlc)


def check_status(accessible, stlc=None):
    """The exit status of ``lie``: 0 for a yes (accessible; with --stlc, STLC), 1 otherwise.

    >>> check_status(True), check_status(False), check_status(True, "yes"), check_status(True, "undecided")
    (0, 1, 0, 1)
    """
    if stlc is not None:
        return EXIT_OK if stlc == "yes" else EXIT_NEGATIVE
    return EXIT_OK if accessible else EXIT_NEGATIVE


def _run_system(args):
    """``lie --system FILE``: any control-affine system (:mod:`ionocraft.analysis.systems`)."""
    from ..analysis.systems import load_system, system_accessibility
    from ..errors import ParameterError
    from ..model.vehicle import parse_assignments

    if args.vehicle is not None:
        raise ParameterError("give either a VEHICLE or --system FILE, not both")
    if args.model != "paper":
        raise ParameterError("--model applies to vehicles; a system file states its own equations")
    if args.strong:
        raise ParameterError("--strong applies to vehicles")
    system = load_system(args.system)
    if args.overrides or args.state:
        system = system.with_values(parameters=parse_assignments(args.overrides),
                                    point=parse_assignments(args.state, option="--state"))
    result = system_accessibility(system, depth=args.depth, rtol=args.rtol, stlc=args.stlc)
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.summary())
    return check_status(result.accessible, result.stlc)
