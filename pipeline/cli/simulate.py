"""``simulate``: a study (or one problem) into its directory of tables and recordings."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from pipeline.cli.common import (
    BatchOpt,
    ExecutorOpt,
    FreshOpt,
    JobsOpt,
    QuietOpt,
    RetriesOpt,
    SchedulerOpt,
    SetOpt,
    SharedDirOpt,
    check_executor_options,
    err,
    make_executor,
    mean_std,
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


def _note_starts(st: Study, starts: int | None) -> None:
    """Say so when --starts asks for more starting configurations than the study has: it takes
    them all (the DVC pipeline's --starts 25 on any study relies on that), and `sweep --starts`
    is the command that draws more."""
    have = 1 + max((r.config for r in st.runs), default=-1)
    if starts is not None and starts > have:
        more = f" (`sweep --starts {starts}` draws more from its seed)" if "starts" in st.spec else ""
        err.print(f"note: study {st.name} has {have} starting configurations a goal; --starts {starts} takes all "
                  f"of them{more}", highlight=False)


@user_errors
def simulate(
    study: Annotated[str | None, typer.Option("--study", "-s", help="Built-in study name (see `studies`) or a study file \\[default: paper].", show_default=False)] = None,
    problem: Annotated[Path | None, typer.Option("--problem", "-p", help="Run one problem file (YAML/JSON) instead of a study.")] = None,
    sets: SetOpt = None,
    out_dir: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory \\[default: runs/<study>].")] = None,
    jobs: JobsOpt = None,
    goals: Annotated[list[str] | None, typer.Option("--goal", "-g", help="Only these goals (repeatable).")] = None,
    run_ids: Annotated[list[str] | None, typer.Option("--run", help="Only these runs, e.g. --run a-07 (repeatable).")] = None,
    starts: Annotated[int | None, typer.Option("--starts", min=1, help="Only the first N starting configurations a goal (`sweep --starts` can draw more than the study has).")] = None,
    fresh: FreshOpt = False,
    states: Annotated[bool, typer.Option("--states/--no-states", help="Write the per-step states tables.")] = True,
    record: Annotated[bool, typer.Option(
        "--record/--no-record", help="Write a Rerun recording per run (recordings/<run_id>.rrd); "
        "`disk-assembly log` can make them later from the tables.")] = True,
    spawn: Annotated[bool, typer.Option(
        "--spawn", help="Start a Rerun viewer (needs a display) and stream every simulated run to it.",
        rich_help_panel="Live viewer")] = False,
    connect: Annotated[str | None, typer.Option(
        "--connect", metavar="ADDR", help="Stream every simulated run to a running Rerun viewer or server: "
        "PORT, HOST:PORT or rerun+http://HOST:PORT/proxy.", rich_help_panel="Live viewer")] = None,
    serve_web: Annotated[bool, typer.Option(
        "--serve-web", help="Host a web viewer and stream every simulated run to it; keeps serving after the "
        "study until Ctrl-C.", rich_help_panel="Live viewer")] = False,
    bind: Annotated[str, typer.Option(
        "--bind", help="Address the --spawn/--serve-web server listens on (0.0.0.0: every interface).",
        rich_help_panel="Live viewer")] = "127.0.0.1",
    port: Annotated[int, typer.Option(
        "--port", min=1, max=65535, help="gRPC port of the --spawn/--serve-web server.",
        rich_help_panel="Live viewer")] = 9876,
    web_port: Annotated[int, typer.Option(
        "--web-port", min=1, max=65535, help="HTTP port of the --serve-web viewer.",
        rich_help_panel="Live viewer")] = 9090,
    policy: Annotated[str | None, typer.Option("--policy", help="A named policy (see `policies`), applied before --set.")] = None,
    executor: ExecutorOpt = "local",
    scheduler: SchedulerOpt = None,
    shared_dir: SharedDirOpt = False,
    retries: RetriesOpt = 3,
    batch: BatchOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Simulate a study (default: the paper's) and write its tables under [bold]runs/<study>/[/bold].

    Finished runs are kept: an interrupted study resumes where it stopped.

    [bold]Live viewing[/bold] (--spawn, --connect, --serve-web): every run this command simulates is sent,
    as soon as it is finished, to the viewer as a recording of its own (named <study>/<run_id>),
    besides the .rrd file (or instead of it, with --no-record). Pick the runs with --run/--goal/--starts;
    runs reused from an earlier call are not simulated again, so they are not sent (use --fresh,
    or `disk-assembly view`). Servers listen on 127.0.0.1 unless --bind says otherwise.
    """
    if spawn + serve_web + (connect is not None) > 1:
        raise InputError("--spawn, --connect and --serve-web: choose one")
    streamed = spawn or serve_web or connect is not None
    check_executor_options(executor, scheduler, jobs, shared_dir)
    start_local_pool(executor, jobs, record or streamed)
    from pipeline.model.study import load_study, problem_study

    changes = overrides(sets)
    if policy is not None:
        changes = {"policy": policy, **changes}
    if problem is not None and study is not None:
        raise InputError("--problem and --study: the problem file is the study; give one of them")
    st = problem_study(problem, changes) if problem else load_study(study or "paper", changes)
    _note_starts(st, starts)
    if run_ids and (goals or starts is not None):  # a run of the study that the other options leave out
        st.select(run_ids=run_ids)  # names a run the study lacks, if one is
        chosen = {r.run_id for r in st.select(goals=goals, max_starts=starts).runs}
        out_of = [r for r in run_ids if r not in chosen]
        if out_of:
            raise InputError(f"--run {out_of[0]}: a run of study {st.name}, but not one --goal/--starts select")
    st = st.select(run_ids=run_ids, goals=goals, max_starts=starts)
    if not st.runs:
        raise InputError("no runs selected")
    target = output_directory(out_dir or Path("runs") / st.name, executor, scheduler, shared_dir)
    ex = make_executor(executor, scheduler, jobs, st.runs, retries, batch, record=record or streamed)

    from pipeline.cli.progress import run_with_progress
    from pipeline.run.runner import Outputs

    server = live = None
    if streamed:
        from pipeline.sinks import viewers

        if connect is not None:
            live = viewers.check_viewer(connect)
        else:
            server, live = viewers.start_viewer(web=serve_web, bind=bind, port=port, web_port=web_port)
            if serve_web:
                err.print(f"web viewer: {viewers.web_viewer_url(live, web_port)}", highlight=False,
                          soft_wrap=True)
    outputs = Outputs(target, states=states, record=record, live=live,
                      shared=workers_share_output(executor, scheduler, shared_dir))
    result = run_with_progress(st, outputs, ex, fresh=fresh, quiet=quiet, err=err)
    if not quiet and len(result.runs):  # every run failed: nothing to summarise, the failures are printed
        _print_summary(result.runs, title=f"{st.name}: {len(result.runs)} runs "
                       f"({result.computed} simulated, {result.reused} reused) -> {target}")
    if live and result.reused:
        err.print(f"{result.reused} finished runs were reused and not streamed: add --fresh to simulate them "
                  "again, or open them with `disk-assembly view`", highlight=False)
    if server is not None and serve_web and live is not None:
        import signal

        from pipeline.run.stopping import stoppable

        with stoppable() as stop:  # SIGTERM, SIGHUP as Ctrl-C: the web viewer goes too, not orphaned
            viewers.serve_until_interrupted(server, live, lambda m: err.print(m, highlight=False, soft_wrap=True),
                                            web_port)
        if stop.seen and stop.signum != signal.SIGINT:
            raise typer.Exit(stop.exit_code)
    if result.failed:
        raise typer.Exit(1)


def _print_summary(runs: Any, title: str) -> None:
    from rich.table import Table

    from pipeline.analysis.summary import per_goal

    table = Table(title=title, title_justify="left")
    for col in ("goal", "log10 β", "assembled", "npl", "rpl", "switches", "pi", "pi@3/part"):
        table.add_column(col, justify="right")
    for _, r in per_goal(runs).iterrows():
        table.add_row(str(r["goal"]), f"{r['log10_beta']:.2f}", f"{r['assembled']}/{r['runs']}",
                      mean_std(r, "npl"), mean_std(r, "rpl"), mean_std(r, "switches"), mean_std(r, "pi", ".2g"),
                      mean_std(r, "pi_budget"))
    out.print(table)
    terms = runs["termination"].value_counts()
    out.print("terminations: " + ", ".join(f"{k} {v}" for k, v in terms.items()), highlight=False)
