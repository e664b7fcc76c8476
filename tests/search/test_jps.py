"""Jump point search against the same references as A*, with and without a band."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from tests.helpers import assert_valid_path, grid_graph
from uavpath.search.core import Workspace, distance_fields, prepare, projection
from uavpath.search.jps import jps
from uavpath.search.lines import path_cost
from uavpath.world.movingai import read_map, read_scen


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 30),
    w=st.integers(1, 30),
    density=st.floats(0.0, 0.45),
    banded=st.booleans(),
)
def test_cost_equals_dijkstra_on_random_grids(seed, h, w, density, banded):
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    band = None
    allowed = None
    if banded:
        ang = rng.uniform(0, 2 * np.pi)
        u = (math.cos(ang), math.sin(ang))
        o = (rng.uniform(0, w), rng.uniform(0, h))
        lo, hi = sorted(rng.uniform(-10, 10, 2))
        tp = projection(blocked.shape, o, u)
        band = (tp, lo, hi)
        ys, xs = np.mgrid[0:h, 0:w]
        t = (xs - o[0]) * u[0] + (ys - o[1]) * u[1]
        allowed = (t >= lo) & (t <= hi)
    ok = ~blocked if allowed is None else ~blocked & allowed
    free = np.argwhere(ok)
    if len(free) == 0:
        return
    graph = grid_graph(blocked, allowed)
    p = prepare(blocked)
    ws = Workspace(blocked.shape, heap_capacity=2)
    for _ in range(4):
        sy, sx = free[rng.integers(len(free))]
        gy, gx = free[rng.integers(len(free))]
        ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
        cost, path, _ = jps(p, (sx, sy), (gx, gy), band=band, workspace=ws)
        if math.isinf(ref):
            assert math.isinf(cost) and path is None
        else:
            assert cost == pytest.approx(ref, rel=1e-12, abs=1e-12)
            assert path_cost(path) == pytest.approx(cost, rel=1e-9)
            assert_valid_path(blocked, path, (sx, sy), (gx, gy), allowed)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(2, 40),
    w=st.integers(2, 40),
    density=st.floats(0.0, 0.4),
    landmarks=st.booleans(),
    slack=st.sampled_from([-0.2, -1e-6, 1e-9, 0.05, 1.0]),
)
def test_a_search_within_a_cost_finds_the_optimum_or_proves_none_that_cheap(
    seed, h, w, density, landmarks, slack
):
    # ``within``: the scans give up past the cost, so only paths costing at most it survive.
    # It must find the optimum when the optimum is within, and nothing when it is not.
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    free = np.argwhere(~blocked)
    if len(free) < 2:
        return
    p = prepare(blocked)
    lm = None
    if landmarks:
        cells = [tuple(free[i][::-1]) for i in rng.choice(len(free), 2)]
        lm = distance_fields(p, cells)
    graph = grid_graph(blocked)
    ws = Workspace(blocked.shape, heap_capacity=2)
    for _ in range(4):
        sy, sx = free[rng.integers(len(free))]
        gy, gx = free[rng.integers(len(free))]
        ref = dijkstra(graph, indices=sy * w + sx, directed=False)[gy * w + gx]
        if math.isinf(ref) or ref == 0:
            continue
        within = ref * (1.0 + slack)
        cost, path, _ = jps(p, (sx, sy), (gx, gy), workspace=ws, landmarks=lm, within=within)
        if ref <= within:
            assert cost == pytest.approx(ref, rel=1e-12, abs=1e-12)
            assert path_cost(path) == pytest.approx(cost, rel=1e-9)
            assert_valid_path(blocked, path, (sx, sy), (gx, gy), None)
        else:
            assert math.isinf(cost) and path is None


def test_open_grid_and_same_cell():
    b = np.zeros((20, 30), bool)
    cost, path, _ = jps(b, (0, 0), (29, 19))
    assert cost == pytest.approx(10 + 19 * math.sqrt(2))
    assert len(path) == 30
    cost, path, _ = jps(b, (4, 4), (4, 4))
    assert cost == 0 and path.tolist() == [[4, 4]]
    assert jps(b, (4, 4), (4, 4), within=0.0)[0] == 0
    cost, path, _ = jps(b, (4, 4), (4, 4), within=-1.0)  # no path costs that little
    assert math.isinf(cost) and path is None


@pytest.mark.parametrize("name", ["Berlin_1_256", "London_1_512", "Sydney_2_256"])
def test_every_moving_ai_scenario_is_optimal(data_dir, name):
    blocked = read_map(data_dir / f"{name}.map")
    scen = read_scen(data_dir / f"{name}.map.scen")
    p, ws = prepare(blocked), Workspace(blocked.shape)
    bad = []
    for i, s in enumerate(scen):
        cost, path, _ = jps(p, s.start, s.goal, workspace=ws)
        if not math.isclose(cost, s.optimal, rel_tol=1e-6, abs_tol=1e-6):
            bad.append((s.start, s.goal, cost, s.optimal))
        elif i % 10 == 0:
            assert_valid_path(blocked, path, s.start, s.goal)
            assert path_cost(path) == pytest.approx(cost, rel=1e-9)
    assert not bad, f"{len(bad)} of {len(scen)} scenarios not optimal, e.g. {bad[:3]}"
