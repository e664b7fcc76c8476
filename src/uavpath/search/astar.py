"""Optimal 8-connected A* on an occupancy grid, in numba.

Movement rule (the Moving AI octile rule): 8 neighbours, orthogonal step cost 1, diagonal
sqrt(2), and a diagonal step only when both orthogonal neighbours it passes are free (no corner
cutting: a UAV must not clip a building's corner). Cells are ``(x, y)`` with ``x`` the column
and ``y`` the row of ``blocked[y, x]``.

Design, for speed and for running many searches in parallel threads:

* every kernel is ``njit(cache=True, nogil=True)``, so searches in Python threads run at once;
* all state lives in a :class:`Workspace` reused across queries. A cell's ``g`` and parent
  are valid only when its ``stamp`` equals the current query's number, so a query never
  clears the arrays (cost proportional to the cells it touches, not to the grid);
  ``stamp == 2q`` means open or reached in query ``q``, ``2q + 1`` means closed;
* the open list is a binary heap of (key, cell) without decrease-key: an improved cell is
  pushed again and its stale entries are skipped when popped (the cell is closed by then);
* ties on f go to the larger g (deeper node), which on grids expands far fewer cells. The key
  is ``f - TIE * g``. Costs and octile heuristics are both ``A + B sqrt(2)`` with integers
  ``|A|, |B| <= n`` (the grid side), and two distinct such values differ by more than about
  ``1 / (3 n)``; with ``TIE = 1e-12`` the term ``TIE * g`` stays far below that gap on every grid
  we accept (side < 10^5), so it never reorders distinct f values and the search stays exact;
* the heuristic is the octile distance, consistent for this movement rule, so the first pop
  of the goal is optimal and a closed cell is never reopened;
* a search can be confined to an axis-aligned window and to a band ``tmin <= tp[cell] <= tmax``
  of a per-cell projection (ADE's regions) without copying the grid. Cells outside count as
  blocked, for corner cutting too, so a confined search is a search on a grid with more
  obstacles (the same rule as :mod:`uavpath.search.jps`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "Prepared",
    "prepare",
    "Workspace",
    "astar",
    "SQRT2",
    "path_cost",
]

SQRT2 = math.sqrt(2.0)
TIE = 1e-12

# Neighbour order: 4 orthogonal moves first, then the 4 diagonals.
_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


class Prepared:
    """A grid laid out for the kernels: flat ``uint8`` with a one-cell blocked border.

    The border lets the inner loop skip bounds checks; cell ``(x, y)`` is index
    ``(y + 1) * pw + x + 1``. It is a copy (1 byte per cell), made once and shared read-only
    by every thread; the caller's array is never touched.
    """

    def __init__(self, blocked: np.ndarray):
        b = np.asarray(blocked)
        if b.ndim != 2:
            raise ValueError("blocked must be a 2-D array")
        self.h, self.w = b.shape
        self.pw = self.w + 2
        pad = np.ones((self.h + 2, self.pw), dtype=np.uint8)
        pad[1:-1, 1:-1] = b.astype(bool)
        self.pad = pad.ravel()

    @property
    def shape(self) -> tuple[int, int]:
        return (self.h, self.w)


def prepare(blocked) -> Prepared:
    """``blocked`` as a :class:`Prepared` grid (returned as is when it already is one)."""
    return blocked if isinstance(blocked, Prepared) else Prepared(blocked)


class Workspace:
    """Per-thread search state for grids of one shape, reused across queries.

    Memory: 8 (g) + 4 (stamp) + 1 (parent) bytes per cell, plus the heap, which grows on
    demand. One workspace must not be used by two threads at once.
    """

    def __init__(self, shape: tuple[int, int], heap_capacity: int = 4096):
        n = (int(shape[0]) + 2) * (int(shape[1]) + 2)
        self.shape = (int(shape[0]), int(shape[1]))
        self.g = np.empty(n, dtype=np.float64)
        self.stamp = np.zeros(n, dtype=np.int32)
        self.parent = np.zeros(n, dtype=np.uint8)
        self.heap_k = np.empty(heap_capacity, dtype=np.float64)
        self.heap_i = np.empty(heap_capacity, dtype=np.int64)
        # state[0] = current query number q, state[1] = the last search's expansions
        self.state = np.zeros(2, dtype=np.int64)

    def solve(self, kernel, *args) -> float:
        """``kernel(*args, g, stamp, parent, heap_k, heap_i, state)``, again on a 4x larger
        heap each time it reports the heap full (-1): the heap never grows inside a kernel."""
        while True:
            cost = kernel(
                *args, self.g, self.stamp, self.parent, self.heap_k, self.heap_i, self.state
            )
            if cost >= 0.0:
                return cost
            self.grow()

    def grow(self) -> None:
        """Quadruple the heap (its contents are scratch; the search that filled it restarts)."""
        cap = 4 * len(self.heap_k)
        self.heap_k = np.empty(cap, dtype=np.float64)
        self.heap_i = np.empty(cap, dtype=np.int64)


def _check_ws(ws: Workspace | None, p: Prepared) -> Workspace:
    if ws is None:
        return Workspace(p.shape)
    if ws.shape != p.shape:
        raise ValueError(f"workspace is for shape {ws.shape}, grid is {p.shape}")
    return ws


@njit(cache=True, nogil=True, inline="always")
def _octile(x, y, gx, gy):
    dx = abs(x - gx)
    dy = abs(y - gy)
    if dx > dy:
        return dx + (SQRT2 - 1.0) * dy
    return dy + (SQRT2 - 1.0) * dx


@njit(cache=True, nogil=True, inline="always")
def _begin(g, stamp, parent, hk, hi, state, start, h0):
    """Start a query: a new stamp number q, the start cell open, the heap holding it alone.

    Returns the open and closed marks (2q, 2q + 1). Stamps are int32: before they would
    overflow, all are cleared and numbering restarts at 1.
    """
    q = state[0] + 1
    if q >= 1_000_000_000:
        stamp[:] = 0
        q = 1
    state[0] = q
    g[start] = 0.0
    stamp[start] = np.int32(2 * q)
    parent[start] = 255
    hk[0] = h0
    hi[0] = start
    return np.int32(2 * q), np.int32(2 * q + 1)


@njit(cache=True, nogil=True, inline="always")
def _heap_pop(hk, hi, n):
    """Remove the root of the binary heap (keys hk, cells hi, size n); return (cell, n - 1)."""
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
    return cur, n


@njit(cache=True, nogil=True, inline="always")
def _heap_push(hk, hi, n, key, cell):
    """Add (key, cell) to the heap of size n < capacity; return n + 1."""
    k = n
    while k > 0:
        p = (k - 1) >> 1
        if key < hk[p]:
            hk[k] = hk[p]
            hi[k] = hi[p]
            k = p
        else:
            break
    hk[k] = key
    hi[k] = cell
    return n + 1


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
def _search(
    pad, pw, x0, y0, x1, y1, tp, tmin, tmax, cut, sx, sy, gx, gy, g, stamp, parent, hk, hi, state
):
    """Core A* on a padded grid. Returns the cost: inf if unreachable, -1 if the heap is full.

    Cells are unpadded (x, y); the window [x0, x1) x [y0, y1) and the band restrict which
    cells may be entered. On -1 the caller grows the heap and searches again: growing it in
    here would make the heap arrays loop-variant, which halves the kernel's speed.
    """
    use_band = tp is not None
    h = pad.shape[0] // pw - 2
    use_window = x0 > 0 or y0 > 0 or x1 < pw - 2 or y1 < h
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    start = (sy + 1) * pw + sx + 1
    goal = (gy + 1) * pw + gx + 1
    open_mark, closed_mark = _begin(g, stamp, parent, hk, hi, state, start, _octile(sx, sy, gx, gy))
    n = 1
    expanded = 0
    cap = hk.shape[0]
    while n > 0:
        cur = hi[0]
        n -= 1
        if n > 0:  # as _heap_pop, written out: the call costs this kernel ~10% (measured)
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
                # (``cut`` lifts the rule, for comparisons with libraries that cut corners)
                if not cut and (pad[cur + (1 if d < 6 else -1)] or pad[nb - (1 if d < 6 else -1)]):
                    continue
                ng = g0 + SQRT2
            else:
                ng = g0 + 1.0
            if s == open_mark and ng >= g[nb]:
                continue
            ny = cy + _DY[d] - 1  # unpadded coordinates
            nx = cx + _DX[d] - 1
            if use_window or use_band:
                # outside the window or band counts as blocked: for the cell entered and,
                # on a diagonal step, for the two corner cells beside it
                if not _inside(nb, nx, ny, x0, y0, x1, y1, tp, tmin, tmax):
                    continue
                if d >= 4 and not cut:
                    ca = cur + (1 if d < 6 else -1)  # (x + dx, y)
                    cb = nb - (1 if d < 6 else -1)  # (x, y + dy)
                    if not (
                        _inside(ca, nx, ny - _DY[d], x0, y0, x1, y1, tp, tmin, tmax)
                        and _inside(cb, nx - _DX[d], ny, x0, y0, x1, y1, tp, tmin, tmax)
                    ):
                        continue
            g[nb] = ng
            stamp[nb] = open_mark
            parent[nb] = d
            key = ng + _octile(nx, ny, gx, gy) - TIE * ng
            if n == cap:
                return -1.0
            n = _heap_push(hk, hi, n, key, nb)
    state[1] = expanded
    return np.inf


@njit(cache=True, nogil=True, inline="always")
def _reverse(out, k):
    """Reverse the first k rows of ``out`` in place (traces are built goal first)."""
    for i in range(k // 2):
        j = k - 1 - i
        a0 = out[i, 0]
        a1 = out[i, 1]
        out[i, 0] = out[j, 0]
        out[i, 1] = out[j, 1]
        out[j, 0] = a0
        out[j, 1] = a1


@njit(cache=True, nogil=True)
def _trace(parent, pw, sx, sy, gx, gy, out):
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
        x -= _DX[d]
        y -= _DY[d]
    _reverse(out, k)
    return k


def astar(
    blocked,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    window: tuple[int, int, int, int] | None = None,
    band: np.ndarray | None = None,
    workspace: Workspace | None = None,
    corner_cutting: bool = False,
) -> tuple[float, np.ndarray | None, int]:
    """Shortest path between two free cells.

    Parameters
    ----------
    blocked : bool array [height, width] or Prepared
        True where the UAV may not be. Never modified.
    start, goal : (x, y)
        Free cells, inside the window and band.
    window : (x0, y0, x1, y1), optional
        Half-open cell window the search may enter (default: the whole grid).
    band : (tp, tmin, tmax), optional
        ``tp`` a per-cell projection from :func:`uavpath.search.jps.projection`; only cells
        with ``tmin <= tp <= tmax`` may be used (outside counts as blocked, corners too).
    workspace : Workspace, optional
        Reused state; one is made when omitted.
    corner_cutting : bool
        Allow a diagonal step past blocked orthogonal cells (python-tcod's and
        scikit-image's rule). Off by default: a UAV must not clip a building's corner. Only
        for comparisons; every planner uses the default.

    Returns
    -------
    cost : float
        Sum of step lengths (1 or sqrt 2) in cells; ``inf`` when unreachable.
    path : int64 array (N, 2) of (x, y), start first, or None when unreachable.
    expanded : int
        Cells expanded.
    """
    p = prepare(blocked)
    ws = _check_ws(workspace, p)
    x0, y0, x1, y1 = window if window is not None else (0, 0, p.w, p.h)
    sx, sy = int(start[0]), int(start[1])
    gx, gy = int(goal[0]), int(goal[1])
    tp, tmin, tmax = (None, 0.0, 0.0) if band is None else band
    cost = ws.solve(
        _search,
        p.pad,
        p.pw,
        x0,
        y0,
        x1,
        y1,
        tp,
        float(tmin),
        float(tmax),
        bool(corner_cutting),
        sx,
        sy,
        gx,
        gy,
    )
    expanded = int(ws.state[1])
    if not np.isfinite(cost):
        return float("inf"), None, expanded
    out = np.empty((int(cost) + 2, 2), dtype=np.int64)  # every step is >= 1 long
    k = _trace(ws.parent, p.pw, sx, sy, gx, gy, out)
    return float(cost), out[:k].copy(), expanded


def path_cost(path: np.ndarray) -> float:
    """Sum of step lengths of a cell path: 1 per orthogonal step, sqrt(2) per diagonal."""
    p = np.asarray(path)
    if len(p) < 2:
        return 0.0
    d = np.abs(np.diff(p, axis=0)).sum(axis=1)
    return float(np.count_nonzero(d == 1) + SQRT2 * np.count_nonzero(d == 2))


def warmup() -> None:
    """Load (or compile, on first use) the search kernels, so later timings are pure runs."""
    from .jps import jps, projection
    from .regions import region_batch

    b = np.zeros((3, 3), dtype=bool)
    p = Prepared(b)
    ws = Workspace(b.shape)
    tp = projection(b.shape, (0, 0), (1.0, 0.0))
    for fn in (astar, jps):
        fn(p, (0, 0), (2, 2), workspace=ws)
        fn(p, (0, 0), (2, 2), band=(tp, 0.0, 2.0), workspace=ws)
    q = np.array([[0, 0, 2, 2, 1]], dtype=np.int64)
    region_batch(p, tp, q, np.array([0.0]), np.array([2.0]), [ws])
