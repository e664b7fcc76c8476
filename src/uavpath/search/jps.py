"""Jump point search (Harabor & Grastien 2011) for the no-corner-cutting octile rule.

It returns the same optimal cost as A* on the same grid, expanding only "jump points", so the
heap sees a small fraction of the cells. The pruning rules for this movement rule (a diagonal
step needs both orthogonal cells free):

* a diagonal move has no forced neighbours (a blocked cell beside it would have forbidden the
  step); its natural successors are the two straight moves and the diagonal;
* a straight move east (``dx = 1``) reaches a jump point at ``x`` when a cell beside the
  parent is blocked and the cell beside ``x`` is free: ``(x - dx, y +- 1)`` blocked and
  ``(x, y +- 1)`` free, since the parent cannot reach ``(x, y +- 1)`` diagonally; the forced
  successors are that orthogonal move and the diagonal ``(dx, +-1)``; likewise vertically;
* a diagonal scan stops at a cell from which a straight scan finds a jump point.

A search may be confined to a band ``tmin <= tp[cell] <= tmax`` of a per-cell projection
``tp`` (ADE's regions): cells outside the band count as blocked, for corners too, so the
confined search is JPS on a grid with more obstacles and keeps every guarantee.

State and layout come from :mod:`uavpath.search.core`, as for :mod:`uavpath.search.astar`
(same :class:`~uavpath.search.core.Workspace`, padded grid, stamps and heap key with ties to
larger g). Parents are stored as the direction of the jump (1 byte a cell); the path is
rebuilt by walking back along that direction to a closed cell whose g plus the walked
distance equals the cell's g, an optimal predecessor by construction.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .core import (
    DX,
    DY,
    HEAP_FULL,
    NO_PARENT,
    SQRT2,
    STOPPED,
    TIE,
    Prepared,
    Workspace,
    begin,
    check_workspace,
    heap_pop,
    heap_push,
    heuristic,
    prepare,
    reverse_rows,
)

__all__ = ["jps", "jps_kernel", "jps_args", "trace_jps"]

# Direction d is the step (DX[d], DY[d]) of uavpath.search.core: 0..3 straight, 4..7 diagonal;
# a cell's parent byte is the direction of the jump that reached it.


@njit(cache=True, nogil=True, inline="always")
def _dir_index(dx, dy):
    if dy == 0:
        return 0 if dx > 0 else 1
    if dx == 0:
        return 2 if dy > 0 else 3
    if dx > 0:
        return 4 if dy > 0 else 5
    return 6 if dy > 0 else 7


@njit(cache=True, nogil=True, inline="always")
def _blk(pad, tp, idx, tmin, tmax):
    """Blocked, or outside the band ``tmin <= tp[idx] <= tmax``.

    ``tp`` is None for an unconfined search: numba then compiles a separate specialisation
    with the band test pruned away (a runtime flag here costs the scans a factor of ~10).
    """
    if tp is None:
        return pad[idx] != 0
    if pad[idx]:
        return True
    t = tp[idx]
    return t < tmin or t > tmax


@njit(cache=True, nogil=True, inline="always")
def _past(lm, scan, g, idx, goal, x, y, gx, gy):
    """Whether a scanned cell reached at cost ``g`` is past the scan limit: ``g + h > scan``
    (never when ``scan`` is None, a separate specialisation with the test pruned away).

    The heuristic is consistent, so ``g + h`` never decreases along a scan: once past the
    limit, every cell further on is too, and no path through them costs ``scan`` or less.
    """
    if scan is None:
        return False
    return g + heuristic(lm, idx, goal, x, y, gx, gy) > scan


@njit(cache=True, nogil=True)
def _jump_s(pad, tp, tmin, tmax, idx, d, side, goal, lm, scan, g0, x, y, ux, uy, gx, gy):
    """Scan straight by offset ``d`` (``side`` = the perpendicular offset); (jump point, steps).

    Stops at a cell whose perpendicular neighbour is free while the one beside the previous
    cell is blocked: the parent cannot reach that neighbour diagonally, so the scan's cell
    is a jump point. With a ``scan`` limit, the scan gives up (-1) at the first cell past it
    (:func:`_past`; ``g0`` is the cost at ``idx`` = (x, y), (ux, uy) the unit step).
    """
    k = 0
    while True:
        idx += d
        k += 1
        if _blk(pad, tp, idx, tmin, tmax):
            return -1, k
        if idx == goal:
            return idx, k
        if _past(lm, scan, g0 + k, idx, goal, x + k * ux, y + k * uy, gx, gy):
            return -1, k
        if (
            _blk(pad, tp, idx - d + side, tmin, tmax) and not _blk(pad, tp, idx + side, tmin, tmax)
        ) or (
            _blk(pad, tp, idx - d - side, tmin, tmax) and not _blk(pad, tp, idx - side, tmin, tmax)
        ):
            return idx, k


@njit(cache=True, nogil=True)
def _jump_d(pad, tp, tmin, tmax, pw, idx, dx, dy, goal, lm, scan, g0, x, y, gx, gy):
    """Scan diagonally from idx = (x, y), reached at cost ``g0``; return (jump point or -1,
    diagonal steps). A ``scan`` limit ends it as in :func:`_jump_s`."""
    dv = dy * pw
    k = 0
    while True:
        if (
            _blk(pad, tp, idx + dx, tmin, tmax)
            or _blk(pad, tp, idx + dv, tmin, tmax)
            or _blk(pad, tp, idx + dx + dv, tmin, tmax)
        ):
            return -1, k
        idx += dx + dv
        k += 1
        if idx == goal:
            return idx, k
        gk = g0 + k * SQRT2
        cx = x + k * dx
        cy = y + k * dy
        if _past(lm, scan, gk, idx, goal, cx, cy, gx, gy):
            return -1, k
        if (
            _jump_s(pad, tp, tmin, tmax, idx, dx, pw, goal, lm, scan, gk, cx, cy, dx, 0, gx, gy)[0]
            >= 0
            or _jump_s(pad, tp, tmin, tmax, idx, dv, 1, goal, lm, scan, gk, cx, cy, 0, dy, gx, gy)[
                0
            ]
            >= 0
        ):
            return idx, k


@njit(cache=True, nogil=True)
def jps_kernel(
    pad, pw, tp, tmin, tmax, lm, limit, scan, sx, sy, gx, gy, g, stamp, parent, hk, hi, state
):  # fmt: skip
    """JPS on a padded grid. Returns the cost: inf if unreachable, -1 if the heap is full.

    Cells are unpadded (x, y); ``tp`` None, or the band ``tmin <= tp <= tmax`` the search is
    confined to. ``limit``: as for :func:`~uavpath.search.astar.astar_kernel`. ``scan``: None,
    or a cost past which the scans give up (:func:`_past`); with ``scan = limit`` the search
    only looks at cells that some path of cost ``<= limit`` may use, so it is far cheaper
    when it stops, and still exact when it finds the goal (every path of cost ``<= limit``
    is intact). The last six arguments are a :class:`~uavpath.search.core.Workspace`'s
    arrays; on -1 the caller grows the heap and calls again.
    """
    start = (sy + 1) * pw + sx + 1
    goal = (gy + 1) * pw + gx + 1
    open_mark, closed_mark = begin(
        g, stamp, parent, hk, hi, state, start, heuristic(lm, start, goal, sx, sy, gx, gy)
    )
    n = 1
    cap = hk.shape[0]
    expanded = 0
    dirs = np.empty(8, dtype=np.int64)
    while n > 0:
        if hk[0] > limit:
            state[1] = expanded
            return STOPPED - hk[0]
        cur, n = heap_pop(hk, hi, n)
        if stamp[cur] == closed_mark:
            continue
        stamp[cur] = closed_mark
        expanded += 1
        g0 = g[cur]
        if cur == goal:
            state[1] = expanded
            return g0
        # successor directions, pruned by the parent's direction
        nd = 0
        p = parent[cur]
        if p == NO_PARENT:  # the start: no direction to prune by
            for d in range(8):
                dirs[nd] = d
                nd += 1
        else:
            dx = DX[p]
            dy = DY[p]
            if dx != 0 and dy != 0:
                dirs[0] = _dir_index(dx, 0)
                dirs[1] = _dir_index(0, dy)
                dirs[2] = p
                nd = 3
            elif dy == 0:
                dirs[0] = p
                nd = 1
                for s in (1, -1):
                    if _blk(pad, tp, cur - dx + s * pw, tmin, tmax) and not _blk(
                        pad, tp, cur + s * pw, tmin, tmax
                    ):
                        dirs[nd] = _dir_index(0, s)
                        dirs[nd + 1] = _dir_index(dx, s)
                        nd += 2
            else:
                for s in (1, -1):
                    if _blk(pad, tp, cur - dy * pw + s, tmin, tmax) and not _blk(
                        pad, tp, cur + s, tmin, tmax
                    ):
                        dirs[nd] = _dir_index(s, 0)
                        dirs[nd + 1] = _dir_index(s, dy)
                        nd += 2
                dirs[nd] = p
                nd += 1
        cy = cur // pw
        cx = cur - cy * pw
        for j in range(nd):
            d = dirs[j]
            dx = DX[d]
            dy = DY[d]
            x0 = cx - 1
            y0 = cy - 1
            if d < 2:
                jp, steps = _jump_s(
                    pad, tp, tmin, tmax, cur, dx, pw, goal, lm, scan, g0, x0, y0, dx, 0, gx, gy
                )  # fmt: skip
                step = 1.0
            elif d < 4:
                jp, steps = _jump_s(
                    pad, tp, tmin, tmax, cur, dy * pw, 1, goal, lm, scan, g0, x0, y0, 0, dy, gx, gy
                )  # fmt: skip
                step = 1.0
            else:
                jp, steps = _jump_d(
                    pad, tp, tmin, tmax, pw, cur, dx, dy, goal, lm, scan, g0, x0, y0, gx, gy
                )  # fmt: skip
                step = SQRT2
            if jp < 0:
                continue
            ng = g0 + steps * step
            s_ = stamp[jp]
            if s_ == closed_mark or (s_ == open_mark and ng >= g[jp]):
                continue
            g[jp] = ng
            stamp[jp] = open_mark
            parent[jp] = d
            jx = cx + dx * steps - 1
            jy = cy + dy * steps - 1
            key = ng + heuristic(lm, jp, goal, jx, jy, gx, gy) - TIE * ng
            if n == cap:
                return HEAP_FULL
            n = heap_push(hk, hi, n, key, jp)
    state[1] = expanded
    return np.inf


@njit(cache=True, nogil=True, inline="always")
def jps_args(layout, band, lm, limit, scan, ends):
    """:func:`jps_kernel`'s arguments but the workspace's six, in its order: the one place they
    are assembled, as :func:`uavpath.search.astar.astar_args` does for A* (``layout``,
    ``band``, ``ends`` as there; the layout's cost layer is not used: JPS needs uniform
    costs). Inlined where numba calls it, so the kernel still takes plain arrays."""
    pad, pw, _ = layout
    tp, tmin, tmax = band
    sx, sy, gx, gy = ends
    return (pad, pw, tp, tmin, tmax, lm, limit, scan, sx, sy, gx, gy)


@njit(cache=True, nogil=True)
def trace_jps(parent, g, stamp, closed_mark, pw, start, goal, out):
    """Rebuild the cell path (x, y), start first, into ``out``; return its length."""
    k = 0
    cur = goal
    out[k, 0] = cur % pw - 1
    out[k, 1] = cur // pw - 1
    k += 1
    while cur != start:
        d = parent[cur]
        dx = DX[d]
        dy = DY[d]
        off = dx + dy * pw
        step = SQRT2 if (dx != 0 and dy != 0) else 1.0
        walked = 0
        c = cur
        while True:
            c -= off
            walked += 1
            out[k, 0] = c % pw - 1
            out[k, 1] = c // pw - 1
            k += 1
            # a closed cell on the way back whose g accounts for the whole jump is an optimal
            # predecessor (it is usually the jump's origin; any such cell will do)
            if stamp[c] == closed_mark and abs(g[c] + walked * step - g[cur]) <= 1e-9 * (
                1.0 + g[cur]
            ):
                break
        cur = c
    reverse_rows(out, k)
    return k


def jps(
    blocked,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    band: tuple[np.ndarray, float, float] | None = None,
    workspace: Workspace | None = None,
    landmarks: np.ndarray | None = None,
    within: float | None = None,
) -> tuple[float, np.ndarray | None, int]:
    """Jump point search; same contract as :func:`uavpath.search.astar.astar`.

    Parameters
    ----------
    band : tuple (tp, tmin, tmax), optional
        ``tp`` from :func:`uavpath.search.core.projection`, ``tmin`` and ``tmax`` floats;
        only cells with ``tmin <= tp <= tmax`` may be used (cells outside count as blocked,
        for corner cutting too).
    landmarks : float64 array (k, padded cells), optional
        Exact cost fields used as extra lower bounds, as in :func:`uavpath.search.astar.astar`.
    within : float, optional
        Look only for paths costing at most this (cells): the scans give up past it, so the
        search touches only cells such a path may use. The cost found is still the optimum;
        ``(inf, None, expanded)`` means that every path costs more (or none exists). Costs
        are compared as this search sums them: a cost summed in another order (by another
        solver, say) can differ in its last bits, so allow for that (ADE's corridor
        searches add a relative 4e-9).

    Returns ``(cost, path, expanded)``; the path is the full 8-connected cell path.
    """
    p: Prepared = prepare(blocked)
    if p.weighted:
        raise ValueError("jump point search needs uniform costs: use astar on a cost layer")
    ws = check_workspace(workspace, p)
    sx, sy = int(start[0]), int(start[1])
    gx, gy = int(goal[0]), int(goal[1])
    if (sx, sy) == (gx, gy):
        if within is not None and within < 0:
            return float("inf"), None, 0
        return 0.0, np.array([[sx, sy]], dtype=np.int64), 0
    tp, tmin, tmax = (None, 0.0, 0.0) if band is None else band
    if within is None:
        limit, scan = np.inf, None
    else:
        limit = scan = float(within)
    # jps_args's Python function, as in uavpath.search.astar.astar
    args = jps_args.py_func(
        p.layout, (tp, float(tmin), float(tmax)), landmarks, limit, scan, (sx, sy, gx, gy)
    )
    cost = ws.solve(jps_kernel, *args)
    expanded = int(ws.state[1])
    if not np.isfinite(cost) or cost <= STOPPED:
        return float("inf"), None, expanded
    out = np.empty((int(cost) + 2, 2), dtype=np.int64)
    closed = np.int32(2 * ws.state[0] + 1)
    start_i = (sy + 1) * p.pw + sx + 1
    goal_i = (gy + 1) * p.pw + gx + 1
    k = trace_jps(ws.parent, ws.g, ws.stamp, closed, p.pw, start_i, goal_i, out)
    return float(cost), out[:k].copy(), expanded
