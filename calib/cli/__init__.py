"""The ``calib`` command line: a thin typer layer over the library.

Each command parses its options, builds the library's option objects, calls
the library and prints. Bad input ends with exit code 2 and a one-paragraph
message (no traceback unless ``--debug``); a calibration that does not
converge ends with exit code 1.
"""

from __future__ import annotations

import gc
import os
import sys

# each module registers its commands on `app`; `calib --help` lists them in this order
from calib.cli import init, run, show, analysis, images, importers  # noqa: F401, I001
from calib.cli.common import app


INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT)."""


def main() -> None:
    """Console-script entry point.

    After Ctrl-C (exit code 130) the process ends at once, without the interpreter's teardown of the loaded
    libraries (over a second for matplotlib alone on a busy machine): every output is written atomically, so
    nothing is left to finish, and the worker processes are already gone (:mod:`calib.workers`).
    """
    try:
        app()
    except SystemExit as e:
        if e.code != INTERRUPTED:
            raise
    else:
        return
    gc.collect()  # the interrupted frames are gone with the exception: free what they held (a pool's semaphores)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(INTERRUPTED)


__all__ = ["app", "main"]
