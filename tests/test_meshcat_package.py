"""calib.viz.meshcat_package: meshcat without IPython's import, its notebook helpers intact."""

from __future__ import annotations

import subprocess
import sys


def test_meshcat_notebook_helper_still_gets_ipython_html():
    """meshcat imported without IPython (calib.viz.meshcat_package) still gives IPython's HTML to its notebook
    helpers, and `import IPython.display` afterwards is IPython's own module."""
    program = ("import sys\n"
               "from calib.viz.meshcat_package import meshcat\n"
               "assert 'IPython' not in sys.modules\n"
               "html = meshcat.visualizer.HTML('<b>x</b>')\n"
               "import IPython.display\n"
               "assert type(html) is IPython.display.HTML, type(html)\n"
               "assert IPython.display.__file__.endswith('display.py')\n")
    proc = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
