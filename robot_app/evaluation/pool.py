"""A process pool for the evaluation's independent jobs (rendering captures, refits).

Workers start from a fork server, not a plain fork: forking a process whose BLAS or
OpenMP threads hold a lock leaves the child waiting on it forever. Each worker keeps its
numeric libraries to one thread, so the workers, not their threads, share the cores.

On this machine the kernel shares the CPU between sessions (autogroup), so a pool gains
only while other sessions leave a core idle; busy, it gained nothing (see
``tests/benchmarks/bench_eval.py``).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

log = logging.getLogger(__name__)


PRELOAD = ["numpy", "sklearn.mixture", "robot_app.evaluation.study", "sim.emulator", "sim.world"]


def n_workers(workers: int | None) -> int:
    """``workers`` if given; else every core this process may use while the machine is
    idle (load average below the cores less one half), 1 when it is busy: other sessions
    then hold the cores, and a pool only adds its start-up (measured: 7.5 vs 5.2 s)."""
    if workers:
        return max(1, int(workers))
    try:
        cores = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        cores = max(1, os.cpu_count() or 1)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    chosen = cores if load < cores - 0.5 else 1
    log.info("%d worker(s): %d cores, load average %.1f", chosen, cores, load)
    return chosen


def _init(initializer: Callable | None, initargs: tuple) -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    if initializer is not None:
        initializer(*initargs)


def process_pool(
    workers: int, initializer: Callable | None = None, initargs: tuple = ()
) -> ProcessPoolExecutor:
    ctx = multiprocessing.get_context("forkserver")
    # the server imports the heavy modules once; each worker forks from it ready to run
    # (it computes nothing, so no thread of it holds a lock when it forks)
    ctx.set_forkserver_preload(PRELOAD)
    return ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init, initargs=(initializer, initargs)
    )
