"""`--help` says everything its source says, wrapped to the reader's terminal."""

from __future__ import annotations

import click
import pytest
import typer
from rich.markup import render
from typer.testing import CliRunner

from pipeline.cli import app

COMMAND = typer.main.get_command(app)
NAMES = sorted(COMMAND.commands)  # type: ignore[attr-defined]


def words(text: str) -> str:
    return " ".join(text.replace("│", " ").split())


def rendered_help(name: str, columns: int) -> str:
    result = CliRunner().invoke(app, [name, "--help"], env={"COLUMNS": str(columns)}, terminal_width=columns)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("name", NAMES)
def test_every_options_help_is_shown_whole(name):
    """An unescaped ``[default: ...]`` is a rich tag, and rich drops it without a word."""
    shown = words(rendered_help(name, 200))
    for param in COMMAND.commands[name].params:  # type: ignore[attr-defined]
        if isinstance(param, click.Option) and param.help:
            assert words(render(param.help).plain) in shown, (name, param.name)


@pytest.mark.parametrize("name", NAMES)
def test_the_description_is_wrapped_to_the_terminal_not_to_the_source(name):
    description = COMMAND.commands[name].help or ""  # type: ignore[attr-defined]
    assert all("\n" not in p for p in description.split("\n\n")), name
    text = rendered_help(name, 80)
    body = text.split("Usage:", 1)[1].split("╭", 1)[0]
    assert max(len(line.rstrip()) for line in body.splitlines()) <= 80
    assert words(render(description).plain) in words(body)


@pytest.mark.parametrize("name", NAMES)
def test_a_flag_shows_no_value_type(name):
    """typer printed ``--fresh <bool>``, as if the flag took a value; options that take one keep theirs."""
    text = rendered_help(name, 200)
    assert "<bool>" not in text
    top = CliRunner().invoke(app, ["--help"], terminal_width=200)
    assert top.exit_code == 0 and "--help" in top.output and "<bool>" not in top.output
    for param in COMMAND.commands[name].params:  # type: ignore[attr-defined]
        if isinstance(param, click.Option) and not param.is_flag:
            line = next(row for row in text.splitlines() if f" {param.opts[-1]} " in row + " ")
            assert "<" in line, (name, param.name)
