"""Safe output: every file is written atomically, never over an input, and over
an existing output only when asked."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable

from .errors import InputError


class OutputExists(InputError):
    """An output file exists and overwriting it was not allowed."""


def check_writable(path: str | Path, *, force: bool = False, inputs: Iterable[str | Path] = ()) -> Path:
    """Check, before any work is done, that ``path`` may be written.

    Raises:
        InputError: ``path`` is one of ``inputs``, or exists without ``force``,
            or its folder is missing.
    """
    path = Path(path)
    resolved = path.resolve()
    for item in inputs:
        if item is not None and Path(item).resolve() == resolved:
            raise InputError("refusing to overwrite an input file.", path=path, hint="Choose another output path.")
    if path.exists() and not force:
        raise OutputExists("the output file exists.", path=path, hint="Pass --force to overwrite it.")
    if not path.parent.exists():
        raise InputError("the output folder does not exist.", path=path.parent)
    return path


def atomic_write(path: str | Path, data: str | bytes, *, force: bool = False,
                 inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A reader, or an interrupted run, sees either the old file or the complete
    new one, never a part.

    Args:
        path: Destination.
        data: Text (written as UTF-8) or bytes.
        force: Overwrite an existing file.
        inputs: Files that must never be overwritten.
    """
    path = check_writable(path, force=force, inputs=inputs)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
