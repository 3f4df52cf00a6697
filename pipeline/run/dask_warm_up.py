"""The kernels' warm-up on every Dask worker, before its first task.

Without it a worker compiles (or loads from numba's cache) the kernels inside its first run,
whose ``compute_s`` then counts the compile: about 0.6 s with a warm cache, a minute on a
fresh checkout. Imported only by the Dask executor (it needs ``distributed``).
"""

from __future__ import annotations

import asyncio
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
