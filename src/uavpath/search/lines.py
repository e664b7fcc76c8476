"""Raster geometry of straight segments on the grid, shared by the planners and missions.

Cells are ``(x, y)`` with ``x`` the column and ``y`` the row of ``blocked[y, x]``; a cell's
centre has integer coordinates; lengths are in cells (orthogonal step 1, diagonal
``sqrt(2)``). Two rasterizations of a segment serve two purposes:

* :func:`line_cells`, the 8-connected digital segment: the cell path a DE leg or ADE's
  start-goal line *is* (:func:`leg_cost` prices and checks one such leg);
* :func:`supercover`, every cell the segment *touches*: a flown straight leg stays inside
  free cells only when all of them are free (:func:`visible`), which the 8-connected line
  does not guarantee (a thin line can graze a cell that it skips).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .core import SQRT2

__all__ = ["line_cells", "leg_cost", "supercover", "visible", "path_cost", "path_risk"]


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


@njit(cache=True, nogil=True)
def leg_cost(blocked, cost, ax, ay, bx, by, first):
    """Cost and violations of one leg rasterized by :func:`line_cells` (a DE leg).

    Parameters
    ----------
    blocked : bool array [height, width]
    cost : float array [height, width] or None
        Cost factors: a step ``a -> b`` costs its length times ``(c_a + c_b) / 2``; None for
        uniform costs.
    ax, ay, bx, by : float
        The leg's ends, in cells; cells outside the grid are clamped onto its edge.
    first : bool
        Count the leg's first cell too (the path's first leg; later legs share it with the
        previous leg's last cell).

    Returns
    -------
    cost : float
        Sum of the step costs, in cells (the step lengths when ``cost`` is None).
    bad : int
        Violations: blocked cells entered, plus diagonal steps that cut a blocked corner.
    """
    h, w = blocked.shape
    cells = line_cells(ax, ay, bx, by)
    total = 0.0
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
            step = 0.0
            if px != x and py != y:
                step = SQRT2
                if blocked[py, x] or blocked[y, px]:
                    bad += 1
            elif px != x or py != y:
                step = 1.0
            if cost is None:
                total += step
            else:
                total += step * (cost[py, px] + cost[y, x]) * 0.5
    return total, bad


@njit(cache=True, nogil=True)
def _walk(blocked, ax, ay, bx, by, out):
    """Walk the supercover of the segment between the centres of cells a and b.

    Writes the cells into ``out`` (when it is not empty) and returns how many there are, or
    -1 as soon as a cell is blocked (when ``blocked`` is not empty). The crossing order is
    decided in exact integer arithmetic: the segment meets its k-th vertical grid line at
    ``t = (2k + 1) / (2 |dx|)`` and its k-th horizontal one at ``(2k + 1) / (2 |dy|)``, so a
    tie (a corner crossing) is found exactly, never by a rounding accident.
    """
    check = blocked.shape[0] > 0
    store = out.shape[0] > 0
    nx = abs(bx - ax)
    ny = abs(by - ay)
    sx = 1 if bx > ax else -1
    sy = 1 if by > ay else -1
    x = ax
    y = ay
    ix = 0
    iy = 0
    n = 0
    if check and blocked[y, x]:
        return -1
    if store:
        out[n, 0] = x
        out[n, 1] = y
    n += 1
    while ix < nx or iy < ny:
        if ix == nx:
            cmp = 1
        elif iy == ny:
            cmp = -1
        else:
            cmp = (2 * ix + 1) * ny - (2 * iy + 1) * nx
        if cmp == 0:
            # Through a corner: the two side cells touch the segment at that point.
            if check and (blocked[y, x + sx] or blocked[y + sy, x]):
                return -1
            if store:
                out[n, 0] = x + sx
                out[n, 1] = y
                out[n + 1, 0] = x
                out[n + 1, 1] = y + sy
            n += 2
            x += sx
            y += sy
            ix += 1
            iy += 1
        elif cmp < 0:
            x += sx
            ix += 1
        else:
            y += sy
            iy += 1
        if check and blocked[y, x]:
            return -1
        if store:
            out[n, 0] = x
            out[n, 1] = y
        n += 1
    return n


# Empty arrays tell _walk to skip the blocked test or the output.
_NO_BLOCKED = np.zeros((0, 0), dtype=np.bool_)
_NO_OUT = np.zeros((0, 2), dtype=np.int64)


@njit(cache=True, nogil=True)
def visible(blocked, ax, ay, bx, by):
    """True when every cell of the supercover between the centres of cells a and b is free.

    ``blocked`` is a bool array [height, width]; the ends are integer cells inside it.
    """
    return _walk(blocked, ax, ay, bx, by, np.zeros((0, 2), dtype=np.int64)) >= 0


def supercover(a, b) -> np.ndarray:
    """Every cell the straight segment between the centres of cells ``a`` and ``b`` touches.

    Cells ``(x, y)`` in the order the segment meets them, ``a`` first and ``b`` last; where
    the segment passes exactly through a grid corner, the two side cells at that corner come
    before the diagonal cell. int64 (N, 2).
    """
    ax, ay = (int(v) for v in a)
    bx, by = (int(v) for v in b)
    n = _walk(_NO_BLOCKED, ax, ay, bx, by, _NO_OUT)
    out = np.empty((n, 2), dtype=np.int64)
    _walk(_NO_BLOCKED, ax, ay, bx, by, out)
    return out


def path_cost(path: np.ndarray, cost: np.ndarray | None = None) -> float:
    """Sum of step costs of a cell path: 1 per orthogonal step, sqrt(2) per diagonal, each
    times ``(c_a + c_b) / 2`` of its two cells when a ``cost`` layer [height, width] is given.

    ``path`` is an (N, 2) array of 8-connected cells; the result is in cells (0 for N < 2).
    With a cost layer the steps are summed one by one in path order, as a search sums g.
    """
    p = np.asarray(path)
    if len(p) < 2:
        return 0.0
    d = np.abs(np.diff(p, axis=0)).sum(axis=1)
    if cost is None:
        return float(np.count_nonzero(d == 1) + SQRT2 * np.count_nonzero(d == 2))
    c = np.asarray(cost, dtype=np.float64)[p[:, 1], p[:, 0]]
    steps = np.where(d == 2, SQRT2, 1.0) * (c[:-1] + c[1:]) * 0.5
    total = 0.0
    for v in steps.tolist():  # sequential, like g in a search (np.sum pairs them up)
        total += v
    return total


def path_risk(path: np.ndarray, cost: np.ndarray) -> float:
    """What the cost layer adds to a path's cost: :func:`path_cost` with ``cost`` minus
    without, summed as each step's length times ``(c_a + c_b) / 2 - 1`` (0 exactly when every
    factor along the path is 1)."""
    p = np.asarray(path)
    if len(p) < 2:
        return 0.0
    d = np.abs(np.diff(p, axis=0)).sum(axis=1)
    c = np.asarray(cost, dtype=np.float64)[p[:, 1], p[:, 0]]
    return float(np.sum(np.where(d == 2, SQRT2, 1.0) * ((c[:-1] + c[1:]) * 0.5 - 1.0)))
