"""The planners behind one entry point, :func:`plan`."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..options import (
    OPTIONS,
    STRATEGIES,
    ADEOptions,
    Algorithm,
    AStarOptions,
    DEOptions,
    EvolutionOptions,
    make_options,
    resolve_strategy,
)
from ..result import PlanResult
from .ade import plan_ade
from .astar import plan_astar
from .de import plan_de
from .problem import Problem

if TYPE_CHECKING:
    from ..world.grid import Grid

__all__ = [
    "plan",
    "Problem",
    "AStarOptions",
    "DEOptions",
    "ADEOptions",
    "EvolutionOptions",
    "OPTIONS",
    "make_options",
    "plan_astar",
    "plan_de",
    "plan_ade",
    "ALGORITHMS",
    "STRATEGIES",
    "resolve_strategy",
]

ALGORITHMS = ("astar", "de", "ade")


def plan(
    problem: Problem | Grid,
    *args: Any,
    algorithm: Algorithm | None = None,
    rng: None | int | np.random.Generator = None,
    options: AStarOptions | DEOptions | ADEOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    **params: Any,
) -> PlanResult:
    """Plan a path: ``plan(problem, algorithm)`` or ``plan(grid, start, goal, algorithm)``.

    Parameters
    ----------
    problem : Problem, or a Grid followed by ``start, goal``
        Cells ``(x, y)``: x the column, y the row of ``grid.occupied[y, x]`` (row 0 is the
        southern edge on OSM grids, the first map line on Moving AI grids). A
        :class:`~uavpath.planners.problem.Problem` keeps the per-grid state (padded grid,
        components) for every run that shares it.
    algorithm : {"astar", "de", "ade"}
        Positional after the problem (or after ``goal``), or by keyword; default ``astar``.
    rng : None, int or numpy Generator
        Seeds DE and ADE (A* is deterministic). With None a seed is drawn and reported in
        ``result.seed``.
    options : AStarOptions, DEOptions or ADEOptions, optional
        The algorithm's options; ``**params`` override its fields.
    progress : callable, optional
        ``progress(generation, total)`` after each DE generation (DE, ADE).
    **params
        Fields of the algorithm's options class (see :mod:`uavpath.options`):
        A*: ``search``; DE: ``waypoints``, ``penalty``, ``pop``, ``F``, ``CR``,
        ``strategy``, ``iterations``; ADE: ``regions``, ``overlap``, ``workers``,
        ``prune`` and the same DE parameters.

    Returns
    -------
    PlanResult
        Invalid endpoints and unreachable goals are reported in ``status``.

    Raises
    ------
    ParameterError
        An unknown algorithm, an unknown parameter (the message lists each algorithm's), or
        a value of the wrong type or out of range.
    """
    if isinstance(problem, Problem):
        if len(args) > 1:
            raise ParameterError("plan(problem, algorithm): too many positional arguments")
        rest = list(args)
    else:
        if len(args) < 2 or len(args) > 3:
            raise ParameterError("plan(grid, start, goal[, algorithm]) needs a start and a goal")
        problem = Problem(problem, args[0], args[1])
        rest = list(args[2:])
    if rest:
        if algorithm is not None:
            raise ParameterError("give the algorithm once, positionally or by keyword")
        algorithm = rest[0]
    if algorithm is None:
        algorithm = options.algorithm if options is not None else "astar"  # type: ignore[assignment]
    if algorithm not in OPTIONS:
        raise ParameterError(f"unknown algorithm {algorithm!r}; use one of {', '.join(ALGORITHMS)}")
    if options is not None:
        if options.algorithm != algorithm:
            raise ParameterError(
                f"{type(options).__name__} are options of {options.algorithm}, not {algorithm}"
            )
        opts = options.replace(**params) if params else options
    else:
        opts = make_options(algorithm, params)
    if isinstance(opts, AStarOptions):
        return plan_astar(problem, opts)
    if isinstance(opts, DEOptions):
        return plan_de(problem, opts, rng=rng, progress=progress)
    assert isinstance(opts, ADEOptions)
    return plan_ade(problem, opts, rng=rng, progress=progress)


def warmup(algorithms: Iterable[str] | None = None, *, layered: bool = False) -> None:
    """Run every planner once on a tiny grid, so that no later timing includes numba's
    loading (or first compilation) of a kernel.

    ``layered``: for a flight over altitude levels, only the kernels such a plan runs (the
    layered search's, and for ``ade`` among ``algorithms`` the DE engine's and the cuts');
    ``algorithms`` (default: all) matters only then.
    """
    import numpy as np

    from ..search import warmup as warm_kernels
    from ..world.georef import GeoRef
    from ..world.grid import Grid

    if layered:
        warm_kernels(layered_only=True)
        if algorithms is None or "ade" in algorithms:
            from .cuts import chain_bounds, resolve_cuts
            from .evolution import run_de

            z = np.zeros((3, 3), dtype=bool)
            line = np.array([[0, 0], [1, 1]], dtype=np.int64)
            resolve_cuts(z, np.ones((3, 3), np.int32), np.int32(1), line, 0.0, 1.0, 0.25)
            chain_bounds(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)))
            run_de(lambda X: X.sum(axis=1), 2, 0.0, 1.0, ADEOptions(pop=5, iterations=1),
                   np.random.default_rng(0))  # fmt: skip
        return
    warm_kernels()
    b = np.zeros((8, 8), dtype=bool)
    b[3, 1:7] = True
    grid = Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))
    problem = Problem(grid, (0, 0), (7, 7))
    plan(problem, "astar")
    plan(problem, options=DEOptions(pop=5, iterations=1), algorithm="de", rng=0)
    plan(
        problem,
        options=ADEOptions(pop=5, iterations=1, regions=3, workers=1),
        algorithm="ade",
        rng=0,
    )
