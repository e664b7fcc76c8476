"""ADE over altitude levels: DE picks cut points on the vertical plane over the start-goal line,
the exact layered search (:mod:`uavpath.search.layered`) solves each region.

The 2D ADE (:mod:`uavpath.planners.ade`) cuts the map at points of the start-goal line. Over a
terrain with an ``agl`` band the path also has an altitude, so a cut here is a point of the
vertical plane above the line: a line cell and one of its valid levels. Choices made:

Design variables
    ``2 (D - 1)`` fractions in [0, 1]: the first ``D - 1`` the cuts' positions on the line, as
    in 2D (line cell ``round(f (M - 1))``), the next ``D - 1`` their levels, in the order of
    the positions they go with (the positions are sorted before use and their levels move
    with them). Level fraction ``f`` in a cut cell with the valid levels ``lo .. hi`` picks
    ``lo + round(f (hi - lo))``: 0 is the lowest level the envelope allows there. (Choosing the
    cut levels inside the fitness, by a minimum over every level of every cut, would make a
    region's cost depend on the whole chain before it and defeat the memo below; a region
    from one level to every level of the next cut needs a search per level.)
Usable cuts
    A usable cell is one whose column has a valid level and is connected to the start's
    column (:func:`~uavpath.search.layered.column_components`: nodes are connected exactly
    when their columns are). A line cell that is not usable is replaced by the nearest usable
    cell on the line's perpendicular by the 2D rule (:func:`~uavpath.planners.cuts.resolve_cuts`);
    a line cell with none makes the candidate infeasible. The start is at its cell's lowest
    level, the goal too (where the takeoff climbs to and the landing starts, as for A*).
Regions
    Region ``i`` joins cut ``i`` to cut ``i + 1`` inside the 2D rule's band (between the
    perpendiculars through the two cells, ``overlap`` cells more on each side), widened by
    64, 512, then 4096 cells on each side and only then the whole map, until one holds a path
    (a column flood, :class:`~uavpath.search.layered.BandFlood`, tells); the region's cost
    is the least cost in the first band that holds a path, in the layered search's metres
    (level metres plus the climb and descent costs). As in 2D with landmarks, the whole map
    is searched first and a band only when that path leaves it (``_LayeredRegions._region``
    says why): the same cost, less work. Costs are memoised by the two cut nodes.
Landmarks
    Two exact cost fields over every node, from the start and to the goal
    (:func:`~uavpath.search.layered.layered_field`, built once per plan in two threads,
    8 bytes a slot each), bound every region search's cost left (ALT: the triangle
    inequality in both directions, since climbs and descents cost differently) and give the
    trials' chain bounds their costs from the start and to the goal of each cut. On Monaco at
    5 m (29 M nodes) they cost about 32 CPU-seconds each, and cut a region search's
    expansions about 3-fold (the longest searches of the initial population: 533 k -> 143 k,
    151 k -> 49 k).
Fitness and pruning
    The sum of the region costs. As in 2D, DE keeps a trial only when it is no worse than its
    parent: a trial whose chain bound (:func:`~uavpath.planners.cuts.chain_bounds`: known
    costs, lower bounds on the others from the layered heuristic, the landmarks and stopped
    searches, and the landmark costs of reaching each cut) exceeds the parent's fitness is
    rejected without searching, and the others search each unknown region only up to the
    cost at which a chain through it would lose. The run is the same with ``prune`` off (a
    test compares them). Jump point search and the 2D corridor searches have no layered
    counterpart here.
The path
    The best candidate's regions are searched again with their nodes and joined, each joint
    node kept once; a node visited twice has the loop between its visits cut out. Every step
    is a move of the layered graph, so ``cost`` is that path's (:func:`layered_path_cost`),
    at most the fitness.
Memory
    The two landmark fields (16 bytes a slot), and per worker thread one
    :class:`~uavpath.search.layered.LayeredWorkspace` (17 bytes a slot) and one band flood
    (12 bytes a cell): on Monaco at 5 m with 10 levels (32 M slots) and two workers, 1.6 GB.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..pool import worker_pool
from ..result import PlanResult, PlanStatus
from ..search.core import LANDMARK_SHADE, projection
from ..search.layered import (
    BandFlood,
    LayeredGrid,
    LayeredWorkspace,
    column_components,
    layered_astar,
    layered_field,
    layered_path_cost,
    move_costs,
    slot,
)
from ..search.lines import line_cells
from .common import remove_loops
from .cuts import INFEASIBLE, pruned_fitness, resolve_cuts, run_stats, unplaced
from .evolution import run_de
from .problem import Problem

__all__ = ["plan_ade_layered", "WIDENINGS", "INFEASIBLE"]

#: Cells added on each side of a band that holds no path, tried in turn; then the whole map.
WIDENINGS = (64.0, 512.0, 4096.0)


class _LayeredRegions:
    """The line, its cuts' cells and levels, the memo of region costs and the evaluator."""

    def __init__(self, problem: Problem, overlap: float, workers: int, executor, labels=None):
        self.layered: LayeredGrid = problem.layered
        lg = self.layered
        climb, descent = problem.grid.options.climb_descent
        self.climb, self.descent = climb, descent
        self.mc = move_costs(lg, climb, descent)
        labels = column_components(lg) if labels is None else labels
        s, g = problem.start, problem.goal
        self.line = line_cells(float(s[0]), float(s[1]), float(g[0]), float(g[1]))
        self.m = len(self.line)
        dx, dy = g[0] - s[0], g[1] - s[1]
        norm = math.hypot(dx, dy)
        self.ux, self.uy = dx / norm, dy / norm
        self.cuts = resolve_cuts(
            labels == 0, labels, labels[s[1], s[0]], self.line, -self.uy, self.ux, 0.25
        )
        self.cuts[0] = s
        self.cuts[-1] = g
        self.valid = self.cuts[:, 0] >= 0
        cx = np.where(self.valid, self.cuts[:, 0], 0)
        cy = np.where(self.valid, self.cuts[:, 1], 0)
        c = (cy + 1) * lg.pw + cx + 1
        self.lo = lg.lo[c].astype(np.int64)
        self.hi = lg.hi[c].astype(np.int64)
        self.t = (self.cuts[:, 0] - s[0]) * self.ux + (self.cuts[:, 1] - s[1]) * self.uy
        self.overlap = overlap
        self.tp = projection(lg.shape, s, (self.ux, self.uy))
        self.span = int(lg.levels)
        self.memo: dict[int, float] = {}
        self.floor: dict[int, float] = {}  # lower bounds proved by searches stopped at a limit
        self.workspaces = [(LayeredWorkspace(lg), BandFlood(lg)) for _ in range(workers)]
        self.executor = executor
        self.searches = 0
        ends = [(s[0], s[1], int(self.lo[0])), (g[0], g[1], int(self.lo[-1]))]

        def field(j: int) -> np.ndarray:
            return layered_field(
                lg, ends[j], climb_cost=climb, descent_cost=descent, reverse=j == 1
            )

        pool = executor.map if executor is not None else map
        self.fields = tuple(pool(field, range(2)))  # from the start, to the goal

    # -- candidates -> nodes ------------------------------------------------------------
    def nodes(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidates (S, 2 (D - 1)) -> line indices (S, D + 1) with the ends, the levels
        (S, D + 1), and whether each cut is usable (S, D + 1)."""
        S, n = X.shape
        r = n // 2
        k = np.rint(np.clip(X[:, :r], 0.0, 1.0) * (self.m - 1)).astype(np.int64)
        order = np.argsort(k, axis=1, kind="stable")
        k = np.take_along_axis(k, order, axis=1)
        f = np.take_along_axis(np.clip(X[:, r:], 0.0, 1.0), order, axis=1)
        idx = np.hstack([np.zeros((S, 1), np.int64), k, np.full((S, 1), self.m - 1)])
        ok = self.valid[idx]
        lo, hi = self.lo[idx], self.hi[idx]
        frac = np.hstack([np.zeros((S, 1)), f, np.zeros((S, 1))])  # the ends: lowest level
        lev = lo + np.rint(frac * np.maximum(hi - lo, 0)).astype(np.int64)
        return idx, lev, ok

    def _node_ids(self, idx: np.ndarray, lev: np.ndarray) -> np.ndarray:
        return idx * self.span + (lev - self.lo[idx])

    def _slots(self, idx: np.ndarray, lev: np.ndarray) -> np.ndarray:
        """The fields' slots of cut nodes; an unusable cut (whose regions count INFEASIBLE
        anyway) gets the start's, so that no index leaves the fields."""
        ok = self.valid[idx]
        c = self.cuts[np.where(ok, idx, 0)]
        return slot(self.layered, c[..., 0], c[..., 1], np.where(ok, lev, self.lo[0]))

    def _lower_bounds(self, a, ka, b, kb) -> np.ndarray:
        """Lower bounds on region costs: the layered heuristic between the nodes (octile
        metres plus the climb or descent between their levels) and the landmarks' triangle
        inequalities, shaded so rounding never rejects a trial that ties."""
        ca, cb = self.cuts[a], self.cuts[b]
        dx = np.abs(ca[..., 0] - cb[..., 0])
        dy = np.abs(ca[..., 1] - cb[..., 1])
        ax, by, diag = self.mc[0], self.mc[2], self.mc[4]
        lb = np.where(
            dx > dy, np.minimum(dx, dy) * diag + (dx - dy) * ax, dx * diag + (dy - dx) * by
        )
        dk = kb - ka
        lb = lb + np.where(dk > 0, dk * self.mc[8], -dk * self.mc[9])
        f, t = self.fields
        pa, pb = self._slots(a, ka), self._slots(b, kb)
        lb = np.maximum(lb, (f[pb] - f[pa]) * LANDMARK_SHADE)
        lb = np.maximum(lb, (t[pa] - t[pb]) * LANDMARK_SHADE)
        return lb * (1.0 - 1e-9) - 1e-9

    def fitness(self, X: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        """Sum of region costs of each candidate; with ``cutoff``, a candidate whose fitness
        is above ``cutoff[i]`` may get a bound above it instead (see the module docstring)."""
        idx, lev, ok = self.nodes(X)
        ids = self._node_ids(idx, lev)
        keys = ids[:, :-1] * (self.m * self.span) + ids[:, 1:]
        bad = ~(ok[:, :-1] & ok[:, 1:])
        known = self._known(keys, self.memo)
        missing = np.isnan(known) & ~bad
        if cutoff is None:
            self._search(keys[missing], None)
            return np.where(bad, INFEASIBLE, self._known(keys, self.memo)).sum(axis=1)
        lb = np.fmax(
            self._lower_bounds(idx[:, :-1], lev[:, :-1], idx[:, 1:], lev[:, 1:]),
            self._known(keys, self.floor),
        )
        y = np.where(missing, lb, np.where(bad, INFEASIBLE, known))
        # chains of regions (cuts.chain_bounds) with the exact costs from the start and to
        # the goal of each cut node, from the landmark fields
        f, t = self.fields
        p = self._slots(idx, lev)
        ds = np.where(ok, f[p], 0.0) * LANDMARK_SHADE
        dg = np.where(ok, t[p], 0.0) * LANDMARK_SHADE
        return pruned_fitness(
            y, ds, dg, missing, bad, keys, cutoff, self._search,
            lambda k: self._known(k, self.memo),
        )  # fmt: skip

    @staticmethod
    def _known(keys: np.ndarray, table: dict[int, float]) -> np.ndarray:
        flat = [table.get(int(q), np.nan) for q in keys.ravel()]
        return np.array(flat, dtype=float).reshape(keys.shape)

    def _split(self, key: int) -> tuple[tuple[int, int, int], tuple[int, int, int], int, int]:
        """Key -> the two nodes (x, y, k) and their line indices."""
        na, nb = divmod(key, self.m * self.span)
        out = []
        for n in (na, nb):
            i, j = divmod(n, self.span)
            x, y = (int(v) for v in self.cuts[i])
            out.append(((x, y, int(self.lo[i] + j)), i))
        return out[0][0], out[1][0], out[0][1], out[1][1]

    def _keeps_to(self, path: np.ndarray, tmin: float, tmax: float) -> bool:
        """Whether a path's cells, and the two corner cells of each diagonal step, lie in the
        band ``tmin <= tp <= tmax``."""
        pw = self.layered.pw
        x, y = path[:, 0], path[:, 1]
        cells = [(y + 1) * pw + x + 1]
        d = (np.diff(x) != 0) & (np.diff(y) != 0)
        if d.any():
            cells.append((y[:-1][d] + 1) * pw + x[1:][d] + 1)
            cells.append((y[1:][d] + 1) * pw + x[:-1][d] + 1)
        t = self.tp[np.concatenate(cells)]
        return bool(((t >= tmin) & (t <= tmax)).all())

    def _region(self, key: int, limit: float, worker: int):
        """Search one region: (value, stopped, path).

        The whole map is searched first, up to ``limit``: no band costs less than the whole
        map, so a search stopped there proves the region costs more than the limit, and a
        path found that keeps to a band is that band's least-cost path too (a band only takes
        nodes away). Only when it leaves the region's band is the band searched, and, when
        the band holds no path (a column flood says), the next widening: the region's cost
        is that of the first band holding a path (the module docstring). On Monaco (D = 4,
        5 generations) flooding every band first took as much CPU as the searches.
        """
        s, t, ia, ib = self._split(key)
        ws, flood = self.workspaces[worker]
        kw = dict(climb_cost=self.climb, descent_cost=self.descent, landmarks=self.fields,
                  workspace=ws)  # fmt: skip
        whole = layered_astar(self.layered, s, t, limit=limit, **kw)
        if whole.stopped:
            return whole.cost, True, whole.path
        lo = min(self.t[ia], self.t[ib]) - self.overlap
        hi = max(self.t[ia], self.t[ib]) + self.overlap
        for widen in (0.0, *WIDENINGS):
            tmin, tmax = lo - widen, hi + widen
            if self._keeps_to(whole.path, tmin, tmax):
                break
            if flood.connected(s[:2], t[:2], self.tp, tmin, tmax):
                r = layered_astar(self.layered, s, t, band=(self.tp, tmin, tmax), limit=limit, **kw)
                return r.cost, r.stopped, r.path
        return whole.cost, False, whole.path

    def _search(self, keys: np.ndarray, limits: np.ndarray | None):
        """Search the regions ``keys`` (each distinct one once, up to the largest of its
        limits), over the worker threads; exact costs to the memo, bounds to the floor."""
        todo, inverse = np.unique(keys, return_inverse=True)
        inverse = inverse.ravel()
        if not len(todo):
            return np.empty(0), np.zeros(0, dtype=bool)
        lim = np.full(len(todo), math.inf)
        if limits is not None:
            lim = np.full(len(todo), -np.inf)
            np.maximum.at(lim, inverse, limits)
        n = len(self.workspaces)

        def run(w: int):
            return [
                self._region(int(todo[i]), float(lim[i]), w)[:2] for i in range(w, len(todo), n)
            ]

        if self.executor is not None:
            parts = list(self.executor.map(run, range(n)))
        else:
            parts = [run(0)]
        values = np.empty(len(todo))
        stopped = np.zeros(len(todo), dtype=bool)
        for w, part in enumerate(parts):
            for j, (v, st) in enumerate(part):
                values[w + j * n] = v
                stopped[w + j * n] = st
        self.searches += len(todo)
        for key, v, st in zip(todo.tolist(), values.tolist(), stopped.tolist(), strict=True):
            if st:
                self.floor[key] = max(v, self.floor.get(key, -math.inf))
            else:
                self.memo[key] = min(v, INFEASIBLE)
        return values[inverse], stopped[inverse]

    def path(self, x: np.ndarray) -> np.ndarray | None:
        """The best candidate's joined path (N, 3) of (x, y, k), None when a cut is unusable."""
        idx, lev, ok = self.nodes(x[None, :])
        if not ok.all():
            return None
        ids = self._node_ids(idx, lev)[0]
        parts = []
        for a, b in zip(ids[:-1].tolist(), ids[1:].tolist(), strict=True):
            key = a * (self.m * self.span) + b
            if a == b:
                parts.append(np.array([self._split(key)[0]], dtype=np.int64))
                continue
            self.searches += 1
            parts.append(self._region(key, math.inf, 0)[2])
        joined = np.concatenate([parts[0]] + [p[1:] for p in parts[1:]])
        return remove_loops(joined)  # (x, y, k) nodes: a loop is a node visited twice


def plan_ade_layered(
    problem: Problem,
    opts,
    gen: np.random.Generator,
    done: Callable[..., PlanResult],
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> PlanResult:
    """ADE over the altitude levels of ``problem`` (its grid has an ``agl`` band), D >= 2 and
    start != goal; ``done`` makes the result (:func:`~uavpath.planners.common.opening`)."""
    regions = opts.regions
    lg = problem.layered
    (sx, sy), (gx, gy) = problem.start, problem.goal
    labels = column_components(lg)  # before the fields and workspaces: a NO_PATH costs little
    if labels[sy, sx] == 0 or labels[sy, sx] != labels[gy, gx]:
        return done(
            PlanStatus.NO_PATH,
            None,
            message=f"no path from {problem.start} to {problem.goal} between the "
            "altitudes allowed above the ground: they are not connected",
        )
    with worker_pool(workers, always=True) as executor:  # the main thread only waits
        reg = _LayeredRegions(problem, opts.overlap, workers, executor, labels)
        n = 2 * (regions - 1)
        res = run_de(reg.fitness, n, 0.0, 1.0, opts, gen, progress, cutoffs=opts.prune)
        path = reg.path(res.x)
    stats = run_stats(res, reg.searches)
    if path is None or res.fun >= INFEASIBLE:
        return unplaced(done, stats, regions, "column")
    cost = layered_path_cost(lg, path, climb_cost=reg.climb, descent_cost=reg.descent)
    return done(
        PlanStatus.EXACT,
        path[:, :2],
        **stats,
        cost=cost,
        altitudes=path[:, 2] * lg.level_step_m,
        message=f"best of {res.nit} generations over altitude levels: fitness {res.fun:.3f} m "
        f"(level metres plus {reg.climb:g} per metre up and {reg.descent:g} per metre down), "
        f"{reg.searches} region searches",
    )
