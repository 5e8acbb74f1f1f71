"""The ``calib`` command line: a thin typer layer over the library.

Each command parses its options, builds the library's option objects, calls
the library and prints. Bad input ends with exit code 2 and a one-paragraph
message (no traceback unless ``--debug``); a calibration that does not
converge ends with exit code 1.
"""

from __future__ import annotations

import atexit
import copy
import gc
import os
import sys
import threading

import typer.main

# each module registers its commands on `app`; `calib --help` lists them in this order
from calib.cli import init, run, show, analysis, images, importers  # noqa: F401, I001
from calib.cli.common import app


INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT)."""


def main() -> None:
    """Console-script entry point.

    The process ends without the interpreter's teardown of the loaded libraries: clearing a thousand modules and
    every object they hold takes 0.1-0.2 s after any command that loaded numpy, Pinocchio and meshcat (over a
    second for matplotlib alone on a busy machine after Ctrl-C, exit code 130). Every output is written
    atomically, so nothing is left to finish: the exit handlers (``atexit``: a viewer's server, logging's
    handlers, the worker pools' finalizers) run, the streams are flushed, and the process exits with the
    command's code. With another thread still running, or a profiler or tracer attached (:func:`_observed`), the
    process ends the usual way.
    """
    try:
        only(app, sys.argv[1:])()
    except SystemExit as e:
        code = e.code
        if code == INTERRUPTED:
            gc.collect()  # the interrupted frames are gone with the exception: free what they held (semaphores)
            _exit_now(INTERRUPTED, handlers=False)
        if (code is None or isinstance(code, int)) and threading.active_count() == 1 and not _observed():
            _exit_now(code or 0)
        raise


def only(typer_app: typer.Typer, args: list[str]) -> typer.Typer:
    """``typer_app`` with only the command (or group of commands) that the command line ``args`` names: typer makes
    the click command of every registered command before it parses (reading each function's signature and
    options: about 1 ms a command), and a run needs its own. ``typer_app`` itself when ``args`` name none of its
    commands (``calib --help``, a misspelt name, which click's message then compares with all of them).

    The app's own options (``--debug``) are flags, so the first argument that is not an option names the command.
    """
    name = next((a for a in args if not a.startswith("-")), None)
    commands = [c for c in typer_app.registered_commands
                if (c.name or typer.main.get_command_name(c.callback.__name__)) == name]
    groups = [g for g in typer_app.registered_groups if g.name == name]
    if not commands and not groups:
        return typer_app
    one = copy.copy(typer_app)
    one.registered_commands, one.registered_groups = commands, groups
    return one


def _observed() -> bool:
    """A profiler or a tracer is attached (``python -m cProfile``, coverage): it writes its results once the program
    returns, so the process must end the usual way."""
    return sys.getprofile() is not None or sys.gettrace() is not None


def _exit_now(code: int, handlers: bool = True) -> None:
    """End the process with ``code``: the exit handlers run (unless ``handlers`` is False: after Ctrl-C, the
    worker processes are already gone, :mod:`calib.workers`), the streams flushed, no teardown."""
    if handlers:
        atexit._run_exitfuncs()  # what the interpreter's exit runs first; the module teardown after it is skipped
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):  # the reader is gone (`calib ... | head`), or the stream closed
            pass
    os._exit(code)


__all__ = ["app", "main", "only"]
