"""Smoothing on a cost layer: the flown legs' cost (segment_cost, polyline_cost/_risk) against
shapely's lengths of each leg inside each cell, and shortcuts() against the path it smooths."""

import math

import numpy as np
import pytest
import shapely
from scipy.sparse.csgraph import dijkstra

from tests.helpers import SQRT2, grid_graph
from uavpath.mission.waypoints import smooth_path
from uavpath.search.lines import (
    path_cost,
    path_risk,
    polyline_cost,
    polyline_risk,
    segment_cost,
    shortcuts,
    supercover,
    visible,
)


def _reference_leg(cost, a, b):
    """The factors' integral along the leg a -> b (cell centres): for every cell of the
    leg's bounding box, shapely's length of the leg inside the cell's square times its
    factor."""
    line = shapely.LineString([a, b])
    x0, x1 = sorted((a[0], b[0]))
    y0, y1 = sorted((a[1], b[1]))
    total = 0.0
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            inside = line.intersection(shapely.box(x - 0.5, y - 0.5, x + 0.5, y + 0.5)).length
            total += inside * cost[y, x]
    return total


def _reference_path(cost, path):
    """A cell path's cost step by step, written out here: length times the mean factor."""
    total = 0.0
    for (ax, ay), (bx, by) in zip(path[:-1].tolist(), path[1:].tolist(), strict=True):
        step = SQRT2 if ax != bx and ay != by else 1.0
        total += step * (cost[ay, ax] + cost[by, bx]) / 2
    return total


def test_a_leg_costs_its_length_in_each_cell_times_the_cell_factor():
    rng = np.random.default_rng(3)
    cost = 1.0 + 9.0 * rng.random((25, 30))
    for _ in range(200):
        a = (int(rng.integers(0, 30)), int(rng.integers(0, 25)))
        b = (int(rng.integers(0, 30)), int(rng.integers(0, 25)))
        want = _reference_leg(cost, a, b)
        assert segment_cost(cost, a, b) == pytest.approx(want, rel=1e-12, abs=1e-12), (a, b)
        assert segment_cost(None, a, b) == pytest.approx(math.dist(a, b), rel=1e-15)
    # through grid corners exactly: the side cells are touched, but over no length
    for a, b in [((0, 0), (4, 4)), ((2, 1), (8, 3)), ((0, 24), (29, 24))]:
        assert segment_cost(cost, a, b) == pytest.approx(_reference_leg(cost, a, b), rel=1e-12)


def test_a_step_between_neighbours_costs_what_the_path_cost_says():
    rng = np.random.default_rng(4)
    cost = 1.0 + 50.0 * rng.random((6, 6))
    for dx, dy in [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)]:
        a, b = (2, 3), (2 + dx, 3 + dy)
        step = np.array([a, b])
        assert segment_cost(cost, a, b) == pytest.approx(path_cost(step, cost), rel=1e-15)
        assert polyline_risk(step, cost) == pytest.approx(path_risk(step, cost), rel=1e-14)


def _band():
    """No obstacle, a 1000x band across the direct line: the least-cost path goes round it."""
    occ = np.zeros((40, 40), bool)
    occ[10:12, 5:15] = True
    cost = np.ones((40, 40))
    cost[0:31, 20] = 1000.0
    return occ, cost


def _least_cost_path(occ, cost, s, g):
    """The optimal cell path by scipy's Dijkstra on a graph built here (weights per step)."""
    h, w = occ.shape
    graph = grid_graph(occ).tocoo()
    flat = cost.ravel()
    weights = graph.data * (flat[graph.row] + flat[graph.col]) / 2
    graph = type(graph)((weights, (graph.row, graph.col)), shape=graph.shape).tocsr()
    _, pred = dijkstra(graph, directed=False, indices=s[1] * w + s[0], return_predecessors=True)
    node, out = g[1] * w + g[0], []
    while node >= 0:
        out.append((node % w, node // w))
        node = pred[node]
    return np.array(out[::-1], dtype=np.int64)


def test_smoothing_on_a_weighted_grid_keeps_no_shortcut_across_a_costly_band():
    occ, cost = _band()
    path = _least_cost_path(occ, cost, (5, 5), (35, 5))
    assert _reference_path(cost, path) == pytest.approx(path_cost(path, cost))
    assert path_risk(path, cost) == 0.0  # the path goes round the band
    # visibility alone (the mission writer's smoothing) flies straight across it
    old, _ = smooth_path(occ, path)
    assert old.tolist() == [[5, 5], [35, 5]]
    assert polyline_risk(old, cost) == pytest.approx(999.0)
    keep = shortcuts(occ, path, cost)
    verts = path[keep]
    assert keep[0] == 0 and keep[-1] == len(path) - 1 and np.all(np.diff(keep) > 0)
    assert 2 < len(verts) < len(path)  # it still smooths
    flown = sum(_reference_leg(cost, a, b) for a, b in zip(verts[:-1], verts[1:], strict=True))
    assert flown == pytest.approx(polyline_cost(verts, cost), rel=1e-12)
    assert flown <= _reference_path(cost, path) + 1e-9
    assert polyline_risk(verts, cost) == pytest.approx(0.0, abs=1e-9)  # never over the band
    for a, b in zip(verts[:-1], verts[1:], strict=True):
        cells = supercover(a, b)
        assert not occ[cells[:, 1], cells[:, 0]].any()


@pytest.mark.parametrize("seed", range(6))
def test_every_kept_leg_is_free_and_costs_no_more_than_the_steps_it_replaces(seed):
    rng = np.random.default_rng(seed)
    h, w = 35, 45
    occ = rng.random((h, w)) < 0.15
    cost = np.where(rng.random((h, w)) < 0.3, 1.0 + 20.0 * rng.random((h, w)), 1.0)
    free = np.argwhere(~occ)
    s, g = (int(v) for v in free[0][::-1]), (int(v) for v in free[-1][::-1])
    path = _least_cost_path(occ, cost, tuple(s), tuple(g))
    assert len(path) >= 3  # connected (the seeds are chosen so)
    keep = shortcuts(occ, path, cost)
    for i, j in zip(keep[:-1], keep[1:], strict=True):
        a, b = path[i], path[j]
        assert visible(occ, a[0], a[1], b[0], b[1])
        assert _reference_leg(cost, a, b) <= _reference_path(cost, path[i : j + 1]) * (1 + 1e-9)
    verts = path[keep]
    assert polyline_cost(verts, cost) <= path_cost(path, cost) * (1 + 1e-9)
    length = polyline_cost(verts)
    assert polyline_risk(verts, cost) == pytest.approx(polyline_cost(verts, cost) - length)


@pytest.mark.parametrize("seed", range(4))
def test_without_a_layer_or_with_factors_all_one_it_is_the_visibility_smoothing(seed):
    rng = np.random.default_rng(10 + seed)
    occ = rng.random((50, 60)) < 0.2
    free = np.argwhere(~occ)
    path = _least_cost_path(occ, np.ones(occ.shape), tuple(free[0][::-1]), tuple(free[-1][::-1]))
    old, _ = smooth_path(occ, path)
    assert np.array_equal(path[shortcuts(occ, path)], old)
    assert np.array_equal(path[shortcuts(occ, path, np.ones(occ.shape))], old)
    assert polyline_risk(old, np.ones(occ.shape)) == 0.0


def test_short_paths_keep_every_cell():
    occ = np.zeros((3, 3), bool)
    assert shortcuts(occ, np.array([[1, 1]])).tolist() == [0]
    assert shortcuts(occ, np.array([[0, 0], [1, 1]]), np.ones((3, 3))).tolist() == [0, 1]
    assert polyline_cost(np.array([[1, 1]]), np.ones((3, 3))) == 0.0


def test_a_smoothed_mission_on_a_weighted_grid_flies_round_the_band():
    from uavpath.mission.waypoints import make_mission
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    occ, cost = _band()
    geo = GeoRef("metric", 5.0, (500000.0, 6700000.0), "EPSG:32635")
    grid = Grid(occ, occ, np.zeros(occ.shape, np.float32), geo, cost=cost)
    path = _least_cost_path(occ, cost, (5, 5), (35, 5))
    m = make_mission(grid, path, smooth=True)
    assert polyline_risk(m.cells, cost) == pytest.approx(0.0, abs=1e-9)
