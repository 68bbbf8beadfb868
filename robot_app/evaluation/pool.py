"""A process pool for the evaluation's independent jobs (rendering captures, refits).

Workers start from a fork server, not a plain fork: forking a process whose BLAS or
OpenMP threads hold a lock leaves the child waiting on it forever. Each worker keeps its
numeric libraries to one thread, so the workers, not their threads, share the cores.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor


def n_workers(workers: int | None) -> int:
    """``workers`` if given, else every core this process may use."""
    if workers:
        return max(1, int(workers))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _init(initializer: Callable | None, initargs: tuple) -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    if initializer is not None:
        initializer(*initargs)


def process_pool(
    workers: int, initializer: Callable | None = None, initargs: tuple = ()
) -> ProcessPoolExecutor:
    ctx = multiprocessing.get_context("forkserver")
    return ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init, initargs=(initializer, initargs)
    )
