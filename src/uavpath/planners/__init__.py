"""The planners behind one entry point, :func:`plan`."""

from __future__ import annotations

from ..errors import ParameterError
from ..result import PlanResult
from .ade import plan_ade
from .astar import plan_astar
from .de import plan_de
from .evolution import STRATEGIES, resolve_strategy

__all__ = [
    "plan",
    "plan_astar",
    "plan_de",
    "plan_ade",
    "ALGORITHMS",
    "STRATEGIES",
    "resolve_strategy",
]

ALGORITHMS = ("astar", "de", "ade")


def plan(grid, start, goal, algorithm: str = "astar", *, rng=None, **params) -> PlanResult:
    """Plan a path from ``start`` to ``goal`` on ``grid``.

    Parameters
    ----------
    grid : Grid
    start, goal : (x, y)
        Cells: x the column, y the row of ``grid.occupied[y, x]`` (row 0 is the southern edge
        on OSM grids, the first map line on Moving AI grids).
    algorithm : {"astar", "de", "ade"}
    rng : None, int or numpy Generator
        Seeds DE and ADE (A* is deterministic). With None a seed is drawn and reported in
        ``result.seed``.
    **params
        Passed to :func:`plan_astar` (``search``: ``jps`` or ``astar``), :func:`plan_de`
        (``waypoints``, ``penalty``, ``pop``, ``F``, ``CR``,
        ``strategy``, ``iterations``) or :func:`plan_ade` (``regions``, ``overlap``,
        ``workers`` and the same DE parameters).

    Returns
    -------
    PlanResult
        Invalid endpoints and unreachable goals are reported in ``status``; bad parameters
        raise :class:`~uavpath.errors.ParameterError`.
    """
    if algorithm == "astar":
        extra = set(params) - {"search"}
        if extra:
            raise ParameterError(
                f"A* takes only the 'search' parameter, got {', '.join(sorted(extra))}"
            )
        return plan_astar(grid, start, goal, **params)
    if algorithm == "de":
        return plan_de(grid, start, goal, rng=rng, **params)
    if algorithm == "ade":
        return plan_ade(grid, start, goal, rng=rng, **params)
    raise ParameterError(f"unknown algorithm {algorithm!r}; use one of {', '.join(ALGORITHMS)}")


def warmup() -> None:
    """Run every planner once on a tiny grid, so that no later timing includes numba's
    loading (or first compilation) of a kernel."""
    import numpy as np

    from ..search.astar import warmup as warm_kernels
    from ..world.grid import GeoRef, Grid

    warm_kernels()
    b = np.zeros((8, 8), dtype=bool)
    b[3, 1:7] = True
    grid = Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))
    for algo, kw in (
        ("astar", {}),
        ("de", {"pop": 5, "iterations": 1}),
        ("ade", {"pop": 5, "iterations": 1, "regions": 3, "workers": 1}),
    ):
        plan(grid, (0, 0), (7, 7), algo, **({"rng": 0} if kw else {}), **kw)
