import math

import numpy as np
import pytest

from tests.helpers import assert_valid_path, grid_graph
from uavpath.errors import ParameterError
from uavpath.planners import ade, plan
from uavpath.planners.common import line_cells, remove_loops
from uavpath.planners.de import de_fitness
from uavpath.result import PlanStatus
from uavpath.search.astar import path_cost

FAST = {"pop": 12, "iterations": 15}


def bare_grid(blocked):
    """A Grid with no georeference around a bool array (obstacles = occupancy)."""
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    b = np.asarray(blocked, dtype=bool)
    return Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))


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
    f = de_fitness(b, None, np.array([[2.0, 2.0]]), 2, 0, 2, 4, 100.0, cost, bad)
    assert bad[0] == 1 and cost[0] == pytest.approx(4.0) and f[0] == pytest.approx(104.0)
    # diagonal from (0,1) to (1,2)? (1,2) is blocked; from (0,3) to (1,... use a corner cut
    b2 = np.zeros((3, 3), bool)
    b2[0, 1] = True
    f = de_fitness(b2, None, np.array([[1.0, 1.0]]), 0, 0, 2, 2, 10.0, cost, bad)
    assert bad[0] == 1  # the step (0,0)->(1,1) clips the blocked (1,0)


def _one_waypoint_trap():
    """A 21 x 21 grid that has a path from (20, 0) to (20, 20) but none with one waypoint.

    Row 10 is a wall with one gap at x = 0, and x = 2 is a wall over rows 11..18. A
    two-leg path must cross row 10 in the gap: with the turn beyond the gap it can leave only
    towards (20, 20) and hits the x = 2 wall; with the turn before it, its second leg would
    have to aim through (0, 10) from inside the grid to a goal on the far side, which no leg
    ending at x = 20 does.
    """
    b = np.zeros((21, 21), bool)
    b[10, 1:] = True
    b[11:19, 2] = True
    return b


def test_the_one_waypoint_trap_has_a_path_but_no_one_waypoint_path():
    b = _one_waypoint_trap()
    assert plan(bare_grid(b), (20, 0), (20, 20), "astar").status is PlanStatus.EXACT
    # every waypoint on a 0.05-cell lattice over the grid gives a blocked cell or a cut corner
    t = np.linspace(0.0, 20.0, 401)
    pts = np.column_stack([np.repeat(t, len(t)), np.tile(t, len(t))])
    cost, bad = np.empty(len(pts)), np.empty(len(pts), np.int64)
    de_fitness(b, None, pts, 20, 0, 20, 20, 100.0, cost, bad)
    assert bad.min() >= 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_de_reports_approximate_when_no_candidate_is_collision_free(seed):
    # With one waypoint no candidate can be collision-free (the test above), so DE must
    # return its best candidate as APPROXIMATE, whatever the seed and however long it runs,
    # and not NO_PATH (a path exists) nor EXACT (its path is not collision-free).
    grid = bare_grid(_one_waypoint_trap())
    r = plan(grid, (20, 0), (20, 20), "de", rng=seed, waypoints=1, pop=6, iterations=5)
    assert r.status is PlanStatus.APPROXIMATE
    assert "DE found no collision-free path in 5 generations" in r.message
    assert tuple(r.path[0]) == (20, 0) and tuple(r.path[-1]) == (20, 20)
    assert np.isfinite(r.cost) and r.cost == pytest.approx(path_cost(r.path))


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


def test_start_equal_to_goal_is_the_one_cell_for_every_planner():
    # DE used to evolve waypoints from the cell back to itself: through buildings at random,
    # then cut by loop removal, so it said "approximate, N blocked cells" with cost 0.
    rng = np.random.default_rng(5)
    b = rng.random((40, 40)) < 0.35
    b[20, 20] = False
    grid = bare_grid(b)
    results = {a: plan(grid, (20, 20), (20, 20), a, rng=3, **FAST) for a in ("de", "ade")}
    results["astar"] = plan(grid, (20, 20), (20, 20), "astar")
    for algo, r in results.items():
        assert r.status is PlanStatus.EXACT, (algo, r.message)
        assert r.path.tolist() == [[20, 20]] and r.cost == 0.0 and r.steps == 0, algo
        assert "blocked" not in r.message, algo
    de = results["de"]
    assert de.message.startswith("start = goal") and de.seed == 3
    assert de.generations == 0 and de.history.tolist() == [0.0]
    assert de.searches == results["ade"].searches == 1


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
    with pytest.raises(
        ParameterError,
        match="astar takes no parameter 'pop'; parameters are astar: search; de: .*; ade: ",
    ):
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
    from uavpath.options import EvolutionOptions
    from uavpath.planners.evolution import run_de

    seen = []

    def f(X, cutoff):
        seen.append(cutoff.copy())
        return ((X - 0.25) ** 2).sum(axis=1)

    def plain(X):
        return ((X - 0.25) ** 2).sum(axis=1)

    p = EvolutionOptions(pop=9, iterations=12, strategy="DE/best/1")
    a = run_de(f, 3, 0.0, 1.0, p, np.random.default_rng(4), cutoffs=True)
    b = run_de(plain, 3, 0.0, 1.0, p, np.random.default_rng(4))
    assert np.array_equal(a.x, b.x) and a.history == b.history
    assert np.all(np.isinf(seen[0])) and np.all(np.isfinite(seen[1]))
    # the parent energies handed to generation k are the population's after generation k-1
    assert min(seen[-1]) == pytest.approx(a.history[-2])


# ---- plain A* through plan() -------------------------------------------------------------


def test_plain_astar_search_gives_the_optimal_cost_of_jps(city_deg, city_endpoints):
    from scipy.sparse.csgraph import dijkstra

    s, g = city_endpoints
    far = (city_deg.nearest_free(5, 190), city_deg.nearest_free(390, 5))
    pairs = [(s, g), (g, s), far]
    # the reference: Dijkstra on a movement graph built without uavpath
    w = city_deg.width
    starts = [a[1] * w + a[0] for a, _ in pairs]
    ref = dijkstra(grid_graph(city_deg.occupied), directed=False, indices=starts)
    for k, (a_, b_) in enumerate(pairs):
        j = plan(city_deg, a_, b_, "astar")
        a = plan(city_deg, a_, b_, "astar", search="astar")
        assert j.status is a.status is PlanStatus.EXACT
        assert (j.params, a.params) == ({"search": "jps"}, {"search": "astar"})
        # both optimal: the reference cost (summed in other orders, so equal up to rounding)
        best = ref[k, b_[1] * w + b_[0]]
        assert a.cost == pytest.approx(best, rel=1e-12)
        assert j.cost == pytest.approx(best, rel=1e-12)
        assert a.cost == pytest.approx(path_cost(a.path), rel=1e-12)
        assert_valid_path(city_deg.occupied, a.path, a_, b_)
        # the plain kernel really ran: it expands cell by cell, more than jump point search
        assert a.expanded > j.expanded


def test_unknown_search_is_a_parameter_error(city_deg, city_endpoints):
    s, g = city_endpoints
    with pytest.raises(ParameterError, match="search must be one of jps, astar"):
        plan(city_deg, s, g, "astar", search="dijkstra")


# ---- progress callbacks -------------------------------------------------------------------


@pytest.mark.parametrize("algo, kw", [("de", {"waypoints": 2}), ("ade", {"regions": 3})])
def test_progress_is_called_once_per_generation_and_ends_at_total(
    city_deg, city_endpoints, algo, kw
):
    s, g = city_endpoints
    calls = []
    r = plan(
        city_deg,
        s,
        g,
        algo,
        rng=5,
        pop=8,
        iterations=7,
        progress=lambda gen, total: calls.append((gen, total)),
        **kw,
    )
    assert calls == [(k, 7) for k in range(1, 8)]
    assert r.generations == 7 and len(r.history) == 8  # initial population + 7 generations


# ---- ADE: resolving blocked cuts ------------------------------------------------------------


def _regions(blocked, s, g, labels=None):
    """ADE's region table for ``s -> g`` on a bare grid (one worker, no thread pool).

    ``labels`` replaces the problem's connected components (a cached property, preset).
    """
    from uavpath.planners.problem import Problem

    problem = Problem(bare_grid(blocked), s, g)
    if labels is not None:
        problem.__dict__["labels"] = labels
    return ade._Regions(problem, ade.DEFAULT_OVERLAP, 1, None)


def _cut_at(reg, cell):
    """The resolved cut of the line cell ``cell``."""
    (i,) = np.nonzero((reg.line == cell).all(axis=1))[0]
    return tuple(int(v) for v in reg.cuts[i]), bool(reg.valid[i])


# Start -> goal directions on a 21 x 21 grid, each line through the middle cell (10, 10),
# with "left": the direction turned a quarter turn counterclockwise in (x, y) (x right, y up,
# the map drawn north-up), i.e. (-dy, dx), as a cell step.
#
# The perpendicular is sampled every 1/4 cell and rounded half up. Along a diagonal no sample
# lands on a half cell, so both sides reach cells at the same distance at the same step: a
# true tie, which the left side must win. Along an axis the samples at +-1/2 cell do land
# there, and half-up rounding reaches the +x / +y neighbour one step before the other one,
# so equal cell distances are not a tie there; only "nearest first" is tested on axes.
DIAGONALS = {
    "north-east": ((0, 0), (20, 20), (-1, 1)),
    "south-west": ((20, 20), (0, 0), (1, -1)),
    "north-west": ((20, 0), (0, 20), (-1, -1)),
    "south-east": ((0, 20), (20, 0), (1, 1)),
}
AXES = {
    "east": ((0, 10), (20, 10), (0, 1)),
    "west": ((20, 10), (0, 10), (0, -1)),
    "north": ((10, 0), (10, 20), (-1, 0)),
    "south": ((10, 20), (10, 0), (1, 0)),
}


@pytest.mark.parametrize("direction", DIAGONALS)
def test_blocked_cut_moves_to_the_left_on_a_tie(direction):
    s, g, (lx, ly) = DIAGONALS[direction]
    b = np.zeros((21, 21), bool)
    b[10, 10] = True  # the middle line cell; its two perpendicular neighbours are free
    reg = _regions(b, s, g)
    assert _cut_at(reg, (10, 10)) == ((10 + lx, 10 + ly), True)
    assert _cut_at(reg, (10 + ly, 10 - lx)) == ((10 + ly, 10 - lx), True)  # free: kept
    b[10 + ly, 10 + lx] = True  # the left neighbour blocked: the right one is nearest
    assert _cut_at(_regions(b, s, g), (10, 10)) == ((10 - lx, 10 - ly), True)
    b[10 - ly, 10 - lx] = True  # both blocked: a tie one cell further out, left again
    assert _cut_at(_regions(b, s, g), (10, 10)) == ((10 + 2 * lx, 10 + 2 * ly), True)


@pytest.mark.parametrize("direction", AXES)
def test_blocked_cut_moves_to_the_nearest_side_first(direction):
    s, g, (lx, ly) = AXES[direction]
    b = np.zeros((21, 21), bool)
    b[10, 10] = True
    b[10 + ly, 10 + lx] = True  # the left neighbour too: the right one (distance 1) wins
    assert _cut_at(_regions(b, s, g), (10, 10)) == ((10 - lx, 10 - ly), True)
    b[10 + ly, 10 + lx] = False
    b[10 - ly, 10 - lx] = True  # the right neighbour instead: the left one
    assert _cut_at(_regions(b, s, g), (10, 10)) == ((10 + lx, 10 + ly), True)


def test_cut_not_connected_to_the_start_is_moved_too():
    # A free pocket walled off on the line: free, but not reachable, so not usable.
    b = np.zeros((21, 21), bool)
    b[9:12, 9:12] = True
    b[10, 10] = False  # the pocket, on the diagonal line (0, 0) -> (20, 20)
    reg = _regions(b, (0, 0), (20, 20))
    assert _cut_at(reg, (10, 10)) == ((8, 12), True)  # past the ring, a tie: the left side
    assert _cut_at(reg, (9, 9)) == ((8, 10), True)  # a blocked ring cell: likewise


def test_line_cell_without_a_usable_perpendicular_cell_makes_the_candidate_infeasible():
    # On a real grid where start and goal are connected, every perpendicular crosses every
    # path between them and so holds a usable cell; the case arises when the perpendicular's
    # free cells lie in another component. Mark column x = 10 as one here, through the labels.
    from uavpath.planners.problem import components

    b = np.zeros((21, 21), bool)
    labels = components(b).copy()
    labels[:, 10] = labels.max() + 1
    reg = _regions(b, (0, 10), (20, 10), labels)
    assert _cut_at(reg, (10, 10)) == ((-1, -1), False)
    assert reg.valid.sum() == len(reg.line) - 1  # only that one
    # one cut (D = 2): fraction 0.5 picks line cell 10, fraction 0.3 picks line cell 6
    f = reg.fitness(np.array([[0.5], [0.3]]))
    assert f[0] >= ade.INFEASIBLE
    assert f[1] == pytest.approx(20.0)  # 6 + 14 cells along the free line
    # with cutoffs (pruning) the infeasible candidate stays infeasible
    f = reg.fitness(np.array([[0.5], [0.3]]), np.array([np.inf, np.inf]))
    assert f[0] >= ade.INFEASIBLE and f[1] == pytest.approx(20.0)


# ---- ADE: the region-cost memo ------------------------------------------------------------


def test_memo_switches_to_a_dict_above_four_million_entries():
    assert ade._Memo(2000).dense is not None  # 2000^2 = 4,000,000 entries: an array
    assert ade._Memo(2001).dense is None  # one more line cell: a dict


@pytest.mark.parametrize("m", [50, 2001])
def test_memo_array_and_dict_behave_alike(m):
    memo = ade._Memo(m)
    keys = np.array([[0, 7, m * m - 1], [7, 3, 0]], dtype=np.int64)
    assert np.isnan(memo.get(keys)).all() and memo.get(keys).shape == (2, 3)
    memo.set(np.array([7, m * m - 1], np.int64), np.array([1.5, ade.INFEASIBLE]))
    got = memo.get(keys)
    assert got.shape == (2, 3)
    assert got[0, 1] == got[1, 0] == 1.5 and got[0, 2] == ade.INFEASIBLE
    assert np.isnan(got[[0, 1, 1], [0, 1, 2]]).all()
    memo.set(np.array([7], np.int64), np.array([2.5]))  # a later value replaces
    assert memo.get(np.array([7], np.int64))[0] == 2.5


def test_ade_with_the_dict_memo_is_the_same_run(city_deg, city_endpoints, monkeypatch):
    # The paper's grid has a line far shorter than 2001 cells, so force the dict branch.
    class DictMemo(ade._Memo):
        def __init__(self, m):
            super().__init__(m)
            self.dense = None

    s, g = city_endpoints
    a = plan(city_deg, s, g, "ade", rng=4, regions=4, workers=1, **FAST)
    monkeypatch.setattr(ade, "_Memo", DictMemo)
    b = plan(city_deg, s, g, "ade", rng=4, regions=4, workers=1, **FAST)
    assert np.array_equal(a.path, b.path) and np.array_equal(a.history, b.history)
    assert a.message == b.message  # the same number of region searches: the memo worked
