"""Executors: where independent runs are computed. The engine and the sinks know nothing of them.

An executor takes a task function and its items and yields ``(item, result, error)`` as runs
finish, in completion order; the runner restores study order before writing tables, so the
tables do not depend on which executor ran them or how fast.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Protocol

from pipeline.errors import ClusterLost, InputError
from pipeline.run import stopping

POLL_S = 0.1  # how long a pool's wait may sit on a noted Ctrl-C (pipeline.run.stopping)


class Executor(Protocol):
    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Generator[tuple[Any, Any, BaseException | None]]:
        """Yield (item, result, error) for every item as it finishes.

        A generator, so that its caller can close it (``contextlib.closing``): one left paused at
        a ``yield`` by an exception in the caller (Ctrl-C) shut its pool down only when it was
        collected, and a command could hang at exit joining workers that waited for work."""
        ...  # pragma: no cover


def default_jobs() -> int:
    """The cores this process may use (respects CPU affinity, e.g. under taskset or CI)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_FORK_WORKERS = False


def fork_workers_from_this_process() -> None:
    """Make local pools fork their workers from this process rather than from a fork server.

    For a command run by the warm daemon (:mod:`pipeline.cli.daemon_server`): it has imported
    everything and loaded the kernels already, so a plain fork of it is a warm worker, where a
    fork server would start cold (a second)."""
    global _FORK_WORKERS
    _FORK_WORKERS = True


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group: let the parent alone decide what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _die_with(parent: int) -> None:
    """Make this worker die with ``parent``, the command that started its pool.

    A worker left alive by a killed command is not harmless. One forked from a daemon's
    command holds that command's descriptors (the study directory's writer lock, its client's
    connection): it kept the directory locked and the client waiting. One forked from the fork
    server holds both ends of the pool's result pipe, so it blocks for ever writing a batch
    nobody reads, and keeps the fork server alive with it (the server waits for its last
    child). The first kind is the command's child and gets the kernel's parent-death signal;
    the second is the fork server's, and a thread waits on the command's pidfd instead."""
    if os.getppid() == parent:
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG (Linux)
        except (OSError, AttributeError):  # pragma: no cover - not Linux
            return
        if os.getppid() != parent:  # the command died before the line above
            os._exit(1)
        return
    try:
        fd = os.pidfd_open(parent)  # Linux 5.3 on; the command is alive: it is starting this pool
    except ProcessLookupError:  # it died already
        os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - no pidfds: a worker may outlive a killed command
        return
    import threading

    threading.Thread(target=_exit_when_readable, args=(fd,), name="die-with-command", daemon=True).start()


def _exit_when_readable(fd: int) -> None:
    import select

    select.select([fd], [], [])  # a pidfd becomes readable when its process exits
    os._exit(1)


GROUP_SIGNALS = {signal.SIGINT, signal.SIGHUP}  # what a terminal sends the whole process group


@contextlib.contextmanager
def _group_signals_blocked() -> Iterator[None]:
    """Start the fork server (and multiprocessing's resource tracker) with Ctrl-C and SIGHUP
    blocked.

    Both reach the whole process group; the command alone decides what stops, and unwinds
    (:mod:`pipeline.run.stopping`). A Ctrl-C while the server was still importing printed its
    traceback, as the server ignores SIGINT only once started; a hang-up killed the tracker,
    which ignores only SIGINT and SIGTERM, and it was started again with a warning that
    resources might leak. The mask is inherited through exec and fork, so the workers too
    finish their batch, and die with the command if it is killed (``_die_with``)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, GROUP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _start_worker(initializer: Callable[[], None] | None, parent: int | None = None) -> None:
    _ignore_sigint()
    if parent is not None:
        _die_with(parent)
    if initializer is not None:
        initializer()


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


def _run_batch(fn: Callable[[Any], Any], batch: list[Any]) -> list[tuple[Any, BaseException | None, float]]:
    """A local task: some runs, each one's (result, error, seconds)."""
    out: list[tuple[Any, BaseException | None, float]] = []
    for item in batch:
        t0 = time.perf_counter()
        try:
            out.append((fn(item), None, time.perf_counter() - t0))
        except Exception as exc:  # noqa: BLE001 - reported per run by the runner
            out.append((None, exc, time.perf_counter() - t0))
    return out


class LocalExecutor:
    """A process pool over the local cores.

    Workers are forked from multiprocessing's fork server, which starts when this executor
    does (``start``, best called as early as the command can) and imports ``preload`` first:
    the CLI's list makes it load the compiled kernels (:mod:`pipeline.run.warm_start`). The
    server boots on another core while this process is still building its study, and every
    worker starts as a copy of it, with numba's machine code in memory; a parent that forked
    its workers itself had to load the kernels first, on the only busy core, before any run
    could start (about a second of every command; ``benchmarks/scale.md``). The server is one
    per process: the first executor's ``preload`` is the one it keeps. ``initializer`` runs
    in every worker before its first task. Where there is no fork server (Windows), workers
    are spawned.

    Runs go to the workers in small batches (about ``target_s`` of work a task, sized from the
    run times measured so far): a task costs the parent a few hundred microseconds of pickling
    and waking up, which on 20 ms runs is several per cent of a core. At most ``2 * jobs``
    tasks are in flight, so an interrupted study has little work in the air.
    """

    def __init__(self, jobs: int | None = None, initializer: Callable[[], None] | None = None,
                 target_s: float = 0.1, preload: Sequence[str] = ()):
        self.jobs = jobs or default_jobs()
        self.initializer = initializer
        self.target_s = target_s
        self.preload = tuple(preload)
        self._ctx: Any = None

    def start(self) -> LocalExecutor:
        """Start the fork server now (it imports ``preload`` while the caller goes on)."""
        if self._ctx is None:
            if _FORK_WORKERS:
                self._ctx = mp.get_context("fork")
            elif "forkserver" in mp.get_all_start_methods():
                from multiprocessing import forkserver, resource_tracker

                self._ctx = mp.get_context("forkserver")
                self._ctx.set_forkserver_preload(["pipeline.run.fork_server", *self.preload])
                with _group_signals_blocked():  # the tracker first: starting, it unblocks SIGINT here again
                    resource_tracker.ensure_running()
                with _group_signals_blocked():
                    forkserver.ensure_running()
            else:  # pragma: no cover - Windows
                self._ctx = mp.get_context("spawn")
        return self

    def run(self, fn, items):
        from collections import deque

        todo = deque(items)
        self.start()
        pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=self._ctx, initializer=_start_worker,
                                   initargs=(self.initializer, os.getpid()))
        sizer = BatchSizer(self.target_s)
        pending: dict[Future, list[Any]] = {}

        broken: list[BaseException] = []

        def fill() -> None:
            while todo and len(pending) < 2 * self.jobs and not broken:
                n = min(sizer.size(len(todo), self.jobs), len(todo))
                try:
                    fut = pool.submit(_run_batch, fn, list(itertools.islice(todo, n)))
                except BrokenProcessPool as exc:  # a worker died: the pool takes nothing more
                    broken.append(exc)
                    return
                pending[fut] = [todo.popleft() for _ in range(n)]

        try:
            fill()
            while pending:
                done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                stopping.check()  # a Ctrl-C that landed inside the pool's locks, raised from here
                finished: list[tuple[Any, Any, BaseException | None]] = []
                for fut in done:
                    batch = pending.pop(fut)
                    exc = fut.exception()  # the task itself failed: a worker died, or it did not pickle
                    if exc is not None:
                        finished.extend((item, None, exc) for item in batch)
                        continue
                    for item, (result, error, seconds) in zip(batch, fut.result()):
                        sizer.observe(seconds)
                        finished.append((item, result, error))
                fill()  # before the caller writes these runs' rows: the workers are never idle
                yield from finished
            while broken and todo:  # never started: the runner reports each as failed
                yield todo.popleft(), None, broken[0]
        except BaseException:  # closed early (the caller's Ctrl-C) or interrupted here
            _stop_workers(pool)
            raise
        finally:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=True, cancel_futures=True)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the workers of a pool whose caller has gone, rather than wait for their batches: the
    runs in flight would be thrown away, and a log stage's batch of recordings kept a Ctrl-C
    waiting for seconds. What a worker writes itself goes through a temporary file, which the
    next command clears away."""
    terminate = getattr(pool, "terminate_workers", None)  # Python 3.14 on
    if terminate is not None:
        terminate()
        return
    processes = getattr(pool, "_processes", None) or {}
    for proc in list(processes.values()):
        with contextlib.suppress(Exception):
            proc.terminate()


class RunFailed(Exception):
    """A run's exception as it crossed a process boundary (its type name kept in the message)."""


class BatchSizer:
    """How many runs go into the next task: enough for about ``target_s`` of work, learned
    from the run times measured so far, and small enough that every worker stays busy to the
    end. Before any run time is known, one run a task probes it. ``fixed`` forces a size.
    """

    def __init__(self, target_s: float = 1.0, fixed: int | None = None):
        self.target_s = target_s
        self.fixed = fixed
        self.total = 0.0
        self.count = 0

    def observe(self, seconds: float) -> None:
        self.total += seconds
        self.count += 1

    def size(self, remaining: int, workers: int) -> int:
        if self.fixed is not None:
            return max(1, self.fixed)
        if self.count == 0:
            return 1
        mean = max(self.total / self.count, 1e-4)
        share = -(-remaining // (2 * max(1, workers)))  # ceil: the tail still reaches every worker
        return max(1, min(round(self.target_s / mean), share))


# Dask settings for many short runs (quieter worker bookkeeping: the file says why and what it costs);
# the local cluster uses them, and a cluster started by hand takes them through DASK_CONFIG
DASK_SETTINGS = Path(__file__).with_name("dask.yaml")


def dask_settings() -> dict[str, Any]:
    """``DASK_SETTINGS`` as dotted keys, for ``dask.config.set`` (which, given a nested mapping,
    would replace the whole ``distributed`` section rather than the few keys in the file)."""
    import yaml

    def flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
        return out

    return flat(yaml.safe_load(DASK_SETTINGS.read_text(encoding="utf-8")))


REPORT_EVERY_S = 0.5  # a Dask batch sends its finished runs' outcomes at most this often (see benchmarks/scale.md)


def _dask_batch(fn: Callable[[Any], Any], batch: list[tuple[int, Any]], queue_name: str, done_name: str,
                report_every_s: float = REPORT_EVERY_S) -> int:
    """A Dask task: run a batch, putting the finished runs' outcomes on the client's queue as it
    goes, a group every ``report_every_s`` (so results stream back while the batch runs, and the
    scheduler, which relays the queue, handles a message per group rather than per run). A
    batch the scheduler re-runs (its worker died) skips the runs the client already has, from
    the shared ``done`` variable; the runs of the group a dead worker had not sent (up to
    ``report_every_s`` of work, plus the run in progress) are redone.
    """
    import time as _time

    from distributed import Queue, Variable

    queue = Queue(queue_name)
    try:
        done = set(Variable(done_name).get(timeout=1) or ())
    except Exception:  # noqa: BLE001 - no variable (an old client): nothing done
        done = set()
    ran = 0
    group: list[tuple[int, Any, Exception | None, float]] = []
    sent = _time.perf_counter()
    for index, item in batch:
        if index in done:
            continue
        t0 = _time.perf_counter()
        try:
            outcome: tuple[Any, Exception | None] = (fn(item), None)
        except Exception as exc:  # noqa: BLE001 - reported per run by the runner
            outcome = (None, RunFailed(f"{type(exc).__name__}: {exc}"))
        now = _time.perf_counter()
        group.append((index, outcome[0], outcome[1], now - t0))
        ran += 1
        if now - sent >= report_every_s:
            queue.put(group)
            group, sent = [], now
    if group:
        queue.put(group)
    return ran


class DaskExecutor:
    """Runs on a Dask distributed cluster: an existing one (``address``) or a local one.

    Runs go to the workers in batches (tasks of about ``target_s`` of work, sized from the run
    times measured so far; ``batch`` forces a size), which cuts the per-task overhead that
    dominates short runs. Each run's outcome still streams back as soon as it is done, through
    a Dask queue. A run that raises is retried up to ``retries`` times; when a batch's worker
    dies, only the batch's runs that had not reported are run again (by the scheduler's own
    rescheduling, which skips the finished ones, or by a new batch). Results come in
    completion order; the runner restores study order. ``report_every_s`` trades scheduler
    messages against the work a dead worker takes with it (its unsent group of outcomes).

    ``while_waiting`` is called once, in this process, as soon as every worker has a full batch
    ahead of it (the first, one-run batches that measure the run time are back): work of the
    caller's that need not delay the first tasks. On a running cluster nothing else delays
    them, so the client's own start (importing the table libraries, a third of a second) is
    better spent there than before the first task.
    """

    def __init__(self, address: str | None = None, jobs: int | None = None, retries: int = 3,
                 batch: int | None = None, target_s: float = 1.0, initializer: Callable[[], None] | None = None,
                 report_every_s: float = REPORT_EVERY_S, while_waiting: Callable[[], None] | None = None,
                 note: Callable[[str], None] | None = None):
        self.address = address
        self.note = note
        self.while_waiting = while_waiting
        self.report_every_s = report_every_s
        self.initializer = initializer
        self.jobs = jobs or default_jobs()
        self.retries = retries
        self.batch = batch
        self.target_s = target_s
        self._connected: tuple[Any, Any] | None = None

    def connect(self) -> None:
        """Connect now, so that a bad --scheduler fails before the study directory is touched."""
        if self._connected is None:
            self._connected = self._client()

    def _client(self):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--executor dask: install the dask extra (pip install 'disk-assembly[dask]')") from None
        dask.config.set({"distributed.scheduler.allowed-failures": self.retries})
        if self.address:
            return _connect(Client, self.address), None
        with dask.config.set(dask_settings()):  # read as the scheduler and the nannies start
            cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster

    def run(self, fn, items):
        import logging

        items = list(items)
        if not items:
            return
        client, cluster = self._connected or self._client()
        self._connected = None  # closed below: a second run connects anew
        quiet = _QuietConnectionLoss()
        logging.getLogger("distributed.client").addFilter(quiet)
        try:
            if cluster is not None:  # ours, in this command's process group (see dask_warm_up)
                from pipeline.run.dask_warm_up import LeaveInterruptsToTheClient

                _register(client, LeaveInterruptsToTheClient(), self.address)
            if self.initializer is not None:  # every worker, before its first task (see dask_warm_up)
                from pipeline.run.dask_warm_up import WarmUp

                _register(client, WarmUp(self.initializer), self.address)
            yield from self._run(client, cluster, fn, items)
        except Exception as exc:
            if isinstance(exc, (InputError, ClusterLost)) or not _connection_lost(client, exc):
                raise
            quiet.all = True  # the client's own tracebacks of its reconnecting: the line below says it
            raise ClusterLost(f"lost the Dask scheduler{f' at {self.address}' if self.address else ''} "
                              f"({_first_line(exc)}): the finished runs are kept; run the same command again to "
                              "resume once the scheduler and its workers are back") from None
        finally:
            with contextlib.suppress(Exception):
                client.close()
            if cluster is not None:
                cluster.close()
            logging.getLogger("distributed.client").removeFilter(quiet)

    def _run(self, client: Any, cluster: Any, fn: Callable[[Any], Any], items: list[Any]):
        import uuid
        from collections import deque

        from distributed import Queue, Variable
        from distributed import wait as dask_wait

        key = uuid.uuid4().hex
        queue, done_var = Queue(f"disk-assembly-{key}", client=client), Variable(f"disk-assembly-done-{key}",
                                                                                  client=client)
        present = len(client.scheduler_info().get("workers", {}))
        if not present and self.address and self.note is not None:  # else a silent wait: for jobs still queued?
            self.note(f"the Dask scheduler at {self.address} has no workers yet: the study starts when one joins "
                      "(Ctrl-C to stop)")
        workers = max(1, present or self.jobs)
        sizer = BatchSizer(self.target_s, self.batch)
        todo: deque[int] = deque(range(len(items)))
        done: set[int] = set()
        tries: dict[int, int] = {}
        in_flight: dict[Any, list[int]] = {}
        rechecked: set[Any] = set()
        published, last_publish = 0, time.monotonic()
        done_var.set([])  # a batch that finds no variable would wait for one
        probes: set[Any] = set()  # batches sized before any run time was known
        while_waiting = self.while_waiting

        def fail_or_retry(i: int, exc: BaseException) -> bool:
            """True if run i is given up (report it), False if it goes back in the queue."""
            tries[i] = tries.get(i, 0) + 1
            if tries[i] > self.retries:
                return True
            todo.appendleft(i)
            return False

        try:
            while todo or in_flight:
                while todo and len(in_flight) < 2 * workers:
                    n = min(sizer.size(len(todo), workers), len(todo))
                    idx = [todo.popleft() for _ in range(n)]
                    fut = client.submit(_dask_batch, fn, [(i, items[i]) for i in idx], queue.name, done_var.name,
                                        self.report_every_s, pure=False)
                    in_flight[fut] = idx
                    if sizer.count == 0:
                        probes.add(fut)
                if while_waiting is not None and sizer.count and probes.isdisjoint(in_flight):
                    while_waiting()
                    while_waiting = None
                with contextlib.suppress(TimeoutError):  # no batch finished: read the queue anyway
                    dask_wait(list(in_flight), timeout=max(self.report_every_s, 0.01), return_when="FIRST_COMPLETED")
                stopping.check()  # a Ctrl-C that landed inside the client's locks, raised from here
                finished = [f for f in in_flight if f.done()]
                for i, result, exc, seconds in itertools.chain.from_iterable(queue.get(batch=True)):
                    if i in done:
                        continue  # reported twice: a batch re-run by the scheduler raced the variable
                    if exc is not None and not fail_or_retry(i, exc):
                        continue
                    done.add(i)
                    sizer.observe(seconds)
                    yield items[i], result, exc
                for fut in finished:
                    idx = in_flight.pop(fut)
                    waiting = set(todo)
                    lost = [i for i in idx if i not in done and i not in waiting]
                    if not lost:
                        continue
                    if fut.status == "finished" and fut not in rechecked:
                        rechecked.add(fut)  # its outcomes were put before it returned: read them next round
                        in_flight[fut] = lost
                        continue
                    why = (fut.exception() if fut.status == "error" else None) or RunFailed(
                        "the batch ended without reporting these runs")
                    for i in lost:
                        if fail_or_retry(i, why):
                            done.add(i)
                            yield items[i], None, why
                if len(done) > published and time.monotonic() - last_publish > self.report_every_s:
                    done_var.set(sorted(done))  # for batches the scheduler re-runs after a worker died
                    published, last_publish = len(done), time.monotonic()
        except BaseException as exc:
            if cluster is not None and not isinstance(exc, Exception):  # Ctrl-C, or the caller stopped
                import logging

                # the local cluster's scheduler runs in this process: closed under running batches, it
                # logs tracebacks of the requests it drops; the command says it was interrupted
                logging.getLogger("distributed").setLevel(logging.CRITICAL)
            raise
        finally:
            with contextlib.suppress(Exception):
                done_var.delete()


EXECUTORS = ("local", "dask")


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [""])[0][:200] or type(exc).__name__


def _connection_lost(client: Any, exc: BaseException) -> bool:
    """Whether ``exc`` means the scheduler is gone (its futures cancelled, the comm closed)."""
    import asyncio
    import concurrent.futures

    if getattr(client, "status", "running") not in ("running", "newly-created"):
        return True
    return isinstance(exc, (asyncio.CancelledError, concurrent.futures.CancelledError, OSError)) or \
        type(exc).__name__ in ("FuturesCancelledError", "CommClosedError", "StreamClosedError")


class _QuietConnectionLoss:
    """A logging filter for the Dask client: drops the tracebacks it logs while the scheduler is
    unreachable (it reconnects, then gives up), which came before the command's own line; with
    ``all`` set (the command has said the scheduler is lost), everything it logs."""

    def __init__(self) -> None:
        self.all = False

    def filter(self, record: Any) -> bool:
        if self.all:
            return False
        exc = record.exc_info[1] if record.exc_info else None
        lost = isinstance(exc, OSError) or type(exc).__name__ in ("CancelledError", "CommClosedError")
        return exc is None or not lost


def _register(client: Any, plugin: Any, address: str | None) -> None:
    """``client.register_plugin``, waited for between Ctrl-C checks, its failure one line.

    The call waits for every worker's setup, with no timeout: a worker that cannot import this
    project, joined after the plugin was first registered, stays registered with the scheduler
    until its time to live runs out (about ten minutes), and the command sat in the call with
    Ctrl-C and SIGTERM noted but never raised (the call is inside distributed's code)."""
    import threading

    box: dict[str, BaseException] = {}

    def register() -> None:
        try:
            client.register_plugin(plugin)
        except BaseException as exc:  # noqa: BLE001 - reported below, in one line
            box["error"] = exc

    thread = threading.Thread(target=register, name="dask-register-plugin", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(POLL_S)
        stopping.check()
    if "error" in box:
        exc = box["error"]
        where = f"--scheduler {address}" if address else "the local Dask cluster"
        if "No module named" in str(exc) or isinstance(exc, ImportError):
            raise InputError(f"{where}: a worker cannot import this project ({_first_line(exc)}): every worker "
                             "needs disk-assembly installed in its Python environment, the same version as "
                             "here (the README's Dask section)") from None
        if isinstance(exc, Exception) and _connection_lost(client, exc):
            raise exc
        raise InputError(f"{where}: a worker failed to set up ({_first_line(exc)})") from None


def _connect(client_class: Any, address: str, timeout_s: float = 10.0) -> Any:
    """A client of the scheduler at ``address``, or one line saying why not.

    Client's own timeout covers the TCP connect only: a server that accepts the connection
    but never answers Dask's handshake (an HTTP server, say) held it forever, so the connection
    is made on a thread this waits for. Anything it raises (a bad address, a reply that is not
    Dask's) is the address's fault, not a bug of ours.
    """
    import threading

    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = client_class(address, timeout=f"{timeout_s:g}s")
        except BaseException as exc:  # noqa: BLE001 - reported below, in one line
            box["error"] = exc

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(timeout_s + 5)
    if thread.is_alive():
        raise InputError(f"--scheduler {address}: no Dask scheduler answered within {timeout_s + 5:g} s "
                         "(is something else listening there?)")
    if "error" in box:
        exc = box["error"]
        why = (str(exc).splitlines() or [""])[0][:200] or type(exc).__name__
        raise InputError(f"--scheduler {address}: cannot connect ({why})")
    return box["client"]


def make_executor(kind: str, scheduler: str | None = None, jobs: int | None = None, n_runs: int = 2,
                  retries: int = 3, initializer: Callable[[], None] | None = None,
                  batch: int | None = None, preload: Sequence[str] = (),
                  while_waiting: Callable[[], None] | None = None,
                  note: Callable[[str], None] | None = None) -> Executor:
    """The executor a command line asks for, already started (``local`` with one job, or one run
    and no ``preload``, runs inline).

    ``initializer`` runs once before work starts: in this process (one run inline), in every
    local worker, or on every Dask worker before its first task. ``preload``: the modules
    the local pool's fork server imports (see ``LocalExecutor``). ``while_waiting``: see
    ``DaskExecutor``; any other executor calls it at once. ``note``: where the Dask executor
    says what it waits for (a scheduler without workers).
    """
    if kind not in EXECUTORS:
        raise InputError(f"--executor {kind}: expected one of {', '.join(EXECUTORS)}")
    if scheduler and kind != "dask":
        raise InputError("--scheduler: only with --executor dask")
    if kind == "dask":
        dask_ex = DaskExecutor(scheduler, jobs, retries, batch=batch, initializer=initializer,
                               while_waiting=while_waiting, note=note)
        if scheduler:  # a local cluster starts with the first run, as before
            dask_ex.connect()
        return dask_ex
    ex: Executor
    if jobs == 1 or (n_runs <= 1 and not preload):
        if initializer is not None:
            initializer()
        ex = InlineExecutor()
    else:
        # one run, too, goes to a worker when a fork server warms one up: the warm-up then runs
        # beside this process's own start instead of after it (1.30 s a command, against 1.61 s inline)
        ex = LocalExecutor(min(jobs or default_jobs(), max(1, n_runs)), initializer, preload=preload).start()
    if while_waiting is not None:  # after the fork server starts: beside its loading the kernels
        while_waiting()
    return ex
