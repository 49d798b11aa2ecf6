"""Options, conventions and output helpers shared by the subcommands.

The conventions of every ``ionocraft`` command are written here once
(:data:`CONVENTIONS`, shown by ``ionocraft --help``):

* exit status 0 when the command did its job (for a check, the answer is
  yes); 1 when it did its job and the answer is negative (a check that
  fails: size, authority, tilt, observe, lie, ``analyze --check``, fit-iv;
  ``analyze`` alone is a report, a vehicle that cannot hover in a command that still reports on it,
  a sweep with designs left to compute, a report with a section that hit an
  internal error); 2 for bad input or an infeasible request (one line on
  stderr, nothing written); 128 + the signal number when interrupted: 130
  for Ctrl-C (SIGINT), 143 for SIGTERM, 129 for SIGHUP, each handled as
  Ctrl-C (:mod:`ionocraft.io.signals`);
* every output path is checked before any work starts (extension, folder
  creatable and writable); missing folders are created; files are written
  atomically and carry their provenance;
* one progress flag, ``--progress`` / ``--no-progress`` (default: shown for
  work expected to take more than a few seconds, on stderr; one line every
  few seconds when stderr is not a terminal);
* work estimated to take very long asks for ``--yes``; work that would not
  fit in memory is refused with the estimate;
* figures are written in the format of their extension, any that
  matplotlib can write (``png``, ``pdf``, ``svg``, ``eps``, ...).
"""

from __future__ import annotations

import json
import sys

__all__ = ["add_vehicle_arguments", "add_model_argument", "add_json_argument", "add_progress_arguments",
           "add_yes_argument", "add_tilt_parameter_argument", "load_from_args", "inertia_warning", "warn_inertia",
           "print_json", "atomic_write", "check_output", "check_figure", "positive_float", "nonnegative_float",
           "positive_int", "seed",
           "EXIT_OK", "EXIT_NEGATIVE", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "CONVENTIONS",
           "interrupted_status"]

#: The command did its job (for a check: the answer is yes).
EXIT_OK = 0
#: The command did its job and the answer is negative (a failed check, a vehicle that cannot hover, ...).
EXIT_NEGATIVE = 1
#: Bad input or an infeasible request: one line on stderr, nothing written.
EXIT_BAD_INPUT = 2
#: Interrupted by Ctrl-C; SIGTERM and SIGHUP give 128 + their number (:func:`interrupted_status`).
EXIT_INTERRUPTED = 130


def interrupted_status(exc=None):
    """Exit status of a command stopped by `exc`: 128 + its signal (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP)."""
    from ..io.signals import exit_status

    return exit_status(exc)

#: The conventions of every command, printed by ``ionocraft --help``.
CONVENTIONS = """\
conventions of every command:
  exit status   0  done (for a check: the answer is yes)
                1  done, and the answer is negative: a check that fails (size: cannot
                   hover; authority: not positively controllable; observe: a state not
                   observable; lie: not accessible, or with --stlc not proved small-time
                   locally controllable (no or undecided); analyze --check: the hover
                   linearization is not controllable; fit-iv: poor fit; relaxed-hover: no
                   relaxed hover; identify: the log cannot separate named parameters), a
                   vehicle that
                   cannot hover in a command that still reports on it (size, authority,
                   tilt, report), a sweep with designs left to compute or in which every
                   design failed, a report with a section that hit an internal error;
                   the report and --json are printed either way
                   checks: size, authority, tilt, observe, lie, analyze --check, fit-iv,
                   relaxed-hover, identify;
                   analyze without --check is a report (0 whatever the rank)
                2  bad input or an infeasible request (unknown vehicle or parameter, a
                   value out of range, a missing or malformed file, an output that cannot
                   be written, a vehicle that cannot hover where the command needs its
                   hover trim: analyze, simulate, lie), work too large: one line on
                   stderr, nothing written
              130  interrupted (Ctrl-C); 143 by SIGTERM, 129 by SIGHUP: handled as
                   Ctrl-C (the same line: what is saved, how to resume)
  outputs       checked before any work; missing folders are created; written
                atomically; every file says what produced it (command, vehicle file
                hash, overrides, model, seed, version); figures in the format of their
                extension (png, pdf, svg, eps, ... any that matplotlib writes)
  progress      --progress / --no-progress (default: shown on stderr for work expected
                to take more than a few seconds)
  long work     estimated first: over 15 min needs --yes; more memory than available
                is refused with the estimate"""


def _number(text, what, accept):
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    if not accept(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_float(text):
    """argparse type: a finite number > 0."""
    return _number(text, "> 0", lambda v: v > 0)


def nonnegative_float(text):
    """argparse type: a finite number >= 0."""
    return _number(text, ">= 0", lambda v: v >= 0)


def positive_int(text):
    """argparse type: a whole number >= 1."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def seed(text):
    """argparse type: a seed, a whole number from 0 to 2**64 - 1 (:func:`ionocraft.errors.check_seed`)."""
    import argparse

    from ..errors import ParameterError, check_seed

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    try:
        return check_seed(value, "a seed")
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc).replace(f"got {value!r}", f"got {text!r}")) from None


def add_vehicle_arguments(parser, optional=False):
    """VEHICLE positional (`optional`: may be left out, e.g. for ``lie --system``) and repeatable ``--set``."""
    parser.add_argument("vehicle", metavar="VEHICLE", nargs="?" if optional else None,
                        help="preset name (see 'ionocraft presets') or path of a vehicle .toml file")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a vehicle parameter (repeatable, each parameter once); VALUE is a "
                             "number or an arithmetic expression such as 1e-6, pi/12 or 10*deg")


def add_model_argument(parser, simulation=False):
    """``--model paper|rigid_body`` (`simulation`: also ``quaternion``)."""
    from ..model.dynamics import MODELS, SIMULATION_MODELS

    if simulation:
        parser.add_argument("--model", choices=SIMULATION_MODELS, default="paper",
                            help="dynamic model (default: paper); rigid_body stops at pitch 90 deg, quaternion "
                                 "(the rigid body with a unit quaternion) flies any attitude and flips")
        return
    parser.add_argument("--model", choices=MODELS, default="paper",
                        help="dynamic model (default: paper)")


def add_progress_arguments(parser):
    """``--progress`` / ``--no-progress`` (dest ``progress``: True, False or None = automatic).

    ``--quiet`` is kept as a hidden synonym of ``--no-progress``.
    """
    import argparse

    group = parser.add_mutually_exclusive_group()
    group.add_argument("--progress", dest="progress", action="store_true", default=None,
                       help="always show progress on stderr")
    group.add_argument("--no-progress", dest="progress", action="store_false",
                       help="never show progress (default: shown for work expected to take more than a "
                            "few seconds)")
    group.add_argument("--quiet", dest="progress", action="store_false", help=argparse.SUPPRESS)


def add_yes_argument(parser):
    """``--yes``: run work estimated to take very long without asking."""
    parser.add_argument("--yes", action="store_true",
                        help="run even if the work is estimated to take longer than 15 minutes")


def add_tilt_parameter_argument(parser, default=None):
    """``--tilt-parameter NAME`` (the same option in every command that varies a tilt)."""
    parser.add_argument("--tilt-parameter", default=default, metavar="NAME",
                        help="the vehicle parameter that is the thrusters' tilt angle, in rad "
                             f"(default: {default or 'alpha'})")


def check_output(path, option, formats=None, directory=False):
    """Check an output path before any work (see :func:`ionocraft.io.outputs.check_output_path`)."""
    from ..io.outputs import check_output_path

    if path is None:
        return None
    return check_output_path(path, option, formats, directory=directory)


def check_figure(path, option="--plot"):
    """Check a figure path: any extension matplotlib can write, folder creatable and writable."""
    if path is None:
        return None
    from ..io.outputs import figure_formats

    return check_output(path, option, figure_formats())


def add_json_argument(parser):
    """``--json``: machine-readable output on stdout."""
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def load_from_args(args):
    """The vehicle named by ``args.vehicle`` with ``args.overrides`` applied (and :func:`inertia_warning` said)."""
    from ..model.vehicle import load_vehicle, parse_assignments

    vehicle = load_vehicle(args.vehicle, parse_assignments(args.overrides))
    warn_inertia(vehicle)
    return vehicle


def warn_inertia(vehicle):
    """Print :func:`inertia_warning` of a vehicle on stderr, if it has one."""
    text = inertia_warning(vehicle)
    if text:
        print(f"warning: {text}", file=sys.stderr)


def inertia_warning(vehicle):
    """A warning when ``--set`` changed the mass or the geometry and the file's inertia does not follow them.

    A vehicle file's inertia follows the parameters its expressions name
    (``berkeley-2018``, ``uw-2020``: ``mass*arm**2/12``).  Two presets give
    theirs as parameters of their own instead: ``paper-ehdav``'s J1, J2, J3
    (flat-plate numbers, kept as symbols so that the paper's matrices print
    ``l cos(alpha) / J1``) and ``paper-quadcopter``'s (the Crazyflie's,
    measured).  Setting their mass or arm leaves those inertias as they
    were: this says so, with the flat-plate scaling ``J * (m / m0) * (l /
    l0)^2`` to set them by, unless an inertia was set too.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    str or None
    """
    from ..model.expressions import names_in
    from ..model.vehicle import vehicle_identity

    try:
        changed = vehicle_identity(vehicle)["overrides"]
    except Exception:                   # a vehicle without a file: nothing to compare with
        return None
    if not changed:
        return None
    spec, params = vehicle.spec, vehicle.parameters

    def deps(raw):
        todo, seen = list(names_in(raw) & set(params)), set()
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo += list(names_in(params[name].expression) & set(params)) if params[name].expression else []
        return seen

    inertia = set().union(*(deps(x) for x in spec.get("inertia", ())))
    shape = deps(spec.get("mass", "mass")) | {"mass"} & set(params)
    for t in spec.get("thruster", ()):
        shape |= set().union(*(deps(x) for x in t.get("position", ())))
    moved = sorted((shape - inertia) & set(changed))
    if not moved or inertia & set(changed):
        return None
    own = [n for n in sorted(inertia) if params[n].expression is None]
    scale = 1.0
    for n, power in (("mass", 1), ("arm", 2)):
        base = _file_value(vehicle, n) if n in moved else None
        if base:
            scale *= (float(params[n].value) / base) ** power
    hint = ""
    if own and scale != 1.0:
        hint = " (a flat plate's would scale as mass * arm^2: " + " ".join(
            f"--set {n}={params[n].value * scale:.4g}" for n in own) + ")"
    what = ", ".join(own) if own else "inertia"
    return (f"--set {', '.join(moved)}: the inertia of {vehicle.name} ({what}) does not follow "
            f"{' or '.join(moved)}; it keeps the file's values unless set too{hint}")


def _file_value(vehicle, name):
    """A parameter's value in the vehicle's file (before --set), or None."""
    from ..model.vehicle import load_vehicle

    try:
        return float(load_vehicle(vehicle.source).parameters[name].value)
    except Exception:
        return None


def print_json(obj):
    """Print `obj` as JSON (NumPy types and non-finite floats converted)."""
    from ..io.outputs import jsonable

    json.dump(jsonable(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def atomic_write(path, write):
    """Write a file atomically (see :func:`ionocraft.io.outputs.atomic_write`, which this is)."""
    from ..io.outputs import atomic_write as _atomic_write

    _atomic_write(path, write)
