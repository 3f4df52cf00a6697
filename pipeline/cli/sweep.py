"""Command of the sweep stage: ``sweep`` (a study at every point of a parameter grid)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.cli.common import (
    BatchOpt,
    ExecutorOpt,
    FreshOpt,
    JobsOpt,
    QuietOpt,
    RetriesOpt,
    SchedulerOpt,
    SharedDirOpt,
    check_executor_options,
    err,
    make_executor,
    out,
    output_directory,
    overrides,
    start_local_pool,
    user_errors,
    workers_share_output,
)
from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.model.study import Study


@user_errors
def sweep(
    study: Annotated[str | None, typer.Option("--study", "-s", help="Built-in study name or a study file \\[default: paper].", show_default=False)] = None,
    grid: Annotated[list[str] | None, typer.Option("--grid", help="KEY=V1,V2,... (repeatable; the sweep is the product).")] = None,
    sweep_file: Annotated[Path | None, typer.Option("--file", "-f", help="A sweep file (study, grid, seeds, set) instead of --study, --grid, --starts and --set.")] = None,
    seeds: Annotated[int | None, typer.Option("--seeds", "--starts", min=1, help="Starting configurations per goal: the first N of the study's (the same as simulate's --starts), or more, drawn from the same seed; of a study of random instances (generated, hard), the first N a cell \\[default: the study's].")] = None,
    sets: Annotated[list[str] | None, typer.Option("--set", help="Fixed override for every point, KEY=VALUE (repeatable).")] = None,
    out_dir: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory \\[default: runs/STUDY-sweep; with --file, runs/NAME, the file's `name:` or else its stem].")] = None,
    executor: ExecutorOpt = "local",
    scheduler: SchedulerOpt = None,
    shared_dir: SharedDirOpt = False,
    jobs: JobsOpt = None,
    retries: RetriesOpt = 3,
    batch: BatchOpt = None,
    fresh: FreshOpt = False,
    states: Annotated[bool, typer.Option("--states/--no-states", help="Write the per-step states tables.")] = False,
    record: Annotated[bool, typer.Option("--record/--no-record", help="Write a Rerun recording per run (works without --states; `disk-assembly log` can make them later only from kept states tables).")] = False,
    quiet: QuietOpt = False,
) -> None:
    """Run a study at every point of a parameter grid into [bold]one[/bold] set of tables.

    Every run's row carries its parameter values and its grid point (column [bold]point[/bold]),
    so `analyse` and the notebooks can group by any parameter. Resumes like `simulate`.
    The states tables and recordings are off by default (sweeps are large); use --states and
    --record to keep them, e.g. to replay a policy and the planner side by side.
    """
    if sweep_file is not None:
        given = [name for name, value in (("--grid", grid), ("--study", study), ("--starts", seeds), ("--set", sets))
                 if value]
        if given:
            raise InputError(f"--file and {', '.join(given)}: the sweep file gives the study, grid, seeds and set; "
                             "edit the file, or leave --file out")
    check_executor_options(executor, scheduler, jobs, shared_dir)
    start_local_pool(executor, jobs, record)
    from pipeline.model.sweep import load_sweep, parse_grid_option, sweep_study

    if sweep_file is not None:
        st = load_sweep(sweep_file)
    else:
        parsed: dict = {}
        for g in grid or []:
            key, values = parse_grid_option(g)
            if key in parsed:
                raise InputError(f"--grid {key}: given twice")
            parsed[key] = values
        st = sweep_study(study or "paper", parsed, None, overrides(sets))
        if seeds is not None:
            st = _with_starts(st, study or "paper", parsed, seeds, overrides(sets))
    target = output_directory(out_dir or Path("runs") / st.name, executor, scheduler, shared_dir)
    ex = make_executor(executor, scheduler, jobs, st.runs, retries, batch, record=record)

    from pipeline.cli.progress import run_with_progress
    from pipeline.run.runner import Outputs

    outputs = Outputs(target, states=states, record=record,
                      shared=workers_share_output(executor, scheduler, shared_dir))
    result = run_with_progress(st, outputs, ex, fresh=fresh, quiet=quiet, err=err)
    if not quiet and len(result.runs):
        _print_points(result.runs, f"{st.name}: {len(result.runs)} runs ({result.computed} simulated, "
                      f"{result.reused} reused) -> {target}")
    if result.failed:
        raise typer.Exit(1)


def _print_points(runs, title: str) -> None:
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for col in ("point", "runs", "assembled", "npl", "rpl", "switches", "pi@3/part"):
        table.add_column(col, justify="right")
    for point, g in runs.groupby("point", sort=False):
        table.add_row(point, str(len(g)), f"{g['success'].mean():.0%}", f"{g['npl'].mean():.3g}",
                      f"{g['rpl'].mean():.3g}", f"{g['switches'].mean():.3g}", f"{g['pi_budget'].mean():.3g}")
    out.print(table)


def _with_starts(st: Study, base: str, grid: dict, seeds: int, fixed: dict) -> Study:
    """``--starts N``: a study with random starts draws N of them from its seed; one of random
    instances (generated, hard: no starts to draw) takes its first N a cell, as simulate's
    ``--starts`` does, and cannot give more than its file's ``instances``."""
    from pipeline.model.sweep import sweep_study

    if "starts" in st.spec["sweep"]["study"]:
        return sweep_study(base, grid, seeds, fixed)  # drawn again: a paper-like study builds in milliseconds
    have = 1 + max((r.config for r in st.runs), default=-1)
    if seeds > have:
        raise InputError(f"--starts {seeds}: study {base} has {have} instances a cell and no random starts to draw "
                         "more of; raise `instances` in its file for more")
    return st.select(max_starts=seeds)
