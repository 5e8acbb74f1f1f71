"""Edit a setup file's text in place: new values for some keys, everything else as the user wrote it.

The calibrated setup (:func:`calib.model.urdf_writer.calibrated_setup`) and the base-set setup
(:func:`calib.analysis.base_parameters.write_base_setup`) are the user's setup with a few values changed. The
text is edited with ``tomlkit``, which keeps comments, key order, blank lines, inline tables and the layout of
arrays: a list of numbers that keeps its length has its numbers replaced one by one (a multi-line array keeps its
lines and their comments); any other value replaces the old one at its place; a key the file does not have is
added at the end of its table (a table the file does not have, at the end of the file). Floats are written with
``repr`` precision (exact round trip).
"""

from __future__ import annotations

from typing import Iterable

import tomlkit
from tomlkit.items import Array

Key = tuple[str, ...]
"""A dotted setup key as its parts: ``("module", "xyz")``."""


def edit_setup(text: str, values: dict[Key, object], drop: Iterable[Key] = ()) -> str:
    """``text`` (setup TOML) with each key of ``values`` set to its value and each key of ``drop`` removed.

    Args:
        text: The setup file's text (already checked: :func:`calib.model.setup_file.parse_setup_text`).
        values: ``{key: value}``; a value is a number, a string, or a list of them.
        drop: Keys to remove, with their line (a key the file does not have is ignored).

    Raises:
        tomlkit.exceptions.ParseError: ``text`` is not TOML (callers pass a setup that was read).
    """
    doc = tomlkit.parse(text)
    for key in drop:
        table = _table(doc, key[:-1], create=False)
        if table is not None and key[-1] in table:
            del table[key[-1]]
    for key, value in values.items():
        table = _table(doc, key[:-1], create=True)
        old = table.get(key[-1])
        if isinstance(old, Array) and isinstance(value, (list, tuple)) and _same_shape(old, value):
            for i, v in enumerate(value):
                old[i] = v
        else:
            table[key[-1]] = list(value) if isinstance(value, tuple) else value
    return tomlkit.dumps(doc)


def _same_shape(old: Array, value: list | tuple) -> bool:
    """A flat array of as many numbers (or strings) as ``value``: replaced element by element."""
    return len(old) == len(value) and not any(isinstance(v, (list, dict)) for v in (*old, *value))


def _table(doc, path: Key, create: bool):
    """The (possibly inline or dotted) table at ``path``; a missing one is added (``create``) or None."""
    table = doc
    for part in path:
        if part not in table:
            if not create:
                return None
            table[part] = tomlkit.table()
        table = table[part]
    return table


__all__ = ["edit_setup"]
