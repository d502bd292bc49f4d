"""Process plumbing shared by the server's helpers and the diagnosis's worker (Linux)."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal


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
