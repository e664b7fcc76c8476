"""Raster geometry of straight segments on the grid, shared by the planners and missions.

Cells are ``(x, y)`` with ``x`` the column and ``y`` the row of ``blocked[y, x]``; a cell's
centre has integer coordinates; lengths are in cells (orthogonal step 1, diagonal
``sqrt(2)``). Two rasterizations of a segment serve two purposes:

* :func:`line_cells`, the 8-connected digital segment: the cell path a DE leg or ADE's
  start-goal line *is* (:func:`leg_cost` prices and checks one such leg);
* :func:`supercover`, every cell the segment *touches*: a flown straight leg stays inside
  free cells only when all of them are free (:func:`visible`), which the 8-connected line
  does not guarantee (a thin line can graze a cell that it skips).

A flown leg's cost on a cost layer (:func:`segment_cost`, :func:`polyline_cost`) is the
integral of the cell factors along it: each cell's factor times the length of the leg inside
that cell. For a step between 8-neighbours that is its length times ``(c_a + c_b) / 2`` (half
of it in each cell; a diagonal step meets the two side cells only at their shared corner),
the rule by which :func:`path_cost` prices a cell path, so the two compare on one scale.
:func:`shortcuts` smooths a cell path with straight legs that are free and, on a cost
layer, cost no more than the part of the path they replace.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .core import SQRT2

__all__ = [
    "line_cells",
    "leg_cost",
    "supercover",
    "visible",
    "path_cost",
    "path_risk",
    "segment_cost",
    "polyline_cost",
    "polyline_risk",
    "shortcuts",
    "SHORTCUT_RTOL",
]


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


@njit(cache=True, nogil=True)
def _segment_integral(cost, ax, ay, bx, by, excess):
    """Integral of the factors of ``cost`` (minus 1 with ``excess``) along the segment between
    the centres of cells a and b, in cells: per supercover cell, its factor times the length
    of the segment inside it. The crossings are :func:`_walk`'s, at ``t = (2k + 1) / (2 n)``
    of the segment; at a corner crossing the two side cells get length 0."""
    nx = abs(bx - ax)
    ny = abs(by - ay)
    sx = 1 if bx > ax else -1
    sy = 1 if by > ay else -1
    x = ax
    y = ay
    ix = 0
    iy = 0
    t0 = 0.0
    acc = 0.0
    while ix < nx or iy < ny:
        if ix == nx:
            cmp = 1
        elif iy == ny:
            cmp = -1
        else:
            cmp = (2 * ix + 1) * ny - (2 * iy + 1) * nx
        t = (2 * ix + 1) / (2 * nx) if cmp <= 0 else (2 * iy + 1) / (2 * ny)
        f = cost[y, x] - 1.0 if excess else cost[y, x]
        acc += (t - t0) * f
        t0 = t
        if cmp <= 0:
            x += sx
            ix += 1
        if cmp >= 0:
            y += sy
            iy += 1
    f = cost[y, x] - 1.0 if excess else cost[y, x]
    acc += (1.0 - t0) * f
    return acc * math.sqrt(float(nx * nx + ny * ny))


def segment_cost(cost: np.ndarray | None, a, b) -> float:
    """Cost of the straight leg between the centres of cells ``a`` and ``b`` on a cost layer.

    Parameters
    ----------
    cost : float array [height, width] or None
        Cost factors (:attr:`~uavpath.world.grid.Grid.cost`); None for uniform costs.
    a, b : (x, y)
        Integer cells inside the layer.

    Returns
    -------
    float
        In cells: the integral of the factors along the leg (each cell's factor times the
        leg's length inside it), its Euclidean length when ``cost`` is None. For 8-neighbours
        it is :func:`path_cost` of the step, up to rounding.
    """
    ax, ay = (int(v) for v in a)
    bx, by = (int(v) for v in b)
    if cost is None:
        return math.hypot(bx - ax, by - ay)
    c = np.ascontiguousarray(cost, dtype=np.float64)
    return float(_segment_integral(c, ax, ay, bx, by, False))


def polyline_cost(vertices: np.ndarray, cost: np.ndarray | None = None) -> float:
    """Cost of the polyline through the centres of ``vertices`` (K, 2): the sum of its legs'
    :func:`segment_cost`, in cells (0 for K < 2); the flown cost of a smoothed path."""
    v = np.asarray(vertices, dtype=np.int64)
    c = None if cost is None else np.ascontiguousarray(cost, dtype=np.float64)
    total = 0.0
    for i in range(len(v) - 1):
        ax, ay, bx, by = int(v[i, 0]), int(v[i, 1]), int(v[i + 1, 0]), int(v[i + 1, 1])
        if c is None:
            total += math.hypot(bx - ax, by - ay)
        else:
            total += float(_segment_integral(c, ax, ay, bx, by, False))
    return total


def polyline_risk(vertices: np.ndarray, cost: np.ndarray) -> float:
    """What the cost layer adds to the flown cost of the polyline through ``vertices`` (K, 2):
    :func:`polyline_cost` with ``cost`` minus its length, summed as each cell's factor minus
    1 times the length inside it (0 exactly when every factor along it is 1), in cells. For
    a cell path (consecutive 8-neighbours) it is :func:`path_risk`, up to rounding."""
    v = np.asarray(vertices, dtype=np.int64)
    c = np.ascontiguousarray(cost, dtype=np.float64)
    total = 0.0
    for i in range(len(v) - 1):
        ax, ay, bx, by = int(v[i, 0]), int(v[i, 1]), int(v[i + 1, 0]), int(v[i + 1, 1])
        total += float(_segment_integral(c, ax, ay, bx, by, True))
    return total


#: Relative slack in :func:`shortcuts`' "costs no more": rounding only (a straight run priced
#: step by step and as one leg differ in the last bits, and must still be a shortcut).
SHORTCUT_RTOL = 1e-9


@njit(cache=True, nogil=True)
def _shortcuts(blocked, cost, path, rtol):
    n = path.shape[0]
    weighted = cost.shape[0] > 0
    # prefix[i]: the path's cost from cell 0 to cell i, step by step (path_cost's rule)
    prefix = np.zeros(n, dtype=np.float64)
    if weighted:
        for i in range(1, n):
            dx = abs(path[i, 0] - path[i - 1, 0])
            dy = abs(path[i, 1] - path[i - 1, 1])
            step = SQRT2 if dx + dy == 2 else 1.0
            c0 = cost[path[i - 1, 1], path[i - 1, 0]]
            c1 = cost[path[i, 1], path[i, 0]]
            prefix[i] = prefix[i - 1] + step * (c0 + c1) * 0.5
    keep = np.empty(n, dtype=np.int64)
    m = 0
    i = 0
    keep[m] = 0
    m += 1
    while i < n - 1:
        j = n - 1
        while j > i + 1:
            ax, ay, bx, by = path[i, 0], path[i, 1], path[j, 0], path[j, 1]
            if visible(blocked, ax, ay, bx, by):
                if not weighted:
                    break
                replaced = prefix[j] - prefix[i]
                if _segment_integral(cost, ax, ay, bx, by, False) <= replaced * (1.0 + rtol):
                    break
            j -= 1
        keep[m] = j
        m += 1
        i = j
    return keep[:m]


_NO_COST = np.zeros((0, 0), dtype=np.float64)


def shortcuts(blocked: np.ndarray, path: np.ndarray, cost: np.ndarray | None = None) -> np.ndarray:
    """Indices of the cells of ``path`` that a smoothed path keeps (start and goal included).

    Greedy line of sight: from each kept cell, jump to the farthest later path cell whose
    straight leg is :func:`visible` (every cell it touches is free) and, with a ``cost``
    layer, costs no more along it (:func:`segment_cost`) than the part of the path it
    replaces (:func:`path_cost` of those steps; within :data:`SHORTCUT_RTOL`, rounding). A
    path step is always such a leg, so the result exists, and the polyline through the kept
    cells costs no more than the path (:func:`polyline_cost`), on the layer or in length.

    Parameters
    ----------
    blocked : bool array [height, width]
    path : int array (N, 2)
        An 8-connected cell path ``(x, y)`` without corner cutting, through free cells.
    cost : float array [height, width] or None
        Cost factors (>= 1); None for uniform costs: then only visibility counts.

    Returns
    -------
    int64 array (K,)
        Increasing indices into ``path``, 0 first and N - 1 last (for N >= 1).
    """
    p = np.ascontiguousarray(path, dtype=np.int64).reshape(-1, 2)
    if len(p) <= 2:
        return np.arange(len(p), dtype=np.int64)
    b = np.ascontiguousarray(blocked, dtype=np.bool_)
    c = _NO_COST if cost is None else np.ascontiguousarray(cost, dtype=np.float64)
    return _shortcuts(b, c, p, SHORTCUT_RTOL)
