"""Stopping a long command: Ctrl-C, SIGTERM and SIGHUP all keep what is finished, and say so.

A batch scheduler ends a job with SIGTERM (SLURM, PBS and Kubernetes send SIGKILL only a grace
period later) and a closed terminal sends SIGHUP. Left at their defaults they killed the command
on the spot: the finished runs survived (they are checkpointed) and the pool's workers died with
it, but multiprocessing's semaphores and temporary directory were left behind with a warning,
and nobody was told the study resumes. Handled as Ctrl-C is, they unwind the same way; the
command then exits 128 + the signal's number, the status a shell reports for a command the
signal killed.

Where the signal lands matters. Python raises a handler's exception wherever the main thread
is, and one raised inside the standard library's locks and queues (between a lock's acquire and
the ``try`` that releases it, in a queue's feeder) left a lock held: a Ctrl-C that arrived while
the pool was handed work could hang the command for ever at exit, joining workers that never
got their stop. There the handler only notes the signal, and the executors' wait loops, which
wake every fraction of a second, raise it (``check``) from their own code.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from types import FrameType

WHAT = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)", signal.SIGHUP: "hung up (SIGHUP)"}

_STDLIB = os.path.dirname(threading.__file__)
# where an exception raised from a signal handler can leave a lock held, a queue half fed or a
# live display's refresh thread waiting: the handler leaves the signal to ``check`` there
_UNSAFE = tuple(os.path.join(_STDLIB, name) for name in (
    "threading.py", "queue.py", "selectors.py", "multiprocessing", "concurrent", "logging", "asyncio"))
_UNSAFE_PACKAGES = (f"{os.sep}rich{os.sep}", f"{os.sep}distributed{os.sep}", f"{os.sep}tornado{os.sep}")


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


_active: list[Stop] = []


def check() -> None:
    """Raise the signal the handler noted but left to the code it landed in (see the module's
    docstring); for loops that wait on a pool, between their waits."""
    if _active and threading.current_thread() is threading.main_thread():
        _active[-1].check()


def _interruptible(frame: FrameType | None) -> bool:
    while frame is not None:
        name = frame.f_code.co_filename
        if name.startswith(_UNSAFE) or any(p in name for p in _UNSAFE_PACKAGES):
            return False
        frame = frame.f_back
    return True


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

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.seen.append(signum)
        if len(stop.seen) == 1 and _interruptible(frame):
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
    _active.append(stop)
    try:
        yield stop
    finally:
        _active.remove(stop)
        for sig in taken:
            signal.signal(sig, before[sig])
