"""The A* planner: optimal 8-connected path, no corner cutting (the paper's baseline)."""

from __future__ import annotations

import time
from functools import partial

from ..options import AStarOptions
from ..result import PlanResult, PlanStatus
from ..search.astar import astar
from ..search.jps import jps
from .common import finish
from .problem import Problem

__all__ = ["plan_astar", "SEARCHES"]

#: Exact searches the A* planner can run; both return the optimal cost.
SEARCHES = {"jps": jps, "astar": astar}


def plan_astar(problem: Problem, options: AStarOptions | None = None) -> PlanResult:
    """Optimal path from ``problem.start`` to ``problem.goal`` on ``problem.grid.occupied``.

    Parameters
    ----------
    problem : Problem
    options : AStarOptions, optional
        ``search``: ``jps`` (default), A* with jump point search pruning, the same optimal
        cost with a fraction of the expansions; or ``astar``, the plain cell-by-cell kernel.
        On a grid with a cost layer the plain kernel runs, weighted, whatever ``search``
        says: jump point search holds only for uniform costs.

    Returns
    -------
    PlanResult
        ``EXACT`` with an optimal path, ``NO_PATH`` when start and goal are not connected,
        ``INVALID_START`` / ``INVALID_GOAL`` for an endpoint off the grid or occupied.
        ``searches`` is 1 and ``expanded`` the cells that search expanded.
    """
    t0 = time.perf_counter()
    opts = options if options is not None else AStarOptions()
    grid = problem.grid
    params = opts.as_dict()
    done = partial(finish, grid, "astar", t0=t0, seed=None, params=params)
    bad, msg = problem.check()
    if bad is not None:
        return done(bad, None, message=msg)
    s, g = problem.start, problem.goal
    search = astar if problem.prepared.weighted else SEARCHES[opts.search]
    cost, path, expanded = search(problem.prepared, s, g)
    if path is None:
        return done(
            PlanStatus.NO_PATH,
            None,
            evaluations=1,
            searches=1,
            expanded=expanded,
            message=f"no collision-free path from {s} to {g}: they are not connected",
        )
    return done(
        PlanStatus.EXACT,
        path,
        evaluations=1,
        searches=1,
        expanded=expanded,
        cost=cost,
        message=f"optimal path, cost {cost:.3f} cells"
        + (" (weighted by the cost layer)" if problem.prepared.weighted else ""),
    )
