"""Worker threads for the GIL-free kernels, which an interrupt does not wait for.

A numba kernel (``nogil=True``) runs in a worker thread while the main thread waits on its
future; that wait is where Ctrl-C or SIGTERM (made a ``KeyboardInterrupt`` by the CLI) lands,
within milliseconds, where a kernel run in the main thread would hold the signal until it
returned (25-31 s on a grid of 132 M cells). On the way out the pool is shut down without
waiting: kernels already running finish in the background and queued ones are cancelled.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

__all__ = ["worker_pool"]


@contextmanager
def worker_pool(workers: int, *, always: bool = False) -> Iterator[ThreadPoolExecutor | None]:
    """A thread pool of ``workers`` threads, or None for one worker unless ``always``.

    Parameters
    ----------
    workers : int
        Threads of the pool.
    always : bool
        Give a pool even for one worker (so that the main thread only waits, and stays
        interruptible).

    Notes
    -----
    On leaving normally the pool is shut down and waited for, as a ``with`` block of
    ``ThreadPoolExecutor`` does. On an exception (``KeyboardInterrupt`` included) it is
    shut down without waiting and its queued work cancelled, so the exception reaches the
    caller at once; a process that then exits should do so with ``os._exit``, since the
    interpreter's own exit would join the threads still running.
    """
    if workers <= 1 and not always:
        yield None
        return
    pool = ThreadPoolExecutor(max(1, workers))
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
