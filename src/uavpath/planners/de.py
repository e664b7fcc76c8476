"""The DE planner (the paper's baseline): K free waypoints evolved by differential evolution.

A candidate is ``K`` waypoints ``(x, y)`` anywhere in the grid (continuous, in cells); the
path is start -> waypoints -> goal, each leg a straight line rasterized into 8-connected cells
(:func:`~uavpath.planners.common.line_cells`). Fitness is the path's cost in cells plus
``penalty`` per violation: a blocked cell entered, or a diagonal step that cuts a blocked
corner. A candidate is feasible only with no violation.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from ..errors import ParameterError
from ..result import PlanResult, PlanStatus
from ..search.astar import SQRT2
from .common import check_endpoints, finish, line_cells, make_rng, remove_loops
from .evolution import DEParams, run_de

__all__ = ["plan_de", "de_fitness"]


@njit(cache=True, nogil=True)
def _leg(blocked, ax, ay, bx, by, first):
    """Cost and violations of one rasterized leg (``first``: count its first cell too)."""
    h, w = blocked.shape
    cells = line_cells(ax, ay, bx, by)
    cost = 0.0
    bad = 0
    for i in range(cells.shape[0]):
        x = min(max(cells[i, 0], 0), w - 1)
        y = min(max(cells[i, 1], 0), h - 1)
        if i == 0 and not first:
            continue
        if blocked[y, x]:
            bad += 1
        if i > 0:
            px = min(max(cells[i - 1, 0], 0), w - 1)
            py = min(max(cells[i - 1, 1], 0), h - 1)
            if px != x and py != y:
                cost += SQRT2
                if blocked[py, x] or blocked[y, px]:
                    bad += 1
            elif px != x or py != y:
                cost += 1.0
    return cost, bad


@njit(cache=True, nogil=True)
def de_fitness(blocked, pts, sx, sy, gx, gy, penalty, out_cost, out_bad):
    """Fitness of each row of ``pts`` (S, 2K) = x1, y1, ..., xK, yK (cells)."""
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
            c, b = _leg(blocked, ax, ay, bx, by, j == 0)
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
    grid,
    start,
    goal,
    *,
    rng=None,
    waypoints: int = 4,
    penalty: float = 100.0,
    pop=80,
    F=1.0,
    CR=0.2,
    strategy="DE/rand/1",
    iterations=100,
    progress=None,
) -> PlanResult:
    """Plan with the DE baseline.

    Parameters
    ----------
    grid : Grid
    start, goal : (x, y) cells
    rng : None, int or numpy Generator
    waypoints : int
        K, free waypoints between start and goal (>= 1). Design variables: 2K.
    penalty : float
        Fitness added per violation, in cells (> 0).
    pop, F, CR, strategy, iterations
        See :class:`~uavpath.planners.evolution.DEParams`; defaults are the paper's.
    progress : callable, optional
        ``progress(generation, total)``.

    Returns
    -------
    PlanResult
        ``EXACT`` when the best candidate is collision-free, else ``APPROXIMATE`` (the best
        candidate, with the number of violations in ``message``). The path has repeated
        cells and loops removed; ``cost`` is that path's cost, ``history`` the fitness.
    """
    t0 = time.perf_counter()
    de = DEParams.make(pop, F, CR, strategy, iterations)
    if isinstance(waypoints, bool) or not isinstance(waypoints, int | np.integer) or waypoints < 1:
        raise ParameterError(f"waypoints (K) must be an integer >= 1, got {waypoints!r}")
    if not (isinstance(penalty, int | float) and np.isfinite(penalty) and penalty > 0):
        raise ParameterError(f"penalty must be a number > 0, got {penalty!r}")
    gen, seed = make_rng(rng)
    params = {"waypoints": int(waypoints), "penalty": float(penalty), **de.as_dict()}
    s, g, bad, msg = check_endpoints(grid, start, goal)
    if bad is not None:
        return finish(grid, "de", bad, None, t0=t0, seed=seed, params=params, message=msg)
    blocked = np.ascontiguousarray(grid.occupied)

    def fitness(X):
        c = np.empty(len(X))
        b = np.empty(len(X), np.int64)
        return de_fitness(blocked, X, s[0], s[1], g[0], g[1], float(penalty), c, b)

    upper = np.tile([grid.width - 1.0, grid.height - 1.0], int(waypoints))
    x, fun, history, nfev, nit = run_de(fitness, 2 * int(waypoints), 0.0, upper, de, gen, progress)
    c = np.empty(1)
    b = np.empty(1, np.int64)
    de_fitness(blocked, x[None, :], s[0], s[1], g[0], g[1], float(penalty), c, b)
    violations = int(b[0])
    path = remove_loops(_path_of(x, s, g))
    if violations == 0:
        status, msg = PlanStatus.EXACT, f"collision-free path after {nit} generations"
    else:
        status = PlanStatus.APPROXIMATE
        msg = (
            f"DE found no collision-free path in {nit} generations: its best path has "
            f"{violations} blocked cells or cut corners"
        )
    return finish(
        grid,
        "de",
        status,
        path,
        t0=t0,
        seed=seed,
        params=params,
        evaluations=nfev,
        generations=nit,
        history=history,
        message=msg,
    )
