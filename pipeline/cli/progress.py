"""Running a study with a progress bar: shared by `simulate` and `sweep`."""

from __future__ import annotations

import contextlib
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from pipeline.model.study import Study
from pipeline.run.executors import Executor
from pipeline.run.runner import Outputs, StudyOutcome, run_study
from pipeline.run.stopping import stoppable


def run_with_progress(study: Study, outputs: Outputs, executor: Executor, *, fresh: bool, quiet: bool,
                      err: Console) -> StudyOutcome:
    """Run the study showing runs done, runs not assembled, failures and an ETA; Ctrl-C (or
    SIGTERM, SIGHUP) keeps the finished runs and exits 130 (143, 129).
    """
    counts = {"not assembled": 0, "failed": 0}
    with stoppable() as stop, Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
        console=err, transient=True, disable=quiet or not err.is_terminal,  # a log file got a stray empty line
    ) as progress:
        task = progress.add_task(f"simulate {study.name}", total=len(study.runs), status="")

        def on_progress(run_id: str, row: dict[str, Any] | None, reused: bool) -> None:
            stop.check()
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
            stop.check()  # one noted where it could not be raised, after the last run: still a stop
        except KeyboardInterrupt:
            progress.stop()
            with contextlib.suppress(OSError):  # after a SIGHUP the terminal may be gone
                err.print(f"{stop.what}: finished runs are kept in {outputs.directory}; "
                          "run the same command again to resume", highlight=False)
            raise typer.Exit(stop.exit_code) from None
    for run_id, why in result.failed:
        err.print(f"[red]run {run_id} failed:[/] {escape(why)}", highlight=False)
    if result.not_streamed:  # even with -q: the viewer lacks runs the user may be waiting for
        first = ", ".join(result.not_streamed[:3]) + (" ..." if len(result.not_streamed) > 3 else "")
        err.print(f"warning: the live viewer at {outputs.live} went away; {len(result.not_streamed)} runs simulated "
                  f"after it were not streamed to it ({first}). Their tables{' and recordings' if outputs.record else ''} "
                  f"are whole: open them with `disk-assembly view {outputs.directory}/RUN`"
                  f"{'' if outputs.record else ' after `disk-assembly log`'}", highlight=False, soft_wrap=True)
    if result.stale_analysis is not None:  # even with -q: files the user may have had open are gone
        err.print(f"note: removed {result.stale_analysis}: it described this directory's tables before these runs; "
                  f"run `disk-assembly analyse {result.directory}` again", highlight=False, soft_wrap=True)
    if result.remade:  # even with -q: runs of a finished study were simulated again, and why
        shown = ", ".join(result.remade[:10]) + (f" and {len(result.remade) - 10} more" if len(result.remade) > 10 else "")
        err.print(f"note: {len(result.remade)} finished runs simulated again, as their states table or recording "
                  f"was cut short or is not a Parquet or RRD file: {shown}", highlight=False, soft_wrap=True)
    return result
