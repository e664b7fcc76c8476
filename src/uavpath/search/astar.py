"""Optimal 8-connected A* on an occupancy grid, in numba.

Movement rule (the Moving AI octile rule): 8 neighbours, orthogonal step cost 1, diagonal
sqrt(2), and a diagonal step only when both orthogonal neighbours it passes are free (no corner
cutting: a UAV must not clip a building's corner). Cells are ``(x, y)`` with ``x`` the column
and ``y`` the row of ``blocked[y, x]``.

Design, for speed and for running many searches in parallel threads:

* every kernel is ``njit(cache=True, nogil=True)``, so searches in Python threads run at once;
* all state lives in a :class:`~uavpath.search.core.Workspace` reused across queries. A cell's
  ``g`` and parent are valid only when its ``stamp`` equals the current query's number, so a
  query never clears the arrays (cost proportional to the cells it touches, not to the grid);
  ``stamp == 2q`` means open or reached in query ``q``, ``2q + 1`` means closed;
* the open list is a binary heap of (key, cell) without decrease-key: an improved cell is
  pushed again and its stale entries are skipped when popped (the cell is closed by then);
* ties on f go to the larger g (deeper node), which on grids expands far fewer cells. The key
  is ``f - TIE * g`` with ``TIE = 1e-12``. Bounds, in exact arithmetic, on a grid of ``N``
  cells with longer side ``L``: g, h and f are all ``A + B sqrt(2)`` with integers
  ``A, B >= 0``. A cell's g is the length of its parent-tree path, which visits no cell
  twice, so ``g <= (N - 1) sqrt(2)`` always (g comes near ``N`` in a maze, far above ``L``),
  and ``A + B < N + L`` for an f (the steps of g's path plus the larger axis of h). Two
  distinct f values differ by at least ``1 / ((1 + sqrt(2)) (N + L))``, since
  ``|p + q sqrt(2)| >= 1 / (|p| + sqrt(2) |q|)`` for integers p, q not both 0
  (``p^2 - 2 q^2`` is then a non-zero integer). So ``TIE * g`` stays below that gap, never
  reorders distinct f values and the search is exact, while
  ``N (N + L) < 1 / ((2 + sqrt(2)) TIE) = 2.9e11``: on every grid of up to 3.8e5 cells, and
  up to 5.4e5 cells (735 x 735) when square. Larger grids are accepted (a 1024 x 1024 Moving
  AI map; up to ``uavpath.world.resources.MAX_CELLS`` = 4e8 cells from a map box), and there
  ``TIE * g`` can reach 5.7e-4 while the gap can be near 1e-9. What holds on every grid: the
  key is ``(1 - TIE) (g + h / (1 - TIE))``, A* with its consistent heuristic inflated by
  ``1 / (1 - TIE)`` and no reopening, so the cost found is at most ``C* / (1 - TIE)``: within
  a relative 1e-12 of the optimum ``C*``, less than the float64 rounding error that a sum of
  1e4 or more steps may carry anyway;
* with a cost layer (:class:`~uavpath.search.core.Prepared` ``cost``), a step ``a -> b``
  costs its length times ``(c_a + c_b) / 2``; since every ``c >= 1`` a step costs at least
  its length, so the octile distance stays a consistent lower bound and the search exact.
  The tie analysis above assumes uniform costs; with weights the general bound holds (a
  cost within a relative 1e-12 of the optimum);
* the heuristic is the octile distance, consistent for this movement rule, so the first pop
  of the goal is optimal (up to the tie term above) and a closed cell is never reopened;
  with ``landmarks`` (exact cost fields from a few cells), the larger of it and each
  ``|field[cell] - field[goal]|`` (ALT), consistent too;
* a search can be confined to an axis-aligned window and to a band ``tmin <= tp[cell] <= tmax``
  of a per-cell projection (ADE's regions) without copying the grid. Cells outside count as
  blocked, for corner cutting too, so a confined search is a search on a grid with more
  obstacles (the same rule as :mod:`uavpath.search.jps`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .core import (
    DX,
    DY,
    FIRST_WEST_DIAGONAL,
    HEAP_FULL,
    SQRT2,
    STOPPED,
    TIE,
    Prepared,
    Workspace,
    begin,
    check_workspace,
    heap_push,
    heuristic,
    prepare,
    reverse_rows,
    step_cost,
)
from .lines import path_cost

__all__ = [
    "Prepared",
    "prepare",
    "Workspace",
    "astar",
    "astar_kernel",
    "astar_args",
    "trace_path",
    "SQRT2",
    "path_cost",
]


@njit(cache=True, nogil=True, inline="always")
def _inside(idx, x, y, x0, y0, x1, y1, tp, tmin, tmax):
    """Inside the window and, when ``tp`` is given, the band ``tmin <= tp[idx] <= tmax``."""
    if x < x0 or x >= x1 or y < y0 or y >= y1:
        return False
    if tp is None:
        return True
    t = tp[idx]
    return tmin <= t <= tmax


@njit(cache=True, nogil=True)
def astar_kernel(
    pad,
    pw,
    x0,
    y0,
    x1,
    y1,
    tp,
    tmin,
    tmax,
    lm,
    wc,
    limit,
    cut,
    sx,
    sy,
    gx,
    gy,
    g,
    stamp,
    parent,
    hk,
    hi,
    state,
):
    """Core A* on a padded grid. Returns the cost: inf if unreachable, -1 if the heap is full.

    Cells are unpadded (x, y); the window [x0, x1) x [y0, y1) and the band restrict which
    cells may be entered; ``cut`` allows corner cutting; ``wc`` is None (uniform costs) or
    the padded cost factors (:class:`~uavpath.search.core.Prepared`). With a finite
    ``limit`` the search gives up once every key left exceeds it, returning ``STOPPED - key``
    (:data:`~uavpath.search.core.STOPPED`): every path then costs more than ``limit``; a
    cost found is exact even when it exceeds the limit. The last six arguments are a
    :class:`~uavpath.search.core.Workspace`'s arrays (``Workspace.solve`` passes them). On -1
    the caller grows the heap and searches again: growing it in here would make the heap
    arrays loop-variant, which halves the kernel's speed.
    """
    use_band = tp is not None
    h = pad.shape[0] // pw - 2
    use_window = x0 > 0 or y0 > 0 or x1 < pw - 2 or y1 < h
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    start = (sy + 1) * pw + sx + 1
    goal = (gy + 1) * pw + gx + 1
    open_mark, closed_mark = begin(
        g, stamp, parent, hk, hi, state, start, heuristic(lm, start, goal, sx, sy, gx, gy)
    )
    n = 1
    expanded = 0
    cap = hk.shape[0]
    while n > 0:
        # core.heap_pop, written out: calling it, even inline="always", makes this kernel 15%
        # slower. `python benchmarks/bench_heap.py --rounds 21 --per-map 40 --maps 12` (600
        # Moving AI queries on 15 maps, 2-core Xeon, numba 0.68): medians of 21 rounds 1.791 s
        # written out, 2.055 s calling, ratio 1.147; per-round ratios median 1.156, quartiles
        # 1.126-1.195, against 0.995 (0.968-1.011) for the A/A control of two written-out copies.
        if hk[0] > limit:
            state[1] = expanded
            return STOPPED - hk[0]
        cur = hi[0]
        n -= 1
        if n > 0:  # move the last entry to the root and sift it down
            lk = hk[n]
            li = hi[n]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= n:
                    break
                if c + 1 < n and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] < lk:
                    hk[k] = hk[c]
                    hi[k] = hi[c]
                    k = c
                else:
                    break
            hk[k] = lk
            hi[k] = li
        if stamp[cur] == closed_mark:
            continue  # stale entry: the cell was closed through a cheaper entry
        stamp[cur] = closed_mark
        expanded += 1
        g0 = g[cur]
        if cur == goal:
            state[1] = expanded
            return g0
        cy = cur // pw
        cx = cur - cy * pw
        for d in range(8):
            nb = cur + offs[d]
            if pad[nb]:
                continue
            s = stamp[nb]
            if s == closed_mark:
                continue
            if d >= 4:
                # no corner cutting: both orthogonal cells beside a diagonal step are free
                # (``cut`` lifts the rule, for comparisons with libraries that cut corners);
                # ``1 if d < FIRST_WEST_DIAGONAL else -1`` is the step's dx
                if not cut and (
                    pad[cur + (1 if d < FIRST_WEST_DIAGONAL else -1)]
                    or pad[nb - (1 if d < FIRST_WEST_DIAGONAL else -1)]
                ):
                    continue
                ng = g0 + step_cost(wc, cur, nb, SQRT2)
            else:
                ng = g0 + step_cost(wc, cur, nb, 1.0)
            if s == open_mark and ng >= g[nb]:
                continue
            ny = cy + DY[d] - 1  # unpadded coordinates
            nx = cx + DX[d] - 1
            if use_window or use_band:
                # outside the window or band counts as blocked: for the cell entered and,
                # on a diagonal step, for the two corner cells beside it
                if not _inside(nb, nx, ny, x0, y0, x1, y1, tp, tmin, tmax):
                    continue
                if d >= 4 and not cut:
                    ca = cur + (1 if d < FIRST_WEST_DIAGONAL else -1)  # (x + dx, y)
                    cb = nb - (1 if d < FIRST_WEST_DIAGONAL else -1)  # (x, y + dy)
                    if not (
                        _inside(ca, nx, ny - DY[d], x0, y0, x1, y1, tp, tmin, tmax)
                        and _inside(cb, nx - DX[d], ny, x0, y0, x1, y1, tp, tmin, tmax)
                    ):
                        continue
            g[nb] = ng
            stamp[nb] = open_mark
            parent[nb] = d
            key = ng + heuristic(lm, nb, goal, nx, ny, gx, gy) - TIE * ng
            if n == cap:
                return HEAP_FULL
            n = heap_push(hk, hi, n, key, nb)
    state[1] = expanded
    return np.inf


@njit(cache=True, nogil=True, inline="always")
def astar_args(layout, band, lm, limit, ends, window=None, cut=False):
    """:func:`astar_kernel`'s arguments but the workspace's six, in its order: the one place
    they are assembled, for calls from Python (``Workspace.solve(astar_kernel, *args)``) and
    from numba (``astar_kernel(*args, *workspace_arrays)``).

    ``layout``: :attr:`~uavpath.search.core.Prepared.layout` ``(pad, pw, wc)``; ``band``:
    ``(tp, tmin, tmax)``, ``tp`` None for no band; ``ends``: ``(sx, sy, gx, gy)`` unpadded
    cells; ``window``: ``(x0, y0, x1, y1)``, None for the whole grid; ``cut``: allow corner
    cutting. Inlined where numba calls it, so the kernel still takes plain arrays.
    """
    pad, pw, wc = layout
    tp, tmin, tmax = band
    sx, sy, gx, gy = ends
    if window is None:
        x0, y0, x1, y1 = 0, 0, pw - 2, pad.shape[0] // pw - 2
    else:
        x0, y0, x1, y1 = window
    return (pad, pw, x0, y0, x1, y1, tp, tmin, tmax, lm, wc, limit, cut, sx, sy, gx, gy)


@njit(cache=True, nogil=True)
def trace_path(parent, pw, sx, sy, gx, gy, out):
    """Walk parents from the goal back to the start; fill ``out`` with (x, y), start first."""
    x = gx
    y = gy
    k = 0
    while True:
        out[k, 0] = x
        out[k, 1] = y
        k += 1
        if x == sx and y == sy:
            break
        d = parent[(y + 1) * pw + x + 1]
        x -= DX[d]
        y -= DY[d]
    reverse_rows(out, k)
    return k


def astar(
    blocked,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    window: tuple[int, int, int, int] | None = None,
    band: tuple[np.ndarray, float, float] | None = None,
    workspace: Workspace | None = None,
    corner_cutting: bool = False,
    landmarks: np.ndarray | None = None,
) -> tuple[float, np.ndarray | None, int]:
    """Shortest path between two free cells.

    Parameters
    ----------
    blocked : bool array [height, width] or Prepared
        True where the UAV may not be. Never modified. A :class:`Prepared` with a cost layer
        makes the search weighted (costs in cells times the mean factor of each step).
    start, goal : (x, y)
        Free cells, inside the window and band.
    window : (x0, y0, x1, y1), optional
        Half-open cell window the search may enter (default: the whole grid).
    band : tuple (tp, tmin, tmax), optional
        A 3-tuple, not an array: ``tp`` the float64 per-cell projection (padded layout) from
        :func:`uavpath.search.core.projection`, ``tmin`` and ``tmax`` floats in its units
        (cells for a unit direction). Only cells with ``tmin <= tp <= tmax`` may be used
        (outside counts as blocked, corners too).
    workspace : Workspace, optional
        Reused state; one is made when omitted.
    corner_cutting : bool
        Allow a diagonal step past blocked orthogonal cells (python-tcod's and
        scikit-image's rule). Off by default: a UAV must not clip a building's corner. Only
        for comparisons; every planner uses the default.
    landmarks : float64 array (k, padded cells), optional
        Exact cost fields from k cells (:func:`uavpath.search.core.distance_fields`), used
        as extra lower bounds: the same cost, fewer expansions. Fields from another grid or
        with a corner-cutting rule would make the search inexact.

    Returns
    -------
    cost : float
        Sum of step costs (lengths 1 or sqrt 2 in cells, weighted when the grid has a cost
        layer); ``inf`` when unreachable.
    path : int64 array (N, 2) of (x, y), start first, or None when unreachable.
    expanded : int
        Cells expanded.
    """
    p = prepare(blocked)
    ws = check_workspace(workspace, p)
    sx, sy = int(start[0]), int(start[1])
    gx, gy = int(goal[0]), int(goal[1])
    tp, tmin, tmax = (None, 0.0, 0.0) if band is None else band
    # astar_args's Python function: dispatching to its compiled form would cost more (5 us a
    # call) than the assembly itself
    args = astar_args.py_func(
        p.layout, (tp, float(tmin), float(tmax)), landmarks, np.inf, (sx, sy, gx, gy),
        None if window is None else tuple(window), bool(corner_cutting),
    )  # fmt: skip
    cost = ws.solve(astar_kernel, *args)
    expanded = int(ws.state[1])
    if not np.isfinite(cost):
        return float("inf"), None, expanded
    # every step costs >= 1, and a path visits no cell twice: it has at most min(cost, cells)
    # steps (a weighted cost may be far above the cell count)
    out = np.empty((int(min(cost, p.h * p.w)) + 2, 2), dtype=np.int64)
    k = trace_path(ws.parent, p.pw, sx, sy, gx, gy, out)
    return float(cost), out[:k].copy(), expanded
