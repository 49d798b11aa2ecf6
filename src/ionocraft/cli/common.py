"""Options and output helpers shared by the subcommands."""

from __future__ import annotations

import json
import os
import sys

__all__ = ["add_vehicle_arguments", "add_model_argument", "add_json_argument", "load_from_args",
           "print_json", "atomic_write", "positive_float", "nonnegative_float", "positive_int"]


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


def add_vehicle_arguments(parser):
    """VEHICLE positional and repeatable ``--set NAME=VALUE``."""
    parser.add_argument("vehicle", metavar="VEHICLE",
                        help="preset name (see 'ionocraft presets') or path of a vehicle .toml file")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a vehicle parameter (repeatable); VALUE is a number or an "
                             "arithmetic expression such as 1e-6, pi/12 or 10*deg")


def add_model_argument(parser):
    """``--model paper|rigid_body``."""
    from ..dynamics import MODELS

    parser.add_argument("--model", choices=MODELS, default="paper",
                        help="dynamic model (default: paper)")


def add_json_argument(parser):
    """``--json``: machine-readable output on stdout."""
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def load_from_args(args):
    """The vehicle named by ``args.vehicle`` with ``args.overrides`` applied."""
    from ..vehicle import load_vehicle, parse_assignments

    return load_vehicle(args.vehicle, parse_assignments(args.overrides))


def print_json(obj):
    """Print `obj` as JSON (NumPy types and non-finite floats converted)."""
    from ..analysis import jsonable

    json.dump(jsonable(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def atomic_write(path, write):
    """Write a file atomically (see :func:`ionocraft.outputs.atomic_write`, which this is)."""
    from ..outputs import atomic_write as _atomic_write

    _atomic_write(path, write)
