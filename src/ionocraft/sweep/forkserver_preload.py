"""Imported by the server the local worker processes are forked from (a forkserver preload).

A terminal that closes (SIGHUP) or systemd (SIGTERM) signals the whole
process group, this server too; it ignores SIGINT already.  Ignoring SIGTERM
and SIGHUP here as well leaves the stop to the sweep's own process, which
saves the finished chunks and closes the pool; the server still exits when
that process is gone (its pipe from it closes), and so do the workers
(:mod:`ionocraft.sweep.executors`).
"""

import signal
import sys

__all__ = []


def _in_forkserver():
    """Whether this import runs inside multiprocessing's forkserver (its ``main`` preloading us).

    Any other importer (a test importing every module, the docs' API build) keeps its own handlers.
    """
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_code.co_name == "main" and frame.f_globals.get("__name__") == "multiprocessing.forkserver":
            return True
        frame = frame.f_back
    return False


if _in_forkserver():
    for _name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, _name):
            signal.signal(getattr(signal, _name), signal.SIG_IGN)
