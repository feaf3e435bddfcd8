"""Splitting a batch of independent runs over a few threads, for the compiled loops.

The numba kernels of `quadmodel.model.nonlinear` (RK4 of the plant) and
`quadmodel.control.lq_controller` (the LQ step) release the GIL and compute each run from
that run's rows only, so a batch can be cut into contiguous row ranges computed on
different threads with the same bits as on one. `split_rows` does that for batches of at
least ``2 * MIN_RUNS_PER_THREAD`` runs, over `threads` threads: the CPUs this process may
use (at most 8), or the environment variable ``QUADMODEL_THREADS``, or the module constant
`THREADS` (``QUADMODEL_THREADS=1`` or ``threads.THREADS = 1``: one thread). Calls from a
thread other than the main one (the chunks of an executor, dask's worker threads) stay on
their own thread: the executor already spreads the work, and more threads than cores only
contend.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from quadmodel.errors import QuadmodelError

__all__ = ["THREADS", "MIN_RUNS_PER_THREAD", "ThreadsError", "threads", "split_rows"]


class ThreadsError(QuadmodelError):
    """A thread count that is not an integer >= 1."""


#: Threads for one batch; None: ``QUADMODEL_THREADS`` if set, else the usable CPUs (max 8).
THREADS: int | None = None
#: Fewer runs per thread than this and the handover to the pool costs more than it saves
#: (a 100-Hz sample of one LQ run with every effect costs ~1.4 us of compiled RK4).
MIN_RUNS_PER_THREAD = 64
_POOL: list = [None, 0]                   # the pool and its worker count, made when needed
# A forked child inherits the pool object but none of its threads: it must make its own.
os.register_at_fork(after_in_child=lambda: _POOL.__setitem__(slice(None), [None, 0]))


def threads() -> int:
    """Threads a batch is split over: `THREADS`, else ``QUADMODEL_THREADS``, else the CPUs
    this process may use (at most 8)."""
    n = THREADS
    if n is None:
        env = os.environ.get("QUADMODEL_THREADS", "").strip()
        if env:
            try:
                n = int(env)
            except ValueError:
                n = 0
            if n < 1:
                raise ThreadsError(f"QUADMODEL_THREADS must be an integer >= 1 (1: one "
                                   f"thread), got {env!r}")
        else:
            cpus = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                    else os.cpu_count() or 1)
            n = min(cpus, 8)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ThreadsError(f"threads.THREADS must be None or an int >= 1, got {n!r}")
    return int(n)


def split_rows(kernel, B: int, *args) -> list:
    """``kernel(*args, lo, hi)`` over contiguous row ranges ``[lo, hi)`` covering the `B`
    runs, one range per thread (see the module docstring), the first on this thread.
    Returns the kernel's results in row order."""
    n = min(threads(), B // MIN_RUNS_PER_THREAD)
    if n <= 1 or threading.current_thread() is not threading.main_thread():
        return [kernel(*args, 0, B)]
    if _POOL[1] < n - 1:
        if _POOL[0] is not None:
            _POOL[0].shutdown(wait=False)
        _POOL[:] = [ThreadPoolExecutor(n - 1, thread_name_prefix="quadmodel"), n - 1]
    edges = [B * i // n for i in range(n + 1)]
    futures = [_POOL[0].submit(kernel, *args, edges[i], edges[i + 1]) for i in range(1, n)]
    return [kernel(*args, edges[0], edges[1])] + [f.result() for f in futures]
