"""Nothing outside ``calib/measurements/kinds/`` branches on a measurement kind.

Every module of ``calib/`` outside that folder is parsed with :mod:`ast`. A branch on the kind is:

* a comparison with a kind module's ``NAME`` (``rig.kind != sockets.NAME``), or of a ``kind`` (``rig.kind``,
  ``measurement.kind``, ``kind``) with a kind's name as a literal (``"spots"``) or a tuple, list or set of them
  (the words alone are left free: a ROS stream's role ``"poses"``, a results key ``"points"``);
* a dict literal keyed by a kind module's ``NAME``, or whose keys are all kinds' names (a table per kind);
* ``isinstance`` (or ``type(x) is``) with a kind's data-set or observation class (``SocketSet``,
  ``SpotsObservation``, ``MeasurementSet``, ...);
* ``hasattr`` (or ``getattr`` with a default) on a data set or an observation: its first argument is named
  like one (``data``, ``observation``, ``obs``, ``train``, ``test``, ``held``, ``measurements``, ...).

What the code wants to know of a kind it asks the kind, through the registry
(:mod:`calib.measurements.kinds`).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from calib.measurements import kinds

PACKAGE = Path(__file__).resolve().parent.parent / "calib"
KINDS_DIR = PACKAGE / "measurements" / "kinds"

KIND_NAMES = frozenset(kinds.KINDS)
KIND_MODULES = frozenset(m.__name__.rpartition(".")[2] for m in kinds.KINDS.values())
KIND_CLASSES = frozenset(
    {m.DATA.__name__ for m in kinds.KINDS.values()}
    | {name for m in kinds.KINDS.values() for name, v in vars(m).items()
       if isinstance(v, type) and name.endswith("Observation")})
DATA_LIKE = re.compile(r"^(data|dataset|data_set|measurements|observation|obs|train|test|held(_out)?|"
                       r"shown|sets?)$")
"""Names of a data set or an observation, for the ``hasattr`` rule (``msg`` of a ROS message is not one)."""


def _names_a_kind(node: ast.AST) -> bool:
    """A kind's name as a literal, or a tuple/list/set holding one."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and node.value in KIND_NAMES
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return any(_names_a_kind(e) for e in node.elts)
    return False


def _is_kind_module_name(node: ast.AST) -> bool:
    """``<kind module>.NAME``, e.g. ``sockets.NAME``."""
    return (isinstance(node, ast.Attribute) and node.attr == "NAME" and isinstance(node.value, ast.Name)
            and node.value.id in KIND_MODULES)


def _is_kind_class(node: ast.AST) -> bool:
    if isinstance(node, ast.Tuple):
        return any(_is_kind_class(e) for e in node.elts)
    name = node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else None
    return name in KIND_CLASSES


def _tail(node: ast.AST) -> str | None:
    """The last name of ``a.b.c`` (``c``), or of ``a`` itself."""
    if isinstance(node, ast.Attribute):
        return node.attr
    return node.id if isinstance(node, ast.Name) else None


def branches(tree: ast.AST) -> list[tuple[int, str]]:
    """``(line, what)`` of every branch on a kind in a parsed module."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(_is_kind_module_name(o) for o in operands) or (
                    any(_names_a_kind(o) for o in operands) and any("kind" in (_tail(o) or "") for o in operands)):
                found.append((node.lineno, "comparison with a kind's name"))
            elif any(isinstance(op, (ast.Is, ast.IsNot)) for op in node.ops) and any(
                    _is_kind_class(o) for o in operands):
                found.append((node.lineno, "type check against a kind's class"))
        elif isinstance(node, ast.Dict):
            keys = [k for k in node.keys if k is not None]
            if any(_is_kind_module_name(k) for k in keys) or (
                    len(keys) > 1 and all(isinstance(k, ast.Constant) and _names_a_kind(k) for k in keys)):
                found.append((node.lineno, "table keyed by kind names"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            f, args = node.func.id, node.args
            if f == "isinstance" and len(args) == 2 and _is_kind_class(args[1]):
                found.append((node.lineno, "isinstance with a kind's class"))
            elif (f == "hasattr" or (f == "getattr" and len(args) == 3)) and args and DATA_LIKE.match(
                    _tail(args[0]) or ""):
                found.append((node.lineno, f"{f} on a data set or observation"))
    return found


def outside_kinds() -> dict[str, list[tuple[int, str]]]:
    """``{path relative to the repository: branches}`` of every module outside ``calib/measurements/kinds/``."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if KINDS_DIR in path.parents:
            continue
        found = branches(ast.parse(path.read_text(), filename=str(path)))
        if found:
            out[str(path.relative_to(PACKAGE.parent))] = found
    return out


def test_no_module_outside_the_kinds_branches_on_a_kind():
    """Every branch on a kind lives in calib/measurements/kinds/: no module outside it branches, not once."""
    found = outside_kinds()
    assert not found, "branches on a kind outside calib/measurements/kinds/ (ask the kind through the registry):\n" + \
        "\n".join(f"{path}:{line}: {what}" for path, hits in found.items() for line, what in hits)


def test_the_rule_sees_each_form_of_branch():
    """The walker flags each form it is meant to (and leaves a noise model's kind and a ROS message alone), so
    the test above cannot pass by seeing nothing."""
    flagged = """
if rig.kind == "spots": pass
if kind in ("points", "poses"): pass
if rig.kind != sockets.NAME: pass
what = {plane.NAME: 1, flush.NAME: 2}[k]
END = {"sockets": "point_link", "points": "markers"}
if isinstance(data, SocketSet): pass
if type(data) is MeasurementSet: pass
if hasattr(data, "spots"): pass
if hasattr(self.observation, "residual"): pass
f = getattr(obs, "fixed_links", None)
"""
    clean = """
if self.kind == "uniform": pass
if kind in ("x", "y", "z"): pass
if role == "poses": pass
doc = {"poses": 3, "before": 1}
if hasattr(msg, "transform"): pass
if isinstance(setup, Setup): pass
"""
    assert len(branches(ast.parse(flagged))) == len(flagged.strip().splitlines())
    assert branches(ast.parse(clean)) == []
