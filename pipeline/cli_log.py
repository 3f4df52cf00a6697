"""Commands of the recording stage: ``log`` and ``view`` (see pipeline.sinks.recording)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from pipeline.cli import app, err, user_errors
from pipeline.errors import InputError


@app.command()
@user_errors
def log(
    study_dir: Annotated[Path, typer.Argument(help="A study directory written by `simulate`, e.g. runs/paper.")],
    run_ids: Annotated[list[str] | None, typer.Option("--run", help="Only these runs (repeatable).")] = None,
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", min=1, help="Worker processes \\[default: all cores].")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or summary.")] = False,
) -> None:
    """(Re)build the Rerun recordings of a study from its Parquet tables, without simulating again.

    Writes [bold]STUDY_DIR/recordings/<run_id>.rrd[/bold] from runs.parquet, bodies.parquet,
    events.parquet and states/<run_id>.parquet: for studies simulated with --no-record, or to
    apply a changed layout. The content is the same as that of the recordings `simulate`
    streams (both go through one builder). Needs the states tables (not --no-states).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from pipeline.executors import InlineExecutor, LocalExecutor
    from pipeline.sinks import recording

    tasks = recording.plan_log(study_dir, run_ids)
    if not tasks:
        raise InputError(f"{study_dir / 'runs.parquet'}: no runs to record")
    recording.clean_partial_recordings(study_dir / "recordings")
    executor = InlineExecutor() if len(tasks) == 1 or jobs == 1 else LocalExecutor(jobs)
    bad_input: list[str] = []
    failed: list[str] = []
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err, transient=True, disable=quiet,
    ) as progress:
        bar = progress.add_task(f"log {study_dir.name}", total=len(tasks))
        try:
            for task, _, exc in executor.run(recording.log_run, tasks):
                if isinstance(exc, InputError):
                    bad_input.append(str(exc))
                elif exc is not None:
                    failed.append(f"run {task.run_id} failed: {type(exc).__name__}: {exc}")
                progress.update(bar, advance=1)
        except KeyboardInterrupt:
            progress.stop()
            err.print("interrupted: the recordings written so far are whole; run the same command again",
                      highlight=False)
            raise typer.Exit(130) from None
    for line in failed:
        err.print(f"[red]{escape(line)}[/]", highlight=False)
    if bad_input:
        more = f" (and {len(bad_input) - 1} more runs)" if len(bad_input) > 1 else ""
        raise InputError(bad_input[0] + more)
    if failed:
        raise typer.Exit(1)
    if not quiet:
        err.print(f"wrote {len(tasks)} recordings -> {study_dir / 'recordings'}", highlight=False)


@app.command()
@user_errors
def view(
    target: Annotated[Path, typer.Argument(
        help="A recording (.rrd), a study directory with --run RUN_ID, or STUDY_DIR/RUN_ID, e.g. runs/paper/a-07.")],
    run_id: Annotated[str | None, typer.Option("--run", help="The run, when TARGET is a study directory.")] = None,
    shot: Annotated[Path | None, typer.Option(
        "--screenshot", metavar="FILE.png", help="Render headless to a PNG (needs xvfb-run) instead of opening a window.")] = None,
    size: Annotated[str, typer.Option("--size", help="Window size of the viewer, WIDTHxHEIGHT.")] = "1600x900",
    web: Annotated[bool, typer.Option("--web", help="Serve the web viewer instead of opening a window (no display needed).")] = False,
    bind: Annotated[str, typer.Option("--bind", help="Address the viewer's server listens on.")] = "127.0.0.1",
    web_port: Annotated[int, typer.Option("--web-port", min=1, max=65535, help="HTTP port of --web.")] = 9090,
    port: Annotated[int, typer.Option("--port", min=1, max=65535, help="gRPC port of --web.")] = 9876,
) -> None:
    """Open a run's recording in the Rerun viewer shipped with rerun-sdk.

    [bold]disk-assembly view runs/paper/a-07[/bold] opens runs/paper/recordings/a-07.rrd; so do
    [bold]view runs/paper --run a-07[/bold] and [bold]view runs/paper/recordings/a-07.rrd[/bold].
    With --screenshot FILE.png the viewer renders the end of the run headless (Xvfb and a software
    renderer) and exits: for reports and tests.
    """
    import subprocess

    from pipeline.sinks import recording

    path = recording.resolve_recording(target, run_id)
    try:
        w, h = (int(v) for v in size.lower().split("x"))
        if w < 100 or h < 100:
            raise ValueError
    except ValueError:
        raise InputError(f"--size {size}: expected WIDTHxHEIGHT, e.g. 1600x900") from None
    if shot is not None:
        if shot.suffix.lower() != ".png":
            raise InputError(f"--screenshot {shot}: expected a .png file name")
        recording.screenshot(path, shot, size=(w, h))
        err.print(f"wrote {shot}", highlight=False)
        return
    exe = recording.viewer_executable()
    if web:
        url = recording.web_viewer_url(f"rerun+http://{recording.connect_host(bind)}:{port}/proxy", web_port)
        err.print(f"web viewer: {url}  (press Ctrl-C to stop)", highlight=False, soft_wrap=True)
        cmd = [exe, "--serve-web", "--bind", bind, "--port", str(port), "--web-viewer-port", str(web_port), str(path)]
    else:
        import os

        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise InputError("no display (DISPLAY is not set): use --web, or --screenshot FILE.png")
        # an open viewer on the default port is handed the file; otherwise a new one listens on 127.0.0.1
        cmd = [exe, "--bind", bind, "--window-size", f"{w}x{h}", str(path)]
    try:
        rc = subprocess.call(cmd, env=recording.viewer_env())
    except KeyboardInterrupt:
        rc = 0
    if rc not in (0, 130, -2):
        raise typer.Exit(1)
