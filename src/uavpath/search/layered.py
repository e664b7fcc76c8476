"""Exact A* over a layered graph: grid cells (x, y) times absolute altitude levels k, in numba.

The graph
    Level ``k`` is the altitude ``k * level_step_m`` metres above mean sea level (the datum of
    the caller's terrain; SRTM's is the EGM96 geoid). The step is the caller's choice (10 m by
    default). For each cell ``(x, y)`` the valid levels form **one** contiguous interval
    ``floor[y, x] <= k <= ceil[y, x]`` (integer arrays; ``floor > ceil`` means the cell has no
    valid level). The caller derives them from the world: ``floor`` from the highest ground in
    the cell plus the minimum height above ground, and from the roofs within the horizontal
    margin plus the vertical clearance; ``ceil`` from the lowest ground plus the maximum height
    above ground (or the ceiling). The kernel sees only the two integer arrays.
    Cells are ``(x, y)`` with ``x`` the column and ``y`` the row of ``floor[y, x]`` (which edge
    row 0 is, is the caller's grid's convention); a node is ``(x, y, k)``.
Moves
    * Level, to one of the 8 neighbours at the **same** level ``k``, allowed when ``k`` is in
      the neighbour's interval. A diagonal move also needs ``k`` in the intervals of both
      orthogonal cells it passes (no corner cutting, the rule of :mod:`uavpath.search.astar`).
    * Vertical, ``k -> k + 1`` or ``k -> k - 1`` in the same cell, within its interval.
    There is no combined climb-and-move: the cost is additive, so a staircase costs what a
    slanted move would, and each leg of it is level or vertical, which a 3D check can verify
    cell by cell.
Costs, in metres (float64)
    A level move costs its horizontal length: ``cell_x_m`` along x, ``cell_y_m`` along y,
    ``hypot(cell_x_m, cell_y_m)`` diagonally (cells need not be square). A move up costs
    ``climb_cost * level_step_m``, a move down ``descent_cost * level_step_m``. Any finite
    ``climb_cost, descent_cost >= 0`` is supported, 0 included (free climbs or descents) and
    unequal weights (PX4's global planner weighs a metre up 5 and a metre down 1); the kernel
    has no default, the caller chooses. The ten move costs are computed once, in Python, into
    a table (:func:`move_costs`), and a path's cost is the sum of its moves' table entries
    in path order: :func:`layered_path_cost` sums a path the same way, so the cost a search
    returns equals it bit for bit.
Heuristic
    The octile distance in metres (``min(dx, dy)`` diagonals and the rest straight, with the
    cell sides above) plus ``climb_cost * level_step_m * max(0, dk)`` plus
    ``descent_cost * level_step_m * max(0, -dk)``, ``dk`` the goal's level minus the node's:
    the exact cost on the same graph without obstacles and with unbounded levels, hence
    admissible and consistent, so A* is exact and never reopens a node.
Ties
    The heap key is ``f - TIE * g`` (:data:`~uavpath.search.core.TIE`, 1e-12), as in the 2D
    kernel: among equal f the deeper node first, which on grids expands far fewer nodes. The
    key is ``(1 - TIE) (g + h / (1 - TIE))``, A* with its consistent heuristic inflated by
    ``1 / (1 - TIE)``, so the cost found is at most ``C* / (1 - TIE)``: within a relative
    1e-12 of the optimum (the tests compare with scipy's Dijkstra to 1e-9). The order of the
    moves (the 8 level moves in :data:`~uavpath.search.core.DX` order, then up, then down)
    and the heap make the search deterministic: the same input gives the same path.
Window
    A search may be confined to a half-open rectangle ``x0 <= x < x1, y0 <= y < y1`` (ADE's
    regions); nodes outside count as invalid. The corners of a diagonal move between two
    cells of a rectangle are in it too, so no extra test is needed for them.
Layout and memory
    :class:`LayeredGrid` keeps ``floor`` and ``ceil`` as int32 on the padded layout of
    :mod:`uavpath.search.core` (a one-cell border with no valid level, so the inner loop has
    no bounds checks). Nodes are numbered level-major relative to each cell's floor: node
    ``(x, y, k)`` is ``(k - floor) * cells + c``, with ``c = (y + 1) * pw + x + 1`` the padded
    cell and ``cells`` their number; with ``L`` (:attr:`LayeredGrid.levels`) the longest
    interval there are ``L * cells`` slots. Where neighbouring cells share a floor (level
    ground, one roof) the nodes a level move reaches lie side by side in memory, as in the 2D
    kernel; a climb is ``+ cells``. Per slot a :class:`LayeredWorkspace` holds ``g``
    (float64, 8 bytes), ``stamp`` (int32, 4), ``pos`` (int32, 4: an open node's place in the
    heap) and ``parent`` (uint8, 1): **17 bytes per (cell, level) slot**
    (:data:`BYTES_PER_NODE`), plus 8 bytes per cell (``floor``, ``ceil``) and 16 bytes per
    heap entry (at most one per open node; the heap grows 4x when full). Slots of levels a
    cell does not have (shorter intervals, cells with none) are the layout's price: on the
    benchmark's hilly world 10 % more slots than nodes, 19 bytes per valid node; with at most
    10 levels a cell, Monaco at 5 m (2313 x 1377 cells) needs at most 0.57 GB before the
    heap (``docs/benchmarks/layered.md`` has the measured peak).
Speed
    A 4-ary heap with decrease-key, written out in the kernel. ``benchmarks/bench_layered.py
    --heap-ab --rounds 9`` (the benchmark's ~1 M node world, 10 far queries, CPU time, 2-core
    Xeon shared with other jobs; A/A control 0.99): lazy deletion on the same 4-ary heap took
    1.20x as long, and on :mod:`uavpath.search.core`'s binary heap (``heap_pop``,
    ``heap_push``) 1.85x; with lazy deletion an improved node is pushed again, 0.3-1.4 times
    per expansion on those queries, each a later stale pop. Measured once while choosing the
    layout (scripts not kept): a compact numbering (a cell's levels consecutive, an int64
    first node per cell) was 15-20 % slower than the level-major one, and the 4-ary heap's
    pop and push as ``inline="always"`` functions 15-25 % slower than written out (the 2D
    kernel found the same for its pop).
Why a kernel of its own
    The 2D kernel (:func:`uavpath.search.astar.astar_kernel`) works on one byte of occupancy
    per cell; here the validity of a cell depends on the level and a node's index on the
    cell's floor, and there are vertical moves. Sharing one kernel would add a level and an
    interval test to every 2D expansion, which changes the 2D kernel's code (its results must
    stay bit-identical and its speed must not drop), and the 4-ary heap that is faster here
    would change the 2D kernel's order of expansion among equal keys (its paths, not only
    its speed). So this kernel is written beside it, over the same move table
    (:data:`~uavpath.search.core.DX`, ``DY``, ``FIRST_WEST_DIAGONAL``), tie rule
    (:data:`~uavpath.search.core.TIE`), stamps (:func:`~uavpath.search.core.begin`, the open
    and closed marks) and workspace protocol (:class:`~uavpath.search.core.Workspace`: on
    ``HEAP_FULL`` the heap grows and the search runs again).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from ..errors import ParameterError, ResourceError
from .core import (
    DX,
    DY,
    FIRST_WEST_DIAGONAL,
    HEAP_FULL,
    LANDMARK_SHADE,
    STOPPED,
    TIE,
    Workspace,
    begin,
    heap_pop,
    heap_push,
)

__all__ = [
    "LayeredGrid",
    "LayeredWorkspace",
    "LayeredResult",
    "layered_astar",
    "layered_kernel",
    "layered_path_cost",
    "move_costs",
    "UP",
    "DOWN",
    "BYTES_PER_NODE",
    "BYTES_PER_CELL",
    "MAX_SLOTS",
    "BandFlood",
    "column_components",
    "layered_field",
    "slot",
]

#: Move index of a climb ``k -> k + 1`` (0..7 are the level moves of ``core.DX``/``DY``).
UP = 8
#: Move index of a descent ``k -> k - 1``.
DOWN = 9
#: Workspace bytes per (cell, level) slot: g float64, stamp and pos int32, parent uint8.
BYTES_PER_NODE = 17
#: Grid bytes per padded cell: floor and ceil int32.
BYTES_PER_CELL = 8
#: Most (cell, level) slots a grid may have (34 GB of workspace; heap places fit int32).
MAX_SLOTS = 2_000_000_000
#: Levels are int32 with this much room on each side, so ``k + 1`` and ``k - 1`` never wrap.
_LEVEL_LIMIT = 2**31 - 2


def _positive(name: str, v: object) -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number of metres, got {v!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise ParameterError(f"{name} must be a finite number > 0, got {v!r}")
    return f


def _weight(name: str, v: object) -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {v!r}") from None
    if not (math.isfinite(f) and f >= 0):
        raise ParameterError(f"{name} must be a finite number >= 0, got {v!r}")
    return f


def _levels(name: str, a: object) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ParameterError(
            f"{name} must be a non-empty 2-D array [height, width], got shape {arr.shape}"
        )
    if arr.dtype.kind not in "iu":
        raise ParameterError(f"{name} must be an integer array of levels, got dtype {arr.dtype}")
    if arr.size and (int(arr.min()) < -_LEVEL_LIMIT or int(arr.max()) > _LEVEL_LIMIT):
        raise ParameterError(f"{name} levels must lie within +-{_LEVEL_LIMIT}")
    return arr


class LayeredGrid:
    """The layered graph's geometry, laid out for the kernel (see the module docstring).

    Parameters
    ----------
    floor, ceil : 2-D integer arrays [height, width]
        The lowest and highest valid level of each cell (``ceil < floor``: no valid level).
        Copied; the caller's arrays are never touched.
    cell_m : float or (cell_x_m, cell_y_m)
        Cell side along x (columns) and along y (rows), metres; one number for square cells.
    level_step_m : float
        Metres between consecutive levels (level ``k`` is ``k * level_step_m`` m AMSL).

    Attributes
    ----------
    h, w : int
        Grid height and width, cells. ``pw = w + 2`` is the padded row length.
    lo, hi : int32 arrays ((h + 2) * (w + 2),)
        Floor and ceil on the padded layout (border: no valid level).
    levels : int
        ``L``, the longest interval (>= 1). Node ``(x, y, k)`` is ``(k - lo[c]) * cells + c``
        with ``c = (y + 1) * pw + x + 1``.
    slots : int
        ``L * cells``, the size of a workspace's per-node arrays.
    nodes : int
        Number of valid (cell, level) nodes.

    Raises
    ------
    ParameterError
        Arrays that are not 2-D integer arrays of one shape, or a bad cell side or step.
    ResourceError
        More than :data:`MAX_SLOTS` slots.
    """

    def __init__(
        self,
        floor: npt.ArrayLike,
        ceil: npt.ArrayLike,
        *,
        cell_m: float | tuple[float, float],
        level_step_m: float = 10.0,
    ) -> None:
        f = _levels("floor", floor)
        c = _levels("ceil", ceil)
        if f.shape != c.shape:
            raise ParameterError(f"floor has shape {f.shape}, ceil {c.shape}: they must match")
        if isinstance(cell_m, tuple | list):
            if len(cell_m) != 2:
                raise ParameterError(f"cell_m must be one number or (x, y), got {cell_m!r}")
            cx, cy = cell_m
        else:
            cx = cy = cell_m
        self.cell_x_m = _positive("cell_m (x)", cx)
        self.cell_y_m = _positive("cell_m (y)", cy)
        self.level_step_m = _positive("level_step_m", level_step_m)
        self.h, self.w = f.shape
        self.pw = self.w + 2
        shape = (self.h + 2, self.pw)
        lo = np.ones(shape, dtype=np.int32)  # border: floor 1 > ceil 0, no valid level
        hi = np.zeros(shape, dtype=np.int32)
        lo[1:-1, 1:-1] = f
        hi[1:-1, 1:-1] = c
        self.lo = lo.ravel()
        self.hi = hi.ravel()
        count = np.maximum(self.hi.astype(np.int64) - self.lo + 1, 0)
        self.nodes = int(count.sum())
        self.levels = max(int(count.max()), 1)
        self.slots = self.levels * self.lo.size
        if self.slots > MAX_SLOTS:
            raise ResourceError(
                f"the layered graph needs {self.slots:,} (cell, level) slots "
                f"({self.lo.size:,} cells x {self.levels} levels, "
                f"{BYTES_PER_NODE * self.slots / 1e9:.0f} GB), more than {MAX_SLOTS:,}: "
                "use fewer levels (a larger level step) or a smaller box"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the grid, in cells."""
        return (self.h, self.w)

    def interval(self, x: int, y: int) -> tuple[int, int]:
        """The valid levels of cell (x, y) as (floor, ceil); floor > ceil when there is none."""
        c = (y + 1) * self.pw + x + 1
        return int(self.lo[c]), int(self.hi[c])

    def valid(self, x: int, y: int, k: int) -> bool:
        """True when (x, y) is on the grid and level k is in its interval."""
        if not (0 <= x < self.w and 0 <= y < self.h):
            return False
        lo, hi = self.interval(x, y)
        return lo <= k <= hi

    def memory_bytes(self) -> int:
        """Bytes of this grid's arrays plus a :class:`LayeredWorkspace`'s per-slot arrays
        (its heap excluded)."""
        return BYTES_PER_CELL * self.lo.size + BYTES_PER_NODE * self.slots


class LayeredWorkspace(Workspace):
    """Per-thread search state for one :class:`LayeredGrid` (or any with as many slots).

    ``g``, ``stamp``, ``pos`` and ``parent`` are per (cell, level) slot (17 bytes); the heap
    starts at ``heap_capacity`` entries (default: one per 16 slots, at least 4096) and grows
    4x when a search fills it (that search then runs again).
    :meth:`~uavpath.search.core.Workspace.solve` and ``grow`` are the 2D workspace's.
    One workspace must not be used by two threads at once.
    """

    def __init__(self, grid: LayeredGrid, heap_capacity: int | None = None):
        # not Workspace.__init__: its arrays are per padded cell, these per slot
        self.shape = grid.shape
        self.slots = grid.slots
        if heap_capacity is None:
            # The heap holds each open node once. On the benchmark's Monaco-size world the
            # longest searches had up to ~1 M open nodes of 32 M slots: 1/16 of the slots
            # (1 byte a slot) holds them, so a single search rarely fills it and restarts.
            heap_capacity = max(4096, grid.slots // 16)
        try:
            self.g = np.empty(grid.slots, dtype=np.float64)
            self.stamp = np.zeros(grid.slots, dtype=np.int32)
            self.parent = np.zeros(grid.slots, dtype=np.uint8)
            self.pos = np.zeros(grid.slots, dtype=np.int32)
            self.heap_k = np.empty(heap_capacity, dtype=np.float64)
            self.heap_i = np.empty(heap_capacity, dtype=np.int64)
        except MemoryError:
            raise ResourceError(
                f"not enough memory for the layered search: {grid.slots:,} slots need "
                f"{BYTES_PER_NODE * grid.slots / 1e9:.1f} GB"
            ) from None
        self.state = np.zeros(2, dtype=np.int64)  # [0] query number, [1] last expansions


class LayeredResult(NamedTuple):
    """The outcome of one layered search.

    Attributes
    ----------
    found : bool
        True when a path joins start and goal (inside the window).
    cost : float
        The path's cost in metres (``inf`` when not found): the sum of its move costs in
        path order, equal to :func:`layered_path_cost` of ``path``.
    path : int64 array (N, 3)
        Nodes (x, y, k) from start to goal; (0, 3) when not found. Consecutive nodes differ
        by one level move (8 neighbours, same k) or one vertical move (same cell, k +- 1).
    expanded : int
        Nodes expanded.
    stopped : bool
        True when a search given a ``limit`` gave up there: ``cost`` is then a lower bound
        above the limit on every path's cost (inside the window and band), not a cost.
    """

    found: bool
    cost: float
    path: np.ndarray
    expanded: int
    stopped: bool = False


def move_costs(grid: LayeredGrid, climb_cost: float, descent_cost: float) -> np.ndarray:
    """The cost, in metres, of each move index: 0..7 the level moves of ``core.DX``/``DY``
    (``cell_x_m``, ``cell_y_m``, ``hypot`` of both), :data:`UP`, :data:`DOWN`.

    float64 array (10,). The kernel adds these very numbers, so a reader summing a path's
    moves from this table in path order gets the search's cost bit for bit.
    """
    climb = _weight("climb_cost", climb_cost)
    descent = _weight("descent_cost", descent_cost)
    diag = math.hypot(grid.cell_x_m, grid.cell_y_m)
    mc = np.empty(10, dtype=np.float64)
    mc[0:2] = grid.cell_x_m
    mc[2:4] = grid.cell_y_m
    mc[4:8] = diag
    mc[UP] = climb * grid.level_step_m
    mc[DOWN] = descent * grid.level_step_m
    return mc


@njit(cache=True, nogil=True, inline="always")
def _h(x, y, k, gx, gy, gk, ax, by, diag, up, down):
    """Cost, metres, from (x, y, k) to the goal with no obstacle and no level bound: octile
    distance with cell sides ``ax``, ``by`` plus the climbs or descents to the goal's level."""
    dx = abs(x - gx)
    dy = abs(y - gy)
    if dx > dy:
        h = dy * diag + (dx - dy) * ax
    else:
        h = dx * diag + (dy - dx) * by
    if gk > k:
        h += (gk - k) * up
    elif k > gk:
        h += (k - gk) * down
    return h


@njit(cache=True, nogil=True)
def layered_kernel(
    lo,
    hi,
    pw,
    x0,
    y0,
    x1,
    y1,
    tp,
    tmin,
    tmax,
    limit,
    lf,
    lb,
    mc,
    sx,
    sy,
    sk,
    gx,
    gy,
    gk,
    pos,
    g,
    stamp,
    parent,
    hk,
    hc,
    state,
):
    """Core layered A*. Returns the cost in metres: inf if unreachable, HEAP_FULL (-1) if the
    heap is full (the caller grows it and searches again, as for the 2D kernel).

    ``lo``, ``hi``, ``pw`` are a :class:`LayeredGrid`'s; the window is half-open
    ``[x0, x1) x [y0, y1)`` in unpadded cells; the band keeps to the cells whose ``tp``
    (float64 per padded cell, :func:`~uavpath.search.core.projection`) lies in
    ``[tmin, tmax]``, the corners of a diagonal move included (``tmin = -inf, tmax = inf``:
    no band, and ``tp`` is not read); with a finite ``limit`` the search gives up once every
    key left exceeds it and returns ``STOPPED - key``
    (:data:`~uavpath.search.core.STOPPED`, :func:`~uavpath.search.core.stopped_bound`):
    every path then costs more than ``limit``. ``lf``, ``lb`` (float64 per slot, or both of
    length 1 for none) are landmark fields (:func:`layered_field`): ``lf`` the exact cost from
    some node, ``lb`` the exact cost to some node; the heuristic is then also bounded by
    ``lf[goal] - lf[node]`` and ``lb[node] - lb[goal]`` (shaded by
    :data:`~uavpath.search.core.LANDMARK_SHADE`), which keeps it consistent. ``mc`` is the
    move-cost table
    (:func:`move_costs`); start and goal are valid nodes (unpadded x, y). The last seven
    arguments are a :class:`LayeredWorkspace`'s arrays: ``pos`` an open node's place in the
    heap, ``hk``, ``hc`` the heap's keys and nodes (a 4-ary min-heap with decrease-key).
    ``state[1]`` gets the expansions.
    """
    cells = lo.shape[0]
    h = cells // pw - 2
    use_window = x0 > 0 or y0 > 0 or x1 < pw - 2 or y1 < h
    use_band = tmin > -np.inf or tmax < np.inf
    use_lm = lf.shape[0] > 1
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    ax = mc[0]
    by = mc[2]
    diag = mc[4]
    up = mc[UP]
    down = mc[DOWN]
    scell = (sy + 1) * pw + sx + 1
    gcell = (gy + 1) * pw + gx + 1
    snode = (sk - lo[scell]) * cells + scell
    gnode = (gk - lo[gcell]) * cells + gcell
    lf_goal = lf[gnode] if use_lm else 0.0
    lb_goal = lb[gnode] if use_lm else 0.0
    h0 = _h(sx, sy, sk, gx, gy, gk, ax, by, diag, up, down)
    if use_lm:
        h0 = max(h0, (lf_goal - lf[snode]) * LANDMARK_SHADE, (lb[snode] - lb_goal) * LANDMARK_SHADE)
    open_mark, closed_mark = begin(g, stamp, parent, hk, hc, state, snode, h0)
    pos[snode] = 0
    n = 1
    expanded = 0
    cap = hk.shape[0]
    while n > 0:
        if hk[0] > limit:
            state[1] = expanded
            return STOPPED - hk[0]
        # heap pop, written out (4-ary, decrease-key: see the module docstring): the last
        # entry sifts down from the root, each step to the least of up to four children
        node = hc[0]
        n -= 1
        if n > 0:
            lk = hk[n]
            li = hc[n]
            q = 0
            while True:
                c = 4 * q + 1
                if c >= n:
                    break
                m = c
                mk = hk[c]
                for t in range(c + 1, min(c + 4, n)):
                    if hk[t] < mk:
                        mk = hk[t]
                        m = t
                if mk < lk:
                    hk[q] = mk
                    hc[q] = hc[m]
                    pos[hc[q]] = q
                    q = m
                else:
                    break
            hk[q] = lk
            hc[q] = li
            pos[li] = q
        stamp[node] = closed_mark  # every entry is an open node: no stale entries
        expanded += 1
        g0 = g[node]
        if node == gnode:
            state[1] = expanded
            return g0
        j = node // cells
        cur = node - j * cells
        k = lo[cur] + j
        cy = cur // pw
        cx = cur - cy * pw
        for d in range(10):
            if d < 8:  # level move to a neighbour cell at level k
                nb = cur + offs[d]
                if k < lo[nb] or k > hi[nb]:
                    continue
                if use_band and (tp[nb] < tmin or tp[nb] > tmax):
                    continue
                nn = (k - lo[nb]) * cells + nb
                nk = k
            else:  # vertical move in this cell: the next level is the next slab
                nb = cur
                if d == UP:
                    if k >= hi[cur]:
                        continue
                    nk = k + 1
                    nn = node + cells
                else:
                    if k <= lo[cur]:
                        continue
                    nk = k - 1
                    nn = node - cells
            s = stamp[nn]
            if s == closed_mark:
                continue
            if 4 <= d < 8:
                # no corner cutting: level k valid in both orthogonal cells the diagonal passes
                sxd = 1 if d < FIRST_WEST_DIAGONAL else -1
                ca = cur + sxd  # (x + dx, y)
                cb = nb - sxd  # (x, y + dy)
                if k < lo[ca] or k > hi[ca] or k < lo[cb] or k > hi[cb]:
                    continue
                if use_band and (tp[ca] < tmin or tp[ca] > tmax or tp[cb] < tmin or tp[cb] > tmax):
                    continue
            ng = g0 + mc[d]
            if s == open_mark and ng >= g[nn]:
                continue
            ny = cy - 1
            nx = cx - 1
            if d < 8:
                ny += DY[d]
                nx += DX[d]
                # outside the window counts as invalid (a vertical move stays in its cell;
                # the corners of a diagonal between two cells of a rectangle are in it)
                if use_window and (nx < x0 or nx >= x1 or ny < y0 or ny >= y1):
                    continue
            g[nn] = ng
            parent[nn] = d
            hn = _h(nx, ny, nk, gx, gy, gk, ax, by, diag, up, down)
            if use_lm:
                hn = max(
                    hn,
                    (lf_goal - lf[nn]) * LANDMARK_SHADE,
                    (lb[nn] - lb_goal) * LANDMARK_SHADE,
                )
            key = ng + hn - TIE * ng
            # heap push or decrease-key, written out (4-ary): a new node enters at the end, an
            # open one improves where it is; either sifts up past larger parents
            if s == open_mark:
                q = pos[nn]
            else:
                if n == cap:
                    return HEAP_FULL
                stamp[nn] = open_mark
                q = n
                n += 1
            while q > 0:
                pq = (q - 1) >> 2
                if key < hk[pq]:
                    hk[q] = hk[pq]
                    hc[q] = hc[pq]
                    pos[hc[q]] = q
                    q = pq
                else:
                    break
            hk[q] = key
            hc[q] = nn
            pos[nn] = q
    state[1] = expanded
    return np.inf


@njit(cache=True, nogil=True)
def _back(lo, pw, parent, cells, x, y, k):
    """The node ``(x, y, k)`` was reached from: one step back along its parent."""
    c = (y + 1) * pw + x + 1
    d = parent[(k - lo[c]) * cells + c]
    if d < 8:
        return x - DX[d], y - DY[d], k
    if d == UP:
        return x, y, k - 1
    return x, y, k + 1


@njit(cache=True, nogil=True)
def _trace(lo, pw, parent, sx, sy, sk, gx, gy, gk):
    """The path (N, 3) of (x, y, k) from start to goal, walking parents back from the goal."""
    cells = lo.shape[0]
    n = 1
    x, y, k = gx, gy, gk
    while x != sx or y != sy or k != sk:
        x, y, k = _back(lo, pw, parent, cells, x, y, k)
        n += 1
    out = np.empty((n, 3), dtype=np.int64)
    x, y, k = gx, gy, gk
    for i in range(n - 1, -1, -1):
        out[i, 0] = x
        out[i, 1] = y
        out[i, 2] = k
        if i > 0:
            x, y, k = _back(lo, pw, parent, cells, x, y, k)
    return out


def _node(
    grid: LayeredGrid, name: str, v: object, window: tuple[int, int, int, int]
) -> tuple[int, int, int]:
    try:
        x, y, k = (int(t) for t in v)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a node (x, y, k) of integers, got {v!r}") from None
    x0, y0, x1, y1 = window
    if not (0 <= x < grid.w and 0 <= y < grid.h):
        raise ParameterError(
            f"{name} cell ({x}, {y}) is outside the grid ({grid.w} x {grid.h} cells)"
        )
    if not (x0 <= x < x1 and y0 <= y < y1):
        raise ParameterError(f"{name} cell ({x}, {y}) is outside the window {window}")
    lo, hi = grid.interval(x, y)
    if lo > hi:
        raise ParameterError(f"{name} cell ({x}, {y}) has no valid level")
    if not lo <= k <= hi:
        raise ParameterError(
            f"{name} level {k} is not valid in cell ({x}, {y}), whose levels are {lo}..{hi}"
        )
    return x, y, k


def _window(
    grid: LayeredGrid, window: tuple[int, int, int, int] | None
) -> tuple[int, int, int, int]:
    if window is None:
        return (0, 0, grid.w, grid.h)
    try:
        x0, y0, x1, y1 = (int(t) for t in window)
    except (TypeError, ValueError):
        raise ParameterError(f"window must be (x0, y0, x1, y1) integers, got {window!r}") from None
    if not (0 <= x0 < x1 <= grid.w and 0 <= y0 < y1 <= grid.h):
        raise ParameterError(
            f"window {window!r} must satisfy 0 <= x0 < x1 <= {grid.w} and 0 <= y0 < y1 <= {grid.h}"
        )
    return x0, y0, x1, y1


#: What the kernel gets for a band's ``tp`` or a landmark field when none is given.
_NONE = np.zeros(1, dtype=np.float64)


def _band(
    grid: LayeredGrid,
    band: tuple[np.ndarray, float, float] | None,
    start: tuple[int, int],
    goal: tuple[int, int],
) -> tuple[np.ndarray, float, float]:
    if band is None:
        return _NONE, -math.inf, math.inf
    try:
        tp, tmin, tmax = band
        tmin, tmax = float(tmin), float(tmax)
    except (TypeError, ValueError):
        raise ParameterError(f"band must be (tp, tmin, tmax), got {band!r}") from None
    tp = np.asarray(tp)
    if tp.dtype != np.float64 or tp.shape != (grid.lo.size,):
        raise ParameterError(
            f"band's tp must be float64 of shape ({grid.lo.size},) (the padded cells), "
            f"got {tp.dtype} {tp.shape}"
        )
    if math.isnan(tmin) or math.isnan(tmax):
        raise ParameterError("band bounds must be numbers, got nan")
    for name, (x, y) in (("start", start), ("goal", goal)):
        t = tp[(y + 1) * grid.pw + x + 1]
        if not tmin <= t <= tmax:
            raise ParameterError(f"{name} cell ({x}, {y}) is outside the band")
    return np.ascontiguousarray(tp), tmin, tmax


def layered_astar(
    grid: LayeredGrid,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    *,
    climb_cost: float,
    descent_cost: float,
    window: tuple[int, int, int, int] | None = None,
    band: tuple[np.ndarray, float, float] | None = None,
    limit: float | None = None,
    landmarks: tuple[np.ndarray, np.ndarray] | None = None,
    workspace: LayeredWorkspace | None = None,
) -> LayeredResult:
    """Least-cost path between two nodes of the layered graph (see the module docstring).

    Parameters
    ----------
    grid : LayeredGrid
        The valid levels per cell, cell sides and level step.
    start, goal : (x, y, k)
        Valid nodes: cell on the grid and inside the window, level in the cell's interval.
    climb_cost, descent_cost : float
        Cost per metre up and per metre down (finite, >= 0), added to the horizontal metres.
    window : (x0, y0, x1, y1), optional
        Half-open cell window the search may enter (default: the whole grid).
    band : (tp, tmin, tmax), optional
        A band the search may enter as well: the cells whose ``tp`` (float64 per padded
        cell, :func:`~uavpath.search.core.projection`) lies in ``[tmin, tmax]``, the two
        corner cells of a diagonal move included (ADE's regions). Start and goal must be in it.
    limit : float, optional
        Give up once every path left would cost more than this (metres): the result is then
        ``stopped``, with a lower bound above ``limit`` as its ``cost``. A cost found is exact
        whatever the limit.
    landmarks : (from_field, to_field), optional
        Exact cost fields of this grid with the same climb and descent costs
        (:func:`layered_field`): the cost from one node to every node, and from every node to
        one node. They bound the cost left (ALT) and change only the work, never the cost.
    workspace : LayeredWorkspace, optional
        Reused state (for a grid with as many slots); one is made when omitted.

    Returns
    -------
    LayeredResult
        ``found``, ``cost`` (metres), ``path`` (N, 3) of (x, y, k), ``expanded``.

    Raises
    ------
    ParameterError
        A bad grid, node, window, cost or workspace; the message says which and why.
    """
    if not isinstance(grid, LayeredGrid):
        raise ParameterError(f"grid must be a LayeredGrid, got {type(grid).__name__}")
    mc = move_costs(grid, climb_cost, descent_cost)
    win = _window(grid, window)
    sx, sy, sk = _node(grid, "start", start, win)
    gx, gy, gk = _node(grid, "goal", goal, win)
    tp, tmin, tmax = _band(grid, band, (sx, sy), (gx, gy))
    lf, lb = _NONE, _NONE
    if landmarks is not None:
        lf, lb = (np.asarray(f) for f in landmarks)
        for f in (lf, lb):
            if f.dtype != np.float64 or f.shape != (grid.slots,):
                raise ParameterError(
                    f"landmark fields must be float64 of shape ({grid.slots},), got "
                    f"{f.dtype} {f.shape}"
                )
    lim = math.inf if limit is None else float(limit)
    if math.isnan(lim):
        raise ParameterError("limit must be a number of metres, got nan")
    if workspace is None:
        workspace = LayeredWorkspace(grid)
    elif not isinstance(workspace, LayeredWorkspace) or workspace.slots != grid.slots:
        raise ParameterError("workspace is not one for this grid (another number of slots)")
    cost = workspace.solve(
        layered_kernel,
        grid.lo,
        grid.hi,
        grid.pw,
        *win,
        tp,
        tmin,
        tmax,
        lim,
        lf,
        lb,
        mc,
        sx,
        sy,
        sk,
        gx,
        gy,
        gk,
        workspace.pos,
    )
    expanded = int(workspace.state[1])
    none = np.empty((0, 3), dtype=np.int64)
    if cost <= STOPPED:
        return LayeredResult(False, float(STOPPED - cost), none, expanded, True)
    if not math.isfinite(cost):
        return LayeredResult(False, math.inf, none, expanded)
    path = _trace(grid.lo, grid.pw, workspace.parent, sx, sy, sk, gx, gy, gk)
    return LayeredResult(True, float(cost), path, expanded)


def layered_path_cost(
    grid: LayeredGrid, path: npt.ArrayLike, *, climb_cost: float, descent_cost: float
) -> float:
    """Cost in metres of a node path, its moves summed in path order (:func:`move_costs`).

    Checks that each step is one move of the layered graph between valid nodes (corners of
    diagonal moves included): ParameterError names the first step that is not.
    """
    mc = move_costs(grid, climb_cost, descent_cost)
    p = np.asarray(path)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ParameterError(f"path must be an (N, 3) array of (x, y, k), got shape {p.shape}")
    for i in range(p.shape[0]):
        if not grid.valid(int(p[i, 0]), int(p[i, 1]), int(p[i, 2])):
            raise ParameterError(f"path node {i} {tuple(int(t) for t in p[i])} is not valid")
    total = 0.0
    for i in range(1, p.shape[0]):
        x, y, k = (int(t) for t in p[i - 1])
        dx, dy, dk = (int(a) - int(b) for a, b in zip(p[i], p[i - 1], strict=True))
        if dk == 0 and (dx, dy) != (0, 0) and abs(dx) <= 1 and abs(dy) <= 1:
            d = next(j for j in range(8) if DX[j] == dx and DY[j] == dy)
            if dx and dy and not (grid.valid(x + dx, y, k) and grid.valid(x, y + dy, k)):
                raise ParameterError(f"path step {i} cuts a corner at level {k}")
        elif dx == 0 and dy == 0 and abs(dk) == 1:
            d = UP if dk == 1 else DOWN
        else:
            raise ParameterError(f"path step {i} ({dx}, {dy}, {dk}) is not a move of the graph")
        total += mc[d]
    return total


@njit(cache=True, nogil=True)
def _flood(lo, hi, pw, tp, tmin, tmax, start, goal, label, mark, queue):
    """Breadth-first flood over columns from padded cell ``start``: each reached cell gets
    ``mark`` in ``label``. Returns True when it reaches ``goal`` (-1: flood everything).

    A column is a cell's interval of levels. Two 4-neighbour columns whose intervals overlap
    are joined (from any level of one, climb or descend to a shared level and cross), and a
    diagonal move adds nothing: it needs its level in both orthogonal cells it passes, so
    the two orthogonal moves through either of them are there too. So (cell, level) nodes
    are connected exactly when their columns are, and no level needs visiting. With a band
    (``tmin > -inf`` or ``tmax < inf``) only the cells whose ``tp`` lies in it are entered.
    """
    use_band = tmin > -np.inf or tmax < np.inf
    offs = (1, -1, pw, -pw)
    label[start] = mark
    queue[0] = start
    head = 0
    tail = 1
    while head < tail:
        c = queue[head]
        head += 1
        if c == goal:
            return True
        for d in range(4):
            nb = c + offs[d]
            if label[nb] == mark or lo[nb] > hi[nb]:
                continue
            if max(lo[c], lo[nb]) > min(hi[c], hi[nb]):
                continue
            if use_band and (tp[nb] < tmin or tp[nb] > tmax):
                continue
            label[nb] = mark
            queue[tail] = nb
            tail += 1
    return goal < 0


def column_components(grid: LayeredGrid) -> np.ndarray:
    """Connected-component label of every cell's column of levels (see :func:`_flood`).

    Returns
    -------
    int32 array (h, w)
        0 where a cell has no valid level, else a label from 1 up; two (cell, level) nodes
        are joined by a path of the layered graph exactly when their cells' labels are equal.
    """
    label = np.zeros(grid.lo.size, dtype=np.int32)
    queue = np.empty(grid.lo.size, dtype=np.int64)
    _label_all(grid.lo, grid.hi, grid.pw, label, queue)
    return label.reshape(grid.h + 2, grid.pw)[1:-1, 1:-1].copy()


@njit(cache=True, nogil=True)
def _label_all(lo, hi, pw, label, queue):
    tp = np.zeros(1, dtype=np.float64)
    mark = 0
    for c in range(lo.shape[0]):
        if label[c] == 0 and lo[c] <= hi[c]:
            mark += 1
            _flood(lo, hi, pw, tp, -np.inf, np.inf, c, -1, label, mark, queue)


class BandFlood:
    """Per-thread scratch for :meth:`connected` (an int32 mark and an int64 queue slot per
    padded cell: 12 bytes a cell). One must not be used by two threads at once."""

    def __init__(self, grid: LayeredGrid):
        self.grid = grid
        self.label = np.zeros(grid.lo.size, dtype=np.int32)
        self.queue = np.empty(grid.lo.size, dtype=np.int64)
        self.mark = 0

    def connected(
        self, a: tuple[int, int], b: tuple[int, int], tp: np.ndarray, tmin: float, tmax: float
    ) -> bool:
        """Whether a path of the layered graph joins cells ``a`` and ``b`` (any of their
        levels: see :func:`_flood`) inside the band ``tmin <= tp <= tmax``."""
        g = self.grid
        if self.mark >= 2**31 - 2:
            self.label[:] = 0
            self.mark = 0
        self.mark += 1
        s = (a[1] + 1) * g.pw + a[0] + 1
        t = (b[1] + 1) * g.pw + b[0] + 1
        return bool(
            _flood(g.lo, g.hi, g.pw, tp, float(tmin), float(tmax), s, t, self.label,
                   self.mark, self.queue)
        )  # fmt: skip


@njit(cache=True, nogil=True)
def _field_kernel(lo, hi, pw, mc, snode, dist, hk, hc):
    """Dijkstra from ``snode`` over every node (the moves and rules of :func:`layered_kernel`),
    into ``dist`` (per slot, inf where unreachable). Returns 0, or 1 when the heap (``hk``,
    ``hc``: binary, lazy deletion) is full: the caller grows it and calls again.

    A kernel of its own rather than :func:`layered_kernel` run to exhaustion: that one stops
    at its goal and keys its heap with a heuristic, which a field over every node has no use
    for. The move rules are the same lines (a diagonal needs its level in both corners).
    """
    cells = lo.shape[0]
    offs = np.array([1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1], dtype=np.int64)
    dist[:] = np.inf
    dist[snode] = 0.0
    hk[0] = 0.0
    hc[0] = snode
    n = 1
    cap = hk.shape[0]
    while n > 0:
        key = hk[0]
        node, n = heap_pop(hk, hc, n)
        if key > dist[node]:
            continue  # a stale entry: the node was reached more cheaply since
        j = node // cells
        cur = node - j * cells
        k = lo[cur] + j
        for d in range(10):
            if d < 8:
                nb = cur + offs[d]
                if k < lo[nb] or k > hi[nb]:
                    continue
                if d >= 4:
                    sxd = 1 if d < FIRST_WEST_DIAGONAL else -1
                    ca = cur + sxd
                    cb = nb - sxd
                    if k < lo[ca] or k > hi[ca] or k < lo[cb] or k > hi[cb]:
                        continue
                nn = (k - lo[nb]) * cells + nb
            elif d == UP:
                if k >= hi[cur]:
                    continue
                nn = node + cells
            else:
                if k <= lo[cur]:
                    continue
                nn = node - cells
            nd = key + mc[d]
            if nd < dist[nn]:
                if n == cap:
                    return 1
                dist[nn] = nd
                n = heap_push(hk, hc, n, nd, nn)
    return 0


def layered_field(
    grid: LayeredGrid, node: tuple[int, int, int], *, climb_cost: float, descent_cost: float,
    reverse: bool = False,
) -> np.ndarray:  # fmt: skip
    """Exact least costs between ``node`` and every node of the layered graph, metres.

    Parameters
    ----------
    grid : LayeredGrid
    node : (x, y, k)
        A valid node.
    climb_cost, descent_cost : float
        Cost per metre up and per metre down, as for :func:`layered_astar`.
    reverse : bool
        False: the cost **from** ``node`` to each node. True: the cost from each node **to**
        ``node``, computed as the forward field of the reversed graph, whose level moves are
        the same and whose climbs cost what the descents they reverse cost (and the reverse).

    Returns
    -------
    float64 array (grid.slots,)
        Indexed like a workspace's ``g`` (node ``(x, y, k)`` at ``(k - floor) * cells + c``);
        inf at unreachable nodes and at slots that are no node. 8 bytes a slot.
    """
    x, y, k = _node(grid, "node", node, (0, 0, grid.w, grid.h))
    up, down = (descent_cost, climb_cost) if reverse else (climb_cost, descent_cost)
    mc = move_costs(grid, up, down)
    snode = int(slot(grid, x, y, k))
    dist = np.empty(grid.slots, dtype=np.float64)
    cap = max(1 << 16, grid.slots // 8)
    while True:
        hk = np.empty(cap, dtype=np.float64)
        hc = np.empty(cap, dtype=np.int64)
        if _field_kernel(grid.lo, grid.hi, grid.pw, mc, snode, dist, hk, hc) == 0:
            return dist
        cap *= 4


def slot(grid: LayeredGrid, x, y, k):
    """The slot index of node(s) ``(x, y, k)`` (numpy arrays or ints), as fields index them."""
    c = (np.asarray(y) + 1) * grid.pw + np.asarray(x) + 1
    return (np.asarray(k, dtype=np.int64) - grid.lo[c]) * grid.lo.size + c
