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
"""

import signal
from multiprocessing import spawn

signal.signal(signal.SIGINT, signal.SIG_IGN)
spawn._fixup_main_from_path = lambda main_path: None  # type: ignore[attr-defined]
spawn._fixup_main_from_name = lambda mod_name: None  # type: ignore[attr-defined]
