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

from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable)


@contextmanager
def single_thread() -> Iterator[None]:
    """Limit every BLAS thread pool to one thread inside the block."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def single_threaded(func: F) -> F:
    """Decorator form of :func:`single_thread`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with single_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
