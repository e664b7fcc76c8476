"""ADE: the hybrid of differential evolution and A* (the paper's section 3.4).

The paper leaves several choices open; uavpath makes them as follows.

Design variables
    ``D - 1`` cut positions, each a fraction in [0, 1] of the straight start-goal line, sorted
    before use. The line is the 8-connected digital segment from start to goal
    (:func:`~uavpath.planners.common.line_cells`), ``M`` cells long; fraction ``f`` picks
    line cell ``round(f (M - 1))``. So cuts live on the line's grid cells, as in section 3.2.
Blocked cuts
    A line cell that is occupied, or not connected to the start, is replaced by the first
    usable cell met walking out along the perpendicular to the line through it, sampled
    every 1/4 cell on both sides to the grid's edge (each sample rounded half up to a cell;
    at each distance the left side of the start -> goal direction is tried first). On a
    diagonal line the left side so wins a tie in distance; on a line along an axis, rounding
    half up reaches the +x/+y neighbour a quarter cell before the -x/-y one, so going west or
    south the right-hand neighbour is met first. A line cell with no usable cell on its
    perpendicular makes any candidate that picks it infeasible (fitness ``INFEASIBLE``; the
    result is ``NOT_FOUND`` when the best candidate does). This table is computed once per
    plan.
Regions
    Region ``i`` joins cut ``i`` to cut ``i + 1`` (start and goal at the ends). With ``t`` the
    distance along the line from the start, it is the band of the map between the
    perpendiculars through its two end cells, widened by ``overlap`` cells on each side:
    ``min(t_a, t_b) - overlap <= t <= max(t_a, t_b) + overlap``. A* from one end cell to the
    other runs inside it (cells outside the band count as blocked, corners included). When no
    path exists inside the band, the band is widened by 64, then 512, then 4096 cells on each
    side, and only then is the whole map searched (cuts are connected to the start, so that
    succeeds); the region's cost is the shortest path in the first of these bands that holds
    one (a breadth-first flood tells which one that is, so that no search runs in a band
    without a path). (Searching the whole map at once, as uavpath first did, took 80 % of
    the search time for 15 % of the regions on the dense coastal city.) Region searches use
    plain A* for short regions and jump point search for long ones
    (:mod:`uavpath.search.regions`); both return the optimal cost in their band. With the
    landmarks below, a region is first searched on the whole map, and its band only when
    that shortest path leaves the band: a path that keeps to the band (corners included) is
    the band's shortest too, so the cost is the same and the work less (on the dense city
    99.6 % of the whole-map paths kept to their band, and a band test at every cell a JPS
    scan passes made band searches about twice as slow). That whole-map search is, for a
    jump point search, first a corridor search for a path costing at most the landmarks'
    lower bound, then, when there is none, the plain search (:mod:`uavpath.search.regions`):
    on the dense city 92 % of the regions cost exactly that bound, and their plain searches
    were 64 % of the search time (D = 4). The cost is the same optimum either way.
Landmarks
    Two exact cost fields over the whole map, from the start and from the goal (built once
    per :class:`~uavpath.planners.problem.Problem`, in two threads), give every region search
    the lower bound ``|field[cell] - field[end]|`` besides the octile distance (A* with
    landmarks, ALT). It is consistent, so each search stays exact and closes no cell twice,
    and it is tight along the start-goal corridor where the regions lie: on the dense city it
    cut a region search's median expansions about 3-fold. The same fields bound a trial's
    unknown regions when pruning (below). Not built above 50 M cells (16 bytes a cell).
Fitness
    The sum of the regions' A* costs (section 3.3). DE keeps a trial only when it is no
    worse than its parent, so a trial's searches need not go further than that decision
    needs (the run is the same, which a test checks). A trial's fitness is bounded below by
    chains of its regions (:func:`~.cuts.chain_bounds`: known region costs, lower bounds
    on the others from the octile distance, the landmarks and earlier stopped searches, and the
    cost of reaching a cut, at least its distance from the start). A trial whose bound
    exceeds its parent's fitness is rejected without its searches. The others search their
    unknown regions, each up to the limit at which a chain through it would exceed the
    parent's fitness: the whole-map search stops there (no band costs less than the whole
    map), the trial is rejected, and the bound proved is kept for later trials. (Searching
    one region per trial and round, so that each result tightens the others' limits, was
    measured slower: 0.27 s against 0.18 s on the sample city, D = 4, and no gain on the
    dense city.) Region costs are memoised by their end
    cells, since the band is a function of them; a generation's candidates are evaluated as
    one batch whose unseen regions are split over ``workers`` threads (numba ``nogil``).
The path
    The best candidate's region paths are recomputed with their cells (in parallel), joined
    with each joint cell kept once, and any loop (a cell visited twice) is cut out. Every step
    is a step of a region path, so the joined path is 8-connected and cuts no corner. Its
    ``cost`` can be below the fitness when a loop was cut.
Cost layers
    On a grid with a cost layer every region search is the weighted A* (jump point search
    holds for uniform costs only), the landmarks are weighted cost fields, and the fitness
    is the sum of the weighted region costs; the octile distance stays a lower bound since
    every factor is >= 1. Nothing else changes.
``D = 1``
    One region: plain A* on the whole map, no DE run.
Over altitude levels
    On a grid over a terrain with an ``agl`` band, a cut is also given a level and each
    region is solved by the layered search: :mod:`uavpath.planners.ade_layered`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from ..options import DEFAULT_OVERLAP, MAX_REGIONS, ADEOptions, AStarOptions
from ..pool import worker_pool
from ..result import PlanResult, PlanStatus
from ..search.core import LANDMARK_SHADE, Workspace, projection
from ..search.lines import line_cells
from ..search.regions import region_bounds, region_path
from .ade_layered import plan_ade_layered
from .astar import solve
from .common import make_rng, opening, remove_loops
from .cuts import INFEASIBLE, pruned_fitness, resolve_cuts, run_stats, unplaced
from .evolution import run_de
from .problem import Problem

__all__ = ["plan_ade", "DEFAULT_OVERLAP", "INFEASIBLE", "MAX_REGIONS"]


class _Memo:
    """Region costs by key ``a * m + b`` (line indices of the two ends); NaN when unknown.

    A dense array while it stays small (m^2 <= 4M entries, 32 MB), else a dict.
    """

    def __init__(self, m: int):
        self.dense = np.full(m * m, np.nan) if m * m <= 4_000_000 else None
        self.table: dict[int, float] = {}

    def get(self, keys: np.ndarray) -> np.ndarray:
        if self.dense is not None:
            return self.dense[keys]
        flat = [self.table.get(int(k), np.nan) for k in keys.ravel()]
        return np.array(flat, dtype=float).reshape(keys.shape)

    def set(self, keys: np.ndarray, values: np.ndarray) -> None:
        if self.dense is not None:
            self.dense[keys] = values
        else:
            self.table.update(zip(keys.tolist(), values.tolist(), strict=True))


class _Regions:
    """The line, its resolved cuts, the memo of region costs and the batch evaluator."""

    def __init__(self, problem: Problem, overlap: float, workers: int, executor):
        grid, labels = problem.grid, problem.labels
        s, g = problem.start, problem.goal
        self.prepared = problem.prepared
        self.pw = self.prepared.pw
        self.lm = problem.landmarks  # None on grids too large for the two fields
        self.line = line_cells(float(s[0]), float(s[1]), float(g[0]), float(g[1]))
        self.m = len(self.line)
        dx, dy = g[0] - s[0], g[1] - s[1]
        norm = math.hypot(dx, dy)
        self.ux, self.uy = dx / norm, dy / norm
        self.cuts = resolve_cuts(
            grid.occupied, labels, labels[s[1], s[0]], self.line, -self.uy, self.ux, 0.25
        )
        self.cuts[0] = s
        self.cuts[-1] = g
        self.valid = self.cuts[:, 0] >= 0
        self.t = (self.cuts[:, 0] - s[0]) * self.ux + (self.cuts[:, 1] - s[1]) * self.uy
        self.overlap = overlap
        self.tp = projection(grid.shape, s, (self.ux, self.uy))  # distance along the line
        self.memo = _Memo(self.m)
        self.floor = _Memo(self.m)  # lower bounds proved by searches stopped at a limit
        self.workspaces = [Workspace(grid.shape) for _ in range(workers)]
        self.executor = executor
        self.searches = 0

    def indices(self, X: np.ndarray) -> np.ndarray:
        """Candidates (S, D-1) of fractions -> sorted line indices (S, D+1) with the ends."""
        k = np.rint(np.clip(X, 0.0, 1.0) * (self.m - 1)).astype(np.int64)
        k.sort(axis=1)
        S = len(X)
        return np.hstack([np.zeros((S, 1), np.int64), k, np.full((S, 1), self.m - 1)])

    def _band(self, a: int, b: int) -> tuple[float, float]:
        lo = min(self.t[a], self.t[b]) - self.overlap
        hi = max(self.t[a], self.t[b]) + self.overlap
        return lo, hi

    def fitness(self, X: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        """Sum of region costs of each candidate (row of fractions).

        With ``cutoff``, a candidate whose true fitness is above ``cutoff[i]`` may get a
        lower bound above ``cutoff[i]`` instead (DE will reject it whatever its true cost;
        see :func:`~uavpath.planners.evolution.run_de`): its chain bound
        (:func:`~.cuts.chain_bounds`) when that already exceeds the cutoff, without searches; else
        its unknown regions are searched, each up to the cost at which a chain through it
        would exceed the cutoff, and a search stopped there proves the candidate loses.
        """
        idx = self.indices(X)
        a, b = idx[:, :-1], idx[:, 1:]
        keys = a * self.m + b
        bad = ~(self.valid[a] & self.valid[b])
        known = self.memo.get(keys)
        missing = np.isnan(known) & ~bad
        if cutoff is None:
            self._search(keys[missing])
            return np.where(bad, INFEASIBLE, self.memo.get(keys)).sum(axis=1)
        lb = self._lower_bounds(a, b, keys)
        y = np.where(missing, lb, np.where(bad, INFEASIBLE, known))
        ds, dg = self._ends(idx)
        return pruned_fitness(y, ds, dg, missing, bad, keys, cutoff, self._search, self.memo.get)

    def _search(self, keys: np.ndarray, limits: np.ndarray | None = None):
        """Search the regions ``keys`` (each distinct one once), up to ``limits`` when given.

        Exact costs go to the memo, the bounds of stopped searches to the floor. Returns,
        per entry of ``keys``, the value found and whether it is only a bound.
        """
        todo, inverse = np.unique(keys, return_inverse=True)
        inverse = inverse.ravel()
        if not len(todo):
            return np.empty(0), np.zeros(0, dtype=bool)
        ka, kb = todo // self.m, todo % self.m
        q = np.column_stack([self.cuts[ka], self.cuts[kb]])
        lo = np.minimum(self.t[ka], self.t[kb]) - self.overlap
        hi = np.maximum(self.t[ka], self.t[kb]) + self.overlap
        lim = None
        if limits is not None:  # a region shared by candidates: the largest limit serves all
            lim = np.full(len(todo), -np.inf)
            np.maximum.at(lim, inverse, limits)
        values, stopped = region_bounds(
            self.prepared, self.tp, q, lo, hi, lim, self.workspaces, self.executor,
            landmarks=self.lm,
        )  # fmt: skip
        self.searches += len(todo)
        self.memo.set(todo[~stopped], np.minimum(values[~stopped], INFEASIBLE))
        self.floor.set(todo[stopped], values[stopped])
        return values[inverse], stopped[inverse]

    def _ends(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The costs from the start and to the goal of the cuts at line indices ``idx``
        (:func:`~.cuts.chain_bounds`' ``ds``, ``dg``), from the landmarks, shaded."""
        if self.lm is None:  # no fields: only the plain sum (ds, dg = 0 make it the largest)
            return np.zeros(idx.shape), np.zeros(idx.shape)
        c = self.cuts[idx]
        p = (c[..., 1] + 1) * self.pw + c[..., 0] + 1
        ok = self.valid[idx]  # a cut with no usable cell: its regions are INFEASIBLE in y
        ds = np.where(ok, self.lm[0][p], 0.0) * LANDMARK_SHADE
        dg = np.where(ok, self.lm[1][p], 0.0) * LANDMARK_SHADE
        return ds, dg

    def _lower_bounds(self, a: np.ndarray, b: np.ndarray, keys: np.ndarray) -> np.ndarray:
        """Lower bounds on the region costs: octile distance, the landmarks' triangle
        inequality and what stopped searches proved, whichever is largest."""
        ca, cb = self.cuts[a], self.cuts[b]
        dx = np.abs(ca[..., 0] - cb[..., 0])
        dy = np.abs(ca[..., 1] - cb[..., 1])
        lb = np.maximum(dx, dy) + (math.sqrt(2.0) - 1.0) * np.minimum(dx, dy)
        if self.lm is not None:  # the triangle inequality on the start and goal fields
            pa = (ca[..., 1] + 1) * self.pw + ca[..., 0] + 1
            pb = (cb[..., 1] + 1) * self.pw + cb[..., 0] + 1
            for field in self.lm:
                lb = np.maximum(lb, np.abs(field[pa] - field[pb]) * LANDMARK_SHADE)
        lb = np.fmax(lb, self.floor.get(keys))
        # A path's cost is summed step by step, the bound in one go: on a straight free
        # run they are equal but may round apart, and a trial that ties its parent is
        # accepted (<=). Shade the bound so that rounding never rejects such a trial.
        return lb * (1.0 - 1e-9) - 1e-9

    def path(self, x: np.ndarray):
        idx = self.indices(x[None, :])[0]
        pairs = [(int(idx[i]), int(idx[i + 1])) for i in range(len(idx) - 1)]
        if not all(self.valid[a] and self.valid[b] for a, b in pairs):
            return None, 0
        self.searches += sum(a != b for a, b in pairs)

        def solve(j):
            a, b = pairs[j]
            if a == b:
                return np.array([self.cuts[a]], np.int64), 0
            lo, hi = self._band(a, b)
            ws = self.workspaces[j % len(self.workspaces)]
            _, p, e = region_path(
                self.prepared, self.tp, self.cuts[a], self.cuts[b], lo, hi, ws, landmarks=self.lm
            )
            return p, e

        if self.executor is not None:
            # one workspace per thread: run in rounds of len(workspaces) regions
            parts = []
            n = len(self.workspaces)
            for r in range(0, len(pairs), n):
                parts += list(self.executor.map(solve, range(r, min(r + n, len(pairs)))))
        else:
            parts = [solve(j) for j in range(len(pairs))]
        if any(p is None for p, _ in parts):
            return None, sum(e for _, e in parts)
        joined = np.concatenate([parts[0][0]] + [p[1:] for p, _ in parts[1:]])
        return remove_loops(joined), sum(e for _, e in parts)


def plan_ade(
    problem: Problem,
    options: ADEOptions | None = None,
    *,
    rng=None,
    progress: Callable[[int, int], None] | None = None,
) -> PlanResult:
    """Plan with ADE (DE picks cuts on the start-goal line, A* solves each region).

    Parameters
    ----------
    problem : Problem
    options : ADEOptions, optional
        ``regions`` (D), ``overlap``, the DE control parameters (defaults: the paper's) and
        the runtime settings ``workers`` and ``prune``, which never change the result.
    rng : None, int or numpy Generator
    progress : callable, optional
        ``progress(generation, total)`` after each generation.

    Returns
    -------
    PlanResult
        ``EXACT`` with the best candidate's joined path; ``NO_PATH`` when start and goal are
        not connected; ``NOT_FOUND`` when they are but the best candidate puts a cut on a line
        cell with no usable cell on its perpendicular. ``searches`` counts the region searches.
        With one region (or start = goal) the result is the A* planner's (its default
        search), its history that one cost.
    """
    t0 = time.perf_counter()
    opts = options if options is not None else ADEOptions()
    workers = opts.workers if opts.workers is not None else min(os.cpu_count() or 1, 8)
    gen, seed = make_rng(rng)
    regions = opts.regions
    params = {"regions": 1} if regions == 1 else opts.as_dict()
    done, invalid = opening(problem, "ade", t0=t0, seed=seed, params=params)
    if invalid is not None:
        return invalid
    s, g = problem.start, problem.goal
    if regions == 1 or s == g:
        # one region is the whole map: the A* planner's search, with its default (JPS)
        search = AStarOptions().search
        return solve(problem, search, done, note="one region, A*: ", history=True)
    if problem.grid.options.agl is not None and problem.grid.envelope is not None:
        return plan_ade_layered(problem, opts, gen, done, workers, progress)
    if not problem.connected:
        return done(
            PlanStatus.NO_PATH,
            None,
            message=f"no collision-free path from {s} to {g}: they are not connected",
        )
    with worker_pool(workers, always=True) as executor:  # the main thread only waits
        reg = _Regions(problem, opts.overlap, workers, executor)
        res = run_de(reg.fitness, regions - 1, 0.0, 1.0, opts, gen, progress, cutoffs=opts.prune)
        path, expanded = reg.path(res.x)
    stats = run_stats(res, reg.searches)
    if path is None or res.fun >= INFEASIBLE:
        return unplaced(done, stats, regions, "cell")
    return done(
        PlanStatus.EXACT,
        path,
        **stats,
        expanded=expanded,
        message=f"best of {res.nit} generations: fitness {res.fun:.3f} cells, "
        f"{reg.searches} region searches",
    )
