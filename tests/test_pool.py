"""Ctrl-C and SIGTERM reach a run within a second while a kernel is busy: the kernels run in
worker threads (uavpath.pool) and the main thread only waits. On a grid of 132 M cells a
SIGTERM during ADE's region searches once took 25-31 s to act."""

import signal
import time

import numpy as np
import pytest
from numba import njit

from uavpath.planners import Problem, plan
from uavpath.pool import worker_pool
from uavpath.search import regions

SPIN_S = 3.0


@njit(nogil=True)
def _spin(n):  # pure compute, GIL released: what a search kernel looks like to a signal
    x = 0.0
    for i in range(n):
        x += (i % 7) * 1e-9
    return x


def _calibrated() -> int:
    _spin(10)
    n = 100_000_000  # about 0.1 s: long enough to time on a shared machine
    t0 = time.perf_counter()
    _spin(n)
    return int(n * SPIN_S / max(time.perf_counter() - t0, 1e-6))


@pytest.fixture
def alarm():
    """Raise KeyboardInterrupt in the main thread ``after`` seconds, by a real signal (as the
    CLI's SIGTERM handler does); yields a function that starts it and returns its time."""
    fired = []

    def handler(signum, frame):
        fired.append(time.perf_counter())
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, handler)

    def start(after: float):
        signal.setitimer(signal.ITIMER_REAL, after)
        return fired

    yield start
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, previous)


def test_a_kernel_in_the_pool_does_not_hold_up_an_interrupt(alarm):
    n = _calibrated()
    fired = alarm(0.2)
    with pytest.raises(KeyboardInterrupt):
        with worker_pool(1, always=True) as pool:
            pool.submit(_spin, n).result()
    assert time.perf_counter() - fired[0] < 1.0


def test_ade_hears_an_interrupt_during_its_region_searches(
    monkeypatch, alarm, city_deg, city_endpoints
):
    # One worker: before uavpath.pool the searches ran in the main thread, and the signal
    # waited for the kernel (here SPIN_S seconds per batch).
    n = _calibrated()
    s, g = city_endpoints
    problem = Problem(city_deg, s, g)
    plan(problem, "ade", rng=1, workers=1, pop=6, iterations=1)  # every kernel loaded
    real = regions._region_batch
    armed: list[bool] = []

    def slow(*args):
        if not armed:  # the signal comes 0.2 s into the first search
            armed.append(True)
            signal.setitimer(signal.ITIMER_REAL, 0.2)
        _spin(n)
        return real(*args)

    monkeypatch.setattr(regions, "_region_batch", slow)
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        plan(problem, "ade", rng=1, workers=1, pop=6, iterations=2)
    took = time.perf_counter() - t0
    assert armed and took < 1.5, f"the interrupt took {took:.2f} s"


def test_the_pool_waits_for_its_work_when_nothing_went_wrong():
    with worker_pool(2) as pool:
        futures = [pool.submit(np.sum, np.arange(k)) for k in range(5)]
    assert all(f.done() for f in futures)
    with worker_pool(1) as pool:
        assert pool is None  # one worker, no pool unless asked


def test_a_search_called_from_the_main_thread_hears_an_interrupt(monkeypatch, alarm):
    # Workspace.solve, the entry of every A*/JPS/layered search: on a large grid the kernel
    # runs off the main thread (before, a plain A* over 132 M cells held a SIGTERM until
    # it ended). OFF_MAIN_CELLS set to 0 makes this small grid count as large.
    from uavpath.search import core

    n = _calibrated()
    monkeypatch.setattr(core, "OFF_MAIN_CELLS", 0)
    ws = core.Workspace((20, 20))

    def kernel(*arrays):
        _spin(n)
        return 1.0

    fired = alarm(0.2)
    with pytest.raises(KeyboardInterrupt):
        ws.solve(kernel)
    assert time.perf_counter() - fired[0] < 1.0
    # and the result comes back as before when nothing interrupts it
    assert ws.solve(lambda *a: 2.5) == 2.5
