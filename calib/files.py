"""Safe output: every file is written atomically, never over an input, and over
an existing output only when asked.

A file is written to a temporary file in the destination's folder, flushed to
disk, then renamed over the destination (``os.replace``, atomic on POSIX and
Windows). A reader, a crash or a Ctrl-C sees the old file or the complete new
one, never a part. :func:`atomic_write_all` extends this to a set of outputs:
every temporary file is complete before the first rename, and Ctrl-C is held
back during the renames, so a run leaves all old outputs or all new ones.
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from calib.errors import InputError


class OutputExists(InputError):
    """An output file exists and overwriting it was not allowed."""


class OutputError(InputError):
    """An output file cannot be written (folder missing or read-only, disk full...)."""


def check_writable(path: str | Path, *, force: bool = False, inputs: Iterable[str | Path] = ()) -> Path:
    """Check, before any work is done, that ``path`` may be written.

    Raises:
        InputError: ``path`` is one of ``inputs`` (never overwritten, even with
            ``force``), or a folder; :class:`OutputExists` when it exists
            without ``force``; :class:`OutputError` when its folder is missing
            or not writable.
    """
    path = Path(path)
    resolved = path.resolve()
    for item in inputs:
        if item is not None and Path(item).resolve() == resolved:
            raise InputError("refusing to overwrite an input file.", path=path,
                             hint="Choose another output path; inputs are never overwritten, even with --force.")
    if path.is_dir():
        raise OutputError("the output path is a folder.", path=path, hint="Give a file name.")
    if path.exists() and not path.is_file():
        raise OutputError("is not a regular file (a device, pipe or socket): outputs are written through a "
                          "rename, which would replace it.", path=path, hint="Give the path of a regular file.")
    if path.exists() and not force:
        raise OutputExists("the output file exists.", path=path, hint="Pass --force to overwrite it.")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError("is a file, not a folder: the output cannot be written under it.", path=parent)
    if not parent.is_dir():
        raise OutputError("the output folder does not exist.", path=parent, hint="Create it first.")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError("the output folder is not writable.", path=parent)
    _probe(parent, path)
    return path


def check_output_folder(folder: str | Path) -> Path:
    """Check, before any work is done, that ``folder`` is a folder that exists or can be created, and is writable.

    Nothing is created: the deepest folder that exists is probed with a temporary file.

    Raises:
        OutputError: naming the path that is a file, or the folder that cannot be created or written.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError("is a file, not a folder: give a folder for the outputs.", path=folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"the output folder {folder} cannot be created: this path is a file.", path=existing)
    _probe(existing, folder)
    return folder


def _probe(folder: Path, target: Path) -> None:
    """Create and remove a temporary file in ``folder``, or raise OutputError naming ``target`` and the reason."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".calib-probe.", dir=folder)
    except OSError as e:
        raise OutputError(f"cannot be written: creating a file in {folder} fails ({e.strerror or e}).",
                          path=target) from None
    os.close(fd)
    os.unlink(tmp)


def atomic_write(path: str | Path, data: str | bytes, *, force: bool = False,
                 inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A reader, or an interrupted run, sees either the old file or the complete
    new one, never a part. The new file gets the old one's permissions, or the
    usual ``0o666 & ~umask`` for a new file.

    Args:
        path: Destination.
        data: Text (written as UTF-8) or bytes.
        force: Overwrite an existing file.
        inputs: Files that must never be overwritten.

    Raises:
        InputError: see :func:`check_writable`; :class:`OutputError` when the
            write itself fails (the old file, if any, is left as it was).
    """
    return atomic_write_all({path: data}, force=force, inputs=inputs)[0]


def atomic_write_all(files: Mapping[str | Path, str | bytes], *, force: bool = False,
                     inputs: Iterable[str | Path] = ()) -> list[Path]:
    """Write several outputs so that a failure or Ctrl-C leaves all old files or all new ones.

    Every destination is checked first, then every temporary file is written
    completely, then all are renamed in a row with SIGINT held back (a Ctrl-C
    arriving then takes effect after the last rename). A failure before the
    renames removes the temporary files and leaves every destination untouched.

    Args:
        files: ``{destination: text or bytes}``.
        force: Overwrite existing files.
        inputs: Files that must never be overwritten.

    Returns:
        The destinations, in the order given.
    """
    inputs = list(inputs)
    paths = [check_writable(p, force=force, inputs=inputs) for p in files]
    if len({p.resolve() for p in paths}) != len(paths):
        raise OutputError("the same output file is named twice.", path=paths[0])
    temps: list[str] = []
    current = paths[0] if paths else None
    try:
        for current, data in zip(paths, files.values()):
            temps.append(_write_temp(current, data))
        with _sigint_held():
            for tmp, current in zip(temps, paths):
                os.replace(tmp, current)
    except OSError as e:
        raise OutputError(f"the output cannot be written: {e.strerror or e}.", path=current) from e
    finally:
        for tmp in temps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
    for folder in {p.parent for p in paths}:
        _fsync_dir(folder)
    return paths


def _write_temp(path: Path, data: str | bytes) -> str:
    """A complete, flushed temporary copy of ``data`` beside ``path``; its name."""
    payload = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _mode_for(path))
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return tmp


def _mode_for(path: Path) -> int:
    """Permissions of the file being replaced, or ``0o666 & ~umask`` (mkstemp's 0o600 would hide outputs)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _fsync_dir(folder: Path) -> None:
    """Make the renames durable (best effort: not every platform can open a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Defer SIGINT (Ctrl-C) to the end of the block; a no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is None or previous == signal.SIG_IGN:  # installed outside Python, or ignored: leave it
        yield
        return
    caught: list[tuple] = []
    signal.signal(signal.SIGINT, lambda *args: caught.append(args))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        if callable(previous):
            previous(*caught[0])  # the usual handler raises KeyboardInterrupt here
        else:
            raise KeyboardInterrupt


def read_input(path: Path, error: type[InputError], what: str, hint: str | None = None) -> bytes:
    """The bytes of an input file, or ``error`` saying why they cannot be had.

    Args:
        path: The file.
        error: The :class:`InputError` subclass to raise.
        what: How to call the file in messages (``"measurement file"``).
        hint: Extra advice when the file does not exist.
    """
    if path.is_dir():
        raise error(f"is a folder, not a {what}.", path=path)
    if not path.is_file():
        raise error(f"the {what} does not exist.", path=path, hint=hint)
    try:
        return path.read_bytes()
    except OSError as e:
        raise error(f"the {what} cannot be read: {e.strerror or e}.", path=path) from e


def decode_text(raw: bytes, path: Path, error: type[InputError], what: str, hint: str | None = None) -> str:
    """UTF-8 text (a BOM is dropped), or ``error`` naming the line of the first bad byte (not UTF-8, or NUL)."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"the {what} is not UTF-8 text.", path=path, line=raw[: e.start].count(b"\n") + 1,
                    hint=hint) from e
    if "\0" in text:
        raise error(f"the {what} holds binary data (a NUL byte), not text.", path=path,
                    line=raw[: raw.index(b"\0")].count(b"\n") + 1, hint=hint)
    return text

