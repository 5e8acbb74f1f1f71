"""Single-threaded BLAS for the small dense algebra of calibration.

The matrices here are tiny (p = 34 columns): OpenBLAS' thread pools only add
overhead, and with numpy and scipy each bringing their own OpenBLAS, the two
pools' busy-waiting threads fight over two cores (measured: a 34 x 34
``cho_solve`` went from microseconds to 3 ms). Estimators run inside
:func:`single_thread`; nothing is changed at import time.

scipy is not imported here (it costs about 0.3 s, which commands such as
``calib analyze`` need not pay): the controller that limits the pools is made
anew when numpy or scipy has been loaded since the last one was made, so a
block entered after scipy is loaded limits its pool too.
"""

from __future__ import annotations

import functools
import sys
from contextlib import contextmanager
from typing import Callable, Iterator, TypeVar

import numpy  # noqa: F401  (load numpy's OpenBLAS before the controller scans for it)
from threadpoolctl import ThreadpoolController

F = TypeVar("F", bound=Callable)
_BLAS_MODULES = ("numpy", "scipy.linalg")
"""Modules that bring their own OpenBLAS."""
_controller: dict[tuple[str, ...], ThreadpoolController] = {}


@contextmanager
def single_thread() -> Iterator[None]:
    """Limit every BLAS thread pool to one thread inside the block.

    The controller, which scans the loaded libraries (milliseconds), is made
    once per set of loaded BLAS modules; entering the block is then a few
    microseconds.
    """
    loaded = tuple(name for name in _BLAS_MODULES if name in sys.modules)
    if loaded not in _controller:
        _controller[loaded] = ThreadpoolController()
    with _controller[loaded].limit(limits=1, user_api="blas"):
        yield


def single_threaded(func: F) -> F:
    """Decorator form of :func:`single_thread`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with single_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
