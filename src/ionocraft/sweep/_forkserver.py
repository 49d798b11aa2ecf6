"""Imported only by the server the local worker processes are forked from (a forkserver preload).

A terminal that closes (SIGHUP) or systemd (SIGTERM) signals the whole
process group, this server too; it ignores SIGINT already.  Ignoring SIGTERM
and SIGHUP here as well leaves the stop to the sweep's own process, which
saves the finished chunks and closes the pool; the server still exits when
that process is gone (its pipe from it closes), and so do the workers
(:mod:`ionocraft.sweep.executors`).
"""

import signal

__all__ = []

for _name in ("SIGTERM", "SIGHUP"):
    if hasattr(signal, _name):
        signal.signal(getattr(signal, _name), signal.SIG_IGN)
