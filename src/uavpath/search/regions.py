"""Batches of band-confined searches: ADE's region costs and paths.

Each query is solved by the kernel that is faster for its length, both exact and with the same
band rule (cells outside the band count as blocked, corners included), so the choice never
changes a cost: plain A* below :data:`JPS_FROM` cells of octile distance between the ends,
jump point search from there on. Measured on the sample city (docs/benchmarks/regions.md):
JPS's diagonal scans run far along a band, which costs more than A*'s few expansions on a
short region, and saves many expansions on a long one.

When a band holds no path between its two ends (the way round a bay or a block leaves the
strip), the band is widened on both sides by :data:`WIDEN_FIRST` cells, then by
:data:`WIDEN_FACTOR` times as much, up to :data:`WIDEN_LAST`, and only then is the whole grid
searched. Each search is exact in its band, so the region's cost is the shortest path in the
first of these bands that holds one: never below the whole-grid cost, and equal to it
whenever that path fits the band. Before, the whole grid was searched at once; on a dense
coastal city those searches were 15 % of the regions and 80 % of the search time.

``landmarks`` (optional, float64 (k, padded cells)): exact cost fields from k cells (ADE: the
start and the goal). Both kernels then bound the cost to the goal by the largest
``|field[cell] - field[goal]|`` as well as by the octile distance (ALT), which keeps them
exact and expands far fewer cells (:mod:`uavpath.search.core`, ``heuristic``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .astar import astar, astar_kernel
from .core import Prepared, Workspace, octile
from .jps import jps, jps_kernel

__all__ = ["region_batch", "region_path", "JPS_FROM"]

#: Octile distance (cells) from which a region search uses JPS rather than plain A*.
JPS_FROM = 20.0
#: Widening (cells of projection, each side) of a band that holds no path, first try.
WIDEN_FIRST = 64.0
#: Each further try widens this many times more ...
WIDEN_FACTOR = 8.0
#: ... up to this; past it the whole grid is searched (64, 512, 4096, then all).
WIDEN_LAST = 4096.0


@njit(cache=True, nogil=True, inline="always")
def _one(pad, pw, tp, tmin, tmax, lm, sx, sy, gx, gy, g, stamp, parent, hk, hi, state, jps_from):
    w = pw - 2
    h = pad.shape[0] // pw - 2
    if octile(sx, sy, gx, gy) >= jps_from:
        return jps_kernel(
            pad, pw, tp, tmin, tmax, lm, sx, sy, gx, gy, g, stamp, parent, hk, hi, state
        )
    return astar_kernel(
        pad,
        pw,
        0,
        0,
        w,
        h,
        tp,
        tmin,
        tmax,
        lm,
        False,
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
    )


@njit(cache=True, nogil=True)
def _region_batch(
    pad,
    pw,
    tp,
    lm,
    queries,
    tmins,
    tmaxs,
    order,
    costs,
    g,
    stamp,
    parent,
    hk,
    hi,
    state,
    start,
    jps_from,
):
    """Costs of queries ``order[start:]`` (rows: sx, sy, gx, gy) in their bands.

    When the band holds no path it is widened (see the module docstring), then the whole
    grid is searched (with JPS). Returns
    the position in ``order`` of the first query not solved (< len(order) if the heap filled).
    """
    for j in range(start, order.shape[0]):
        k = order[j]
        sx, sy, gx, gy = queries[k, 0], queries[k, 1], queries[k, 2], queries[k, 3]
        if sx == gx and sy == gy:
            costs[k] = 0.0
            continue
        extra = 0.0  # the band itself, then widened (WIDEN_FIRST, x WIDEN_FACTOR, ...)
        while True:
            c = _one(
                pad,
                pw,
                tp,
                tmins[k] - extra,
                tmaxs[k] + extra,
                lm,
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
                jps_from,
            )
            if c != np.inf or extra >= WIDEN_LAST:
                break
            extra = WIDEN_FIRST if extra == 0.0 else extra * WIDEN_FACTOR
        if c == np.inf:
            c = jps_kernel(
                pad, pw, None, 0.0, 0.0, lm, sx, sy, gx, gy, g, stamp, parent, hk, hi, state
            )
        if c < 0.0:
            return j
        costs[k] = c
    return order.shape[0]


def region_batch(
    prepared: Prepared,
    tp,
    queries,
    tmins,
    tmaxs,
    workspaces,
    executor=None,
    jps_from: float | None = None,
    landmarks: np.ndarray | None = None,
) -> np.ndarray:
    """Band-confined shortest-path costs for many independent queries, split across threads.

    Parameters
    ----------
    prepared : Prepared
    tp : float64 array
        Per-cell projection from :func:`uavpath.search.core.projection`.
    queries : int64 array (n, 4): sx, sy, gx, gy. When a band holds no path, the whole grid
        is widened, then the whole grid searched (ADE's cuts are connected to the start,
        so that search succeeds).
    tmins, tmaxs : float64 arrays (n,)
    workspaces : list of Workspace, one per thread
    executor : thread pool, optional
        The calling thread solves one share and the pool the others. Queries are dealt out
        longest first (by octile distance), round robin, so the shares take similar time.
        Each cost depends on its query alone, so the result never depends on the split.

    Returns
    -------
    costs : float64 array (n,), inf where no path exists
    """
    n = len(queries)
    costs = np.empty(n, dtype=np.float64)
    if n == 0:
        return costs
    jps_from = JPS_FROM if jps_from is None else jps_from
    queries = np.ascontiguousarray(queries, dtype=np.int64)
    tmins = np.ascontiguousarray(tmins, dtype=np.float64)
    tmaxs = np.ascontiguousarray(tmaxs, dtype=np.float64)
    parts = min(len(workspaces), n) if executor is not None else 1
    if parts > 1:
        dx = np.abs(queries[:, 2] - queries[:, 0])
        dy = np.abs(queries[:, 3] - queries[:, 1])
        order = np.argsort(-(np.maximum(dx, dy) + 0.4142 * np.minimum(dx, dy)), kind="stable")
        shares = [np.ascontiguousarray(order[i::parts]) for i in range(parts)]
    else:
        shares = [np.arange(n, dtype=np.int64)]

    def run(i):
        ws, share = workspaces[i], shares[i]
        j = 0
        while j < len(share):
            j = _region_batch(
                prepared.pad,
                prepared.pw,
                tp,
                landmarks,
                queries,
                tmins,
                tmaxs,
                share,
                costs,
                ws.g,
                ws.stamp,
                ws.parent,
                ws.heap_k,
                ws.heap_i,
                ws.state,
                j,
                float(jps_from),
            )
            if j < len(share):
                ws.grow()

    futures = [executor.submit(run, i) for i in range(1, parts)]
    run(0)
    for f in futures:
        f.result()
    return costs


def region_path(
    prepared: Prepared,
    tp,
    start,
    goal,
    tmin,
    tmax,
    workspace: Workspace,
    jps_from: float | None = None,
    landmarks: np.ndarray | None = None,
):
    """The path of one region query, by the same kernel choice and fallback as the batch.

    Returns ``(cost, path, expanded)``; path None only when no path exists at all.
    """
    (sx, sy), (gx, gy) = start, goal
    jps_from = JPS_FROM if jps_from is None else jps_from
    fn = jps if octile(sx, sy, gx, gy) >= jps_from else astar
    extra, e = 0.0, 0  # the same bands, in the same order, as the batch kernel
    while True:
        cost, path, e2 = fn(
            prepared,
            start,
            goal,
            band=(tp, tmin - extra, tmax + extra),
            workspace=workspace,
            landmarks=landmarks,
        )
        e += e2
        if path is not None or extra >= WIDEN_LAST:
            break
        extra = WIDEN_FIRST if extra == 0.0 else extra * WIDEN_FACTOR
    if path is None:
        cost, path, e2 = jps(prepared, start, goal, workspace=workspace, landmarks=landmarks)
        e += e2
    return cost, path, e
