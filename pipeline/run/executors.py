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

from pipeline.errors import InputError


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


def _interrupted(exc: BaseException | None) -> bool:
    """Whether ``exc`` is a Ctrl-C in disguise: one landing inside a compiled kernel comes
    out as a SystemError whose cause chain holds the KeyboardInterrupt."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class InlineExecutor:
    """Runs in this process, one after another: for one run, tests and debugging."""

    def run(self, fn, items):
        for item in items:
            try:
                yield item, fn(item), None
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # noqa: BLE001 - reported per run by the runner
                if _interrupted(exc):
                    raise KeyboardInterrupt from exc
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


class DaskExecutor:
    """Runs on a Dask distributed cluster: an existing one (``address``) or a local one.

    Tasks are submitted with ``pure=False`` (a rerun is a new task) and ``retries``: a task
    that raises is retried, and a task whose worker dies is rescheduled by the scheduler up
    to ``distributed.scheduler.allowed-failures`` times (set to ``retries`` here for a local
    cluster). Results stream back in completion order.
    """

    def __init__(self, address: str | None = None, jobs: int | None = None, retries: int = 3):
        self.address = address
        self.jobs = jobs or default_jobs()
        self.retries = retries

    def _client(self):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--executor dask: install the dask extra (pip install 'disk-assembly[dask]')") from None
        dask.config.set({"distributed.scheduler.allowed-failures": self.retries})
        if self.address:
            try:
                return Client(self.address, timeout="10s"), None
            except OSError as exc:
                raise InputError(f"--scheduler {self.address}: cannot connect ({exc})") from None
        cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster

    def run(self, fn, items):
        from distributed import as_completed

        items = list(items)
        client, cluster = self._client()
        try:
            futures = {client.submit(fn, item, pure=False, retries=self.retries): i for i, item in enumerate(items)}
            for fut in as_completed(futures):
                item = items[futures[fut]]
                try:
                    yield item, fut.result(), None
                except (KeyboardInterrupt, SystemExit):
                    raise
                except Exception as exc:  # noqa: BLE001 - reported per run by the runner
                    yield item, None, exc
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


EXECUTORS = ("local", "dask")


def make_executor(kind: str, scheduler: str | None = None, jobs: int | None = None, n_runs: int = 2,
                  retries: int = 3, initializer: Callable[[], None] | None = None) -> Executor:
    """The executor a command line asks for (``local`` runs one run inline).

    ``initializer`` runs once in this process before local work starts (the runner's kernel
    warm-up: forked workers then start with the compiled code in memory).
    """
    if kind not in EXECUTORS:
        raise InputError(f"--executor {kind}: expected one of {', '.join(EXECUTORS)}")
    if scheduler and kind != "dask":
        raise InputError("--scheduler: only with --executor dask")
    if kind == "dask":
        return DaskExecutor(scheduler, jobs, retries)
    if n_runs <= 1 or jobs == 1:
        if initializer is not None:
            initializer()
        return InlineExecutor()
    return LocalExecutor(jobs, initializer)
