"""Command line: ``disk-assembly simulate | sweep | log | view | compare | serve | analyse | policies | studies | daemon``.

Thin on purpose: each command module parses, calls the package, reports; this module only
assembles them into one typer app. Errors a user can cause arrive as InputError and leave
as one line on stderr with exit status 2 (:func:`pipeline.cli.common.user_errors`).
"""

from __future__ import annotations

import atexit
import inspect
import os
import sys
from typing import Any

import typer

from pipeline.cli import analyse, compare, daemon, info, log, serve, simulate, sweep, view


def _no_type(option: Any) -> Any:
    if option is not None and option.metavar is None:
        option.metavar = ""
    return option


class _Command(typer.core.TyperCommand):
    """A command whose flags show no value type in ``--help``: typer 0.29 printed ``--fresh <bool>``,
    which reads as if the flag took a value (``--fresh true`` is then an unexpected argument)."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        for param in self.params:
            if getattr(param, "is_flag", False):
                _no_type(param)

    def get_help_option(self, ctx: Any) -> Any:
        return _no_type(super().get_help_option(ctx))


class _Group(typer.core.TyperGroup):
    """The same for ``disk-assembly --help`` itself."""

    def get_help_option(self, ctx: Any) -> Any:
        return _no_type(super().get_help_option(ctx))


app = typer.Typer(
    cls=_Group,
    help="Reactive assembly of disk parts by a disk robot (Bozma & Koditschek 1995): "
    "simulate studies, record them for the Rerun viewer, analyse them.",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_show_locals=False,
    add_completion=False,
)


def reflow(doc: str | None) -> str:
    """A docstring as paragraphs of one line each, for rich to wrap to the terminal.

    Rich help keeps a docstring's line breaks, so source lines wrapped at 100 columns broke
    again at 80 and came out ragged.
    """
    paragraphs = inspect.cleandoc(doc or "").split("\n\n")
    return "\n\n".join(" ".join(line.strip() for line in p.splitlines()) for p in paragraphs)


for command in (simulate.simulate, sweep.sweep, log.log, view.view, compare.compare, serve.serve,
                analyse.analyse, info.policies, info.studies):
    app.command(help=reflow(command.__doc__), cls=_Command)(command)

daemon_app = typer.Typer(cls=_Group, no_args_is_help=True, rich_markup_mode="rich", add_completion=False,
                         help="A warm process that later commands start from: `daemon start`, `daemon status`, "
                         "`daemon stop`. With it, simulate, sweep, log, analyse, policies and studies start in a "
                         "fraction of a second instead of one or two, with the same results.")
for command in (daemon.start, daemon.stop, daemon.status):
    daemon_app.command(help=reflow(command.__doc__), cls=_Command)(command)
app.add_typer(daemon_app, name="daemon")


def main() -> None:  # pragma: no cover - the console script
    """Run the app, then leave without the interpreter's teardown.

    Tearing down numba, llvmlite, pandas and pyarrow costs about 0.3 s a command, a tenth of a
    short study. Every file the package writes is closed (and renamed) before its command
    returns, so after the exit handlers have run and the streams are flushed nothing is left
    for the teardown to do. An exception other than an exit propagates as usual, and under a
    profiler or a tracer (cProfile, coverage, a debugger) the exit is the normal one, so that
    they can write their results.
    """
    from pipeline.cli.common import start_local_pool_early

    try:
        start_local_pool_early(sys.argv[1:])
    except KeyboardInterrupt:  # Ctrl-C while the command starts: nothing has run, nothing to say
        raise SystemExit(130) from None
    if sys.getprofile() is not None or sys.gettrace() is not None:
        app()
        return
    try:
        app()
        code: int | str | None = 0
    except SystemExit as exc:
        code = exc.code
    except KeyboardInterrupt:  # one that landed before the command's own handling (typer building it)
        code = 130
    atexit._run_exitfuncs()
    if isinstance(code, str):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (e.g. `| head`): nothing more to say
            pass
    os._exit(code or 0)
