"""Process plumbing shared by the server's helpers, the diagnosis's worker and the sweeps' (Linux)."""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import signal
import sys


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when the thread that started it ends
    (``PR_SET_PDEATHSIG``): a helper must not outlive a killed server. A parent that died
    before the ask (a spawned child imports for a second or two first) is noticed here: this
    process then has another parent already, and exits."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: the helper then outlives a killed parent until its pipe breaks
        return
    parent = mp.parent_process()
    if parent is not None and os.getppid() != parent.pid:
        os._exit(1)


MATH_THREADS = 1
"""BLAS and OpenMP threads per process of the server (the server, the loop, the diagnosis
worker), of a sweep's workers and of the gap benchmark"""
MATH_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""the environment variables the libraries read their thread count from when they load"""


def one_math_thread() -> None:
    """MATH_THREADS BLAS and OpenMP threads in this process, and in the processes it starts from
    now on (they read the environment when they load the libraries). Their idle threads spin for
    a CPU the loop and the diagnosis need, and on two cores a second one made nothing faster
    (docs/performance.md)."""
    _limit_math_threads(os.getpid())  # once a process: a sweep's worker asks on every task


@functools.cache
def _limit_math_threads(pid: int) -> None:
    from threadpoolctl import threadpool_limits

    for var in MATH_THREAD_VARS:
        os.environ[var] = str(MATH_THREADS)
    threadpool_limits(MATH_THREADS)
    if "torch" in sys.modules:  # torch keeps its own count; never imported for this alone
        sys.modules["torch"].set_num_threads(MATH_THREADS)
