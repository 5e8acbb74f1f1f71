"""Work in parallel processes that a Ctrl-C stops at once.

:func:`map_in_processes` runs one function over a list of tasks in a pool of
worker processes and returns the results in order. The workers ignore SIGINT
(Ctrl-C reaches the whole process group): only the parent reacts. On Ctrl-C,
or on any error, the queued tasks are dropped and the workers are terminated
before the exception goes on, so nothing keeps running and nothing waits for
the rest of the queue. On Linux each worker also dies with its parent
(``PR_SET_PDEATHSIG``), so even a killed parent leaves no orphan.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import sys
import threading
from multiprocessing import get_context
from typing import Callable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

_PR_SET_PDEATHSIG = 1


def map_in_processes(func: Callable[[T], R], tasks: Sequence[T], jobs: int, *, start: str = "fork",
                     initializer: Callable[[], None] | None = None,
                     on_result: Callable[[R], None] | None = None) -> list[R]:
    """``[func(t) for t in tasks]`` computed by ``jobs`` worker processes, in the order of ``tasks``.

    Args:
        func: A module-level function (it is pickled to the workers).
        tasks: Its arguments, one per call (pickled).
        jobs: Worker processes (at least 1).
        start: The multiprocessing start method (``"fork"``, ``"spawn"``).
        initializer: Called once in each worker before its first task.
        on_result: Called in this process with each result, in order, as it arrives.

    Raises:
        KeyboardInterrupt: on Ctrl-C, after the workers are terminated.
        Exception: the first exception of a task, after the workers are terminated.
    """
    with _sigint_ignored():  # the workers start with Ctrl-C ignored: none is caught half-started
        pool = get_context(start).Pool(jobs, initializer=_worker_start, initargs=(initializer,))
    results: list[R] = []
    try:
        for r in pool.imap(func, tasks):
            results.append(r)
            if on_result is not None:
                on_result(r)
    except BaseException:
        pool.terminate()  # drops the queue, SIGTERMs the workers and waits for them
        raise
    pool.close()
    pool.join()
    return results


def _worker_start(initializer: Callable[[], None] | None) -> None:
    """In a worker: ignore Ctrl-C (the parent stops the pool), die with the parent, then the caller's set-up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if initializer is not None:
        initializer()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT for the block, in this process and in the processes started in it.

    A spawned worker inherits the ignored disposition through ``exec`` and Python keeps it at start-up, so a
    Ctrl-C during its imports does not raise there (a blocked mask is not inherited by spawned processes).
    The block lasts as long as starting the processes (milliseconds); a Ctrl-C within it is lost.
    """
    if threading.current_thread() is not threading.main_thread():  # only the main thread sets handlers
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
