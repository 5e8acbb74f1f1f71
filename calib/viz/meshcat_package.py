"""The meshcat package, imported without IPython.

meshcat's ``visualizer`` module imports ``IPython.display.HTML`` at its top, for its notebook helpers
(``Visualizer.jupyter_cell``, ``render_static``), which calib never calls: IPython, prompt_toolkit and jedi are about
0.3 s of a 1.5 s ``calib run`` (docs/performance.md). When IPython's display module is not loaded yet, meshcat is
imported with a stand-in for it, whose ``HTML`` imports IPython's own on its first call (so that the notebook helpers
still work), and the stand-in is removed at once: ``import IPython.display`` afterwards is IPython's.

Example::

    from calib.viz.meshcat_package import meshcat

    vis = meshcat.Visualizer(window=recorder)
"""

from __future__ import annotations

import sys
import types


def _html(*args, **kwargs):
    """``IPython.display.HTML(*args, **kwargs)``, IPython imported on this first use."""
    from IPython.display import HTML

    return HTML(*args, **kwargs)


def _import_meshcat() -> types.ModuleType:
    """``import meshcat``, with :func:`_html` standing in for ``IPython.display.HTML`` unless IPython's is loaded."""
    if "meshcat" in sys.modules or "IPython.display" in sys.modules:
        import meshcat

        return meshcat
    stand_in = types.ModuleType("IPython.display", "calib's stand-in while meshcat is imported")
    stand_in.HTML = _html
    sys.modules["IPython.display"] = stand_in
    try:
        import meshcat
    finally:
        if sys.modules.get("IPython.display") is stand_in:
            del sys.modules["IPython.display"]
    return meshcat


meshcat = _import_meshcat()
geometry = meshcat.geometry

__all__ = ["meshcat", "geometry"]
