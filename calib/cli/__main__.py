"""``python -m calib.cli``: the ``calib`` command."""

from calib.cli import main

main()
