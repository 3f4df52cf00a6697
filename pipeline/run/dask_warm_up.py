"""Worker plugins: the kernels' warm-up on every Dask worker, before its first task, and Ctrl-C
left to the client on the workers of a local cluster.

Without the warm-up a worker compiles (or loads from numba's cache) the kernels inside its
first run, whose ``compute_s`` then counts the compile: about 0.6 s with a warm cache, a
minute on a fresh checkout. Imported only by the Dask executor (it needs ``distributed``).
"""

from __future__ import annotations

import asyncio
import logging
import signal
from collections.abc import Callable

from distributed.diagnostics.plugin import WorkerPlugin

NAME = "disk-assembly-warm-up"


class WarmUp(WorkerPlugin):
    """Runs ``fn`` once on each worker, now and on every worker that joins later. Registering
    it again under the same name (the next study) runs the new ``fn`` on every worker."""

    name = NAME

    def __init__(self, fn: Callable[[], None]):
        self.fn = fn

    async def setup(self, worker) -> None:  # a thread: a minute of compiling must not stall the event loop
        await asyncio.get_running_loop().run_in_executor(None, self.fn)


class LeaveInterruptsToTheClient(WorkerPlugin):
    """For the workers of the local cluster a command starts: they are in its process group, so
    a Ctrl-C at the terminal reached each of them too, and each printed its own tracebacks
    (about 65 lines) before the command's one line. The command stops them itself when it is
    interrupted. Never for a cluster of the user's: Ctrl-C there must stop a worker."""

    name = "disk-assembly-leave-interrupts"

    async def setup(self, worker) -> None:  # on the worker's event loop, in its main thread
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # and the cluster closed under a running batch is no news: the command says it was interrupted
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
