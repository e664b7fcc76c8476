"""The A* planner: optimal 8-connected path, no corner cutting (the paper's baseline)."""

from __future__ import annotations

import time
from collections.abc import Callable

from ..options import AStarOptions
from ..result import PlanResult, PlanStatus
from ..search.astar import astar
from ..search.jps import jps
from .common import opening
from .problem import Problem

__all__ = ["plan_astar", "solve", "SEARCHES"]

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
    done, invalid = opening(problem, "astar", t0=t0, seed=None, params=opts.as_dict())
    if invalid is not None:
        return invalid
    return solve(problem, opts.search, done)


def solve(
    problem: Problem,
    search: str,
    done: Callable[..., PlanResult],
    *,
    note: str = "",
    history: bool = False,
) -> PlanResult:
    """The A* planner's search from ``problem.start`` to ``problem.goal`` (valid cells), as
    the result ``done`` makes (:func:`~uavpath.planners.common.opening`).

    ``search`` names one of :data:`SEARCHES`; on a grid with a cost layer the plain kernel
    runs, weighted, whatever it says. ``note`` starts the message; with ``history`` the
    result's history is ``[cost]`` (ADE with one region, whose history is a fitness's).
    """
    if problem.grid.options.agl is not None and problem.grid.envelope is not None:
        return _solve_layered(problem, done, note=note, history=history)
    s, g = problem.start, problem.goal
    weighted = problem.prepared.weighted
    cost, path, expanded = (astar if weighted else SEARCHES[search])(problem.prepared, s, g)
    if path is None:
        return done(
            PlanStatus.NO_PATH,
            None,
            evaluations=1,
            searches=1,
            expanded=expanded,
            message=f"{note}no collision-free path from {s} to {g}: they are not connected",
        )
    return done(
        PlanStatus.EXACT,
        path,
        evaluations=1,
        searches=1,
        expanded=expanded,
        cost=cost,
        history=[cost] if history else (),
        message=f"{note}optimal path, cost {cost:.3f} cells"
        + (" (weighted by the cost layer)" if weighted else ""),
    )


def _solve_layered(
    problem: Problem, done: Callable[..., PlanResult], *, note: str, history: bool
) -> PlanResult:
    """The exact search over (cell, altitude level) of a flight between ``agl`` MIN and MAX
    (:mod:`uavpath.search.layered`): from the start cell's lowest level (where the takeoff
    climbs to) to the goal cell's lowest level (where the landing starts)."""
    from ..search.layered import layered_astar

    layered = problem.layered
    (sx, sy), (gx, gy) = problem.start, problem.goal
    sk, gk = layered.interval(sx, sy)[0], layered.interval(gx, gy)[0]
    climb, descent = problem.grid.options.climb_descent
    r = layered_astar(layered, (sx, sy, sk), (gx, gy, gk), climb_cost=climb, descent_cost=descent)
    if not r.found:
        return done(
            PlanStatus.NO_PATH,
            None,
            evaluations=1,
            searches=1,
            expanded=r.expanded,
            message=f"{note}no path from {problem.start} to {problem.goal} between the "
            "altitudes allowed above the ground",
        )
    return done(
        PlanStatus.EXACT,
        r.path[:, :2],
        evaluations=1,
        searches=1,
        expanded=r.expanded,
        cost=r.cost,
        altitudes=r.path[:, 2] * layered.level_step_m,
        history=[r.cost] if history else (),
        message=f"{note}optimal path over altitude levels, cost {r.cost:.3f} m (level metres "
        f"plus {climb:g} per metre up and {descent:g} per metre down)",
    )
