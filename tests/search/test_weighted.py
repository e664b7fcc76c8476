"""Weighted A* (a cost layer) against references, never against itself.

References: scipy.sparse.csgraph.dijkstra on a weighted 8-connected graph built here, from
the rule written out (a step a -> b costs its length, 1 or sqrt 2, times (c_a + c_b) / 2);
scikit-image ``MCP_Geometric``, whose rule that is, for the corner-cutting option; the
unweighted kernel for an all-ones layer; and path costs recomputed here step by step.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from tests.helpers import assert_valid_path, grid_graph
from uavpath.planners import plan
from uavpath.search.astar import astar
from uavpath.search.core import Prepared, Workspace, distance_fields
from uavpath.search.jps import jps
from uavpath.search.lines import path_cost

# Written out here rather than imported from uavpath: the references must not depend on the
# code under test.
SQRT2 = math.sqrt(2.0)
REL = 1e-9


def weighted_graph(blocked: np.ndarray, cost: np.ndarray, cut: bool = False):
    """The weighted 8-connected graph (each undirected edge once, a -> a + (dx, dy)).

    Edge weight ``length * (c_a + c_b) / 2``; a diagonal needs both orthogonal cells free
    unless ``cut``. Cell (x, y) is node ``y * w + x``.
    """
    h, w = blocked.shape
    free = ~np.asarray(blocked, bool)
    c = np.asarray(cost, np.float64)
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        y0, y1 = 0, h - dy  # rows of a whose b = a + (dx, dy) is inside
        x0, x1 = max(0, -dx), w - max(0, dx)
        if y1 <= y0 or x1 <= x0:
            continue
        a = (slice(y0, y1), slice(x0, x1))
        b = (slice(y0 + dy, y1 + dy), slice(x0 + dx, x1 + dx))
        ok = free[a] & free[b]
        if dx and dy and not cut:
            ok &= free[y0:y1, x0 + dx : x1 + dx]  # (x + dx, y)
            ok &= free[y0 + dy : y1 + dy, x0:x1]  # (x, y + dy)
        length = SQRT2 if dx and dy else 1.0
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        vals.append(length * (c[a][ok] + c[b][ok]) / 2.0)
    n = h * w
    if not rows:
        return coo_matrix((n, n)).tocsr()
    r, q, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return coo_matrix((v, (r, q)), shape=(n, n)).tocsr()


def weighted_length(path, cost) -> float:
    """A path's cost recomputed step by step: length times the mean factor of its ends."""
    total = 0.0
    p = np.asarray(path).tolist()
    for (x0, y0), (x1, y1) in zip(p[:-1], p[1:], strict=True):
        dx, dy = abs(x1 - x0), abs(y1 - y0)
        assert max(dx, dy) == 1
        length = SQRT2 if dx and dy else 1.0
        total += length * (cost[y0, x0] + cost[y1, x1]) / 2.0
    return total


def unweighted_length(path) -> float:
    """Orthogonal steps count 1, diagonal ones sqrt 2."""
    d = np.abs(np.diff(np.asarray(path), axis=0))
    diag = int(np.count_nonzero((d[:, 0] == 1) & (d[:, 1] == 1)))
    ortho = int(np.count_nonzero(d.sum(axis=1) == 1))
    assert diag + ortho == len(d)
    return ortho + SQRT2 * diag


def cost_layer(rng, shape, kind: str) -> np.ndarray:
    if kind == "ones":
        return np.ones(shape)
    if kind == "int":
        return rng.integers(1, 21, size=shape).astype(np.float64)
    if kind == "smooth":
        f = gaussian_filter(rng.random(shape), 2.0)
        f = (f - f.min()) / max(f.max() - f.min(), 1e-12)
        return 1.0 + 19.0 * f
    return rng.uniform(1.0, 20.0, size=shape)


def smooth_field(rng, shape, top=10.0) -> np.ndarray:
    f = gaussian_filter(rng.random(shape), 6.0)
    f = (f - f.min()) / (f.max() - f.min())
    return 1.0 + (top - 1.0) * f


def close(a: float, b: float, rel: float = REL) -> bool:
    return (math.isinf(a) and math.isinf(b)) or math.isclose(a, b, rel_tol=rel, abs_tol=rel)


def assert_connected_path(blocked, path, start, goal):
    """8-connected through free cells, corners may be cut (the corner-cutting rule)."""
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    d = np.abs(np.diff(path, axis=0))
    assert np.all(d <= 1) and np.all(d.sum(axis=1) >= 1)
    assert not blocked[path[:, 1], path[:, 0]].any()


def test_reference_graph_with_unit_costs_is_the_octile_graph():
    # The reference builder above, with every factor 1, is the reviewed octile graph.
    rng = np.random.default_rng(3)
    for h, w in [(1, 1), (1, 7), (6, 1), (13, 17)]:
        blocked = rng.random((h, w)) < 0.3
        ours = weighted_graph(blocked, np.ones((h, w)))
        ref = grid_graph(blocked)
        assert ours.shape == ref.shape and ours.nnz == ref.nnz
        assert np.array_equal(ours.toarray(), ref.toarray())


def _random_case(seed, h, w, density, kind):
    """(rng, blocked, free cells, cost layer) of a hypothesis example, or None without a
    free cell; the draws in the order the tests always made them."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    free = np.argwhere(~blocked)
    if len(free) == 0:
        return None
    return rng, blocked, free, cost_layer(rng, (h, w), kind)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 20),
    w=st.integers(1, 20),
    density=st.floats(0.0, 0.4),
    kind=st.sampled_from(["ones", "int", "float", "smooth"]),
)
def test_weighted_cost_equals_dijkstra_on_random_grids(seed, h, w, density, kind):
    case = _random_case(seed, h, w, density, kind)
    if case is None:
        return
    rng, blocked, free, cost = case
    graph = weighted_graph(blocked, cost)
    p = Prepared(blocked, cost)
    assert p.weighted
    ws = Workspace(blocked.shape, heap_capacity=4)  # tiny heap: exercises the regrowth
    for _ in range(4):
        sy, sx = free[rng.integers(len(free))]
        gy, gx = free[rng.integers(len(free))]
        ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
        c, path, _ = astar(p, (sx, sy), (gx, gy), workspace=ws)
        if math.isinf(ref):
            assert math.isinf(c) and path is None
            continue
        assert close(c, ref), (c, ref)
        assert_valid_path(blocked, path, (sx, sy), (gx, gy))
        assert close(path_cost(path, cost), c)
        assert close(weighted_length(path, cost), c)


def test_mcp_geometric_rule_by_hand():
    # So that the comparison below means what we claim: MCP_Geometric's step a -> b costs
    # length * (c_a + c_b) / 2, cuts corners, and treats inf as impassable.
    c = np.array([[2.0, 3.0], [5.0, 7.0]])  # costs[row, col]
    cum, _ = MCP_Geometric(c, fully_connected=True).find_costs([(0, 0)])
    assert cum[0, 0] == 0.0
    assert cum[0, 1] == pytest.approx(1.0 * (2 + 3) / 2, rel=1e-15)
    assert cum[1, 0] == pytest.approx(1.0 * (2 + 5) / 2, rel=1e-15)
    assert cum[1, 1] == pytest.approx(SQRT2 * (2 + 7) / 2, rel=1e-15)  # diagonal is cheapest
    # inf cells: never entered, but a diagonal passes between two of them (corner cutting)
    c = np.array([[1.0, np.inf], [np.inf, 3.0]])
    cum, _ = MCP_Geometric(c, fully_connected=True).find_costs([(0, 0)])
    assert math.isinf(cum[0, 1]) and math.isinf(cum[1, 0])
    assert cum[1, 1] == pytest.approx(SQRT2 * (1 + 3) / 2, rel=1e-15)
    c = np.array([[1.0, np.inf, 1.0]])
    cum, _ = MCP_Geometric(c, fully_connected=True).find_costs([(0, 0)])
    assert math.isinf(cum[0, 2])
    # and uavpath agrees on the same two grids
    cost = np.array([[2.0, 3.0], [5.0, 7.0]])
    got, _, _ = astar(Prepared(np.zeros((2, 2), bool), cost), (0, 0), (1, 1), corner_cutting=True)
    assert got == pytest.approx(SQRT2 * 4.5, rel=1e-15)
    blocked = np.array([[0, 1], [1, 0]], bool)
    cost = np.array([[1.0, 1.0], [1.0, 3.0]])
    got, _, _ = astar(Prepared(blocked, cost), (0, 0), (1, 1), corner_cutting=True)
    assert got == pytest.approx(SQRT2 * 2.0, rel=1e-15)
    got, _, _ = astar(Prepared(blocked, cost), (0, 0), (1, 1))
    assert math.isinf(got)  # without corner cutting it is walled in


@settings(max_examples=40, derandomize=True, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 24),
    w=st.integers(1, 24),
    density=st.floats(0.0, 0.4),
    kind=st.sampled_from(["ones", "int", "float", "smooth"]),
)
def test_corner_cutting_equals_mcp_geometric(seed, h, w, density, kind):
    case = _random_case(seed, h, w, density, kind)
    if case is None:
        return
    rng, blocked, free, cost = case
    p = Prepared(blocked, cost)
    ws = Workspace(blocked.shape)
    mcp_costs = np.where(blocked, np.inf, cost)
    for _ in range(3):
        sy, sx = free[rng.integers(len(free))]
        cum, _ = MCP_Geometric(mcp_costs, fully_connected=True).find_costs([(sy, sx)])
        for gy, gx in free[rng.integers(len(free), size=3)]:
            ref = float(cum[gy, gx])
            c, path, _ = astar(p, (sx, sy), (gx, gy), workspace=ws, corner_cutting=True)
            assert close(c, ref), (c, ref)
            if path is not None:
                assert_connected_path(blocked, path, (sx, sy), (gx, gy))
                assert close(weighted_length(path, cost), c)


def test_all_ones_layer_is_the_unweighted_search_and_jps_refuses_it():
    rng = np.random.default_rng(5)
    for h, w, density in [(30, 40, 0.25), (50, 20, 0.35), (64, 64, 0.1)]:
        blocked = rng.random((h, w)) < density
        free = np.argwhere(~blocked)
        plain, ones = Prepared(blocked), Prepared(blocked, np.ones((h, w)))
        assert not plain.weighted and ones.weighted
        ws = Workspace(blocked.shape)
        for _ in range(25):
            (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
            for cut in (False, True):
                a, _, _ = astar(plain, (sx, sy), (gx, gy), workspace=ws, corner_cutting=cut)
                b, path, _ = astar(ones, (sx, sy), (gx, gy), workspace=ws, corner_cutting=cut)
                assert (math.isinf(a) and math.isinf(b)) or b == pytest.approx(a, rel=1e-12)
                if path is not None and not cut:
                    assert_valid_path(blocked, path, (sx, sy), (gx, gy))
        s = tuple(int(v) for v in free[0][::-1])
        with pytest.raises(ValueError):
            jps(ones, s, s)
        with pytest.raises(ValueError):
            jps(Prepared(blocked, cost_layer(rng, (h, w), "float")), s, s)


def test_weighted_landmarks_keep_the_search_exact_and_expand_no_more():
    rng = np.random.default_rng(13)
    h, w = 60, 80
    blocked = rng.random((h, w)) < 0.25
    cost = smooth_field(rng, (h, w), top=8.0)
    p = Prepared(blocked, cost)
    graph = weighted_graph(blocked, cost)
    free = np.argwhere(~blocked)
    cells = [(int(x), int(y)) for y, x in free[rng.integers(len(free), size=4)]]
    lm = distance_fields(p, cells)
    # the fields themselves are the weighted Dijkstra fields (padded layout)
    for j, (x, y) in enumerate(cells):
        ref = dijkstra(graph, indices=y * w + x, directed=False).reshape(h, w)
        field = lm[j].reshape(h + 2, w + 2)
        inner = field[1:-1, 1:-1]
        fin = np.isfinite(ref)
        assert np.array_equal(fin, np.isfinite(inner))
        np.testing.assert_allclose(inner[fin], ref[fin], rtol=REL)
    ws = Workspace(blocked.shape)
    total_plain = total_lm = 0
    for _ in range(40):
        (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
        ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
        a, _, ea = astar(p, (sx, sy), (gx, gy), workspace=ws)
        b, path, eb = astar(p, (sx, sy), (gx, gy), workspace=ws, landmarks=lm)
        assert close(a, ref) and close(b, ref), (a, b, ref)
        if path is not None:
            assert_valid_path(blocked, path, (sx, sy), (gx, gy))
            assert close(weighted_length(path, cost), b)
        total_plain += ea
        total_lm += eb
    assert total_lm <= total_plain


@pytest.fixture(scope="module")
def weighted_city(city_deg):
    cost = smooth_field(np.random.default_rng(0), city_deg.shape, top=10.0)
    grid = city_deg.with_cost(cost)
    graph = weighted_graph(np.asarray(grid.occupied), np.asarray(grid.cost))
    return grid, graph


def test_planners_on_the_weighted_city(weighted_city, city_endpoints):
    grid, graph = weighted_city
    blocked, cost = np.asarray(grid.occupied), np.asarray(grid.cost)
    assert cost.min() >= 1.0 and cost.max() > 5.0
    (sx, sy), (gx, gy) = city_endpoints
    w = grid.width
    opt = float(dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx])
    assert math.isfinite(opt)

    r = plan(grid, (sx, sy), (gx, gy), "astar")
    assert r.status.solved
    assert close(r.cost, opt), (r.cost, opt)
    assert_valid_path(blocked, r.path, (sx, sy), (gx, gy))
    assert close(weighted_length(r.path, cost), r.cost)
    assert r.risk == pytest.approx(r.cost - unweighted_length(r.path), rel=1e-9, abs=1e-9)
    assert r.risk > 0
    # the unweighted optimum is shorter in length, the weighted one cheaper in cost
    u = plan(grid.with_cost(None), (sx, sy), (gx, gy), "astar")
    assert u.risk == 0.0
    assert unweighted_length(u.path) <= unweighted_length(r.path) + 1e-9
    assert weighted_length(u.path, cost) >= r.cost * (1 - REL)

    a = plan(grid, (sx, sy), (gx, gy), "ade", rng=1, regions=3, pop=10, iterations=5)
    assert a.status.solved, a.message
    assert_valid_path(blocked, a.path, (sx, sy), (gx, gy))
    wa = weighted_length(a.path, cost)
    assert wa >= opt * (1 - REL)
    assert close(wa, a.cost), (wa, a.cost)
    assert a.risk == pytest.approx(a.cost - unweighted_length(a.path), rel=1e-9, abs=1e-9)

    d = plan(grid, (sx, sy), (gx, gy), "de", rng=2, pop=10, iterations=5)
    assert len(d.path) >= 2
    wd = weighted_length(d.path, cost)
    assert close(wd, d.cost), (wd, d.cost)
    assert d.risk == pytest.approx(d.cost - unweighted_length(d.path), rel=1e-9, abs=1e-9)
    if d.status.solved:
        assert_valid_path(blocked, d.path, (sx, sy), (gx, gy))
        assert wd >= opt * (1 - REL)


def test_weighted_astar_on_the_city_matches_dijkstra(weighted_city):
    grid, graph = weighted_city
    blocked = np.asarray(grid.occupied)
    p = Prepared(blocked, grid.cost)
    ws = Workspace(blocked.shape)
    rng = np.random.default_rng(8)
    free = np.argwhere(~blocked)
    w = grid.width
    for _ in range(4):
        sy, sx = free[rng.integers(len(free))]
        dist = dijkstra(graph, indices=sy * w + sx, directed=False)
        for gy, gx in free[rng.integers(len(free), size=3)]:
            c, path, _ = astar(p, (sx, sy), (gx, gy), workspace=ws)
            assert close(c, float(dist[gy * w + gx])), (c, dist[gy * w + gx])
            if path is not None:
                assert_valid_path(blocked, path, (sx, sy), (gx, gy))


@pytest.mark.slow(6)
def test_a_star_is_dijkstra_on_the_sample_city_with_the_urban_preset():
    # The proof on real data: 100 random pairs (10 sources x 10 goals) of the
    # bundled city at 5 m with the urban preset, against scipy on the weighted graph.
    from uavpath import load_map

    grid = load_map(cell="5m", risk="urban")
    assert grid.cost.max() > 1
    h, w = grid.shape
    graph = weighted_graph(grid.occupied, grid.cost)
    rng = np.random.default_rng(2)
    free = np.argwhere(~grid.occupied)
    src = free[rng.choice(len(free), 10, replace=False)]
    dst = free[rng.choice(len(free), 10, replace=False)]
    dist = dijkstra(graph, directed=False, indices=src[:, 0] * w + src[:, 1])
    p, ws = Prepared(grid.occupied, grid.cost), Workspace(grid.shape)
    checked = 0
    for i, (sy, sx) in enumerate(src):
        for gy, gx in dst:
            ref = dist[i, gy * w + gx]
            got, path, _ = astar(p, (int(sx), int(sy)), (int(gx), int(gy)), workspace=ws)
            if math.isinf(ref):
                assert math.isinf(got) and path is None
                continue
            assert close(got, ref), (sx, sy, gx, gy)
            assert close(weighted_length(path, grid.cost), ref)
            assert_valid_path(grid.occupied, path, (int(sx), int(sy)), (int(gx), int(gy)))
            checked += 1
    assert checked >= 80  # most pairs are connected: the comparison is not vacuous
