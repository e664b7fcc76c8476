"""ADE's fitness bounds: the chains of regions and the limited searches never change a
decision DE makes (the run-level check is test_planners' pruning test)."""

import numpy as np

from uavpath.planners import Problem
from uavpath.planners.ade import INFEASIBLE, _Regions
from uavpath.planners.cuts import chain_bounds


def test_chain_bounds_are_the_largest_chains_by_brute_force():
    rng = np.random.default_rng(3)
    S, R = 30, 5
    y = rng.uniform(0, 10, (S, R))
    ds = rng.uniform(0, 20, (S, R + 1))
    dg = rng.uniform(0, 20, (S, R + 1))
    bound, through = chain_bounds(ds, dg, y)
    for t in range(S):
        chains = {
            (j, k): ds[t, j] + y[t, j:k].sum() + dg[t, k]
            for j in range(R + 1)
            for k in range(j, R + 1)
        }
        assert np.isclose(bound[t], max(chains.values()), rtol=1e-12)
        for r in range(R):
            best = max(c for (j, k), c in chains.items() if j <= r < k) - y[t, r]
            assert np.isclose(through[t, r], best, rtol=1e-12)


def test_fitness_with_cutoffs_is_exact_or_above_the_cutoff(city_deg, city_endpoints):
    # What DE needs from a cutoff: the exact fitness where it is at most the cutoff (the
    # trial may win), and some value above the cutoff where it is above (it loses anyway).
    s, g = city_endpoints
    problem = Problem(city_deg, s, g)
    rng = np.random.default_rng(0)
    X = rng.random((200, 5))
    full = _Regions(problem, 32.0, 1, None)
    exact = full.fitness(X)
    cutoffs = exact * rng.uniform(0.98, 1.02, len(X))
    cutoffs[::7] = exact[::7]  # ties: a trial equal to its parent wins
    reg = _Regions(problem, 32.0, 1, None)
    got = np.concatenate(
        [reg.fitness(X[i : i + 40], cutoffs[i : i + 40]) for i in range(0, 200, 40)]
    )
    win = exact <= cutoffs
    assert win.any() and (~win).any()
    assert np.array_equal(got[win], exact[win])
    assert np.all(got[~win] > cutoffs[~win])
    # both shortcuts were taken: searches stopped at their limit, and regions never searched
    assert np.isfinite(reg.floor.dense).any()
    assert np.isfinite(reg.memo.dense).sum() < np.isfinite(full.memo.dense).sum()
    assert np.all(exact < INFEASIBLE)


def test_one_region_is_the_a_star_planner(city_deg, city_endpoints):
    # D = 1 once ran a copy of plan_astar with other messages; now it runs the A* planner's
    # search: the same path, cost and expansions, on uniform and weighted grids, and the
    # same reason when there is no path.
    from uavpath.planners import plan
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    y, x = np.indices(city_deg.shape)
    weighted = city_deg.with_cost(1.0 + (x % 3))
    for grid in (city_deg, weighted):
        problem = Problem(grid, *city_endpoints)
        a = plan(problem, "astar")
        d1 = plan(problem, "ade", regions=1, rng=3)
        assert np.array_equal(a.path, d1.path) and a.path.size
        assert (d1.cost, d1.expanded, d1.searches, d1.status) == (
            a.cost,
            a.expanded,
            a.searches,
            a.status,
        )
        assert d1.message == f"one region, A*: {a.message}" and list(d1.history) == [a.cost]
        assert d1.seed == 3 and d1.algorithm == "ade"
    b = np.zeros((5, 5), bool)
    b[:, 2] = True
    walled = Problem(Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0)), (0, 0), (4, 4))
    a, d1 = plan(walled, "astar"), plan(walled, "ade", regions=1)
    assert a.status == d1.status == "no_path" and d1.message == f"one region, A*: {a.message}"
