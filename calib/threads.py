"""Single-threaded BLAS for the small dense algebra of calibration.

The matrices here are tiny (p = 34 columns): OpenBLAS' thread pools only add
overhead, and with numpy and scipy each bringing their own OpenBLAS, the two
pools' busy-waiting threads fight over two cores (measured: a 34 x 34
``cho_solve`` went from microseconds to 3 ms). Estimators run inside
:func:`single_thread`; nothing is changed at import time.
"""

from __future__ import annotations

import functools
from contextlib import contextmanager
from typing import Callable, Iterator, TypeVar

import numpy  # noqa: F401  (load both OpenBLAS copies before the controller scans for them)
import scipy.linalg  # noqa: F401
from threadpoolctl import ThreadpoolController

F = TypeVar("F", bound=Callable)
_controller: list[ThreadpoolController] = []


@contextmanager
def single_thread() -> Iterator[None]:
    """Limit every BLAS thread pool to one thread inside the block.

    The controller, which scans the loaded libraries (milliseconds), is made
    once, on first use; entering the block is then a few microseconds.
    """
    if not _controller:
        _controller.append(ThreadpoolController())
    with _controller[0].limit(limits=1, user_api="blas"):
        yield


def single_threaded(func: F) -> F:
    """Decorator form of :func:`single_thread`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with single_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
