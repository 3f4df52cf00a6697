"""Running a study with a progress bar: shared by `simulate` and `sweep`."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from pipeline.model.study import Study
from pipeline.run.executors import Executor
from pipeline.run.runner import Outputs, StudyOutcome, run_study


def run_with_progress(study: Study, outputs: Outputs, executor: Executor, *, fresh: bool, quiet: bool,
                      err: Console) -> StudyOutcome:
    """Run the study showing runs done, runs not assembled, failures and an ETA; Ctrl-C
    keeps the finished runs and exits 130.
    """
    counts = {"not assembled": 0, "failed": 0}
    with _sticky_interrupt() as check_interrupt, Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
        console=err, transient=True, disable=quiet or not err.is_terminal,  # a log file got a stray empty line
    ) as progress:
        task = progress.add_task(f"simulate {study.name}", total=len(study.runs), status="")

        def on_progress(run_id: str, row: dict[str, Any] | None, reused: bool) -> None:
            check_interrupt()
            if row is None:
                counts["failed"] += 1
            elif not row["success"]:
                counts["not assembled"] += 1
            status = f"not assembled: {counts['not assembled']}"
            if counts["failed"]:
                status += f" [red]failed: {counts['failed']}[/]"
            progress.update(task, advance=1, status=status)

        try:
            result = run_study(study, outputs, executor, fresh=fresh, on_progress=on_progress)
        except KeyboardInterrupt:
            progress.stop()
            err.print(f"interrupted: finished runs are kept in {outputs.directory}; "
                      "run the same command again to resume", highlight=False)
            raise typer.Exit(130) from None
    for run_id, why in result.failed:
        err.print(f"[red]run {run_id} failed:[/] {escape(why)}", highlight=False)
    if result.remade:  # even with -q: runs of a finished study were simulated again, and why
        shown = ", ".join(result.remade[:10]) + (f" and {len(result.remade) - 10} more" if len(result.remade) > 10 else "")
        err.print(f"note: {len(result.remade)} finished runs simulated again, as their states table or recording "
                  f"was cut short or is not a Parquet or RRD file: {shown}", highlight=False, soft_wrap=True)
    return result


@contextlib.contextmanager
def _sticky_interrupt() -> Iterator[Callable[[], None]]:
    """A Ctrl-C that cannot be lost; yields the check to call after each run.

    Python raises KeyboardInterrupt wherever the main thread happens to be, and one raised in a
    destructor or a weakref callback is printed and dropped, so the study would run on and exit
    0. The handler also records the signal, and the check raises it again after the run that was
    in flight. A process that ignores SIGINT (started in the background by a script) keeps
    ignoring it.
    """
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield lambda: None  # someone else handles Ctrl-C here (a test harness, an embedding app)
        return
    seen: list[int] = []

    def handler(signum: int, frame: object) -> None:
        seen.append(signum)
        raise KeyboardInterrupt

    def check() -> None:
        if seen:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
