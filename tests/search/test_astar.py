"""A* against references: scipy.sparse.csgraph.dijkstra and the Moving AI optimal lengths."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from tests.helpers import assert_valid_path, grid_graph
from uavpath.search.astar import astar
from uavpath.search.core import SQRT2, Prepared, Workspace, prepare, projection
from uavpath.search.lines import path_cost
from uavpath.world.movingai import read_map, read_scen


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 24),
    w=st.integers(1, 24),
    density=st.floats(0.0, 0.45),
)
def test_cost_equals_dijkstra_on_random_grids(seed, h, w, density):
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    free = np.argwhere(~blocked)
    if len(free) == 0:
        return
    graph = grid_graph(blocked)
    p = prepare(blocked)
    ws = Workspace(blocked.shape, heap_capacity=4)  # tiny heap: exercises the regrowth
    for _ in range(4):
        sy, sx = free[rng.integers(len(free))]
        dist = dijkstra(graph, indices=sy * w + sx, directed=False)
        gy, gx = free[rng.integers(len(free))]
        cost, path, _ = astar(p, (sx, sy), (gx, gy), workspace=ws)
        ref = dist[gy * w + gx]
        if math.isinf(ref):
            assert math.isinf(cost) and path is None
        else:
            assert cost == pytest.approx(ref, rel=1e-12, abs=1e-12)
            assert path_cost(path) == pytest.approx(cost, rel=1e-12)
            assert_valid_path(blocked, path, (sx, sy), (gx, gy))


def test_many_queries_on_one_workspace_match_dijkstra():
    rng = np.random.default_rng(7)
    blocked = rng.random((60, 80)) < 0.3
    graph = grid_graph(blocked)
    free = np.argwhere(~blocked)
    p, ws = prepare(blocked), Workspace(blocked.shape)
    for _ in range(150):
        (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
        ref = dijkstra(graph, indices=sy * 80 + sx, directed=False)[gy * 80 + gx]
        cost, _, _ = astar(p, (sx, sy), (gx, gy), workspace=ws)
        assert cost == pytest.approx(ref, rel=1e-12) or (math.isinf(ref) and math.isinf(cost))


def test_window_and_band_match_dijkstra_on_the_subgraph():
    rng = np.random.default_rng(11)
    h, w = 40, 50
    blocked = rng.random((h, w)) < 0.25
    ys, xs = np.mgrid[0:h, 0:w]
    # window
    win = (5, 3, 40, 35)
    allowed = (xs >= win[0]) & (xs < win[2]) & (ys >= win[1]) & (ys < win[3])
    # band along a diagonal direction
    ux, uy = 0.6, 0.8
    tp = projection(blocked.shape, (2.0, 1.0), (ux, uy))
    band = (tp, 8.0, 30.0)
    t = (xs - 2.0) * ux + (ys - 1.0) * uy
    in_band = (t >= 8.0) & (t <= 30.0)
    p, ws = prepare(blocked), Workspace(blocked.shape)
    for kw, mask in (({"window": win}, allowed), ({"band": band}, in_band)):
        graph = grid_graph(blocked, mask)
        free = np.argwhere(~blocked & mask)
        for _ in range(40):
            (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
            ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
            cost, path, _ = astar(p, (sx, sy), (gx, gy), workspace=ws, **kw)
            if math.isinf(ref):
                assert path is None
            else:
                assert cost == pytest.approx(ref, rel=1e-12)
                assert_valid_path(blocked, path, (sx, sy), (gx, gy), mask)


def test_corner_cutting_is_refused():
    blocked = np.array([[0, 1], [0, 0]], bool)  # (1, 0) blocked
    cost, path, _ = astar(blocked, (0, 0), (1, 1))
    assert cost == pytest.approx(2.0)  # not sqrt(2): the diagonal would clip the corner
    blocked = np.array([[0, 1], [1, 0]], bool)
    cost, path, _ = astar(blocked, (0, 0), (1, 1))
    assert math.isinf(cost) and path is None


def test_input_grid_is_not_modified_and_prepared_is_a_copy():
    blocked = np.zeros((5, 5), bool)
    before = blocked.copy()
    p = Prepared(blocked)
    astar(p, (0, 0), (4, 4))
    assert np.array_equal(blocked, before)
    assert p.pad.sum() == 2 * 7 + 2 * 5  # only the border


def test_workspace_shape_is_checked():
    with pytest.raises(ValueError, match="shape"):
        astar(np.zeros((4, 4), bool), (0, 0), (1, 1), workspace=Workspace((5, 5)))


@pytest.mark.parametrize("name", ["Berlin_1_256", "London_1_512", "Sydney_2_256"])
def test_moving_ai_scenarios_are_optimal(data_dir, name):
    # JPS runs every scenario of these maps (tests/search/test_jps.py, about 1 s); the plain
    # kernel, 20x slower, runs a fixed sample: every 10th scenario and the 30 longest, where
    # a wrong tie-break or a stale stamp would show first.
    blocked = read_map(data_dir / f"{name}.map")
    every = read_scen(data_dir / f"{name}.map.scen")
    longest = sorted(range(len(every)), key=lambda i: every[i].optimal)[-30:]
    scen = [every[i] for i in sorted(set(range(0, len(every), 10)) | set(longest))]
    assert len(scen) >= 100
    p, ws = prepare(blocked), Workspace(blocked.shape)
    bad = []
    for s in scen:
        cost, path, _ = astar(p, s.start, s.goal, workspace=ws)
        if not math.isclose(cost, s.optimal, rel_tol=1e-6, abs_tol=1e-6):
            bad.append((s.start, s.goal, cost, s.optimal))
    assert not bad, f"{len(bad)} of {len(scen)} scenarios not optimal, e.g. {bad[:3]}"
    # and the paths themselves are valid on a sample
    for s in scen[:: max(1, len(scen) // 25)]:
        _, path, _ = astar(p, s.start, s.goal, workspace=ws)
        assert_valid_path(blocked, path, s.start, s.goal)


def test_corner_cutting_option_matches_dijkstra_on_that_graph():
    rng = np.random.default_rng(21)
    h, w = 30, 40
    blocked = rng.random((h, w)) < 0.3
    rows, cols, vals = [], [], []
    for y in range(h):
        for x in range(w):
            for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
                nx, ny = x + dx, y + dy
                if 0 <= nx < w and 0 <= ny < h and not blocked[y, x] and not blocked[ny, nx]:
                    rows.append(y * w + x)
                    cols.append(ny * w + nx)
                    vals.append(SQRT2 if dx and dy else 1.0)
    graph = coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()
    free = np.argwhere(~blocked)
    p, ws = prepare(blocked), Workspace(blocked.shape)
    cheaper = 0
    for _ in range(60):
        (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
        ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
        cost, _, _ = astar(p, (sx, sy), (gx, gy), workspace=ws, corner_cutting=True)
        strict, _, _ = astar(p, (sx, sy), (gx, gy), workspace=ws)
        assert cost == pytest.approx(ref, rel=1e-12) or (math.isinf(ref) and math.isinf(cost))
        assert cost <= strict + 1e-12
        cheaper += cost < strict - 1e-9
    assert cheaper > 0  # the option changes something
