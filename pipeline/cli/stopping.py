"""Stopping a long command: Ctrl-C, SIGTERM and SIGHUP all keep what is finished, and say so.

A batch scheduler ends a job with SIGTERM (SLURM, PBS and Kubernetes send SIGKILL only a grace
period later) and a closed terminal sends SIGHUP. Left at their defaults they killed the command
on the spot: the finished runs survived (they are checkpointed) and the pool's workers died with
it, but multiprocessing's semaphores and temporary directory were left behind with a warning,
and nobody was told the study resumes. Handled as Ctrl-C is, they unwind the same way; the
command then exits 128 + the signal's number, the status a shell reports for a command the
signal killed.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

WHAT = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)", signal.SIGHUP: "hung up (SIGHUP)"}


class Stop:
    """What stopped the command, if anything; ``check()`` raises it again after the run in
    flight, as a KeyboardInterrupt raised in a destructor or a weakref callback is printed and
    dropped and the study would otherwise run on and exit 0."""

    def __init__(self) -> None:
        self.seen: list[int] = []

    def check(self) -> None:
        if self.seen:
            raise KeyboardInterrupt

    @property
    def signum(self) -> int:
        return self.seen[0] if self.seen else signal.SIGINT  # a KeyboardInterrupt raised by hand

    @property
    def what(self) -> str:
        return WHAT[signal.Signals(self.signum)]

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


@contextlib.contextmanager
def stoppable() -> Iterator[Stop]:
    """Turn Ctrl-C, SIGTERM and SIGHUP into a KeyboardInterrupt the command unwinds from; the
    first one only, later ones are noted.

    A signal someone else handles here (a test harness, an embedding app) or that the process
    was started ignoring (``nohup``, a script's background job) is left as it is."""
    stop = Stop()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: object) -> None:
        stop.seen.append(signum)
        if len(stop.seen) == 1:
            raise KeyboardInterrupt
        # a repeat while the command unwinds (a second Ctrl-C; a daemon's client going after its
        # SIGTERM) raised inside whatever the clean-up was doing, threading's locks included, and
        # ended it in a traceback; SIGQUIT (Ctrl-\) or SIGKILL still end a stuck command at once

    expected = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL,
                signal.SIGHUP: signal.SIG_DFL}
    before = {sig: signal.getsignal(sig) for sig in expected}
    taken = [sig for sig, default in expected.items() if before[sig] is default]
    for sig in taken:
        signal.signal(sig, handler)
    try:
        yield stop
    finally:
        for sig in taken:
            signal.signal(sig, before[sig])
