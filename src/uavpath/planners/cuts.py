"""What ADE over the flat grid and over altitude levels share: where the cuts stand (each line
cell's usable cell on the line's perpendicular) and the chain bounds on a candidate's fitness.

Shared by ADE over the flat grid (:mod:`uavpath.planners.ade`, whose docstring states the rule)
and over altitude levels (:mod:`uavpath.planners.ade_layered`, where a usable cell is a column
with a valid level, connected to the start's column).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..result import PlanResult, PlanStatus

__all__ = ["INFEASIBLE", "chain_bounds", "pruned_fitness", "resolve_cuts", "run_stats", "unplaced"]

#: Fitness of a candidate whose cuts cannot all be placed (finite, so DE can rank it).
INFEASIBLE = 1e12


@njit(cache=True, nogil=True)
def resolve_cuts(occupied, labels, start_label, line, nx, ny, step):
    """For each line cell, the usable cell nearest to it on the line's perpendicular.

    Parameters
    ----------
    occupied : bool array (h, w)
        Cells no cut may stand on.
    labels : int array (h, w)
        Connected-component labels; a usable cell has ``start_label``.
    start_label : int
    line : int64 array (m, 2)
        The line's cells (x, y), start to goal.
    nx, ny : float
        The unit normal of the line (its left side, going from start to goal).
    step : float
        Sampling step along the normal, cells.

    Returns
    -------
    int64 array (m, 2)
        The usable cell for each line cell, ``(-1, -1)`` where its perpendicular has none.
    """
    h, w = occupied.shape
    m = line.shape[0]
    out = np.full((m, 2), -1, dtype=np.int64)
    reach = (w + h) / step + 2
    for i in range(m):
        x0 = line[i, 0]
        y0 = line[i, 1]
        if not occupied[y0, x0] and labels[y0, x0] == start_label:
            out[i, 0] = x0
            out[i, 1] = y0
            continue
        k = 1
        alive = True
        while alive and k <= reach:
            alive = False
            for side in (1.0, -1.0):
                d = side * k * step
                x = int(np.floor(x0 + d * nx + 0.5))
                y = int(np.floor(y0 + d * ny + 0.5))
                if 0 <= x < w and 0 <= y < h:
                    alive = True
                    if not occupied[y, x] and labels[y, x] == start_label:
                        out[i, 0] = x
                        out[i, 1] = y
                        break
            if out[i, 0] >= 0:
                break
            k += 1
    return out


@njit(cache=True, nogil=True)
def chain_bounds(ds, dg, y):
    """Lower bounds on candidates' fitness from chains of their regions.

    ``y`` (S, R): each region's cost, or a lower bound on it; ``ds``, ``dg`` (S, R + 1): the
    exact costs from the start and to the goal of each cut (ends included). The regions
    ``j .. k - 1`` form a path from cut ``j`` to cut ``k``, the regions before ``j`` one
    from the start to cut ``j`` (so they cost at least ``ds[j]``) and those from ``k`` on
    one from cut ``k`` to the goal, so the fitness is at least
    ``chain(j, k) = ds[j] + y[j] + ... + y[k - 1] + dg[k]`` for every ``j <= k``. It is the
    plain sum of ``y`` for ``j = 0, k = R``, and the cut's detour ``ds[j] + dg[j]`` for
    ``j = k``. Returns ``bound`` (S,), the largest chain, and ``through`` (S, R), for each
    region the largest chain holding it, less the region's ``y``.
    """
    S, R = y.shape
    bound = np.empty(S)
    through = np.full((S, R), -np.inf)
    for t in range(S):
        best = -np.inf
        for j in range(R + 1):
            v = ds[t, j] + dg[t, j]
            if v > best:
                best = v
        for j in range(R):
            run = ds[t, j]
            for k in range(j + 1, R + 1):
                run += y[t, k - 1]
                c = run + dg[t, k]
                if c > best:
                    best = c
                for r in range(j, k):
                    if c - y[t, r] > through[t, r]:
                        through[t, r] = c - y[t, r]
        bound[t] = best
    return bound, through


def run_stats(res, searches: int) -> dict:
    """What an ADE result reports of its DE run (a :class:`~.evolution.DEResult`)."""
    return {
        "evaluations": res.nfev,
        "generations": res.nit,
        "history": res.history,
        "searches": searches,
    }


def unplaced(done, stats: dict, regions: int, what: str) -> PlanResult:
    """The ``NOT_FOUND`` result of an ADE run whose best candidate puts a cut where no
    ``what`` ("cell", "column") is usable; ``done`` makes it (:func:`~.common.opening`)."""
    return done(
        PlanStatus.NOT_FOUND,
        None,
        **stats,
        message=f"ADE's best placement of the {regions - 1} cuts after {stats['generations']} "
        f"generations puts one where no {what} is usable (start and goal are connected: "
        "raise iterations or pop, or lower regions)",
    )


def pruned_fitness(y, ds, dg, missing, bad, keys, cutoff, search, exact) -> np.ndarray:
    """A batch's fitness under DE's cutoffs, as both ADEs compute it.

    ``y`` (S, R): each region's cost, or a lower bound where ``missing``; ``ds``, ``dg``
    (S, R + 1): the (shaded) costs from the start and to the goal of each cut, 0 where
    unknown; ``bad`` (S, R): regions touching an unusable cut; ``keys`` (S, R): the regions'
    memo keys; ``search(keys, limits) -> (values, stopped)`` searches regions up to limits;
    ``exact(keys)`` gives the memo's costs. A candidate whose chain bound
    (:func:`chain_bounds`) exceeds its cutoff gets that bound without searches; the others
    search their missing regions, each up to the cost at which a chain through it would
    exceed the cutoff, and one stopped there proves its candidate loses.
    """
    bound, through = chain_bounds(
        np.ascontiguousarray(ds), np.ascontiguousarray(dg), np.ascontiguousarray(y)
    )
    bound = bound * (1.0 - 1e-9) - 1e-9  # shaded against rounding like the region bounds
    hopeless = bound > cutoff
    rows, cols = np.nonzero(missing & ~hopeless[:, None])
    # Region r may cost up to ``cutoff - through[r]`` before a chain through it exceeds the
    # cutoff; past that its search may stop. (Inflated by a relative 1e-9: a larger limit
    # only costs time, a smaller one could be wrong.)
    limit = cutoff[rows] - through[rows, cols]
    values, stopped = search(keys[rows, cols], limit + 1e-9 * np.abs(limit) + 1e-9)
    region = np.where(bad, INFEASIBLE, exact(keys))
    region[rows[stopped], cols[stopped]] = values[stopped]  # lower bounds
    total = region.sum(axis=1)
    lost = np.zeros(len(y), dtype=bool)
    lost[rows[stopped]] = True
    # proven above the cutoff; keep the value so even where a float sum rounds down
    total[lost] = np.maximum(total[lost], np.nextafter(cutoff[lost], np.inf))
    total[hopeless] = bound[hopeless]
    return total
