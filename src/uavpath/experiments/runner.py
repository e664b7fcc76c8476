"""Run a spec's runs on any ``concurrent.futures.Executor`` and commit each row at once.

The runner is written against the Executor interface only: a local process pool
(:func:`local_executor`) and a Dask cluster (:func:`dask_executor`, ``Client.get_executor()``)
run exactly the same tasks. A task carries everything its run needs (map options, algorithm,
parameters, cells, seed), so its row depends on nothing but the task: the same whichever
executor, worker or order ran it (timings and host aside).
"""

from __future__ import annotations

import json
import os
import socket
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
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
    "dask_executor",
    "resolve_scenarios",
    "run_spec",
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


def run_experiment(
    spec: Spec,
    store: Store,
    executor: Executor,
    *,
    force: bool = False,
    threads: int = 1,
    progress=None,
) -> tuple[int, int]:
    """Run what is missing from ``store``; commit each row as it finishes.

    Returns (runs executed now, runs found already done). An interruption (Ctrl-C, a kill)
    loses at most the runs still in flight; running again resumes.
    """
    from ..world.load import load_map

    grid = load_map(**spec.map_options())
    store.register(spec.hash, spec.source, spec.labels(), grid, force=force)
    done = store.done(spec.hash)
    tasks = plan_tasks(spec, grid, done, threads)
    total = len(tasks) + len(done)
    futures = [executor.submit(execute, t) for t in tasks]
    finished = 0
    try:
        for f in as_completed(futures):
            store.add(f.result())
            finished += 1
            if progress is not None:
                progress(len(done) + finished, total)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return finished, len(done)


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
        Runs executed now, runs found done, the database path, the report files written.
    """
    from pathlib import Path

    from .report import write_report

    out = Path(out)
    db = Path(db) if db else out / "results.sqlite"
    client = None
    if scheduler:
        executor, client = dask_executor(scheduler)
        threads = 1
    else:
        executor, threads = local_executor(workers)
    try:
        with Store(db) as store:
            ran, skipped = run_experiment(
                spec, store, executor, force=force, threads=threads, progress=progress
            )
            files = write_report(store, out, spec.hash)
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        if client is not None:
            client.close()
    return ran, skipped, db, files


class _InlineExecutor(ThreadPoolExecutor):
    """One worker thread in this process (``--workers 1``): no pickling, no start-up."""

    def __init__(self):
        super().__init__(max_workers=1)


def local_executor(workers: int | None) -> tuple[Executor, int]:
    """A local pool of ``workers`` processes (default: all cores) and threads per ADE run."""
    cores = os.cpu_count() or 1
    workers = cores if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"workers must be an integer >= 1, got {workers!r}")
    threads = max(1, cores // workers)
    if workers == 1:
        return _InlineExecutor(), threads
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn, not fork: the parent may hold thread pools, and forking threads is unsafe
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")), threads


def dask_executor(address: str, timeout: float = 5.0):
    """``(executor, client)`` for a Dask scheduler; a clear error if it cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise ParameterError(
            "a Dask scheduler needs dask.distributed: pip install 'uavpath[experiments]'"
        ) from None
    try:
        client = Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise ParameterError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {type(e).__name__}"
        ) from None
    return client.get_executor(), client
