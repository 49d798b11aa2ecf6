"""The ``ionocraft`` command line.

Each subcommand lives in its own module of this package: it defines
``COMMAND`` (the name), ``HELP`` (one line), ``ORDER`` (position in the help
listing) and two functions, ``add_arguments(parser)`` and
``run(args) -> int``.  Modules are discovered, so adding a command is adding
a file.  Command modules import nothing heavy at module level.  A command whose
module sets ``TUNE_ALLOCATOR = True`` runs with
:func:`ionocraft.io.allocator.tune_allocator` applied to the console
script's process.  Every
:class:`~ionocraft.errors.IonocraftError` (and an unreadable or unwritable
file) becomes one line on stderr and exit code 2.  Every command runs with
SIGTERM and SIGHUP handled as Ctrl-C (:mod:`ionocraft.io.signals`): the same
line, and exit code 128 + the signal number (130 Ctrl-C, 143 SIGTERM, 129
SIGHUP).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

__all__ = ["main", "commands", "build_parser"]

_NOT_COMMANDS = {"common", "__main__"}


def commands():
    """Command name -> module, in help order, discovered from this package."""
    found = []
    for info in pkgutil.iter_modules(__path__):
        if info.name in _NOT_COMMANDS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "COMMAND"):
            found.append((getattr(module, "ORDER", 100), module.COMMAND, module))
    return {name: module for _, name, module in sorted(found, key=lambda t: (t[0], t[1]))}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line (and exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    """The argument parser with every subcommand registered."""
    from .. import __version__
    from .common import CONVENTIONS

    parser = _Parser(prog="ionocraft", description="Design, analyze, control and simulate "
                     "electrohydrodynamic aerial vehicles (ionocrafts) and multirotors.",
                     epilog=CONVENTIONS, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"ionocraft {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, module in commands().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           epilog=getattr(module, "EPILOG", None) or "exit status and conventions: ionocraft --help",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _tune_allocator=bool(getattr(module, "TUNE_ALLOCATOR", False)))
    return parser


def main(argv=None):
    """Entry point of the ``ionocraft`` console script; returns the exit code."""
    from ..errors import IonocraftError
    from ..io.allocator import tune_allocator
    from ..io.outputs import set_command
    from ..io.signals import exit_status, handling, report

    parser = build_parser()
    args = parser.parse_args(argv)
    set_command(["ionocraft", *(sys.argv[1:] if argv is None else argv)])
    if not args.command:
        parser.print_help()
        return 2
    if argv is None and args._tune_allocator:
        # the console script's own process (not a main() called from Python), for the commands that make
        # and free many mid-sized arrays (sweeps, design optimization); a simulation's peak memory is
        # left as it is
        tune_allocator()
    try:
        # the watchdog may end the process only when it is the console script's (argv None)
        with handling(lambda exc: f"ionocraft {args.command}: interrupted", hard=argv is None):
            return int(args._run(args) or 0)
    except IonocraftError as exc:
        print(f"ionocraft {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (for example `| head`): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except OSError as exc:
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"ionocraft {args.command}: error:{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:       # Ctrl-C, SIGTERM, SIGHUP (ionocraft.io.signals)
        report(f"ionocraft {args.command}: interrupted")
        return exit_status(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
