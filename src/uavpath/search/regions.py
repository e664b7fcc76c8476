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
whenever that path fits the band. (Before the widening, the whole grid was searched at once;
on a dense coastal city those searches were 15 % of the regions and 80 % of the search time.)
A band is searched only once a breadth-first flood (no costs, no heap) has found a path in
it: proving a band empty took a search to every cell the band reaches, JPS testing the band
at each cell its scans passed, and on the dense city (D = 9) the queries of a run took
13.0 s with those searches against 7.7 s with the floods (one thread), for the same costs.

``landmarks`` (optional, float64 (k, padded cells)): exact cost fields from k cells (ADE: the
start and the goal). Both kernels then bound the cost to the goal by the largest
``|field[cell] - field[goal]|`` as well as by the octile distance (ALT), which keeps them
exact and expands far fewer cells (:mod:`uavpath.search.core`, ``heuristic``). With them, a
query is first searched on the whole grid: when the shortest path found keeps to the band
(corners of its diagonal steps included), it is a shortest path in the band as well, since
the band only takes cells away, and no band search is needed. Only otherwise are the bands
above searched. On the dense city (Monaco, 5 m, ADE D = 4) the whole-grid path kept to the
band for 6,767 of 6,797 region queries, and those whole-grid searches took 2.9 s against
5.1 s in their bands: a band search tests the band at every cell its scans pass. The cost
is the same either way (the rule above); only the work changes. For the same reason a
widened band that holds the whole-grid path costs what the whole grid does: it is neither
flooded nor searched, and when none does up to :data:`WIDEN_LAST` the whole grid is not
searched again. On the dense city (D = 9) every widened band that held a path held that
one, and the queries of a run took 3.8 s instead of 8.2 s (one thread; 4.7 s -> 0.9 s in
their bands), with the same costs.

Corridor searches: with landmarks, a query that JPS solves is first searched for a path
costing at most the landmarks' lower bound on its cost (:func:`corridor_limit`), with every
scan stopped where ``g + h`` passes that bound (``jps_kernel``'s ``scan``). Such a search
only touches cells that a path of that cost may use, and finds the optimum when the optimum
equals the bound; otherwise it proves the cost above the bound and the plain whole-grid
search runs. On the dense city (D = 4) 92 % of the region queries cost exactly their bound,
and their plain searches were 64 % of the search time: JPS's scans on a whole grid run until
they hit something, across open water to the grid's edge. The plain A* below
:data:`JPS_FROM` has no scans and gains nothing from it (its limit alone never changes a cost
found), so it has no corridor search. The corridor search is a function of the query alone,
so the costs do not depend on the ``limits`` below, and :func:`region_path` runs it too.

``limits`` (:func:`region_bounds`): a query whose whole-grid search passes its limit stops
there, and its cost is known to exceed the limit, since no band costs less than the whole
grid. ADE passes, for each region, the cost above which the trial it belongs to would lose
to its parent (:mod:`uavpath.planners.ade`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .astar import astar, astar_args, astar_kernel, trace_path
from .core import (
    FIRST_WEST_DIAGONAL,
    HEAP_FULL,
    STAMP_LIMIT,
    STOPPED,
    Prepared,
    Workspace,
    heuristic,
    octile,
    stopped_bound,
)
from .jps import jps, jps_args, jps_kernel, trace_jps

__all__ = ["region_batch", "region_bounds", "region_path", "JPS_FROM"]

#: Octile distance (cells) from which a region search uses JPS rather than plain A*.
JPS_FROM = 20.0
#: Widening (cells of projection, each side) of a band that holds no path, first try.
WIDEN_FIRST = 64.0
#: Each further try widens this many times more ...
WIDEN_FACTOR = 8.0
#: ... up to this; past it the whole grid is searched (64, 512, 4096, then all).
WIDEN_LAST = 4096.0
#: The ``band`` argument of a search on the whole grid (no projection, bounds unused).
NO_BAND = (None, 0.0, 0.0)


@njit(cache=True, nogil=True, inline="always")
def _one(layout, band, lm, limit, ends, ws, jps_from):
    """One search on the whole grid in ``band``: JPS from ``jps_from`` cells of octile distance
    on a uniform grid, plain A* below it (the module docstring). ``layout``, ``band``,
    ``ends``: as for :func:`~uavpath.search.astar.astar_args`; ``ws``: a
    :attr:`~uavpath.search.core.Workspace.arrays` tuple."""
    sx, sy, gx, gy = ends
    if layout[2] is None and octile(sx, sy, gx, gy) >= jps_from:  # JPS needs uniform costs
        return jps_kernel(*jps_args(layout, band, lm, limit, None, ends), *ws)
    return astar_kernel(*astar_args(layout, band, lm, limit, ends), *ws)


@njit(cache=True, nogil=True)
def _connected(pad, pw, tp, tmin, tmax, start, goal, stamp, state, ring):
    """Whether ``goal`` is reachable from ``start`` (padded cells) inside the band (the
    kernels' movement and band rules); -1 when the frontier outgrows ``ring`` (grow it and
    call again).

    A breadth-first flood, with no costs and no heap: a band without a path must be searched
    to its last reachable cell to prove it, and on the dense city (D = 9) such failed band
    searches took about half the time of all band searches (JPS tests the band at every
    cell its scans pass). ``ring`` (a Workspace's heap cells) is a circular queue; the
    visited mark is a new query number's open mark in ``stamp``.
    """
    q = state[0] + 1
    if q >= STAMP_LIMIT:
        stamp[:] = 0
        q = 1
    state[0] = q
    mark = np.int32(2 * q)
    cap = ring.shape[0]
    offs = (1, -1, pw, -pw, pw + 1, -pw + 1, pw - 1, -pw - 1)
    stamp[start] = mark
    ring[0] = start
    head = 0
    size = 1
    while size > 0:
        cur = ring[head]
        head = head + 1 if head + 1 < cap else 0
        size -= 1
        for d in range(8):
            nb = cur + offs[d]
            if stamp[nb] == mark or pad[nb] or tp[nb] < tmin or tp[nb] > tmax:
                continue
            if d >= 4:  # both orthogonal cells a diagonal step passes: free and in the band
                sx = 1 if d < FIRST_WEST_DIAGONAL else -1
                a = cur + sx
                b = nb - sx
                if pad[a] or pad[b] or tp[a] < tmin or tp[a] > tmax or tp[b] < tmin or tp[b] > tmax:
                    continue
            if nb == goal:
                return 1
            if size == cap:
                return -1
            stamp[nb] = mark
            tail = head + size
            ring[tail if tail < cap else tail - cap] = nb
            size += 1
    return 0


@njit(cache=True, nogil=True)
def _bands(layout, band, lm, ends, ws, jps_from, whole, path, n):
    """The band's cost, else the first widened band's that holds a path, else the whole
    grid's (see the module docstring); or HEAP_FULL. Only a band that :func:`_connected`
    finds a path in is searched (the search would find none in the others).

    ``layout``, ``band``, ``ends``, ``ws``: as for :func:`_one`. ``whole``, ``path[:n]``: the
    whole grid's cost and a shortest path on it, when known (``n`` = 0 when not). A band that
    holds that path costs ``whole``, so it is neither flooded nor searched (see the module
    docstring)."""
    pad, pw = layout[0], layout[1]
    tp, tmin, tmax = band
    sx, sy, gx, gy = ends
    stamp, ring, state = ws[1], ws[4], ws[5]  # the flood's marks and queue: the search's own
    extra = 0.0  # the band itself, then widened (WIDEN_FIRST, x WIDEN_FACTOR, ...)
    start = (sy + 1) * pw + sx + 1
    goal = (gy + 1) * pw + gx + 1
    c = np.inf
    while True:
        lo = tmin - extra
        hi = tmax + extra
        if n > 0 and _fits(tp, lo, hi, pw, path, n):
            return whole
        ok = _connected(pad, pw, tp, lo, hi, start, goal, stamp, state, ring)
        if ok < 0:
            return HEAP_FULL
        if ok == 1:
            c = _one(layout, (tp, lo, hi), lm, np.inf, ends, ws, jps_from)
        if c != np.inf or extra >= WIDEN_LAST:
            break
        extra = WIDEN_FIRST if extra == 0.0 else extra * WIDEN_FACTOR
    if c == np.inf:
        if n > 0:
            return whole
        c = _one(layout, NO_BAND, lm, np.inf, ends, ws, jps_from)
    return c


@njit(cache=True, nogil=True)
def corridor_limit(lm, pw, sx, sy, gx, gy):
    """The cost up to which a query's corridor search looks (see the module docstring): the
    landmarks' lower bound on its cost, raised by a relative 4e-9 and 1e-9 so that a cost
    equal to the bound in exact arithmetic is never missed by rounding (the bound is shaded
    down by ``LANDMARK_SHADE``, 1e-9)."""
    start = (sy + 1) * pw + sx + 1
    goal = (gy + 1) * pw + gx + 1
    return heuristic(lm, start, goal, sx, sy, gx, gy) * (1.0 + 4e-9) + 1e-9


@njit(cache=True, nogil=True)
def _fits(tp, tmin, tmax, pw, path, k):
    """Whether the path ``path[:k]`` (x, y) keeps to the band, corners of diagonal steps
    included (the band rule of the kernels)."""
    for i in range(k):
        x = path[i, 0]
        y = path[i, 1]
        t = tp[(y + 1) * pw + x + 1]
        if t < tmin or t > tmax:
            return False
        if i > 0 and x != path[i - 1, 0] and y != path[i - 1, 1]:
            px = path[i - 1, 0]
            py = path[i - 1, 1]
            for cx, cy in ((x, py), (px, y)):
                t = tp[(cy + 1) * pw + cx + 1]
                if t < tmin or t > tmax:
                    return False
    return True


@njit(cache=True, nogil=True)
def _region_batch(
    layout, tp, lm, queries, tmins, tmaxs, limits, order, costs, bounded, ws, start, jps_from
):
    """Costs of queries ``order[start:]`` (rows: sx, sy, gx, gy) in their bands.

    With landmarks, each query is searched on the whole grid first (see the module
    docstring), and with a finite ``limits[k]`` a query whose whole-grid search passes the
    limit ends with ``bounded[k]`` set and ``costs[k]`` a lower bound above the limit (no
    band costs less than the whole grid). Without landmarks the limits are not used.
    Returns the position in ``order`` of the first query not solved (< len(order) if the
    heap filled).
    """
    pad, pw, wc = layout
    g, stamp, parent, state = ws[0], ws[1], ws[2], ws[5]  # for tracing the path found
    out = np.empty((16, 2), dtype=np.int64)
    for j in range(start, order.shape[0]):
        k = order[j]
        sx, sy, gx, gy = queries[k, 0], queries[k, 1], queries[k, 2], queries[k, 3]
        ends = (sx, sy, gx, gy)
        bounded[k] = False
        if sx == gx and sy == gy:
            costs[k] = 0.0
            continue
        n = 0  # the whole grid's path out[:n] and cost, when searched
        c = np.inf
        if lm is not None:  # (a compile-time branch: numba specialises on None)
            jump = wc is None and octile(sx, sy, gx, gy) >= jps_from
            lim0 = corridor_limit(lm, pw, sx, sy, gx, gy) if jump else np.inf
            found = False
            c = np.inf
            if lim0 < np.inf:  # the corridor search first (module docstring)
                c = jps_kernel(*jps_args(layout, NO_BAND, lm, lim0, lim0, ends), *ws)
                if c == HEAP_FULL:
                    return j
                found = 0.0 <= c < np.inf  # else every path costs more than lim0 ...
                if not found and lim0 > limits[k]:  # ... and so more than the limit
                    costs[k] = lim0
                    bounded[k] = True
                    continue
            if not found:  # no corridor search, or it found nothing
                c = _one(layout, NO_BAND, lm, limits[k], ends, ws, jps_from)
            if c == HEAP_FULL:
                return j
            if c <= STOPPED:
                costs[k] = stopped_bound(c)
                bounded[k] = True
                continue
            if c == np.inf:
                costs[k] = c
                continue
            need = int(min(c, float(pad.shape[0]))) + 2  # steps <= cost and <= cells
            if out.shape[0] < need:
                out = np.empty((2 * need, 2), dtype=np.int64)
            if jump:
                start_i = (sy + 1) * pw + sx + 1
                goal_i = (gy + 1) * pw + gx + 1
                n = trace_jps(parent, g, stamp, 2 * state[0] + 1, pw, start_i, goal_i, out)
            else:
                n = trace_path(parent, pw, sx, sy, gx, gy, out)
            if _fits(tp, tmins[k], tmaxs[k], pw, out, n):
                costs[k] = c
                continue
        c = _bands(layout, (tp, tmins[k], tmaxs[k]), lm, ends, ws, jps_from, c, out, n)
        if c == HEAP_FULL:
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

    :func:`region_bounds` with no limits; see it for the parameters. Returns the costs,
    float64 (n,), inf where no path exists.
    """
    costs, _ = region_bounds(
        prepared, tp, queries, tmins, tmaxs, None, workspaces, executor, jps_from, landmarks
    )
    return costs


def region_bounds(
    prepared: Prepared,
    tp,
    queries,
    tmins,
    tmaxs,
    limits,
    workspaces,
    executor=None,
    jps_from: float | None = None,
    landmarks: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Band-confined costs for many independent queries, each up to a limit, split across
    threads.

    Parameters
    ----------
    prepared : Prepared
    tp : float64 array
        Per-cell projection from :func:`uavpath.search.core.projection`.
    queries : int64 array (n, 4): sx, sy, gx, gy. When a band holds no path, it is
        widened, then the whole grid searched (ADE's cuts are connected to the start,
        so that search succeeds).
    tmins, tmaxs : float64 arrays (n,)
    limits : float64 array (n,) or None
        A query whose cost is above its limit may stop early (its search gives up once every
        path left is known to cost more) and report a lower bound instead. None: no limits.
    workspaces : list of Workspace, one per thread
    executor : thread pool, optional
        The calling thread solves one share and the pool the others. Queries are dealt out
        longest first (by octile distance), round robin, so the shares take similar time.
        Each cost depends on its query alone, so the result never depends on the split.

    Returns
    -------
    values : float64 array (n,)
        The cost (inf where no path exists) or, where ``bounded``, a lower bound on it that
        exceeds the query's limit.
    bounded : bool array (n,)
    """
    n = len(queries)
    costs = np.empty(n, dtype=np.float64)
    bounded = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return costs, bounded
    lims = np.full(n, np.inf) if limits is None else limits
    lims = np.ascontiguousarray(lims, dtype=np.float64)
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
                prepared.layout, tp, landmarks, queries, tmins, tmaxs, lims, share, costs,
                bounded, ws.arrays, j, float(jps_from),
            )  # fmt: skip
            if j < len(share):
                ws.grow()

    if executor is not None:  # every share in the pool: the main thread only waits (Ctrl-C)
        for f in [executor.submit(run, i) for i in range(parts)]:
            f.result()
    else:
        run(0)
    return costs, bounded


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
    """The path of one region query, by the same searches in the same order as the batch
    (so its cost is the batch's, bit for bit).

    Returns ``(cost, path, expanded)``; path None only when no path exists at all.
    """
    (sx, sy), (gx, gy) = start, goal
    jps_from = JPS_FROM if jps_from is None else jps_from
    uniform = not prepared.weighted  # JPS needs uniform costs
    fn = jps if uniform and octile(sx, sy, gx, gy) >= jps_from else astar
    e = 0
    if landmarks is not None:
        path = None
        lim0 = np.inf
        if fn is jps:
            lim0 = corridor_limit(landmarks, prepared.pw, int(sx), int(sy), int(gx), int(gy))
        if lim0 < np.inf:  # the corridor search first, as in the batch
            cost, path, e = jps(
                prepared, start, goal, workspace=workspace, landmarks=landmarks, within=lim0
            )
        if path is None:
            cost, path, e2 = fn(prepared, start, goal, workspace=workspace, landmarks=landmarks)
            e += e2
        if path is None or _fits(tp, float(tmin), float(tmax), prepared.pw, path, len(path)):
            return cost, path, e
    extra = 0.0  # the same bands, in the same order, as the batch kernel
    whole, whole_path = (cost, path) if landmarks is not None else (np.inf, None)
    while True:
        if whole_path is not None and _fits(
            tp, float(tmin - extra), float(tmax + extra), prepared.pw, whole_path, len(whole_path)
        ):
            return whole, whole_path, e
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
    if path is None and whole_path is not None:
        return whole, whole_path, e
    if path is None:
        cost, path, e2 = fn(prepared, start, goal, workspace=workspace, landmarks=landmarks)
        e += e2
    return cost, path, e
