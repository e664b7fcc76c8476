"""The A* planner: optimal 8-connected path, no corner cutting (the paper's baseline)."""

from __future__ import annotations

import time

from ..errors import ParameterError
from ..result import PlanResult, PlanStatus
from ..search.astar import Workspace, astar, prepare
from ..search.jps import jps
from .common import check_endpoints, finish

__all__ = ["plan_astar", "SEARCHES"]

#: Exact searches the A* planner can run; both return the optimal cost.
SEARCHES = {"jps": jps, "astar": astar}


def plan_astar(
    grid,
    start,
    goal,
    *,
    search: str = "jps",
    prepared=None,
    workspace: Workspace | None = None,
    seed=None,
) -> PlanResult:
    """Optimal path from ``start`` to ``goal`` (cells ``(x, y)``) on ``grid.occupied``.

    Parameters
    ----------
    search : {"jps", "astar"}
        ``jps`` (default): A* with jump point search pruning, the same optimal cost with a
        fraction of the expansions; ``astar``: the plain cell-by-cell A* kernel.
    prepared, workspace
        Let a caller reuse the kernel's buffers across queries.
    """
    t0 = time.perf_counter()
    if search not in SEARCHES:
        raise ParameterError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
    params: dict = {"search": search}
    s, g, bad, msg = check_endpoints(grid, start, goal)
    if bad is not None:
        return finish(grid, "astar", bad, None, t0=t0, seed=seed, params=params, message=msg)
    p = prepared if prepared is not None else prepare(grid.occupied)
    cost, path, expanded = SEARCHES[search](p, s, g, workspace=workspace)
    if path is None:
        return finish(
            grid,
            "astar",
            PlanStatus.NO_PATH,
            None,
            t0=t0,
            seed=seed,
            params=params,
            evaluations=1,
            expanded=expanded,
            message=f"no collision-free path from {s} to {g}: they are not connected",
        )
    return finish(
        grid,
        "astar",
        PlanStatus.EXACT,
        path,
        t0=t0,
        seed=seed,
        params=params,
        evaluations=1,
        expanded=expanded,
        cost=cost,
        message=f"optimal path, cost {cost:.3f} cells",
    )
