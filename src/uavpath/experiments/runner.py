"""Run a spec's runs on any ``concurrent.futures.Executor`` and commit each row at once.

The runner is written against the Executor interface only: a local process pool
(:func:`local_executor`) and a Dask cluster (:func:`dask_executor`, ``Client.get_executor()``)
run exactly the same tasks. A task carries everything its run needs (map options, algorithm,
parameters, cells, seed), so its row depends on nothing but the task: the same whichever
executor, worker or order ran it (timings and host aside).

Each run is claimed in the database before it is submitted (:meth:`Store.claim
<uavpath.experiments.store.Store.claim>`), so processes or machines that run one spec into one
database split its runs. Local pool workers die with the process that started them, even
when it is killed with SIGKILL; an interrupted run (Ctrl-C, SIGTERM) hands its claims back,
and the caller's ``shutdown(executor, now=True)`` (:func:`shutdown`; :func:`run_spec` does
it) cancels what is queued and terminates the workers at once. :func:`run_experiment` itself
cancels nothing: a process pool must cancel in its own manager thread.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import signal
import socket
import threading
import time
import warnings
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import lru_cache

from ..errors import ParameterError, SpecError
from .spec import Spec, run_seeds
from .store import Store

__all__ = [
    "Task",
    "execute",
    "plan_tasks",
    "run_experiment",
    "local_executor",
    "LocalPool",
    "dask_executor",
    "resolve_scenarios",
    "run_spec",
    "shutdown",
]


@dataclass(frozen=True)
class Task:
    spec_hash: str
    map_options: str  # JSON, so tasks hash and pickle cheaply
    config_key: str
    label: str
    algorithm: str
    params: str  # JSON
    scenario: str
    run: int
    seed: int
    start: tuple[int, int]
    goal: tuple[int, int]
    threads: int


@lru_cache(maxsize=4)
def _grid(map_options: str):
    from ..world.load import load_map

    return load_map(**json.loads(map_options))


@lru_cache(maxsize=16)
def _problem(map_options: str, start: tuple[int, int], goal: tuple[int, int]):
    """One Problem per map and scenario in this process: its padded grid and components are
    built once for all the runs that share them."""
    from ..planners import Problem

    return Problem(_grid(map_options), start, goal)


@lru_cache(maxsize=1)
def _warm() -> bool:
    from ..planners import warmup

    warmup()
    return True


def execute(task: Task) -> dict:
    """Run one task (in whatever process the executor chose) and return its row."""
    from .. import __version__
    from ..planners import plan

    problem = _problem(task.map_options, tuple(task.start), tuple(task.goal))
    _warm()
    params = json.loads(task.params)
    if task.algorithm == "ade":
        params["workers"] = task.threads
    rng = None if task.algorithm == "astar" else task.seed
    r = plan(problem, task.algorithm, rng=rng, **params)
    finite = r.path.size > 0
    return {
        "spec_hash": task.spec_hash,
        "config_key": task.config_key,
        "label": task.label,
        "algorithm": task.algorithm,
        "params": task.params,
        "scenario": task.scenario,
        "run": task.run,
        "seed": task.seed,
        "status": r.status.value,
        "cost": r.cost if finite else None,
        "steps": r.steps if finite else None,
        "length_m": r.length_m if finite else None,
        "seconds": r.seconds,
        "evaluations": r.evaluations,
        "generations": r.generations,
        "path": json.dumps(r.path.tolist()),
        "version": __version__,
        "host": socket.gethostname(),
        "finished": datetime.now(UTC).isoformat(),
    }


def resolve_scenarios(spec: Spec, grid) -> dict[str, tuple[tuple[int, int], tuple[int, int]]]:
    """Scenario name -> (start, goal) cells, checked free (the endpoint rules of
    :meth:`uavpath.planners.Problem.make`)."""
    from ..planners import Problem

    out = {}
    for sc in spec.scenarios:
        try:
            problem = Problem.make(
                grid,
                None if sc.start == "paper" else sc.start,
                None if sc.goal == "paper" else sc.goal,
                start_lonlat=sc.start_lonlat,
                goal_lonlat=sc.goal_lonlat,
            )
        except ParameterError as e:
            raise SpecError(f"scenario {sc.name}: {e}") from None
        bad, msg = problem.check()
        if bad is not None:
            raise SpecError(f"scenario {sc.name}: {msg}")
        out[sc.name] = (problem.start, problem.goal)
    return out


def plan_tasks(spec: Spec, grid, done: set, threads: int) -> list[Task]:
    """Every (configuration, scenario, run) not in ``done``, in spec order."""
    seeds = run_seeds(spec.seed, spec.runs)
    ends = resolve_scenarios(spec, grid)
    labels = spec.labels()
    mo = json.dumps(spec.map_options(), sort_keys=True)
    tasks = []
    for c in spec.configs:
        for sc in spec.scenarios:
            for r in range(spec.runs):
                if (c.key, sc.name, r) in done:
                    continue
                tasks.append(
                    Task(
                        spec.hash,
                        mo,
                        c.key,
                        labels[c.key],
                        c.algorithm,
                        json.dumps(c.params, sort_keys=True),
                        sc.name,
                        r,
                        seeds[r],
                        *ends[sc.name],
                        threads,
                    )
                )
    return tasks


#: Seconds between two refreshes of this process's claims (well under STALE_SECONDS).
HEARTBEAT_SECONDS = 10.0
#: Seconds between two looks at runs other processes hold, when nothing else is left.
POLL_SECONDS = 0.5


def _window(executor: Executor) -> int:
    """Runs to keep submitted: two per worker, so none waits for the next while this
    process claims it, and few enough that other processes find runs left to claim."""
    return 2 * max(1, getattr(executor, "workers", None) or os.cpu_count() or 1)


def run_experiment(
    spec: Spec,
    store: Store,
    executor: Executor,
    *,
    force: bool = False,
    threads: int = 1,
    progress=None,
    window: int | None = None,
) -> tuple[int, int]:
    """Run what is missing from ``store``; commit each row as it finishes.

    Each run is claimed in the database (:meth:`Store.claim`) before it is submitted, at
    most ``window`` at a time, so several processes or machines running the same spec into
    one database split its runs and run each once; when nothing is left to claim, this
    process waits for the runs others hold (taking them over if their claimer dies), so
    its report is complete.

    Parameters
    ----------
    window : int, optional
        Runs submitted at once (default: two per worker of ``executor``).

    Returns
    -------
    (ran, skipped)
        Runs executed by this call, and the spec's other runs (done before, or meanwhile by
        another process): ``ran + skipped`` is the spec's number of runs. An interruption
        (Ctrl-C, a kill) loses at most the runs still in flight; running again resumes.
    """
    from ..world.load import load_map

    grid = load_map(**spec.map_options())
    store.register(spec.hash, spec.source, spec.labels(), grid, force=force)
    done = store.done(spec.hash)
    todo = {(t.config_key, t.scenario, t.run): t for t in plan_tasks(spec, grid, done, threads)}
    total = len(todo) + len(done)
    window = max(1, window or _window(executor))
    running: dict = {}  # future -> its run's key
    ran = 0
    beat = time.monotonic()
    try:
        while todo or running:
            if todo and len(running) < window:
                claimed, finished = store.claim(spec.hash, todo, window - len(running))
                for key in finished:
                    del todo[key]
                for key in claimed:
                    running[executor.submit(execute, todo.pop(key))] = key
            if running:
                ready, _ = wait(running, timeout=HEARTBEAT_SECONDS, return_when=FIRST_COMPLETED)
                for f in ready:
                    del running[f]
                    if store.add(f.result()):  # not a run another process stored first
                        ran += 1
            elif todo:  # all that is left is held by other live processes
                time.sleep(POLL_SECONDS)
            if time.monotonic() - beat >= HEARTBEAT_SECONDS:
                store.heartbeat()
                beat = time.monotonic()
            if progress is not None:
                progress(total - len(todo) - len(running), total)
    except BaseException:
        # The queued runs are cancelled by shutdown(executor, now=True), not here: a process
        # pool cancels them in its own manager thread, and cancelling them from this one
        # races with it failing them when a worker dies (Python 3.11's terminate_broken
        # then raises InvalidStateError in that thread and never cleans up).
        # Hand the unfinished runs back at once (a kill leaves them to the staleness rules).
        with contextlib.suppress(Exception):
            store.release()
        raise
    return ran, total - ran


def run_spec(
    spec: Spec,
    out,
    *,
    db=None,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    progress=None,
):
    """Run a spec end to end: open (or create) its results database, run what is missing
    on a local process pool of ``workers`` or on the Dask ``scheduler``, write the report.

    Parameters
    ----------
    out : path
        Folder for the tables and figures (and the database, unless ``db`` is given:
        ``out/results.sqlite``).

    Returns
    -------
    (ran, skipped, db, files)
        Runs executed now, the spec's other runs (done before, or by another process), the
        database path, the report files written.
    """
    from pathlib import Path

    from .report import write_report

    out = Path(out)
    db = Path(db) if db else out / "results.sqlite"
    # A spec that names a missing file must fail before anything (the database) is made.
    opts = spec.map_options()
    for key in ("path", "no_fly"):
        if opts.get(key) is not None and not Path(opts[key]).is_file():
            raise SpecError(f"map: {key} {opts[key]} is not a file")
    client = window = None
    if scheduler:
        executor, client = dask_executor(scheduler)
        threads = 1
        # two per worker thread; workers may still be joining, so not fewer than eight
        window = max(8, 2 * sum(client.nthreads().values()))
    else:
        executor, threads = local_executor(workers)
    ok = False
    try:
        with Store(db) as store:
            ran, skipped = run_experiment(
                spec,
                store,
                executor,
                force=force,
                threads=threads,
                progress=progress,
                window=window,
            )
            files = write_report(store, out, spec.hash)
        ok = True
    finally:
        shutdown(executor, now=not ok)
        if client is not None:
            client.close()
    return ran, skipped, db, files


def shutdown(executor: Executor, *, now: bool = False) -> None:
    """Shut ``executor`` down; with ``now`` (an interruption, an error) without waiting
    for its runs: pending ones are cancelled and a local pool's workers are terminated.

    Works on any Executor: ``cancel_futures`` is passed only where ``shutdown`` takes it
    (Dask's ``ClientExecutor`` does not; its ``wait=False`` cancels instead).
    """
    procs = []
    if now and isinstance(executor, LocalPool):
        # A worker in the middle of a run would finish it first, and shutdown would wait;
        # the pool has no public way to stop it before Python 3.14.
        procs = executor.processes()
        for p in procs:
            with contextlib.suppress(Exception):
                p.terminate()
    kwargs = {"wait": True}
    if "cancel_futures" in inspect.signature(executor.shutdown).parameters:
        kwargs["cancel_futures"] = now
    elif now:
        kwargs["wait"] = False
    executor.shutdown(**kwargs)
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)


class _InlineExecutor(ThreadPoolExecutor):
    """One worker thread in this process (``--workers 1``): no pickling, no start-up."""

    workers = 1

    def __init__(self):
        super().__init__(max_workers=1)


class _Recorded:
    """A multiprocessing context that keeps every process it makes (see :class:`LocalPool`)."""

    def __init__(self, ctx) -> None:
        self._ctx = ctx
        self.made: list = []

    def __getattr__(self, name: str):
        return getattr(self._ctx, name)

    def Process(self, *args, **kwargs):  # noqa: N802 (the context's own name)
        p = self._ctx.Process(*args, **kwargs)
        self.made.append(p)
        return p


class LocalPool(ProcessPoolExecutor):
    """A pool of ``workers`` spawned processes, each of which dies with this one (see
    :func:`_worker_init`); :meth:`processes` lists them, so that an interrupted run can
    terminate them at once (:func:`shutdown`)."""

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.workers = workers
        # spawn, not fork: the parent may hold thread pools, and forking threads is unsafe
        self._spawned = _Recorded(mp.get_context("spawn"))
        super().__init__(
            workers,
            mp_context=self._spawned,  # type: ignore[arg-type]
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )

    def processes(self) -> list:
        """The worker processes still alive (``multiprocessing.Process`` objects)."""
        return [p for p in self._spawned.made if p.is_alive()]


def local_executor(workers: int | None) -> tuple[Executor, int]:
    """A local pool of ``workers`` processes (default: all cores) and threads per ADE run."""
    cores = os.cpu_count() or 1
    workers = cores if workers is None else workers
    top = max(4 * cores, 64)  # more processes than that only fight over the cores
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= top:
        raise ParameterError(f"workers must be an integer in [1, {top}], got {workers!r}")
    threads = max(1, cores // workers)
    if workers == 1:
        return _InlineExecutor(), threads
    return LocalPool(workers), threads


def _watch_parent(parent: int, interval: float) -> None:
    while os.getppid() == parent:
        time.sleep(interval)
    # The parent is gone (killed, even with SIGKILL, which it cannot catch): nobody will
    # read this worker's results, and staying would keep the caller's pipes and the
    # resource tracker alive forever.
    os._exit(1)


def _worker_init(parent: int) -> None:
    """Set up a local pool worker: it dies with its parent ``parent``, and leaves Ctrl-C
    to the parent, which ends the pool (a terminal sends SIGINT to the whole group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The parent already told the user what loading the map warns about; a worker that
    # loads it again must not repeat it, raw, on the shared stderr.
    warnings.simplefilter("ignore")
    threading.Thread(
        target=_watch_parent, args=(parent, 0.2), name="uavpath-watch-parent", daemon=True
    ).start()


def _check_address(address: str, timeout: float) -> None:
    """Make sure a Dask scheduler answers at ``address`` before a Client is made for it.

    A Client whose connection fails with anything but an OSError (a malformed address, TLS
    without its configuration) is left open: at exit its ``__del__`` waits ``2 * timeout``
    for it and prints a traceback. So the address is parsed first, then asked for its
    identity over a plain RPC connection (with the client's security settings), which
    also tells a scheduler from a worker.
    """
    import asyncio

    from distributed import Security, rpc
    from distributed.comm import get_address_host_port

    try:
        _, port = get_address_host_port(address)
        why = None if 0 < port < 65536 else f"port {port} is out of range"
    except (ValueError, TypeError) as e:
        why = str(e)
    if why is not None:
        raise ParameterError(
            f"{address!r} is not a Dask scheduler address like tcp://HOST:8786: {why}"
        )

    async def identity() -> dict:
        args = Security().get_connection_args("client")
        async with rpc(address, timeout=timeout, connection_args=args) as r:
            # a little longer than the connect timeout, whose error says more
            return await asyncio.wait_for(r.identity(), timeout + 1)

    # in a thread of its own, so that this works where an event loop already runs
    with ThreadPoolExecutor(1) as pool:
        try:
            kind = pool.submit(asyncio.run, identity()).result().get("type")
        except MemoryError:
            raise
        except Exception as e:  # whatever the connection raised, the scheduler is not there
            text = (str(e).splitlines() or [""])[0][:200] or "no answer"
            raise ParameterError(
                f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {text}"
            ) from None
    if kind != "Scheduler":
        raise ParameterError(f"{address} is a Dask {kind}, not a scheduler")


def dask_executor(address: str, timeout: float = 5.0):
    """``(executor, client)`` for a Dask scheduler; a clear error if it cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise ParameterError(
            "a Dask scheduler needs dask.distributed: pip install 'uavpath[experiments]'"
        ) from None
    _check_address(address, timeout)
    try:
        client = Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        text = (str(e).splitlines() or [""])[0][:200] or type(e).__name__
        raise ParameterError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {text}"
        ) from None
    return client.get_executor(), client
