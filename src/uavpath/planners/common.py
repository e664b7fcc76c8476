"""Pieces the planners share: endpoint checks, seeding, line rasterization, path joins."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import ndimage

from ..errors import ParameterError
from ..result import PlanResult, PlanStatus
from ..search.astar import path_cost

__all__ = [
    "PAPER_GRID",
    "PAPER_START",
    "PAPER_GOAL",
    "paper_cell",
    "check_endpoints",
    "make_rng",
    "line_cells",
    "remove_loops",
    "components",
    "finish",
]


#: The paper's Table 2: a 461 x 286 grid, start (84, 40), goal (387, 251).
PAPER_GRID = (461, 286)
PAPER_START = (84, 40)
PAPER_GOAL = (387, 251)


def paper_cell(grid, which: str) -> tuple[tuple[int, int], str | None]:
    """The paper's start or goal at the same relative position of ``grid``, snapped to the
    nearest free cell; returns the cell and a notice when it had to move (else None)."""
    rel = PAPER_START if which == "start" else PAPER_GOAL
    x = round(rel[0] / PAPER_GRID[0] * (grid.width - 1))
    y = round(rel[1] / PAPER_GRID[1] * (grid.height - 1))
    near = grid.nearest_free(x, y)
    if near is None:
        raise ParameterError("the grid has no free cell")
    if near != (x, y):
        return near, (
            f"{which} ({x}, {y}) (the paper's relative position) is occupied; "
            f"using the nearest free cell {near}"
        )
    return near, None


def make_rng(rng) -> tuple[np.random.Generator, int | None]:
    """``rng`` (None, int, SeedSequence or Generator) -> (Generator, reproducing seed).

    With None a fresh seed is drawn and reported, so every run can be repeated.
    """
    if isinstance(rng, np.random.Generator):
        return rng, None
    if rng is None:
        seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint64)[0] >> 1)
        return np.random.default_rng(seed), seed
    if isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng), None
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        if rng < 0:
            raise ParameterError(f"seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng)), int(rng)
    raise ParameterError(f"rng must be None, an int seed or a numpy Generator, got {rng!r}")


def _cell(c, what: str) -> tuple[int, int]:
    try:
        x, y = c
        if int(x) != x or int(y) != y:
            raise ValueError
        return int(x), int(y)
    except (TypeError, ValueError):
        raise ParameterError(f"{what} must be an (x, y) pair of integer cells, got {c!r}") from None


def check_endpoints(
    grid, start, goal
) -> tuple[tuple[int, int], tuple[int, int], PlanStatus | None, str]:
    """Validate start and goal; return them with a failing status and its message, if any."""
    s = _cell(start, "start")
    g = _cell(goal, "goal")
    for cell, what, status in (
        (s, "start", PlanStatus.INVALID_START),
        (g, "goal", PlanStatus.INVALID_GOAL),
    ):
        x, y = cell
        if not grid.in_bounds(x, y):
            near = grid.nearest_free(x, y)
            return (
                s,
                g,
                status,
                (
                    f"{what} ({x}, {y}) is outside the {grid.width} x {grid.height} grid"
                    + (f"; nearest free cell is ({near[0]}, {near[1]})" if near else "")
                ),
            )
        if grid.occupied[y, x]:
            where = "inside a building" if grid.buildings[y, x] else "inside the safety margin"
            near = grid.nearest_free(x, y)
            return (
                s,
                g,
                status,
                (
                    f"{what} ({x}, {y}) is {where}"
                    + (
                        f"; nearest free cell is ({near[0]}, {near[1]})"
                        if near
                        else "; no cell is free"
                    )
                ),
            )
    return s, g, None, ""


def components(occupied: np.ndarray) -> np.ndarray:
    """Connected components of the free cells under the movement rule.

    A diagonal step needs both orthogonal cells free, so two cells joined by a diagonal step
    are also joined through 4-neighbours: the components are the 4-connected ones.
    """
    labels, _ = ndimage.label(~occupied)
    return labels


@njit(cache=True, nogil=True)
def line_cells(x0, y0, x1, y1):
    """Cells of the 8-connected digital segment between two points (cell coordinates).

    ``n = max(|dx|, |dy|)`` samples, each rounded half up, so consecutive cells are
    8-neighbours and both ends are included. Returns an int64 (n + 1, 2) array of (x, y).
    """
    ax = int(np.floor(x0 + 0.5))
    ay = int(np.floor(y0 + 0.5))
    bx = int(np.floor(x1 + 0.5))
    by = int(np.floor(y1 + 0.5))
    n = max(abs(bx - ax), abs(by - ay))
    out = np.empty((n + 1, 2), dtype=np.int64)
    for i in range(n + 1):
        t = i / n if n > 0 else 0.0
        out[i, 0] = int(np.floor(ax + (bx - ax) * t + 0.5))
        out[i, 1] = int(np.floor(ay + (by - ay) * t + 0.5))
    return out


def remove_loops(path: np.ndarray) -> np.ndarray:
    """Drop repeated cells and the detour between their visits (keeps 8-connectivity).

    A joined path can pass the same cell twice (a region path that runs into a dead end
    and back); the part between the two visits is a closed loop and cutting it only
    shortens the path, with every remaining step still a step of the original path.
    """
    out: list[tuple[int, int]] = []
    where: dict[tuple[int, int], int] = {}
    for x, y in np.asarray(path).tolist():
        c = (x, y)
        if c in where:
            k = where[c]
            for dropped in out[k + 1 :]:
                del where[dropped]
            del out[k + 1 :]
            continue
        where[c] = len(out)
        out.append(c)
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def finish(
    grid,
    algorithm,
    status,
    path,
    *,
    t0,
    seed,
    params,
    evaluations=0,
    generations=0,
    history=(),
    message="",
    expanded=0,
    cost=None,
) -> PlanResult:
    import time

    path = np.zeros((0, 2), np.int64) if path is None else np.asarray(path, np.int64)
    has = len(path) > 0
    c = (path_cost(path) if cost is None else cost) if has else float("inf")
    length = grid.georef.polyline_length_m(path) if has else float("inf")
    return PlanResult(
        status=status,
        path=path,
        cost=c,
        steps=max(len(path) - 1, 0),
        length_m=length,
        seconds=time.perf_counter() - t0,
        evaluations=evaluations,
        generations=generations,
        history=np.asarray(history, float),
        seed=seed,
        algorithm=algorithm,
        params=params,
        message=message,
        expanded=expanded,
    )
