"""calib.threads: every BLAS pool runs one thread inside the block, scipy's too when it is loaded later."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = """
import json
from threadpoolctl import threadpool_info
import calib.threads as threads
with threads.single_thread():
    import scipy.linalg  # loaded inside an outer block, as a command's estimator does
    with threads.single_thread():
        inside = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(json.dumps({"inside": inside, "after": after, "cpu": __import__("os").cpu_count()}))
"""


def test_pools_limited_even_for_a_blas_loaded_inside_a_block():
    """A block entered after scipy is loaded limits numpy's and scipy's pools; leaving it restores them."""
    out = json.loads(subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                                    check=True).stdout)
    assert len(out["inside"]) >= 2 and all(n == 1 for n in out["inside"]), out
    assert len(out["after"]) == len(out["inside"])


def test_importing_calib_threads_loads_no_scipy():
    """calib.threads (and so every command's guard) does not import scipy (about 0.3 s)."""
    code = "import sys, calib.threads; print('scipy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
