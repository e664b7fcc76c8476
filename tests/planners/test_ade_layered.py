"""ADE over altitude levels, on a crop of Monaco over its SRTM terrain, against scipy's Dijkstra
on the layered graph built by the tests' own rules (tests/search/test_layered.py's World).

The crop (about 330 x 340 m at 5 m, levels 10 m apart between 30 and 120 m above the
ground) climbs the hillside, so its paths change level.
"""

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from tests.search.test_layered import World
from uavpath import load_map
from uavpath.errors import ParameterError
from uavpath.options import ADEOptions
from uavpath.planners import Problem, plan
from uavpath.planners import ade_layered as al

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"
DEM = SHARED / "data" / "dem" / "N43E007.hgt"
BOX = "7.417,43.731,7.421,43.734"

pytestmark = pytest.mark.skipif(not DEM.exists(), reason="../shared/data is not there")

SMALL = dict(pop=20, iterations=15)


@pytest.fixture(scope="module")
def hills():
    """(problem, reference World, its csr graph) of the crop."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=BOX, terrain=str(DEM), agl="30:120", default_height=15.0,
                        clearance=10.0)  # fmt: skip
    problem = Problem.make(grid)
    lg = problem.layered
    floor = lg.lo.reshape(lg.h + 2, lg.pw)[1:-1, 1:-1].astype(np.int64)
    ceil = lg.hi.reshape(lg.h + 2, lg.pw)[1:-1, 1:-1].astype(np.int64)
    climb, descent = grid.options.climb_descent
    sx, sy = grid.georef.cell_size_m
    world = World(floor, ceil, sx, sy, lg.level_step_m, climb, descent)
    return problem, world, world.graph()


def _ends(problem):
    lg = problem.layered
    (sx, sy), (gx, gy) = problem.start, problem.goal
    return (sx, sy, lg.interval(sx, sy)[0]), (gx, gy, lg.interval(gx, gy)[0])


def _nodes(r, step):
    k = np.rint(np.asarray(r.altitudes_m) / step).astype(np.int64)
    assert np.allclose(k * step, r.altitudes_m)  # altitudes are levels
    return np.column_stack([r.path, k])


@pytest.mark.slow(8)
def test_ade_flies_a_path_of_the_layered_graph_no_cheaper_than_dijkstra(hills):
    problem, world, graph = hills
    s, t = _ends(problem)
    optimum = dijkstra(graph, indices=world.ids[s])[world.ids[t]]
    r = plan(problem, "ade", rng=3, options=ADEOptions(**SMALL))
    assert r.status.value == "exact", r.message
    nodes = _nodes(r, problem.layered.level_step_m)
    assert tuple(nodes[0]) == s and tuple(nodes[-1]) == t
    # every step a move of the reference graph, and the cost is those moves' sum
    assert world.path_cost(nodes) == pytest.approx(r.cost, rel=1e-12)
    assert r.cost >= optimum * (1 - 1e-12)
    assert len(set(nodes[:, 2].tolist())) > 1  # the crop makes it change level
    assert "altitude levels" in r.message and r.searches > 0


def _band_graph(world, graph, inside):
    """The reference graph less every move that leaves the band's cells ``inside`` (a
    diagonal's two corner cells included), from the reference graph's own edges."""
    xyz = np.array(list(world.ids), dtype=np.int64)  # node id -> (x, y, k)
    g = graph.tocoo()
    a, b = xyz[g.row], xyz[g.col]
    keep = inside[a[:, 1], a[:, 0]] & inside[b[:, 1], b[:, 0]]
    diag = (a[:, 0] != b[:, 0]) & (a[:, 1] != b[:, 1])
    keep &= ~diag | (inside[a[:, 1], b[:, 0]] & inside[b[:, 1], a[:, 0]])
    return coo_matrix((g.data[keep], (g.row[keep], g.col[keep])), shape=graph.shape).tocsr()


def _reference_region(world, graph, tp, lo, hi, a, b):
    """The region's cost by the rule of the module docstring, with scipy: the band, widened
    by 64, 512, 4096 cells, then the whole map, until one holds a path."""
    h, w = world.h, world.w
    for widen in (0.0, *al.WIDENINGS, math.inf):
        inside = ((tp >= lo - widen) & (tp <= hi + widen)).reshape(h + 2, w + 2)[1:-1, 1:-1]
        if not (inside[a[1], a[0]] and inside[b[1], b[0]]):
            continue
        d = dijkstra(_band_graph(world, graph, inside), indices=world.ids[a])[world.ids[b]]
        if math.isfinite(d):
            return d
    raise AssertionError("no band holds a path")


@pytest.mark.slow(6)
def test_a_candidates_fitness_is_the_sum_of_its_regions_dijkstra_costs_in_their_bands(hills):
    problem, world, graph = hills
    reg = al._LayeredRegions(problem, 1.0, 1, None)
    rng = np.random.default_rng(11)
    X = rng.random((8, 6))
    got = reg.fitness(X)
    idx, lev, ok = reg.nodes(X)
    for i in range(len(X)):
        assert ok[i].all()
        total = 0.0
        for j in range(idx.shape[1] - 1):
            ia, ib = idx[i, j], idx[i, j + 1]
            a = (*(int(v) for v in reg.cuts[ia]), int(lev[i, j]))
            b = (*(int(v) for v in reg.cuts[ib]), int(lev[i, j + 1]))
            lo = min(reg.t[ia], reg.t[ib]) - 1.0
            hi = max(reg.t[ia], reg.t[ib]) + 1.0
            total += _reference_region(world, graph, reg.tp, lo, hi, a, b)
        assert got[i] == pytest.approx(total, rel=1e-9)
        # levels: each cut's fraction picks lo + round(f (hi - lo)) of its column
        assert (reg.lo[idx[i]] <= lev[i]).all() and (lev[i] <= reg.hi[idx[i]]).all()


def test_pruning_and_threads_never_change_the_run(hills):
    problem, _, _ = hills
    runs = [
        plan(problem, "ade", rng=5, options=ADEOptions(**SMALL, prune=prune, workers=workers))
        for prune, workers in ((True, 1), (False, 1), (True, 2))
    ]
    for r in runs[1:]:
        assert r.cost == runs[0].cost
        assert np.array_equal(r.path, runs[0].path)
        assert np.array_equal(r.altitudes_m, runs[0].altitudes_m)
        assert np.array_equal(r.history, runs[0].history)
    assert runs[0].searches < runs[1].searches  # pruning saved searches


def test_with_the_papers_defaults_ade_is_within_half_a_percent_of_the_optimum(hills):
    problem, world, graph = hills
    s, t = _ends(problem)
    optimum = dijkstra(graph, indices=world.ids[s])[world.ids[t]]
    r = plan(problem, "ade", rng=1)  # pop 80, 100 generations, D = 4
    assert r.status.value == "exact", r.message
    assert optimum * (1 - 1e-12) <= r.cost <= optimum * 1.005


def test_one_region_is_the_layered_astar(hills):
    problem, _, _ = hills
    a = plan(problem, "astar")
    r = plan(problem, "ade", rng=1, options=ADEOptions(regions=1))
    assert r.cost == a.cost and np.array_equal(r.path, a.path)
    assert np.array_equal(r.altitudes_m, a.altitudes_m)


def test_de_is_still_refused_over_levels(hills):
    problem, _, _ = hills
    with pytest.raises(ParameterError, match="de plans in 2D only"):
        plan(problem, "de", rng=1)


@pytest.mark.slow(23)
def test_ade_missions_keep_clear_of_the_ground_roofs_and_ceiling(
    hills, tmp_path, shared_footprints
):
    """Judged as tests/safety/test_terrain_missions.py judges A*'s: the written .waypoints
    read back with pymavlink, measured against the DEM read with rasterio and the
    footprints of the tests' own OSM reader."""
    from tests.safety.terrain_reference import Dem, read_wpl_amsl, vertical_check
    from uavpath.mission import make_mission, write_mission_files

    problem, _, _ = hills
    grid = problem.grid
    dem, footprints = Dem(DEM), shared_footprints(OSM, grid.georef.crs)
    clear = np.argwhere((grid.envelope.roof_max == -np.inf) & ~grid.occupied)
    rng = np.random.default_rng(4)
    pairs = [(problem.start, problem.goal)]
    while len(pairs) < 4:
        (sy, sx), (gy, gx) = clear[rng.integers(len(clear), size=2)]
        if abs(int(gx) - int(sx)) + abs(int(gy) - int(sy)) > 60:
            pairs.append(((int(sx), int(sy)), (int(gx), int(gy))))
    for i, (s, g) in enumerate(pairs):
        p = Problem(grid, s, g)
        r = plan(p, "ade", rng=i, options=ADEOptions(pop=16, iterations=8))
        assert r.status.value == "exact", (s, g, r.message)
        m = make_mission(p.grid, r.path, altitudes_m=r.altitudes_m)
        write_mission_files(tmp_path, f"a{i}", m)
        pts = read_wpl_amsl(tmp_path / f"a{i}.waypoints")
        v = vertical_check(pts, dem, footprints, grid.georef.crs, margin_m=5.0,
                           clearance_m=10.0, default_height_m=15.0)  # fmt: skip
        assert v.min_agl >= 30.0 - 0.01 and v.max_agl <= 120.0 + 0.01, (i, v)
        assert v.min_above_roof >= 10.0 - 0.01, (i, v)
        assert v.min_obstacle_distance >= 5.0 - 0.01, (i, v)


def _random_problem(seed):
    """A random layered world (tests/search/test_layered.py's) as the one part of a Problem
    the regions read, with a start and goal joined in it; None when it has no such pair."""
    from types import SimpleNamespace

    from tests.search.test_layered import random_world
    from uavpath.search.layered import LayeredGrid, column_components

    rng = np.random.default_rng(seed)
    w, h = int(rng.integers(6, 20)), int(rng.integers(6, 20))
    floor, ceil = random_world(rng, w, h, float(rng.uniform(0.0, 0.35)))
    cx, cy, step = (float(rng.choice(v)) for v in ([1.0, 5.0], [1.0, 4.0], [2.5, 10.0]))
    climb, descent = float(rng.choice([0.0, 1.0, 5.0])), float(rng.choice([0.0, 1.0, 2.0]))
    lg = LayeredGrid(floor, ceil, cell_m=(cx, cy), level_step_m=step)
    labels = column_components(lg)
    cells = np.argwhere(labels > 0)
    for _ in range(40):
        (sy, sx), (gy, gx) = cells[rng.integers(len(cells), size=2)] if len(cells) else [(0, 0)] * 2
        if labels[sy, sx] and labels[sy, sx] == labels[gy, gx] and (sx, sy) != (gx, gy):
            grid = SimpleNamespace(options=SimpleNamespace(climb_descent=(climb, descent)))
            ends = {"start": (int(sx), int(sy)), "goal": (int(gx), int(gy))}
            problem = SimpleNamespace(layered=lg, grid=grid, **ends)
            return rng, problem, World(floor, ceil, cx, cy, step, climb, descent)
    return None


@pytest.mark.slow(7)
def test_on_random_worlds_fitness_is_the_band_rule_and_pruning_keeps_every_decision(monkeypatch):
    """Random layered worlds with small widenings (2, 5, 9 cells), so that bands, their
    widenings and the whole-map fallback all occur: each candidate's fitness is the sum of
    its regions' scipy costs by the band rule, and with a cutoff a trial within it keeps its
    exact fitness while one above it gets a value above it (DE decides the same)."""
    monkeypatch.setattr(al, "WIDENINGS", (2.0, 5.0, 9.0))
    checked = 0
    for seed in range(60):
        made = _random_problem(seed)
        if made is None:
            continue
        rng, problem, world = made
        graph = world.graph()
        overlap = float(rng.choice([0.0, 1.0]))
        D = int(rng.integers(2, 5))
        reg = al._LayeredRegions(problem, overlap, 1, None)
        X = rng.random((6, 2 * (D - 1)))
        X[:2, : D - 1] = rng.choice([0.0, 0.5, 1.0], size=(2, D - 1))  # cuts on the ends too
        truth = reg.fitness(X)
        idx, lev, ok = reg.nodes(X)
        for i in range(len(X)):
            assert ok[i].all()  # a connected start and goal leave every cut a usable cell
            total = 0.0
            for j in range(idx.shape[1] - 1):
                ia, ib = idx[i, j], idx[i, j + 1]
                a = (*(int(v) for v in reg.cuts[ia]), int(lev[i, j]))
                b = (*(int(v) for v in reg.cuts[ib]), int(lev[i, j + 1]))
                lo = min(reg.t[ia], reg.t[ib]) - overlap
                hi = max(reg.t[ia], reg.t[ib]) + overlap
                total += _reference_region(world, graph, reg.tp, lo, hi, a, b)
            assert truth[i] == pytest.approx(total, rel=1e-9, abs=1e-9), (seed, i)
        fresh = al._LayeredRegions(problem, overlap, 1, None)
        cut = truth + rng.choice([-1.0, -1e-7, 0.0, 1e-7, 1.0], size=len(X)) * rng.random(len(X))
        got = fresh.fitness(X, cut)
        for i in range(len(X)):
            if truth[i] <= cut[i]:
                assert got[i] == truth[i], (seed, i)
            else:
                assert got[i] > cut[i], (seed, i)
        checked += 1
    assert checked > 30


def test_a_cut_without_a_usable_cell_makes_its_candidate_infeasible_with_or_without_a_cutoff(
    hills,
):
    problem, _, _ = hills
    reg = al._LayeredRegions(problem, 1.0, 1, None)
    k = reg.m // 2
    # as resolve_cuts marks a line cell whose perpendicular holds no usable column, its levels
    # those of a cell with none (Envelope.levels' floor for "no level")
    reg.cuts[k] = -1
    reg.valid[k] = False
    reg.lo[k], reg.hi[k] = np.iinfo(np.int32).max // 2, 0
    X = np.array([[k / (reg.m - 1), 0.9, 0.3, 0.5]])
    assert reg.fitness(X)[0] >= al.INFEASIBLE
    assert reg.fitness(X, np.array([np.inf]))[0] >= al.INFEASIBLE
    assert reg.fitness(X, np.array([1.0]))[0] > 1.0


def test_the_layered_warmup_loads_every_kernel_a_plan_over_levels_runs(hills):
    """A plan's seconds exclude numba's start-up only if the warm-up ran each kernel the
    plan runs; over levels it runs no 2D search kernel (the warm-up skips those)."""
    from uavpath.planners import cuts, warmup
    from uavpath.search import layered

    warmup(["ade"], layered=True)
    kernels = [layered.layered_kernel, layered._field_kernel, layered._flood,
               layered._label_all, cuts.resolve_cuts, cuts.chain_bounds]  # fmt: skip
    before = {k.py_func.__name__: len(k.signatures) for k in kernels}
    assert all(before.values()), before
    problem, _, _ = hills
    plan(problem, "ade", rng=2, options=ADEOptions(pop=8, iterations=2, workers=1))
    plan(problem, "astar")
    after = {k.py_func.__name__: len(k.signatures) for k in kernels}
    assert after == before  # nothing compiled for another type at plan time
