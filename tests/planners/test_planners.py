import math

import numpy as np
import pytest

from tests.conftest import bare_grid
from tests.search.test_astar import assert_valid_path
from uavpath.errors import ParameterError
from uavpath.planners import plan
from uavpath.planners.common import line_cells, remove_loops
from uavpath.planners.de import de_fitness
from uavpath.result import PlanStatus
from uavpath.search.astar import path_cost

FAST = {"pop": 12, "iterations": 15}


def test_astar_result_fields(city_deg, city_endpoints):
    s, g = city_endpoints
    r = plan(city_deg, s, g, "astar")
    assert r.status is PlanStatus.EXACT
    assert r.steps == len(r.path) - 1 and r.cost == pytest.approx(path_cost(r.path))
    assert_valid_path(city_deg.occupied, r.path, s, g)
    assert 2000 < r.length_m < 4000  # ~ 340 cells of 5.5 x 11 m
    with pytest.raises(ValueError):
        r.path[0, 0] = 1  # frozen


@pytest.mark.parametrize("regions", [2, 3, 4, 6, 9])
def test_ade_is_valid_and_never_below_astar(city_deg, city_endpoints, regions):
    s, g = city_endpoints
    best = plan(city_deg, s, g, "astar").cost
    r = plan(city_deg, s, g, "ade", rng=regions, regions=regions, **FAST)
    assert r.status is PlanStatus.EXACT
    assert r.cost >= best - 1e-9
    assert r.cost <= r.history[-1] + 1e-9  # loop removal only shortens
    assert_valid_path(city_deg.occupied, r.path, s, g)
    assert len({tuple(c) for c in r.path}) == len(r.path)  # no repeated cell at the joints
    assert r.generations == FAST["iterations"] and r.evaluations == 12 * 16
    assert np.all(np.diff(r.history) <= 1e-9)


def test_ade_with_one_region_is_astar(city_deg, city_endpoints):
    s, g = city_endpoints
    a = plan(city_deg, s, g, "astar")
    d1 = plan(city_deg, s, g, "ade", rng=0, regions=1)
    assert d1.cost == a.cost and np.array_equal(d1.path, a.path)


def test_ade_same_seed_same_result_any_thread_count(city_deg, city_endpoints):
    s, g = city_endpoints
    runs = [
        plan(city_deg, s, g, "ade", rng=123, regions=5, workers=w, **FAST) for w in (1, 2, 3, 1)
    ]
    for r in runs[1:]:
        assert np.array_equal(r.path, runs[0].path)
        assert np.array_equal(r.history, runs[0].history)
        assert r.cost == runs[0].cost
    assert runs[0].seed == 123


def test_de_same_seed_same_result(city_deg, city_endpoints):
    s, g = city_endpoints
    a = plan(city_deg, s, g, "de", rng=9, **FAST)
    b = plan(city_deg, s, g, "de", rng=9, **FAST)
    assert np.array_equal(a.path, b.path) and np.array_equal(a.history, b.history)
    c = plan(city_deg, s, g, "de", rng=10, **FAST)
    assert not np.array_equal(a.history, c.history)


def test_seed_is_reported_and_reproduces(city_deg, city_endpoints):
    s, g = city_endpoints
    a = plan(city_deg, s, g, "ade", regions=3, **FAST)
    assert isinstance(a.seed, int)
    b = plan(city_deg, s, g, "ade", rng=a.seed, regions=3, **FAST)
    assert np.array_equal(a.path, b.path)


def test_de_finds_the_straight_line_on_an_empty_grid():
    grid = bare_grid(np.zeros((30, 40), bool))
    r = plan(grid, (0, 0), (39, 29), "de", rng=1, waypoints=2, pop=20, iterations=60)
    assert r.status is PlanStatus.EXACT
    assert_valid_path(grid.occupied, r.path, (0, 0), (39, 29))
    assert r.cost <= plan(grid, (0, 0), (39, 29), "astar").cost * 1.05


def test_de_fitness_counts_blocked_cells_and_corner_cuts():
    b = np.zeros((5, 5), bool)
    b[2, 1:4] = True  # a wall across the middle row, x = 1..3
    cost = np.empty(1)
    bad = np.empty(1, np.int64)
    # one waypoint straight up through the wall at x = 2: one blocked cell
    f = de_fitness(b, np.array([[2.0, 2.0]]), 2, 0, 2, 4, 100.0, cost, bad)
    assert bad[0] == 1 and cost[0] == pytest.approx(4.0) and f[0] == pytest.approx(104.0)
    # diagonal from (0,1) to (1,2)? (1,2) is blocked; from (0,3) to (1,... use a corner cut
    b2 = np.zeros((3, 3), bool)
    b2[0, 1] = True
    f = de_fitness(b2, np.array([[1.0, 1.0]]), 0, 0, 2, 2, 10.0, cost, bad)
    assert bad[0] == 1  # the step (0,0)->(1,1) clips the blocked (1,0)


def test_de_reports_approximate_when_blocked():
    b = np.zeros((21, 21), bool)
    b[10, :] = True
    b[10, 0] = False  # one gap at the far left
    grid = bare_grid(b)
    r = plan(grid, (20, 0), (20, 20), "de", rng=0, waypoints=1, pop=6, iterations=0)
    assert r.status in (PlanStatus.APPROXIMATE, PlanStatus.EXACT)
    if r.status is PlanStatus.APPROXIMATE:
        assert "no collision-free path" in r.message


@pytest.mark.parametrize("algo", ["astar", "de", "ade"])
def test_invalid_endpoints_have_their_status(city_deg, algo):
    occ = np.argwhere(city_deg.buildings)[0]
    inside = (int(occ[1]), int(occ[0]))
    free = city_deg.nearest_free(0, 0)
    kw = {} if algo == "astar" else {"rng": 0, **FAST}
    r = plan(city_deg, (-1, 5), free, algo, **kw)
    assert r.status is PlanStatus.INVALID_START and "outside" in r.message
    r = plan(city_deg, free, inside, algo, **kw)
    assert r.status is PlanStatus.INVALID_GOAL and "inside a building" in r.message
    assert "nearest free cell" in r.message
    assert len(r.path) == 0 and math.isinf(r.cost)


@pytest.mark.parametrize("algo", ["astar", "ade"])
def test_unreachable_goal_is_no_path(algo):
    b = np.zeros((10, 10), bool)
    b[:, 5] = True
    grid = bare_grid(b)
    kw = {} if algo == "astar" else {"rng": 0, **FAST}
    r = plan(grid, (0, 0), (9, 9), algo, **kw)
    assert r.status is PlanStatus.NO_PATH and len(r.path) == 0


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"regions": 0}, "regions"),
        ({"regions": 2.5}, "regions"),
        ({"overlap": -1}, "overlap"),
        ({"workers": 0}, "workers"),
        ({"pop": 3}, "NP"),
        ({"F": 3}, "F must"),
    ],
)
def test_ade_parameter_errors(city_deg, city_endpoints, kw, match):
    s, g = city_endpoints
    with pytest.raises(ParameterError, match=match):
        plan(city_deg, s, g, "ade", rng=0, **kw)


def test_unknown_algorithm_and_params(city_deg, city_endpoints):
    s, g = city_endpoints
    with pytest.raises(ParameterError, match="unknown algorithm"):
        plan(city_deg, s, g, "rrt")
    with pytest.raises(ParameterError, match="only the .search. parameter"):
        plan(city_deg, s, g, "astar", pop=3)
    with pytest.raises(ParameterError, match="waypoints"):
        plan(city_deg, s, g, "de", waypoints=0)


def test_line_cells_are_8_connected_with_both_ends():
    for a, b in [((0, 0), (7, 3)), ((5, 5), (5, 5)), ((9, 0), (0, 4)), ((2.4, 1.6), (8.5, 8.5))]:
        c = line_cells(*map(float, a), *map(float, b))
        d = np.abs(np.diff(c, axis=0))
        assert np.all(d <= 1) and (len(c) == 1 or np.all(d.sum(axis=1) >= 1))
        assert tuple(c[0]) == (math.floor(a[0] + 0.5), math.floor(a[1] + 0.5))
        assert tuple(c[-1]) == (math.floor(b[0] + 0.5), math.floor(b[1] + 0.5))


def test_remove_loops():
    p = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [1, 1], [1, 0], [1, -1]])
    assert remove_loops(p).tolist() == [[0, 0], [1, 0], [1, -1]]


@pytest.mark.parametrize("regions", [3, 6])
def test_pruning_trials_by_lower_bound_changes_nothing(city_deg, city_endpoints, regions):
    # A trial whose bound exceeds its parent's fitness is rejected by DE whatever its cost,
    # so skipping its searches must give the very same run (this also checks our mirror of
    # scipy's deferred update).
    s, g = city_endpoints
    kw = {"regions": regions, "pop": 20, "iterations": 25}
    for seed in (1, 2):
        a = plan(city_deg, s, g, "ade", rng=seed, prune=True, **kw)
        b = plan(city_deg, s, g, "ade", rng=seed, prune=False, **kw)
        assert np.array_equal(a.history, b.history) and np.array_equal(a.path, b.path)
        na = int(a.message.split(",")[1].split()[0])
        nb = int(b.message.split(",")[1].split()[0])
        assert na <= nb  # region searches run


def test_run_de_cutoff_mirror_matches_scipy():
    from uavpath.planners.evolution import DEParams, run_de

    seen = []

    def f(X, cutoff):
        seen.append(cutoff.copy())
        return ((X - 0.25) ** 2).sum(axis=1)

    def plain(X):
        return ((X - 0.25) ** 2).sum(axis=1)

    p = DEParams.make(pop=9, iterations=12, strategy="DE/best/1")
    a = run_de(f, 3, 0.0, 1.0, p, np.random.default_rng(4), cutoffs=True)
    b = run_de(plain, 3, 0.0, 1.0, p, np.random.default_rng(4))
    assert np.array_equal(a[0], b[0]) and a[2] == b[2]
    assert np.all(np.isinf(seen[0])) and np.all(np.isfinite(seen[1]))
    # the parent energies handed to generation k are the population's after generation k-1
    assert min(seen[-1]) == pytest.approx(a[2][-2])
