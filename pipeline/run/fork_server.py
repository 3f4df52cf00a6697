"""Imported first by the local pool's fork server (multiprocessing's ``forkserver``), never by a command.

Two things a worker forked from the server must not inherit from the way multiprocessing
starts processes that are not forked from their parent:

- Ctrl-C: it reaches the whole process group, and the server ignores it only once its
  imports are done; a Ctrl-C during them would print a traceback and break the pool. The
  parent alone decides what stops.
- the main module: each worker would run the command's ``__main__`` file again (so that
  functions defined there unpickle), and a user's script without an ``if __name__ ==
  "__main__"`` guard would start its whole study again in every worker. A worker runs the
  package's task functions, never the main module's.

The server also ends with the command that started it. It starts with Ctrl-C blocked (the
command alone decides what stops: ``executors._group_signals_blocked``), so a command
interrupted while the server was still importing left it to finish loading the kernels, seconds
of CPU, before it noticed; a thread waiting on the command's pidfd ends it at once. Workers, the
server's forks, do not inherit the thread; they have their own (``executors._die_with``).

And one a worker must not print: a worker forked after its command shut the pool down (a
Ctrl-C while the pool was still starting its workers) finds the pool's semaphores unlinked,
and the server printed its FileNotFoundError under the command's "interrupted" line. It has
nothing to run and nothing to report.
"""

import os
import select
import signal
import sys
import threading
import traceback
from multiprocessing import spawn

signal.signal(signal.SIGINT, signal.SIG_IGN)


def _exit_with(pidfd: int) -> None:
    select.select([pidfd], [], [])  # readable once the command has exited
    os._exit(0)


try:
    _command = os.pidfd_open(os.getppid())  # Linux 5.3 on
except (OSError, AttributeError):  # pragma: no cover - no pidfds: the server notices at its next request
    pass
else:
    threading.Thread(target=_exit_with, args=(_command,), name="exit-with-command", daemon=True).start()


def _quiet_when_the_pool_is_gone(kind, exc, tb):
    if issubclass(kind, FileNotFoundError) and any(
            f.name == "__setstate__" and f.filename.endswith("synchronize.py") for f in traceback.extract_tb(tb)):
        return
    sys.__excepthook__(kind, exc, tb)


sys.excepthook = _quiet_when_the_pool_is_gone  # the server's children (the workers) inherit it
spawn._fixup_main_from_path = lambda main_path: None  # type: ignore[attr-defined]
spawn._fixup_main_from_name = lambda mod_name: None  # type: ignore[attr-defined]
