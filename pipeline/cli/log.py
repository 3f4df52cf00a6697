"""``log``: (re)build a study's recordings from its tables (see pipeline.sinks.logstage)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from pipeline.cli.common import JobsOpt, QuietOpt, err, user_errors
from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.sinks.logstage import LogTask


@user_errors
def log(
    study_dir: Annotated[Path, typer.Argument(help="A study directory written by `simulate` or `sweep`, e.g. runs/paper.")],
    run_ids: Annotated[list[str] | None, typer.Option("--run", help="Only these runs (repeatable).")] = None,
    jobs: JobsOpt = None,
    quiet: QuietOpt = False,
    manifest: Annotated[Path | None, typer.Option(
        "--manifest", metavar="FILE", help="Afterwards, list every recording of the study with the digests of the "
        "tables it was built from in FILE (the DVC log stage's output).")] = None,
) -> None:
    """(Re)build the Rerun recordings of a study from its Parquet tables, without simulating again.

    Writes [bold]STUDY_DIR/recordings/<run_id>.rrd[/bold] from runs.parquet, bodies.parquet,
    events.parquet and states/<run_id>.parquet: for studies simulated with --no-record, or to
    apply a changed layout. The content is the same as that of the recordings `simulate`
    streams (both go through one builder). Needs the states tables (not --no-states). Each
    recording carries digests of the tables it was built from; `view` refuses one that no longer
    matches them.
    """
    from pipeline.run.lock import writer_lock
    from pipeline.sinks import logstage

    if manifest is not None and manifest.is_dir():  # before the recordings are built, not after
        raise InputError(f"--manifest {manifest}: a directory; give a file name, e.g. {manifest / 'recordings.txt'}")
    if not study_dir.is_dir():
        logstage.plan_log(study_dir, run_ids)  # says what is missing (the lock would make the directory)
        raise InputError(f"{study_dir}: no such study directory")
    with writer_lock(study_dir, has_out=False):  # first: a study still being simulated has no tables yet
        tasks = logstage.plan_log(study_dir, run_ids)
        if not tasks:
            raise InputError(f"{study_dir / 'runs.parquet'}: no runs to record")
        failed, bad_input = _build(tasks, study_dir, jobs, quiet)
    for line in failed:
        err.print(f"[red]{escape(line)}[/]", highlight=False)
    if bad_input:
        more = f" (and {len(bad_input) - 1} more runs)" if len(bad_input) > 1 else ""
        raise InputError(bad_input[0] + more)
    if failed:
        raise typer.Exit(1)
    if manifest is not None:
        logstage.write_manifest(study_dir / "recordings", manifest)
    if not quiet:
        err.print(f"wrote {len(tasks)} recordings -> {study_dir / 'recordings'}", highlight=False)


def _build(tasks: list[LogTask], study_dir: Path, jobs: int | None, quiet: bool) -> tuple[list[str], list[str]]:
    """Build the recordings with a progress bar; returns (failures, bad-input messages)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from pipeline import io
    from pipeline.run.executors import InlineExecutor, LocalExecutor
    from pipeline.run.stopping import stoppable
    from pipeline.sinks import logstage

    io.clean_partial_files(study_dir / "recordings", recursive=False)
    executor = InlineExecutor() if len(tasks) == 1 or jobs == 1 else LocalExecutor(jobs)
    bad_input: list[str] = []
    failed: list[str] = []
    with stoppable() as stop, Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err, transient=True, disable=quiet or not err.is_terminal,
    ) as progress:
        bar = progress.add_task(f"log {study_dir.name}", total=len(tasks))
        try:
            with contextlib.closing(executor.run(logstage.log_run, tasks)) as results:  # the pool shut on Ctrl-C too
                for task, _, exc in results:
                    if isinstance(exc, InputError):
                        bad_input.append(str(exc))
                    elif exc is not None:
                        failed.append(f"run {task.run_id} failed: {type(exc).__name__}: {exc}")
                    progress.update(bar, advance=1)
                    stop.check()
            stop.check()  # one noted where it could not be raised, after the last recording: still a stop
        except KeyboardInterrupt:
            progress.stop()
            with contextlib.suppress(OSError):  # after a SIGHUP the terminal may be gone
                err.print(f"{stop.what}: the recordings written so far are whole; run the same command again",
                          highlight=False)
            raise typer.Exit(stop.exit_code) from None
    return failed, bad_input
