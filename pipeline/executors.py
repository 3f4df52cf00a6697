"""Executors: where independent runs are computed. The engine and the sinks know nothing of them.

An executor takes a task function and its items and yields ``(item, result, error)`` as runs
finish, in completion order; the runner restores study order before writing tables, so the
tables do not depend on which executor ran them or how fast.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol


class Executor(Protocol):
    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[Any, Any, BaseException | None]]:
        """Yield (item, result, error) for every item as it finishes."""
        ...  # pragma: no cover


def default_jobs() -> int:
    """The cores this process may use (respects CPU affinity, e.g. under taskset or CI)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group: let the parent alone decide what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class InlineExecutor:
    """Runs in this process, one after another: for one run, tests and debugging."""

    def run(self, fn, items):
        for item in items:
            try:
                yield item, fn(item), None
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # noqa: BLE001 - reported per run by the runner
                yield item, None, exc


class LocalExecutor:
    """A process pool over the local cores.

    Workers are forked after the parent has loaded the compiled kernels, so they start with
    the machine code in memory instead of each loading numba's cache. At most ``2 * jobs``
    runs are in flight, so an interrupted study has little work in the air.
    """

    def __init__(self, jobs: int | None = None, initializer: Callable[[], None] | None = None):
        self.jobs = jobs or default_jobs()
        self.initializer = initializer

    def run(self, fn, items):
        items = list(items)
        if self.initializer is not None:
            self.initializer()
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx, initializer=_ignore_sigint)
        pending: dict[Future, Any] = {}
        it = iter(items)
        try:
            for item in it:
                pending[pool.submit(fn, item)] = item
                if len(pending) >= 2 * self.jobs:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    item = pending.pop(fut)
                    exc = fut.exception()
                    yield item, (None if exc else fut.result()), exc
                    nxt = next(it, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt)] = nxt
        finally:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=True, cancel_futures=True)
