"""The ``calib`` command line: a thin typer layer over the library.

Each command parses its options, builds the library's option objects, calls
the library and prints. Bad input ends with exit code 2 and a one-paragraph
message (no traceback unless ``--debug``); a calibration that does not
converge ends with exit code 1.
"""

from __future__ import annotations

# each module registers its commands on `app`; `calib --help` lists them in this order
from calib.cli import init, run, show, analysis, images, importers  # noqa: F401, I001
from calib.cli.common import app


def main() -> None:
    """Console-script entry point."""
    app()


__all__ = ["app", "main"]
