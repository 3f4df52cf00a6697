"""What the commands share: the consoles, the one-line error boundary, option types, rendering."""

from __future__ import annotations

import errno
import functools
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from pipeline.errors import ClusterLost, InputError


class _Console(Console):
    def on_broken_pipe(self) -> None:
        """Output cut off by its reader (``| head``): the rest goes nowhere, and the command ends
        with its own status. Rich exited 1 there, after the study's tables were all written."""
        try:
            fd = self.file.fileno()
        except (AttributeError, OSError, ValueError):  # not a file descriptor's stream: nothing to redirect
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)


err = _Console(stderr=True)
out = _Console()


def bind_consoles() -> None:
    """Fit the consoles to this process's terminal: at import, and again in a command the warm
    daemon runs, whose stdout and stderr are its client's (every module holds these two objects)."""
    # no emoji codes: rich turned the ":abc" of `--connect nonsense:abc` in an error message into a symbol
    err.__init__(stderr=True, emoji=False)  # type: ignore[misc]
    out.__init__(width=None if sys.stdout.isatty() else 120, emoji=False)  # type: ignore[misc] # logs, CI: no wrap


bind_consoles()

F = TypeVar("F", bound=Callable[..., Any])


# the path is the problem (choose another); any other errno (ENOSPC, EIO) is the disk's
_PATH_ERRNOS = {errno.EEXIST, errno.ENOTDIR, errno.EISDIR, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOENT,
                errno.ENAMETOOLONG}


def user_errors(fn: F) -> F:
    """Turn InputError into a one-line message and exit status 2 (never a traceback).

    A file system error on a path (an --out that is a file, a read-only or full disk) is one
    line too, naming the path: status 2 when another path would do, 1 when the disk itself failed.
    Every write is atomic and every finished run checkpointed, so nothing half-written is left.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except ClusterLost as exc:
            err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None
        except OSError as exc:
            if exc.filename is None:
                raise
            path = f"{exc.filename} -> {exc.filename2}" if exc.filename2 else str(exc.filename)
            err.print(f"[bold red]error:[/] {escape(path)}: {escape(exc.strerror or str(exc))}", highlight=False,
                      soft_wrap=True)
            raise typer.Exit(2 if exc.errno in _PATH_ERRNOS else 1) from None

    return wrapper  # type: ignore[return-value]


def overrides(sets: list[str] | None) -> dict[str, Any]:
    """``--set KEY=VALUE`` options as typed parameter changes."""
    from pipeline.model.params import parse_override

    out: dict[str, Any] = {}
    for text in sets or []:
        key, value = parse_override(text)
        if key in out and out[key] != value:  # the last one won, unsaid (a key twice in a file is refused too)
            raise InputError(f"--set {key}: given twice ({out[key]!r} and {value!r}); give it once")
        out[key] = value
    return out


def mean_std(row: Any, metric: str, fmt: str = ".3g") -> str:
    """``mean ± std`` of a summary row's ``<metric>_mean`` and ``<metric>_std``; the mean alone for
    a single run, whose std is undefined (not ``± nan``)."""
    def sig(x: float, f: str) -> str:  # significant digits kept, trailing zeros too (4.60, 17.0; not 4.6, 17)
        return format(x, "#" + f).rstrip(".") if "g" in f else format(x, f)

    mean, std = row[metric + "_mean"], row[metric + "_std"]
    return sig(mean, fmt) if std != std else f"{sig(mean, fmt)} ± {sig(std, '.2g')}"


# ---------------------------------------------------------------- options shared by simulate and sweep

_EX = "Executor"
ExecutorOpt = Annotated[str, typer.Option("--executor", "-e", metavar="local|dask",
                                          help="local (process pool) or dask.", rich_help_panel=_EX)]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", help="With --executor dask: the address of a running Dask scheduler, e.g. tcp://HOST:8786 "
    "\\[default: start a local cluster].", rich_help_panel=_EX)]
SharedDirOpt = Annotated[bool, typer.Option(
    "--shared-dir", help="With --scheduler: Dask workers write to --out themselves, which must then be the same "
    "path on every worker (a shared file system: NFS, Lustre); otherwise they return their files to this "
    "process.", rich_help_panel=_EX)]
JobsOpt = Annotated[int | None, typer.Option("--jobs", "-j", min=1, help="Worker processes \\[default: all cores].",
                                             rich_help_panel=_EX)]
RetriesOpt = Annotated[int, typer.Option("--retries", min=0, help="Times a run is retried when it fails or its "
                                         "worker dies.", rich_help_panel=_EX)]
BatchOpt = Annotated[int | None, typer.Option(
    "--batch", min=1, help="Runs per Dask task \\[default: sized to about 1 s of work from the measured run "
    "times].", rich_help_panel=_EX)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="Override a parameter, KEY=VALUE (repeatable), e.g. --set k3=32.")]
FreshOpt = Annotated[bool, typer.Option("--fresh", help="Discard earlier results in the output directory.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or summary.")]


def make_executor(kind: str, scheduler: str | None, jobs: int | None, runs: Sequence[Any], retries: int,
                  batch: int | None = None, record: bool = False) -> Any:
    """The executor the options ask for, started. Call it as soon as the runs are known and
    before the heavy imports: a local pool's fork server then loads the kernels on another
    core while this process goes on (``pipeline.run.warm_start``). Every Dask worker starts
    with the kernels compiled for the methods and policies of ``runs``.

    The libraries the tables need are imported here too: for the local pool at once, beside
    the fork server's start; for Dask once its workers have work (``DaskExecutor``), since
    the workers of a running cluster are warm and the first tasks wait on nothing else."""
    from pipeline.run import executors

    if batch is not None and kind != "dask":
        raise InputError("--batch: only with --executor dask (the local pool sizes its own small batches)")
    initializer = None
    if kind == "dask":
        from pipeline.run.runner import warm_up, warm_up_runs

        initializer = functools.partial(warm_up, warm_up_runs(runs))
    return executors.make_executor(kind, scheduler, jobs, len(runs), retries, initializer=initializer, batch=batch,
                                   preload=_preload(record), while_waiting=load_table_libraries,
                                   note=lambda m: err.print(f"note: {escape(m)}", highlight=False, soft_wrap=True))


def load_table_libraries() -> None:
    """Import what the tables need (pandas, pyarrow): a third of a second of this process's time."""
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401


def start_local_pool(kind: str, jobs: int | None, record: bool = False) -> None:
    """Start the local pool's fork server at once, before the study is built: it is the longest
    part of a short command's start (``make_executor``). If the study turns out to be one run
    (run inline), the server finishes its imports unused and exits with this process."""
    if kind == "local" and jobs != 1:
        from pipeline.run.executors import LocalExecutor

        LocalExecutor(jobs, preload=_preload(record)).start()


def start_local_pool_early(argv: list[str]) -> None:
    """``start_local_pool`` from the raw arguments, before typer parses them (a quarter of a
    second, most of it typer importing pydantic): the fork server, the longest part of a short
    command's start, then boots beside it. A hint only: if it guesses wrong, the command starts
    the server itself (``make_executor``), or the unused server finishes its imports and exits
    with this process."""
    if not argv or argv[0] not in ("simulate", "sweep") or {"--help", "--version"} & set(argv):
        return
    value: dict[str, str] = {}
    for i, a in enumerate(argv):
        for long, short in (("--executor", "-e"), ("--jobs", "-j")):
            if a in (long, short) and i + 1 < len(argv):
                value[long] = argv[i + 1]
            elif a.startswith(long + "="):
                value[long] = a[len(long) + 1:]
            elif a.startswith(short) and len(a) > 2 and not a.startswith("--"):
                value[long] = a[2:]
    if value.get("--executor", "local") != "local" or value.get("--jobs") == "1":
        return
    streamed = bool({"--spawn", "--serve-web", "--connect"} & {a.split("=")[0] for a in argv})
    record = "--no-record" not in argv if argv[0] == "simulate" else "--record" in argv
    start_local_pool("local", None, record or streamed)


def _preload(record: bool) -> list[str]:
    # the kernels, and rerun for recordings: imported once by the fork server, not by every worker
    return ["pipeline.run.warm_start", *(["pipeline.sinks.recording"] if record else [])]


def check_executor_options(executor: str, scheduler: str | None, jobs: int | None, shared_dir: bool) -> None:
    """Refuse options that the chosen executor would ignore, before anything starts."""
    if shared_dir and (executor != "dask" or scheduler is None):
        raise InputError("--shared-dir: only with --executor dask --scheduler ADDRESS (the local pool's and a local "
                         "cluster's workers write to --out themselves)")
    if jobs is not None and executor == "dask" and scheduler is not None:
        raise InputError("--jobs: not with --scheduler (the cluster's workers run the study: start as many as you "
                         "want there)")


def workers_share_output(executor: str, scheduler: str | None, shared_dir: bool) -> bool:
    """Whether the workers can write under --out themselves (anything but a remote Dask cluster)."""
    return executor != "dask" or scheduler is None or shared_dir


def output_directory(target: Path, executor: str, scheduler: str | None, shared_dir: bool) -> Path:
    """--out as the workers must see it: with --shared-dir they write there themselves, from
    their own working directories, so a relative path is made absolute (the shared file system
    is at the same path on every host)."""
    return target.absolute() if shared_dir and executor == "dask" and scheduler is not None else target
