"""Command line: ``disk-assembly simulate | log | analyse | view | studies``.

Thin on purpose: parse, call the package, report. Errors a user can cause arrive as
InputError and leave as one line on stderr with exit status 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from pipeline.errors import InputError

app = typer.Typer(
    help="Reactive assembly of disk parts by a disk robot (Bozma & Koditschek 1995): "
    "simulate studies, record them for the Rerun viewer, analyse them.",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_show_locals=False,
    add_completion=False,
)
err = Console(stderr=True)
out = Console(width=None if sys.stdout.isatty() else 120)  # logs and CI: no wrapped tables

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(fn: F) -> F:
    """Turn InputError into a one-line message and exit status 2 (never a traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _overrides(sets: list[str] | None) -> dict[str, Any]:
    from pipeline.model.params import parse_override

    return dict(parse_override(s) for s in sets or [])


@app.command()
@user_errors
def simulate(
    study: Annotated[str, typer.Option("--study", "-s", help="Built-in study name (see `studies`) or a study file.")] = "paper",
    problem: Annotated[Path | None, typer.Option("--problem", "-p", help="Run one problem file (YAML/JSON) instead of a study.")] = None,
    sets: Annotated[list[str] | None, typer.Option("--set", help="Override a parameter, KEY=VALUE (repeatable), e.g. --set k3=32.")] = None,
    out_dir: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory \\[default: runs/<study>].")] = None,
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", min=1, help="Worker processes \\[default: all cores].")] = None,
    goals: Annotated[list[str] | None, typer.Option("--goal", "-g", help="Only these goals (repeatable).")] = None,
    run_ids: Annotated[list[str] | None, typer.Option("--run", help="Only these runs, e.g. --run a-07 (repeatable).")] = None,
    starts: Annotated[int | None, typer.Option("--starts", min=1, help="Only the first N starting configurations.")] = None,
    fresh: Annotated[bool, typer.Option("--fresh", help="Discard earlier results in the output directory.")] = False,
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
    executor: Annotated[str, typer.Option("--executor", "-e", help="local (process pool) or dask.", rich_help_panel="Executor")] = "local",
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786 \\[default: start a local cluster].", rich_help_panel="Executor")] = None,
    shared_dir: Annotated[bool, typer.Option("--shared-dir", help="Dask workers can write to --out themselves (a shared file system); otherwise they return their files to this process.", rich_help_panel="Executor")] = False,
    retries: Annotated[int, typer.Option("--retries", min=0, help="Times a run is retried when it fails or its worker dies.", rich_help_panel="Executor")] = 3,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or summary.")] = False,
) -> None:
    """Simulate a study (default: the paper's) and write its tables under [bold]runs/<study>/[/bold].

    Finished runs are kept: an interrupted study resumes where it stopped.

    [bold]Live viewing[/bold] (--spawn, --connect, --serve-web): every run this command simulates is sent,
    as soon as it is finished, to the viewer as a recording of its own (named <study>/<run_id>),
    besides the .rrd file (or instead of it, with --no-record). Pick the runs with --run/--goal/--starts;
    runs reused from an earlier call are not simulated again, so they are not sent (use --fresh,
    or `disk-assembly view`). Servers listen on 127.0.0.1 unless --bind says otherwise.
    """
    from pipeline.executors import make_executor
    from pipeline.model.study import load_study, problem_study
    from pipeline.progress import run_with_progress
    from pipeline.runner import Outputs

    overrides = _overrides(sets)
    if policy is not None:
        overrides = {"policy": policy, **overrides}
    st = problem_study(problem, overrides) if problem else load_study(study, overrides)
    st = st.select(run_ids=run_ids, goals=goals, max_starts=starts)
    if not st.runs:
        raise InputError("no runs selected")
    target = out_dir or Path("runs") / st.name
    if spawn + serve_web + (connect is not None) > 1:
        raise InputError("--spawn, --connect and --serve-web: choose one")
    server = live = None
    if record or spawn or serve_web or connect is not None:
        # imported before the workers fork, so they do not each import rerun
        from pipeline.sinks import recording as recording_sink

        if connect is not None:
            live = recording_sink.check_viewer(connect)
        elif spawn or serve_web:
            server, live = recording_sink.start_viewer(web=serve_web, bind=bind, port=port, web_port=web_port)
            if serve_web:
                err.print(f"web viewer: {recording_sink.web_viewer_url(live, web_port)}", highlight=False,
                          soft_wrap=True)
    ex = make_executor(executor, scheduler, jobs, len(st.runs), retries)
    outputs = Outputs(target, states=states, record=record, live=live,
                      shared=executor != "dask" or scheduler is None or shared_dir)
    result = run_with_progress(st, outputs, ex, fresh=fresh, quiet=quiet, err=err)
    if not quiet:
        _print_summary(result.runs, title=f"{st.name}: {len(result.runs)} runs "
                       f"({result.computed} simulated, {result.reused} reused) -> {target}")
    if live and result.reused:
        err.print(f"{result.reused} finished runs were reused and not streamed: add --fresh to simulate them "
                  "again, or open them with `disk-assembly view`", highlight=False)
    if server is not None and serve_web:
        recording_sink.serve_until_interrupted(server, live, lambda m: err.print(m, highlight=False, soft_wrap=True),
                                               web_port)
    if result.failed:
        raise typer.Exit(1)


def _print_summary(runs: Any, title: str) -> None:
    from rich.table import Table

    from pipeline.analysis.summary import per_goal

    table = Table(title=title, title_justify="left")
    for col in ("goal", "log10 β", "assembled", "npl", "rpl", "switches", "pi", "pi@3/part"):
        table.add_column(col, justify="right")
    for _, r in per_goal(runs).iterrows():
        def ms(m: str, fmt: str = ".3g", r: Any = r) -> str:
            return f"{r[m + '_mean']:{fmt}} ± {r[m + '_std']:.2g}"

        table.add_row(str(r["goal"]), f"{r['log10_beta']:.2f}", f"{r['assembled']}/{r['runs']}",
                      ms("npl"), ms("rpl"), ms("switches"), ms("pi", ".2g"), ms("pi_budget"))
    out.print(table)
    terms = runs["termination"].value_counts()
    out.print("terminations: " + ", ".join(f"{k} {v}" for k, v in terms.items()), highlight=False)


@app.command()
def policies() -> None:
    """List the named policies (`simulate --policy NAME`, `sweep --grid policy=A,B`)."""
    from pipeline.model.policies import POLICIES

    for p in POLICIES.values():
        out.print(f"[bold]{p.name}[/]: {escape(p.summary)}", highlight=False)


@app.command()
def studies() -> None:
    """List the built-in studies."""
    from pipeline.model.study import builtin_studies, load_study

    for name in builtin_studies():
        st = load_study(name)
        out.print(f"[bold]{name}[/]: {len(st.runs)} runs. {st.description}", highlight=False)


# Stages with their own modules register their commands on `app` when imported.
from pipeline import cli_analyse, cli_log, cli_sweep  # noqa: E402,F401


def main() -> None:  # pragma: no cover - the console script
    app()

