"""The layout every search kernel shares: padded grid, workspace, move table, heap, stamps.

:mod:`uavpath.search.astar` and :mod:`uavpath.search.jps` are both built on this module and on
nothing else of the package, so neither depends on the other.

Conventions
    Cells are ``(x, y)`` with ``x`` the column and ``y`` the row of ``blocked[y, x]``. The
    kernels work on the padded layout of :class:`Prepared`: cell ``(x, y)`` is the flat index
    ``(y + 1) * pw + x + 1`` with ``pw = width + 2``. Costs are in cells: an orthogonal step
    costs 1, a diagonal one ``sqrt(2)``.
Directions
    ``d = 0..7`` is the step ``(DX[d], DY[d])``: the 4 orthogonal moves first, then the 4
    diagonals, the east ones (``dx = +1``) before the west ones. A cell's ``parent`` byte is
    the direction of the step (A*) or jump (JPS) that reached it, :data:`NO_PARENT` at the
    start.
Stamps
    A cell's ``g`` and ``parent`` are valid only when its ``stamp`` is one of the current
    query's marks: ``2q`` open or reached, ``2q + 1`` closed, ``q`` the query number kept in
    ``Workspace.state[0]``. So a query never clears the arrays (its cost is proportional to
    the cells it touches, not to the grid).
Heap
    A binary min-heap of (key, cell) in two parallel arrays, without decrease-key: an
    improved cell is pushed again and its stale entries are skipped when popped.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numba import njit

from ..pool import worker_pool

__all__ = [
    "SQRT2",
    "TIE",
    "DX",
    "DY",
    "FIRST_WEST_DIAGONAL",
    "NO_PARENT",
    "STAMP_LIMIT",
    "Prepared",
    "prepare",
    "Workspace",
    "check_workspace",
    "octile",
    "heuristic",
    "LANDMARK_SHADE",
    "distance_field",
    "uniform_distance_field",
    "distance_fields",
    "begin",
    "heap_pop",
    "heap_push",
    "reverse_rows",
    "projection",
    "HEAP_FULL",
    "STOPPED",
    "stopped_bound",
    "step_cost",
]

#: Length of a diagonal step, in cells.
SQRT2 = math.sqrt(2.0)
#: Weight of the tie-break on g in the heap key ``f - TIE * g`` (:mod:`uavpath.search.astar`
#: derives when it keeps a search exact, and within what bound it keeps every other one).
TIE = 1e-12

#: Direction ``d`` is the step ``(DX[d], DY[d])``: 4 orthogonal moves, then the 4 diagonals.
DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)
#: The diagonals ``4 <= d < FIRST_WEST_DIAGONAL`` step east (``dx = +1``), the others west.
#: A kernel tests ``d < FIRST_WEST_DIAGONAL`` for the sign of ``dx`` instead of loading
#: ``DX[d]`` in its innermost loop; the order of :data:`DX` is what makes that test right.
FIRST_WEST_DIAGONAL = 6
#: ``parent`` byte of a search's start cell: no direction (directions are 0..7, the byte is
#: uint8). JPS reads it as "expand all 8 directions".
NO_PARENT = 255
#: Query numbers stay below this: the closed mark ``2q + 1`` must fit the int32 stamps
#: (2**31 - 1 > 2 * 10**9 + 1). On reaching it every stamp is cleared and numbering restarts.
STAMP_LIMIT = 1_000_000_000


#: A kernel's return value when its heap is full: grow the heap and search again.
HEAP_FULL = -1.0

#: Searches over more slots (cells or (cell, level) nodes) than this run off the main thread
#: when called from it (:meth:`Workspace.solve`): a search over a million slots takes tens
#: of milliseconds at most, one over 132 M cells some seconds, deaf to signals in the main
#: thread. A thread per search costs about 0.1 ms, nothing beside the larger ones.
OFF_MAIN_CELLS = 1 << 20
#: A kernel given a finite ``limit`` returns ``STOPPED - key`` (<= STOPPED) when the smallest
#: key left in its heap exceeds the limit: every path then costs at least ``key``
#: (:func:`stopped_bound`), since a consistent heuristic keeps an open cell of the optimal
#: path at a key no larger than its cost.
STOPPED = -2.0


@njit(cache=True, nogil=True, inline="always")
def stopped_bound(code):
    """The lower bound on the cost carried by a kernel's ``STOPPED - key`` return value."""
    return STOPPED - code


class Prepared:
    """A grid laid out for the kernels: flat ``uint8`` with a one-cell blocked border.

    The border lets the inner loop skip bounds checks; cell ``(x, y)`` is index
    ``(y + 1) * pw + x + 1``. It is a copy (1 byte per cell), made once and shared read-only
    by every thread; the caller's array is never touched.

    Parameters
    ----------
    blocked : 2-D array [height, width]
        Truthy where the UAV may not be.
    cost : 2-D float array [height, width], optional
        A cost factor per cell (finite, >= 1; :meth:`uavpath.world.grid.Grid.with_cost`
        checks it): a step between 8-neighbours ``a -> b`` then costs its length (1 or
        sqrt 2) times ``(c_a + c_b) / 2``, scikit-image ``MCP_Geometric``'s rule. Kept as
        :attr:`wc` (float64, padded layout, 1 on the border), or None for uniform costs, where
        every kernel compiles without the weights (numba specialises on None).
    """

    def __init__(self, blocked: np.ndarray, cost: np.ndarray | None = None):
        b = np.asarray(blocked)
        if b.ndim != 2:
            raise ValueError("blocked must be a 2-D array")
        self.h, self.w = b.shape
        self.pw = self.w + 2
        pad = np.ones((self.h + 2, self.pw), dtype=np.uint8)
        pad[1:-1, 1:-1] = b.astype(bool)
        self.pad = pad.ravel()
        self.wc: np.ndarray | None = None
        if cost is not None:
            c = np.asarray(cost, dtype=np.float64)
            if c.shape != b.shape:
                raise ValueError(f"cost has shape {c.shape}, the grid {b.shape}")
            if not (np.all(np.isfinite(c)) and np.all(c >= 1.0)):
                raise ValueError("cost factors must be finite and >= 1")
            wc = np.ones((self.h + 2, self.pw), dtype=np.float64)
            wc[1:-1, 1:-1] = c
            self.wc = wc.ravel()

    @property
    def weighted(self) -> bool:
        """True when the grid has a cost layer (JPS then does not apply)."""
        return self.wc is not None

    @property
    def layout(self) -> tuple:
        """``(pad, pw, wc)``: the grid as the kernels' argument builders take it
        (:func:`uavpath.search.astar.astar_args`, :func:`uavpath.search.jps.jps_args`)."""
        return (self.pad, self.pw, self.wc)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the unpadded grid, in cells."""
        return (self.h, self.w)


def prepare(blocked, cost: np.ndarray | None = None) -> Prepared:
    """``blocked`` as a :class:`Prepared` grid (returned as is when it already is one)."""
    return blocked if isinstance(blocked, Prepared) else Prepared(blocked, cost)


@njit(cache=True, nogil=True, inline="always")
def step_cost(wc, a, b, length):
    """Cost of the step from padded cell ``a`` to its neighbour ``b`` of ``length`` (1 or
    sqrt 2): the length itself on a uniform grid (``wc`` None), else times the mean factor."""
    if wc is None:
        return length
    return length * (wc[a] + wc[b]) * 0.5


class Workspace:
    """Per-thread search state for grids of one shape, reused across queries.

    Memory: 8 (g) + 4 (stamp) + 1 (parent) bytes per cell, plus the heap, which grows on
    demand. One workspace must not be used by two threads at once.

    Parameters
    ----------
    shape : (height, width)
        The unpadded grid's shape, in cells.
    heap_capacity : int
        Initial heap size, in entries.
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

    @property
    def arrays(self) -> tuple:
        """``(g, stamp, parent, heap_k, heap_i, state)``: the last six arguments of every
        search kernel, in their order (read again after :meth:`grow`, which replaces the heap)."""
        return (self.g, self.stamp, self.parent, self.heap_k, self.heap_i, self.state)

    def solve(self, kernel, *args) -> float:
        """``kernel(*args, *self.arrays)``, again on a 4x larger heap each time it reports the
        heap full (:data:`HEAP_FULL`): the heap never grows inside a kernel.

        Called from the main thread on a grid of more than :data:`OFF_MAIN_CELLS` slots, the
        kernel runs in a worker thread while the main thread waits, so that Ctrl-C or
        SIGTERM is heard at once (:mod:`uavpath.pool`), not when the search ends.
        """
        off_main = (
            len(self.g) > OFF_MAIN_CELLS and threading.current_thread() is threading.main_thread()
        )
        while True:
            if off_main:
                with worker_pool(1, always=True) as pool:
                    cost = pool.submit(kernel, *args, *self.arrays).result()
            else:
                cost = kernel(*args, *self.arrays)
            if cost != HEAP_FULL:
                return cost
            self.grow()

    def grow(self) -> None:
        """Quadruple the heap (its contents are scratch; the search that filled it restarts)."""
        cap = 4 * len(self.heap_k)
        self.heap_k = np.empty(cap, dtype=np.float64)
        self.heap_i = np.empty(cap, dtype=np.int64)


def check_workspace(ws: Workspace | None, p: Prepared) -> Workspace:
    """``ws``, or a new :class:`Workspace` when None; ValueError when it is for another shape."""
    if ws is None:
        return Workspace(p.shape)
    if ws.shape != p.shape:
        raise ValueError(f"workspace is for shape {ws.shape}, grid is {p.shape}")
    return ws


@njit(cache=True, nogil=True, inline="always")
def octile(x, y, gx, gy):
    """Octile distance from (x, y) to (gx, gy), in cells: the exact cost on an empty grid."""
    dx = abs(x - gx)
    dy = abs(y - gy)
    if dx > dy:
        return dx + (SQRT2 - 1.0) * dy
    return dy + (SQRT2 - 1.0) * dx


#: Landmark bounds are shaded by this factor: a distance field is a float sum of steps, so
#: a difference of two may exceed the true distance by rounding; shaded, it never does.
LANDMARK_SHADE = 1.0 - 1e-9


@njit(cache=True, nogil=True, inline="always")
def heuristic(lm, idx, goal, x, y, gx, gy):
    """Lower bound on the cost from cell ``idx`` = (x, y) to ``goal`` = (gx, gy): the octile
    distance, and with landmark distance fields ``lm`` (k, padded cells) the largest
    ``|lm[j, idx] - lm[j, goal]|`` (the triangle inequality; ALT). Both are consistent, so
    their maximum is: A* stays exact and closes no cell twice."""
    h = octile(x, y, gx, gy)
    if lm is not None:
        for j in range(lm.shape[0]):
            v = abs(lm[j, idx] - lm[j, goal]) * LANDMARK_SHADE
            if v > h:
                h = v
    return h


@njit(cache=True, nogil=True)
def distance_field(pad, pw, wc, start, out, hk, hi):
    """Dijkstra from padded cell ``start`` over the whole grid (no corner cutting): ``out``
    (padded cells) gets every cell's cost from it (weighted by ``wc`` unless it is None),
    inf where unreachable. Returns 0, or -1 when ``hk`` is too small (grow and call again).
    Steps cost the same both ways, so this is the cost to ``start`` as well."""
    out[:] = np.inf
    closed = np.zeros(out.shape[0], dtype=np.bool_)
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    out[start] = 0.0
    hk[0] = 0.0
    hi[0] = start
    n = 1
    cap = hk.shape[0]
    while n > 0:
        cur, n = heap_pop(hk, hi, n)
        if closed[cur]:
            continue
        closed[cur] = True
        g0 = out[cur]
        for d in range(8):
            nb = cur + offs[d]
            if pad[nb] or closed[nb]:
                continue
            if d >= 4:
                sx = 1 if d < FIRST_WEST_DIAGONAL else -1
                if pad[cur + sx] or pad[nb - sx]:
                    continue
                ng = g0 + step_cost(wc, cur, nb, SQRT2)
            else:
                ng = g0 + step_cost(wc, cur, nb, 1.0)
            if ng < out[nb]:
                out[nb] = ng
                if n == cap:
                    return -1
                n = heap_push(hk, hi, n, ng, nb)
    return 0


@njit(cache=True, nogil=True)
def uniform_distance_field(pad, pw, start, out, cap=4096):
    """:func:`distance_field` on a uniform grid, with two FIFO queues in place of the heap.

    Steps cost 1 or sqrt 2 only. Cells leave the search in order of cost, so the keys pushed
    with one step length (the popped cost plus that length, rounded) never decrease: each
    step length's queue is sorted as it is filled, and the smaller of the two heads is the
    heap's minimum. Every cell's cost is the same minimum over the same sums as with the
    heap, bit for bit; the heap's ``log n`` per step is gone (0.49 s -> 0.19 s a field on the
    dense city). The queues are rings of ``cap`` entries to start with, doubled when full.
    """
    out[:] = np.inf
    closed = np.zeros(out.shape[0], dtype=np.bool_)
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    qi = [np.empty(cap, np.int64), np.empty(cap, np.int64)]  # [0]: steps of 1, [1]: sqrt 2
    qk = [np.empty(cap, np.float64), np.empty(cap, np.float64)]
    head = np.zeros(2, np.int64)
    size = np.zeros(2, np.int64)
    out[start] = 0.0
    qi[0][0] = start
    qk[0][0] = 0.0
    size[0] = 1
    while size[0] + size[1] > 0:
        # the queue whose head costs less (ties: the straight steps' queue)
        if size[1] == 0 or (size[0] > 0 and qk[0][head[0]] <= qk[1][head[1]]):
            j = 0
        else:
            j = 1
        cur = qi[j][head[j]]
        n = qi[j].shape[0]
        head[j] = head[j] + 1 if head[j] + 1 < n else 0
        size[j] -= 1
        if closed[cur]:
            continue
        closed[cur] = True
        g0 = out[cur]
        # (distance_field's neighbour loop, written out again: the two sharing an inlined
        # helper made this kernel 3-4x slower)
        for d in range(8):
            nb = cur + offs[d]
            if pad[nb] or closed[nb]:
                continue
            if d >= 4:
                sx = 1 if d < FIRST_WEST_DIAGONAL else -1
                if pad[cur + sx] or pad[nb - sx]:
                    continue
                ng = g0 + SQRT2
                k = 1
            else:
                ng = g0 + 1.0
                k = 0
            if ng < out[nb]:
                out[nb] = ng
                n = qi[k].shape[0]
                if size[k] == n:  # full: a ring twice as large, in queue order
                    bi = np.empty(2 * n, np.int64)
                    bk = np.empty(2 * n, np.float64)
                    for t in range(n):
                        src = head[k] + t
                        src = src if src < n else src - n
                        bi[t] = qi[k][src]
                        bk[t] = qk[k][src]
                    qi[k] = bi
                    qk[k] = bk
                    head[k] = 0
                    n = 2 * n
                tail = head[k] + size[k]
                tail = tail if tail < n else tail - n
                qi[k][tail] = nb
                qk[k][tail] = ng
                size[k] += 1
    return 0


def distance_fields(p: Prepared, cells) -> np.ndarray:
    """Whole-grid cost fields from each cell of ``cells`` ((x, y) pairs).

    Returns a float64 array (len(cells), padded cells): the exact movement cost (cells,
    no corner cutting, weighted by the grid's cost layer when it has one) from that cell,
    inf where unreachable and on the border. The fields
    are computed in parallel threads (the kernel releases the GIL).
    """
    out = np.empty((len(cells), p.pad.shape[0]), dtype=np.float64)

    def one(j: int) -> None:
        x, y = cells[j]
        if p.wc is None:  # uniform costs: the queue kernel, no heap
            uniform_distance_field(p.pad, p.pw, (int(y) + 1) * p.pw + int(x) + 1, out[j])
            return
        cap = 1 << 16
        while True:  # the heap grows by re-running: see astar_kernel on loop-variant arrays
            hk = np.empty(cap, np.float64)
            hi = np.empty(cap, np.int64)
            start = (int(y) + 1) * p.pw + int(x) + 1
            if distance_field(p.pad, p.pw, p.wc, start, out[j], hk, hi) == 0:
                return
            cap *= 4

    with worker_pool(min(len(cells), 8), always=True) as ex:
        list(ex.map(one, range(len(cells))))
    return out


@njit(cache=True, nogil=True, inline="always")
def begin(g, stamp, parent, hk, hi, state, start, h0):
    """Start a query: a new stamp number q, the start cell open, the heap holding it alone.

    Returns the open and closed marks (2q, 2q + 1). Stamps are int32: before they would
    overflow (q reaching :data:`STAMP_LIMIT`), all are cleared and numbering restarts at 1.
    """
    q = state[0] + 1
    if q >= STAMP_LIMIT:
        stamp[:] = 0
        q = 1
    state[0] = q
    g[start] = 0.0
    stamp[start] = np.int32(2 * q)
    parent[start] = NO_PARENT
    hk[0] = h0
    hi[0] = start
    return np.int32(2 * q), np.int32(2 * q + 1)


@njit(cache=True, nogil=True, inline="always")
def heap_pop(hk, hi, n):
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
def heap_push(hk, hi, n, key, cell):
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
def reverse_rows(out, k):
    """Reverse the first k rows of ``out`` (k, 2) in place (traces are built goal first)."""
    for i in range(k // 2):
        j = k - 1 - i
        a0 = out[i, 0]
        a1 = out[i, 1]
        out[i, 0] = out[j, 0]
        out[i, 1] = out[j, 1]
        out[j, 0] = a0
        out[j, 1] = a1


def projection(shape: tuple[int, int], origin, direction) -> np.ndarray:
    """Per-cell projection ``(x - ox) ux + (y - oy) uy`` on the padded layout, for band searches.

    Parameters
    ----------
    shape : (height, width)
        The unpadded grid's shape, in cells.
    origin : (ox, oy)
        Cell coordinates where the projection is 0.
    direction : (ux, uy)
        The axis; with a unit vector the projection is a distance in cells.

    Returns
    -------
    float64 array ((height + 2) * (width + 2),)
        Indexed like :attr:`Prepared.pad` (the border cells included).
    """
    h, w = shape
    # A row broadcast by a column, in blocks of rows: the same float64 values as a full
    # mgrid without its two int64 planes (on 132 M cells mgrid took 16 s and 2 GB), and a
    # Ctrl-C is heard between blocks.
    xs = (np.arange(-1, w + 1, dtype=np.int64) - origin[0]) * direction[0]
    ys = (np.arange(-1, h + 1, dtype=np.int64) - origin[1]) * direction[1]
    out = np.empty((h + 2, w + 2), dtype=np.float64)
    step = max(1, (1 << 21) // (w + 2))
    for r in range(0, h + 2, step):
        np.add(xs[None, :], ys[r : r + step, None], out=out[r : r + step])
    return out.ravel()
