"""The DE planner (the paper's baseline): K free waypoints evolved by differential evolution.

A candidate is ``K`` waypoints ``(x, y)`` anywhere in the grid (continuous, in cells); the
path is start -> waypoints -> goal, each leg a straight line rasterized into 8-connected cells
(:func:`~uavpath.planners.common.line_cells`). Fitness is the path's cost in cells (weighted
by the grid's cost layer when it has one) plus
``penalty`` per violation: a blocked cell entered, or a diagonal step that cuts a blocked
corner. A candidate is feasible only with no violation.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numba import njit

from ..options import AStarOptions, DEOptions
from ..result import PlanResult, PlanStatus
from ..search.lines import leg_cost, line_cells
from .astar import solve
from .common import make_rng, opening, remove_loops
from .evolution import run_de
from .problem import Problem

__all__ = ["plan_de", "de_fitness"]


@njit(cache=True, nogil=True)
def de_fitness(blocked, weights, pts, sx, sy, gx, gy, penalty, out_cost, out_bad):
    """Fitness of each row of ``pts`` (S, 2K) = x1, y1, ..., xK, yK (cells); ``weights`` the
    grid's cost layer or None (:func:`~uavpath.search.lines.leg_cost`)."""
    for s in range(pts.shape[0]):
        ax = float(sx)
        ay = float(sy)
        cost = 0.0
        bad = 0
        k = pts.shape[1] // 2
        for j in range(k + 1):
            if j < k:
                bx = pts[s, 2 * j]
                by = pts[s, 2 * j + 1]
            else:
                bx = float(gx)
                by = float(gy)
            c, b = leg_cost(blocked, weights, ax, ay, bx, by, j == 0)
            cost += c
            bad += b
            ax = bx
            ay = by
        out_cost[s] = cost
        out_bad[s] = bad
    return out_cost + penalty * out_bad


def _path_of(x, s, g) -> np.ndarray:
    pts = [(float(s[0]), float(s[1]))]
    pts += [(float(x[2 * j]), float(x[2 * j + 1])) for j in range(len(x) // 2)]
    pts.append((float(g[0]), float(g[1])))
    legs = [line_cells(*pts[i], *pts[i + 1]) for i in range(len(pts) - 1)]
    path = np.concatenate([legs[0]] + [leg[1:] for leg in legs[1:]])
    keep = np.ones(len(path), bool)
    keep[1:] = np.any(path[1:] != path[:-1], axis=1)  # a waypoint on the same cell twice
    return path[keep]


def plan_de(
    problem: Problem,
    options: DEOptions | None = None,
    *,
    rng=None,
    progress: Callable[[int, int], None] | None = None,
) -> PlanResult:
    """Plan with the DE baseline.

    Parameters
    ----------
    problem : Problem
    options : DEOptions, optional
        ``waypoints`` (K), ``penalty`` and the DE control parameters; defaults are the
        paper's.
    rng : None, int or numpy Generator
    progress : callable, optional
        ``progress(generation, total)`` after each generation.

    Returns
    -------
    PlanResult
        ``EXACT`` when the best candidate is collision-free, else ``APPROXIMATE`` (the best
        candidate, with the number of violations in ``message``). The path has repeated
        cells and loops removed; ``cost`` is that path's cost, ``history`` the fitness.
        With start = goal no waypoint is evolved: the result is the A* planner's (the one
        cell, cost 0), as ADE's is.
    """
    t0 = time.perf_counter()
    opts = options if options is not None else DEOptions()
    grid = problem.grid
    gen, seed = make_rng(rng)
    done, invalid = opening(problem, "de", t0=t0, seed=seed, params=opts.as_dict())
    if invalid is not None:
        return invalid
    s, g = problem.start, problem.goal
    if s == g:
        # Waypoints would only fly a loop out and back (through buildings, at random) that
        # loop removal then cuts: the path is the one cell, A*'s and ADE's answer.
        return solve(problem, AStarOptions().search, done, note="start = goal, A*: ", history=True)
    blocked = np.ascontiguousarray(grid.occupied)
    weights = None if grid.cost is None else np.ascontiguousarray(grid.cost, dtype=np.float64)
    k = opts.waypoints

    def fitness(X):
        c = np.empty(len(X))
        b = np.empty(len(X), np.int64)
        return de_fitness(blocked, weights, X, s[0], s[1], g[0], g[1], opts.penalty, c, b)

    upper = np.tile([grid.width - 1.0, grid.height - 1.0], k)
    res = run_de(fitness, 2 * k, 0.0, upper, opts, gen, progress)
    c = np.empty(1)
    b = np.empty(1, np.int64)
    de_fitness(blocked, weights, res.x[None, :], s[0], s[1], g[0], g[1], opts.penalty, c, b)
    violations = int(b[0])
    path = remove_loops(_path_of(res.x, s, g))
    if violations == 0:
        status, msg = PlanStatus.EXACT, f"collision-free path after {res.nit} generations"
    else:
        status = PlanStatus.APPROXIMATE
        msg = (
            f"DE found no collision-free path in {res.nit} generations: its best path has "
            f"{violations} blocked cells or cut corners"
        )
    return done(
        status,
        path,
        evaluations=res.nfev,
        generations=res.nit,
        history=res.history,
        message=msg,
    )
