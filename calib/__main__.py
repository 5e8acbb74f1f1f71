"""``python -m calib``: the ``calib`` command."""

from calib.cli import main

main()
