"""What the command line does to start fast, checked against what it stands for: one command built
(:func:`calib.cli.only`), plain text printed without rich (:func:`calib.cli.common.say`), the kinds' registry
importing a kind when asked for (docs/performance.md, "Start-up")."""

from __future__ import annotations

import io
import sys

import pytest
from typer.testing import CliRunner

from calib.cli import app, only
from calib.cli.common import say
from calib.measurements import kinds


def _names(typer_app) -> list[str]:
    return [c.name or c.callback.__name__ for c in typer_app.registered_commands] + [
        g.name for g in typer_app.registered_groups]


@pytest.mark.parametrize("args, names", [
    (["analyze", "--poses", "10"], ["analyze"]),
    (["--debug", "poses", "--count", "3"], ["poses"]),  # the app's own flag first
    (["import", "mukca", "--help"], ["import"]),  # a group of commands
])
def test_only_keeps_the_named_command(args, names):
    assert _names(only(app, args)) == names
    assert len(_names(app)) > 1  # the app itself is not changed


@pytest.mark.parametrize("args", [[], ["--help"], ["analyse"], ["--debug"]])
def test_only_keeps_every_command_when_none_is_named(args):
    assert only(app, args) is app


@pytest.mark.parametrize("args", [["analyze", "--help"], ["import", "--help"], ["analyze", "--poses", "0"],
                                  ["poses", "--bogus"]])
def test_one_command_prints_what_the_whole_app_prints(args):
    runner = CliRunner()
    whole, one = runner.invoke(app, args), runner.invoke(only(app, args), args)
    assert (one.exit_code, one.output) == (whole.exit_code, whole.output)


TEXTS = ["plain", "  leading and trailing  ", "a\n\nb\n", "", "σ × ≤ — ± mm", "[bold]not markup[/bold] :smile:",
         "x" * 300, "tab\there", "carriage\rreturn", "bell\x07 and form feed\x0c", "\x1b[31mansi\x1b[0m"]


@pytest.mark.parametrize("text", TEXTS)
def test_say_prints_what_rich_prints(text, monkeypatch):
    """Byte for byte what the rich console of the commands prints for the same plain text, tabs and control codes
    included (rich expands and strips them; ``say`` leaves those texts to rich)."""
    from rich.console import Console

    expected = io.StringIO()
    Console(file=expected, width=160, emoji=False).print(text, markup=False, highlight=False, soft_wrap=True)
    out = io.StringIO()
    monkeypatch.setattr(sys, "stdout", out)
    say(text)
    assert out.getvalue() == expected.getvalue()


def test_registry_imports_a_kind_when_asked_for():
    """Names come without imports; a kind's module by its name; every module through ``values``; each module's
    ``NAME`` is its registry key (the registry finds a kind's module by that name)."""
    assert list(kinds.KINDS) == ["spots", "sockets", "points", "poses", "plane", "flush"]
    assert "sockets" in kinds.KINDS and "laser" not in kinds.KINDS
    with pytest.raises(KeyError):
        kinds.KINDS["laser"]
    assert kinds.KINDS.get("laser") is None
    for name, module in kinds.KINDS.items():
        assert module.NAME == name and module.__name__ == f"calib.measurements.kinds.{name}"
    assert kinds.KINDS.imported() == list(kinds.KINDS.values())
