"""What every ``calib`` command shares: the typer app, the consoles, the error guard, common options.

Each command parses its options, builds the library's option objects, calls
the library and prints. Bad input ends with exit code 2 and a one-paragraph
message (no traceback unless ``--debug``); a calibration that does not
converge ends with exit code 1.
"""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Callable, Optional

import typer
import typer.core

from calib.errors import CalibError, InputError

COMMANDS = ("init", "simulate", "run", "show", "analyze", "poses", "spots", "camera", "import")
"""The commands in the order of the work, as `calib --help` lists them."""


class _Commands(typer.core.TyperGroup):
    """Lists the commands in the order of :data:`COMMANDS` (click sorts them by name; typer by registration)."""

    def list_commands(self, ctx) -> list[str]:
        names = list(super().list_commands(ctx))
        return sorted(names, key=lambda n: COMMANDS.index(n) if n in COMMANDS else len(COMMANDS))


app = typer.Typer(cls=_Commands, add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="Kinematic calibration of robot arms with a laser module and a screen (Pinocchio + URDF).")


class _Console:
    """A ``rich.console.Console`` made with ``options`` when it is first used: rich (about 25 ms of import) is loaded
    by the commands that print tables, progress bars or messages on stderr, not by those that print plain text
    (:func:`say`: ``calib analyze``)."""

    def __init__(self, **options) -> None:
        self._options, self._console = options, None

    def __getattr__(self, name: str):
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return getattr(self._console, name)


# emoji=False: calib prints no ":name:" emoji, and rich's emoji table (5-10 ms of import) stays unloaded
console = _Console(width=None if sys.stdout.isatty() else 160, emoji=False)
err_console = _Console(stderr=True, emoji=False)

_RICH_ONLY = frozenset("\t\a\b\v\f\r")
"""Characters rich changes in plain text: tabs (expanded to its 8 columns) and the control codes it strips."""


def say(text: str) -> None:
    """Print plain text on stdout, then a newline, exactly as ``console.print(text, markup=False, highlight=False,
    soft_wrap=True)`` does (no markup, no highlighting, no wrapping), without loading rich when ``text`` has none
    of the characters rich changes (:data:`_RICH_ONLY`)."""
    if _RICH_ONLY.isdisjoint(text):
        sys.stdout.write(f"{text}\n")
        sys.stdout.flush()  # as rich does after each print: stdout and stderr keep their order
    else:
        console.print(text, markup=False, highlight=False, soft_wrap=True)


_state = {"debug": False}


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show Python tracebacks for errors.")) -> None:
    _state["debug"] = debug
    _configure_logging(logging.DEBUG if debug else logging.WARNING)


class _ConsoleHandler(logging.Handler):
    """Log records as ``warning: message`` lines on ``err_console``, soft-wrapped like the errors: the terminal
    folds a long line, and a file name in it is never broken."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            err_console.print(f"{record.levelname.lower()}: {self.format(record)}", markup=False, highlight=False,
                              soft_wrap=True)
        except Exception:  # logging must not raise
            self.handleError(record)


def _configure_logging(level: int) -> None:
    """Library log records go to stderr through ``err_console`` (:class:`_ConsoleHandler`), once per process.

    ``err_console`` looks up ``sys.stderr`` at each write, so the handler keeps working when a test runner swaps
    the streams.
    """
    logger = logging.getLogger("calib")
    logger.setLevel(level)
    if not any(isinstance(h, _ConsoleHandler) for h in logger.handlers):
        logger.addHandler(_ConsoleHandler())
        logger.propagate = False


def guarded(func: Callable) -> Callable:
    """Turn toolkit errors into messages and exit codes (2: bad input, 1: other failures)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from calib.threads import single_thread  # numpy: loaded when a command runs, not for --help

        try:
            with single_thread():
                return func(*args, **kwargs)
        except typer.Exit:
            raise
        except InputError as e:
            if _state["debug"]:
                raise
            # keeps [section] names; soft wrap: a file name or a header line is never broken inside a word
            err_console.print(f"error: {e.format()}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except CalibError as e:
            if _state["debug"]:
                raise
            err_console.print(f"error: {e}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print("interrupted: no partial output was written.", markup=False)
            raise typer.Exit(130) from None

    return wrapper


def resolve_rig_paths(urdf: Optional[Path], setup: Optional[Path]) -> tuple[Path, Optional[Path]]:
    """Default URDF: the embedded MyBot; default setup: ``<urdf stem>.toml`` beside it."""
    from calib.model.bundled import mybot_urdf  # importlib.metadata: only when a command runs

    return (urdf if urdf is not None else mybot_urdf()), setup


def given(ctx: typer.Context, name: str) -> bool:
    """True when the option ``name`` was set on the command line (or by its environment variable)."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name in ("COMMANDLINE", "ENVIRONMENT")


def refuse(ctx: typer.Context, flags: dict[str, str], why: str) -> None:
    """Exit 2 (through InputError) when any of ``flags`` was given: it would be ignored."""
    bad = [flag for name, flag in flags.items() if given(ctx, name)]
    if bad:
        raise InputError(f"{', '.join(bad)} {'does' if len(bad) == 1 else 'do'} not apply {why}.", key=bad[0])


URDF_OPT = typer.Option(None, "--urdf", help="Robot URDF. Default: the embedded MyBot (robots/mybot/mybot.urdf).")
SETUP_OPT = typer.Option(None, "--setup", help="Rig setup TOML. Default: the .toml beside the URDF with the same stem.")
SEED_OPT = typer.Option(0, "--seed", help="Seed of every random draw (numpy Generator).")
FORCE_OPT = typer.Option(False, "--force", help="Overwrite existing output files.")


class progress:
    """A rich progress bar on stderr when it is a terminal; ``total=None`` shows a spinner."""

    def __init__(self, label: str, total: int | None) -> None:
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn  # for long work only

        self.progress = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed}/{task.total}" if total else ""), TimeElapsedColumn(),
                                 console=err_console, transient=True, disable=not err_console.is_terminal)
        self.task = self.progress.add_task(label, total=total)

    def __enter__(self):
        self.progress.start()
        return lambda n=1: self.progress.advance(self.task, n)

    def __exit__(self, *exc) -> None:
        self.progress.stop()


DROPPED_SHOWN = 5
"""Dropped parameters the commands list without ``--verbose``."""
VERBOSE_OPT = typer.Option(False, "--verbose", help="List every parameter preset auto leaves out (default: the "
                                                    "count and the first 5).")


def print_selection(selection, verbose: bool = False) -> None:
    """What ``preset = "auto"`` chose: the count and the first :data:`DROPPED_SHOWN` dropped parameters (every one
    when ``verbose``); nothing for other presets (None)."""
    if selection is not None:
        say("\n".join(selection.lines(None if verbose else DROPPED_SHOWN)))


def write_run(output, out: Path, *, force: bool, inputs, unconverged: str = "") -> None:
    """Print a run's terminal tables, write its files (all or none) and say what was written; a calibration that
    did not converge then exits 1, its message followed by ``unconverged``."""
    from calib.report.outputs import write_outputs  # the report layer: only when a run has finished

    for table in output.terminal:
        console.print(table.rich())
    written = write_outputs(output, out, force=force, inputs=inputs)
    console.print(f"wrote {len(written)} files to {out}/: {', '.join(p.name for p in written)}; full tables in "
                  f"{out}/report.md")
    if not output.converged:
        err_console.print(f"calibration did not converge: {output.message}{unconverged}", markup=False)
        raise typer.Exit(1)
