"""The package's import structure: one-way layers and no cycles.

Imports are parsed with :mod:`ast` from every module of ``calib/``, including
imports inside functions and under ``TYPE_CHECKING``. A module may import its
own layer or a lower one; the import graph between modules has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "calib"

LAYERS = {
    "calib.errors": 0, "calib.files": 0, "calib.threads": 0, "calib.workers": 0,
    "calib.model": 1,
    "calib.measurements": 2,
    "calib.measurements.rosbag": 2,  # ROS bags in: reads bags (rosbags), writes any kind's measurement file
    "calib.images": 2,
    "calib.estimators": 3,
    "calib.analysis": 4,
    "calib.study": 5,
    "calib.runs": 5.5,  # the two jobs of `calib run`, computed: above the study, below viewer and report
    "calib.viz": 6,
    "calib.report": 7,
    "calib.cli": 8,
    "calib": 9,  # the package's own __init__ and __main__: the public API sits on top
}
"""Layer of each package (or top-level module); a lower number is lower in the pipeline."""


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The calib modules that ``name`` imports (absolute or relative, anywhere in the file)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # `from calib.x import y` names module calib.x.y when y is a module, else calib.x
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in known else stem for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t.startswith("calib") and t != name:
                found.add(t)
    return found


def layer_of(name: str) -> int:
    best = None
    for prefix, layer in LAYERS.items():
        if name == prefix or name.startswith(prefix + "."):
            if best is None or len(prefix) > len(best):
                best = prefix
    assert best is not None, f"{name} is in no layer: add its package to LAYERS"
    return LAYERS[best]


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def test_every_module_has_a_layer():
    """Every module of calib/ falls in a package of the LAYERS table (a new package must be placed)."""
    placed = {name: any(name == prefix or name.startswith(prefix + ".") for prefix in LAYERS) for name in modules()}
    assert len(placed) > 50 and all(placed.values()), [name for name, ok in placed.items() if not ok]


def test_no_upward_imports():
    upward = [f"{a} (layer {layer_of(a)}) imports {b} (layer {layer_of(b)})"
              for a, targets in graph().items() for b in targets
              if layer_of(b) > layer_of(a) and not b == "calib"]
    assert not upward, "imports that run up a layer:\n" + "\n".join(sorted(upward))


def test_lower_layers_do_not_import_the_public_api():
    bad = [a for a, targets in graph().items() if "calib" in targets and layer_of(a) < LAYERS["calib"]]
    assert not bad, f"modules importing the top-level calib package: {bad}"


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph, or None (iterative DFS, colours white/grey/black)."""
    colour = {n: 0 for n in g}
    for start in g:
        if colour[start]:
            continue
        stack = [(start, iter(sorted(g[start])))]
        colour[start] = 1
        path = [start]
        while stack:
            node, children = stack[-1]
            for child in children:
                if child not in g:
                    continue
                if colour[child] == 1:
                    return path[path.index(child):] + [child]
                if colour[child] == 0:
                    colour[child] = 1
                    path.append(child)
                    stack.append((child, iter(sorted(g[child]))))
                    break
            else:
                colour[node] = 2
                stack.pop()
                path.pop()
    return None


def test_no_import_cycles():
    g = graph()
    # a package's __init__ that re-exports its submodules is not a cycle with them: drop edges from a
    # submodule to its own package's __init__ only if the __init__ does not import back
    cycle = find_cycle(g)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("edges, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, True),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, False),
    ({"a": {"a2"}, "a2": set(), "b": {"a"}}, False),
])
def test_cycle_finder(edges, expected):
    assert (find_cycle(edges) is not None) == expected


def test_upward_import_is_detected(tmp_path):
    """The parser sees relative, absolute and in-function imports."""
    src = tmp_path / "calib" / "model"
    src.mkdir(parents=True)
    f = src / "x.py"
    f.write_text("from ..report import tables\nimport calib.cli.common\ndef f():\n    from calib.viz.show import show\n")
    known = {"calib.model.x", "calib.report", "calib.report.tables", "calib.cli.common", "calib.viz.show"}
    assert imports_of("calib.model.x", f, known) == {"calib.report.tables", "calib.cli.common", "calib.viz.show"}
