"""Layered (x, y, level) A* against scipy.sparse.csgraph.dijkstra on a graph built here.

The reference graph is built from the rules of issue 21 by this file's own loops (no code
of uavpath.search.layered): level moves to the 8 neighbours at the same level, diagonals only
when both orthogonal cells are valid at that level, vertical moves of one level within a
cell; a move costs its horizontal metres plus climb_cost per metre up and descent_cost per
metre down.
"""

import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from uavpath.errors import ParameterError, ResourceError
from uavpath.search.core import STAMP_LIMIT, projection
from uavpath.search.layered import (
    BandFlood,
    LayeredGrid,
    LayeredWorkspace,
    column_components,
    layered_astar,
    layered_field,
    layered_path_cost,
    slot,
)

STEPS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]


class World:
    """A layered world and its reference graph, from the rules alone."""

    def __init__(self, floor, ceil, cx, cy, step, climb, descent, window=None, allowed=None):
        self.floor, self.ceil = floor, ceil
        self.allowed = allowed  # bool (h, w): the cells a band lets in (None: all)
        self.h, self.w = floor.shape
        self.cx, self.cy, self.step = cx, cy, step
        self.climb, self.descent = climb, descent
        self.window = window if window is not None else (0, 0, self.w, self.h)
        self.ids = {}
        for y in range(self.h):
            for x in range(self.w):
                for k in range(int(floor[y, x]), int(ceil[y, x]) + 1):
                    self.ids[(x, y, k)] = len(self.ids)

    def ok(self, x, y, k):
        x0, y0, x1, y1 = self.window
        if self.allowed is not None and 0 <= x < self.w and 0 <= y < self.h:
            if not self.allowed[y, x]:
                return False
        return x0 <= x < x1 and y0 <= y < y1 and self.floor[y, x] <= k <= self.ceil[y, x]

    def move_cost(self, a, b):
        """Cost of the move a -> b, or None when it is not a move of the graph."""
        (x, y, k), (nx, ny, nk) = a, b
        if not (self.ok(x, y, k) and self.ok(nx, ny, nk)):
            return None
        dx, dy, dk = nx - x, ny - y, nk - k
        if dk == 0 and max(abs(dx), abs(dy)) == 1:
            if dx and dy:
                if not (self.ok(x + dx, y, k) and self.ok(x, y + dy, k)):
                    return None
                return math.hypot(self.cx, self.cy)
            return self.cx if dx else self.cy
        if dx == 0 and dy == 0 and dk == 1:
            return self.climb * self.step
        if dx == 0 and dy == 0 and dk == -1:
            return self.descent * self.step
        return None

    def graph(self):
        rows, cols, vals = [], [], []
        for a, i in self.ids.items():
            x, y, k = a
            for b in [(x + dx, y + dy, k) for dx, dy in STEPS] + [(x, y, k + 1), (x, y, k - 1)]:
                if b in self.ids:
                    c = self.move_cost(a, b)
                    if c is not None:
                        rows.append(i)
                        cols.append(self.ids[b])
                        vals.append(c)
        n = len(self.ids)
        # explicit zeros (free climbs) stay edges in a csr graph for csgraph
        return coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()

    def path_cost(self, path):
        """The path's cost summed in path order; AssertionError on an invalid move."""
        total = 0.0
        for a, b in zip(path[:-1], path[1:], strict=True):
            c = self.move_cost(tuple(int(t) for t in a), tuple(int(t) for t in b))
            assert c is not None, f"{tuple(a)} -> {tuple(b)} is not a move"
            total += c
        return total

    def grid(self):
        return LayeredGrid(self.floor, self.ceil, cell_m=(self.cx, self.cy), level_step_m=self.step)


def random_world(rng, w, h, blocked):
    base = int(rng.integers(-3, 4))
    floor = base + rng.integers(0, 4, size=(h, w))
    ceil = floor + rng.integers(0, 5, size=(h, w))
    dead = rng.random((h, w)) < blocked
    ceil[dead] = floor[dead] - rng.integers(1, 3, size=int(dead.sum()))  # no valid level
    return floor.astype(np.int64), ceil.astype(np.int64)


weights = st.one_of(st.just(0.0), st.floats(0.0, 12.0), st.sampled_from([1.0, 5.0]))


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    w=st.integers(1, 9),
    h=st.integers(1, 9),
    blocked=st.floats(0.0, 0.4),
    cx=st.floats(0.5, 20.0),
    cy=st.one_of(st.none(), st.floats(0.5, 20.0)),
    step=st.floats(0.5, 20.0),
    climb=weights,
    descent=weights,
    windowed=st.booleans(),
)
def test_cost_equals_dijkstra_on_random_layered_worlds(
    seed, w, h, blocked, cx, cy, step, climb, descent, windowed
):
    rng = np.random.default_rng(seed)
    floor, ceil = random_world(rng, w, h, blocked)
    window = None
    if windowed:
        x0, x1 = sorted(rng.choice(w + 1, size=2, replace=False)) if w > 1 else (0, 1)
        y0, y1 = sorted(rng.choice(h + 1, size=2, replace=False)) if h > 1 else (0, 1)
        window = (int(x0), int(y0), int(x1), int(y1))
    world = World(floor, ceil, cx, cx if cy is None else cy, step, climb, descent, window)
    nodes = [n for n in world.ids if world.ok(*n)]
    if not nodes:
        return
    graph = world.graph()
    grid = world.grid()
    ws = LayeredWorkspace(grid, heap_capacity=2)  # tiny heap: exercises the regrowth
    for _ in range(4):
        s = nodes[rng.integers(len(nodes))]
        t = nodes[rng.integers(len(nodes))]
        ref = dijkstra(graph, directed=True, indices=world.ids[s])[world.ids[t]]
        r = layered_astar(
            grid, s, t, climb_cost=climb, descent_cost=descent, window=window, workspace=ws
        )
        if math.isinf(ref):
            event("no path")
            assert not r.found and math.isinf(r.cost) and r.path.shape == (0, 3)
            continue
        event("path with vertical moves" if len(set(r.path[:, 2])) > 1 else "level path")
        assert r.found
        assert r.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert tuple(r.path[0]) == s and tuple(r.path[-1]) == t
        assert world.path_cost(r.path) == pytest.approx(r.cost, rel=1e-12, abs=1e-12)
        # the module's own summing gives the search's cost bit for bit
        assert layered_path_cost(grid, r.path, climb_cost=climb, descent_cost=descent) == r.cost


def test_many_queries_on_one_workspace_match_dijkstra():
    rng = np.random.default_rng(5)
    floor, ceil = random_world(rng, 25, 20, 0.2)
    world = World(floor, ceil, 5.0, 3.0, 10.0, 2.0, 0.5)
    graph, grid = world.graph(), world.grid()
    ws = LayeredWorkspace(grid)
    nodes = list(world.ids)
    ws.state[0] = STAMP_LIMIT - 3  # the stamps wrap around during these queries
    for _ in range(60):
        s = nodes[rng.integers(len(nodes))]
        t = nodes[rng.integers(len(nodes))]
        ref = dijkstra(graph, indices=world.ids[s])[world.ids[t]]
        r = layered_astar(grid, s, t, climb_cost=2.0, descent_cost=0.5, workspace=ws)
        assert r.cost == pytest.approx(ref, rel=1e-9) or (math.isinf(ref) and not r.found)
    assert ws.state[0] < 100  # numbering restarted


def wall_world(wall_floor):
    """9 x 5 cells of 5 m, levels 0..3 (10 m apart); column x = 4 has levels wall_floor..3
    on rows 0-3 (a building that must be crossed at wall_floor) and is open on row 4."""
    floor = np.zeros((5, 9), dtype=np.int64)
    ceil = np.full((5, 9), 3, dtype=np.int64)
    floor[0:4, 4] = wall_floor
    return LayeredGrid(floor, ceil, cell_m=5.0, level_step_m=10.0)


def test_wall_is_climbed_when_climbing_is_cheap():
    grid = wall_world(3)
    r = layered_astar(grid, (0, 2, 0), (8, 2, 0), climb_cost=0.1, descent_cost=0.1)
    # over: 8 cells x 5 m + 3 levels x 10 m up and down at 0.1 per metre = 46 m, against
    # 48.28 m around (via (4, 4))
    assert r.cost == pytest.approx(46.0, rel=1e-12)
    assert r.path[:, 2].max() == 3
    assert all(k == 3 for x, y, k in r.path if x == 4)
    assert not any(y == 4 for _, y, _ in r.path)


def test_wall_is_gone_around_when_climbing_is_dear():
    grid = wall_world(3)
    r = layered_astar(grid, (0, 2, 0), (8, 2, 0), climb_cost=1.0, descent_cost=1.0)
    around = 4 * 5.0 * math.sqrt(2) + 4 * 5.0  # 4 diagonals and 4 straight steps
    assert r.cost == pytest.approx(around, rel=1e-12)  # over would cost 100 m
    assert (r.path[:, 2] == 0).all()
    assert [tuple(p[:2]) for p in r.path if p[0] == 4] == [(4, 4)]


def test_ceiling_forces_going_around():
    # The ridge's lowest level (6) is above the ceiling of its neighbours (3): even free
    # climbs cannot take the path over it.
    floor = np.zeros((5, 9), dtype=np.int64)
    ceil = np.full((5, 9), 3, dtype=np.int64)
    floor[0:4, 4], ceil[0:4, 4] = 6, 9
    grid = LayeredGrid(floor, ceil, cell_m=5.0, level_step_m=10.0)
    r = layered_astar(grid, (0, 2, 0), (8, 2, 0), climb_cost=0.0, descent_cost=0.0)
    assert r.cost == pytest.approx(4 * 5.0 * math.sqrt(2) + 4 * 5.0, rel=1e-12)
    assert not any(x == 4 and y < 4 for x, y, _ in r.path)
    # with the ridge's floor at the ceiling (3), the same free climbs go straight over it
    floor[0:4, 4] = 3
    grid = LayeredGrid(floor, ceil, cell_m=5.0, level_step_m=10.0)
    r = layered_astar(grid, (0, 2, 0), (8, 2, 0), climb_cost=0.0, descent_cost=0.0)
    assert r.cost == pytest.approx(40.0, rel=1e-12)
    assert (4, 2, 3) in [tuple(p) for p in r.path]


def corner_grid(corner_floor, corner_ceil, other=(0, 2)):
    """2 x 2 cells of 3 m (x) by 4 m (y), levels 0..2; cell (1, 0) has the given levels and
    cell (0, 1) ``other``."""
    floor = np.zeros((2, 2), dtype=np.int64)
    ceil = np.full((2, 2), 2, dtype=np.int64)
    floor[0, 1], ceil[0, 1] = corner_floor, corner_ceil
    floor[1, 0], ceil[1, 0] = other
    return LayeredGrid(floor, ceil, cell_m=(3.0, 4.0), level_step_m=10.0)


def test_diagonal_does_not_cut_a_corner_blocked_at_its_level():
    grid = corner_grid(1, 2)  # (1, 0) blocked at level 0 only
    r = layered_astar(grid, (0, 0, 0), (1, 1, 0), climb_cost=0.0, descent_cost=0.0)
    # the 5 m diagonal at level 0 would clip (1, 0); at level 1 it is allowed
    assert r.cost == pytest.approx(5.0)
    assert [tuple(p) for p in r.path] == [(0, 0, 0), (0, 0, 1), (1, 1, 1), (1, 1, 0)]
    r = layered_astar(grid, (0, 0, 0), (1, 1, 0), climb_cost=1.0, descent_cost=1.0)
    assert r.cost == pytest.approx(7.0)  # 20 m of climb and descent: round the corner
    assert [tuple(p) for p in r.path] == [(0, 0, 0), (0, 1, 0), (1, 1, 0)]


def test_diagonal_past_a_corner_blocked_at_every_level():
    grid = corner_grid(1, 0)  # (1, 0) has no valid level
    r = layered_astar(grid, (0, 0, 0), (1, 1, 0), climb_cost=0.0, descent_cost=0.0)
    assert r.cost == pytest.approx(7.0)
    grid = corner_grid(1, 0, other=(2, 2))  # and (0, 1) only at level 2
    r = layered_astar(grid, (0, 0, 0), (1, 1, 0), climb_cost=0.0, descent_cost=0.0)
    assert r.cost == pytest.approx(4.0 + 3.0)  # via (0, 1, 2), climbs free
    grid = corner_grid(1, 0, other=(1, 0))  # both corners blocked: the diagonal is the only way
    r = layered_astar(grid, (0, 0, 0), (1, 1, 0), climb_cost=0.0, descent_cost=0.0)
    assert not r.found and math.isinf(r.cost) and r.path.shape == (0, 3)


def test_unequal_climb_and_descent_costs_are_directed():
    # one cell with levels 0..4: up 4 levels at 5 per metre, down at 1 per metre
    grid = LayeredGrid(np.zeros((1, 1), np.int64), np.full((1, 1), 4), cell_m=5.0)
    up = layered_astar(grid, (0, 0, 0), (0, 0, 4), climb_cost=5.0, descent_cost=1.0)
    down = layered_astar(grid, (0, 0, 4), (0, 0, 0), climb_cost=5.0, descent_cost=1.0)
    assert (up.cost, down.cost) == (200.0, 40.0)


def test_same_input_gives_the_same_path():
    rng = np.random.default_rng(3)
    floor, ceil = random_world(rng, 40, 30, 0.15)
    ceil = np.maximum(ceil, floor + 2)  # fewer cells blocked: many equal-cost paths
    floor[::7, :] = floor.min()  # flat strips: many ties
    grid = LayeredGrid(floor, ceil, cell_m=5.0, level_step_m=10.0)
    s, t = (0, 0, int(floor[0, 0])), (39, 29, int(floor[29, 39]))
    runs = [
        layered_astar(grid, s, t, climb_cost=0.0, descent_cost=0.0),
        layered_astar(LayeredGrid(floor.copy(), ceil.copy(), cell_m=5.0), s, t,
                      climb_cost=0.0, descent_cost=0.0),
    ]  # fmt: skip
    ws = LayeredWorkspace(grid)
    layered_astar(grid, t, s, climb_cost=1.0, descent_cost=3.0, workspace=ws)  # dirty it
    runs.append(layered_astar(grid, s, t, climb_cost=0.0, descent_cost=0.0, workspace=ws))
    assert runs[0].found
    for r in runs[1:]:
        assert np.array_equal(r.path, runs[0].path)
        assert r.cost == runs[0].cost and r.expanded == runs[0].expanded


def test_window_confines_the_search():
    grid = wall_world(3)
    # the window excludes row 4, so with dear climbs the path must go over after all
    r = layered_astar(
        grid, (0, 2, 0), (8, 2, 0), climb_cost=1.0, descent_cost=1.0, window=(0, 0, 9, 4)
    )
    assert r.cost == pytest.approx(100.0)
    assert r.path[:, 1].max() < 4
    r = layered_astar(
        grid, (0, 2, 0), (3, 2, 0), climb_cost=1.0, descent_cost=1.0, window=(0, 0, 4, 5)
    )
    assert r.path[:, 0].max() <= 3


def test_input_arrays_are_not_modified():
    floor = np.zeros((3, 3), np.int64)
    ceil = np.full((3, 3), 2, np.int64)
    before = (floor.copy(), ceil.copy())
    grid = LayeredGrid(floor, ceil, cell_m=1.0)
    layered_astar(grid, (0, 0, 0), (2, 2, 2), climb_cost=1.0, descent_cost=1.0)
    assert np.array_equal(floor, before[0]) and np.array_equal(ceil, before[1])
    assert grid.nodes == 27


OK = dict(climb_cost=1.0, descent_cost=1.0)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: LayeredGrid(np.zeros(4, int), np.zeros(4, int), cell_m=1.0), "2-D"),
        (lambda: LayeredGrid(np.zeros((2, 2)), np.zeros((2, 2), int), cell_m=1.0), "integer"),
        (lambda: LayeredGrid(np.zeros((2, 2), int), np.zeros((2, 3), int), cell_m=1.0), "shape"),
        (lambda: LayeredGrid(np.zeros((2, 2), int), np.zeros((2, 2), int), cell_m=0.0), "> 0"),
        (
            lambda: LayeredGrid(np.zeros((2, 2), int), np.zeros((2, 2), int), cell_m=(1, 2, 3)),
            "cell_m",
        ),  # fmt: skip
        (
            lambda: LayeredGrid(
                np.zeros((2, 2), int), np.zeros((2, 2), int), cell_m=1, level_step_m=math.nan
            ),
            "level_step_m",
        ),
        (
            lambda: LayeredGrid(np.full((2, 2), 2**40), np.full((2, 2), 2**40), cell_m=1.0),
            "within",
        ),
    ],
)
def test_bad_grids_are_refused(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


@pytest.mark.parametrize(
    ("start", "goal", "kw", "match"),
    [
        ((0, 0, 0), (2, 2, 0), dict(climb_cost=-1.0, descent_cost=1.0), "climb_cost"),
        ((0, 0, 0), (2, 2, 0), dict(climb_cost=1.0, descent_cost=math.inf), "descent_cost"),
        ((0, 0, 0), (2, 2, 0), dict(climb_cost="x", descent_cost=1.0), "climb_cost"),
        ((0, 0, 5), (2, 2, 0), OK, "start level 5 is not valid in cell \\(0, 0\\)"),
        ((0, 0, 0), (3, 0, 0), OK, "goal cell \\(3, 0\\) is outside the grid"),
        ((1, 1, 1), (2, 2, 0), OK, "start cell \\(1, 1\\) has no valid level"),
        ((0, 0), (2, 2, 0), OK, "start must be a node"),
        ((0, 0, 0), (2, 2, 0), dict(OK, window=(0, 0, 2, 2)), "goal cell .* outside the window"),
        ((0, 0, 0), (2, 2, 0), dict(OK, window=(2, 0, 1, 3)), "window"),
        ((0, 0, 0), (2, 2, 0), dict(OK, window=(0, 0, 4, 3)), "window"),
    ],
)
def test_bad_queries_are_refused(start, goal, kw, match):
    floor = np.zeros((3, 3), np.int64)
    ceil = np.full((3, 3), 2, np.int64)
    floor[1, 1] = 3  # no valid level at (1, 1)
    grid = LayeredGrid(floor, ceil, cell_m=1.0)
    with pytest.raises(ParameterError, match=match):
        layered_astar(grid, start, goal, **kw)


def test_workspace_of_another_grid_is_refused():
    a = LayeredGrid(np.zeros((3, 3), int), np.full((3, 3), 2), cell_m=1.0)
    b = LayeredGrid(np.zeros((3, 3), int), np.full((3, 3), 1), cell_m=1.0)
    with pytest.raises(ParameterError, match="workspace"):
        layered_astar(a, (0, 0, 0), (2, 2, 0), workspace=LayeredWorkspace(b), **OK)


def test_path_cost_refuses_a_path_that_is_not_a_move_sequence():
    grid = corner_grid(1, 2)
    with pytest.raises(ParameterError, match="cuts a corner"):
        layered_path_cost(grid, [(0, 0, 0), (1, 1, 0)], **OK)
    with pytest.raises(ParameterError, match="not a move"):
        layered_path_cost(grid, [(0, 0, 0), (0, 0, 2)], **OK)
    with pytest.raises(ParameterError, match="not valid"):
        layered_path_cost(grid, [(0, 0, 0), (1, 0, 0)], **OK)


def test_a_graph_too_large_to_number_is_refused_before_any_allocation():
    floor = np.zeros((2, 2), np.int64)
    ceil = np.zeros((2, 2), np.int64)
    ceil[0, 0] = 2**30  # one cell with 2^30 + 1 levels: 16 cells x that many slots
    with pytest.raises(ResourceError, match="slots"):
        LayeredGrid(floor, ceil, cell_m=1.0)


def test_start_equal_to_goal_is_a_one_node_path():
    grid = wall_world(3)
    r = layered_astar(grid, (4, 1, 3), (4, 1, 3), climb_cost=5.0, descent_cost=1.0)
    assert r.found and r.cost == 0.0 and r.path.tolist() == [[4, 1, 3]] and r.expanded == 1


@settings(max_examples=120, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    w=st.integers(1, 9),
    h=st.integers(1, 9),
    blocked=st.floats(0.0, 0.4),
    climb=weights,
    descent=weights,
    angle=st.floats(0.0, 2 * math.pi),
    width=st.floats(0.0, 6.0),
)
def test_band_limit_and_landmarks_keep_the_cost_of_dijkstra_in_the_band(
    seed, w, h, blocked, climb, descent, angle, width
):
    """ADE's region search: inside a band (a strip of the projection on a direction, the
    corners of a diagonal included), with landmark fields and with a limit, the cost is
    scipy's Dijkstra cost on the graph of the band's cells; a search stopped at a limit
    returns a bound above the limit and not above that cost."""
    rng = np.random.default_rng(seed)
    floor, ceil = random_world(rng, w, h, blocked)
    grid = LayeredGrid(floor, ceil, cell_m=4.0, level_step_m=3.0)
    o = (int(rng.integers(w)), int(rng.integers(h)))
    tp = projection((h, w), o, (math.cos(angle), math.sin(angle)))
    t0 = float(rng.uniform(-4.0, 4.0))
    tmin, tmax = t0, t0 + width
    inside = ((tp >= tmin) & (tp <= tmax)).reshape(h + 2, w + 2)[1:-1, 1:-1]
    band = World(floor, ceil, 4.0, 4.0, 3.0, climb, descent, allowed=inside)
    whole = World(floor, ceil, 4.0, 4.0, 3.0, climb, descent)
    nodes = [n for n in band.ids if band.ok(*n)]
    if not nodes:
        return
    gb, gw = band.graph(), whole.graph()
    # landmark fields from and to random nodes of the whole graph, checked against scipy
    a = list(whole.ids)[rng.integers(len(whole.ids))]
    b = list(whole.ids)[rng.integers(len(whole.ids))]
    fa = layered_field(grid, a, climb_cost=climb, descent_cost=descent)
    tb = layered_field(grid, b, climb_cost=climb, descent_cost=descent, reverse=True)
    ref_a = dijkstra(gw, indices=whole.ids[a])
    ref_b = dijkstra(gw.T.tocsr(), indices=whole.ids[b])
    for n, i in whole.ids.items():
        q = int(slot(grid, *n))
        assert fa[q] == pytest.approx(ref_a[i], rel=1e-9, abs=1e-12)
        assert tb[q] == pytest.approx(ref_b[i], rel=1e-9, abs=1e-12)
    ws = LayeredWorkspace(grid, heap_capacity=2)
    for _ in range(4):
        s = nodes[rng.integers(len(nodes))]
        t = nodes[rng.integers(len(nodes))]
        ref = dijkstra(gb, indices=band.ids[s])[band.ids[t]]
        kw = dict(climb_cost=climb, descent_cost=descent, band=(tp, tmin, tmax), workspace=ws)
        for lm in (None, (fa, tb)):
            r = layered_astar(grid, s, t, landmarks=lm, **kw)
            if math.isinf(ref):
                assert not r.found and not r.stopped
                continue
            assert r.found and r.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
            assert band.path_cost(r.path) == pytest.approx(r.cost, rel=1e-12, abs=1e-12)
            if ref > 0:
                cut = layered_astar(grid, s, t, landmarks=lm, limit=ref * 0.7 - 1e-6, **kw)
                assert cut.stopped and not cut.found
                assert ref * 0.7 - 1e-6 < cut.cost <= ref * (1 + 1e-9) + 1e-12
            kept = layered_astar(grid, s, t, landmarks=lm, limit=ref * 1.001 + 1e-9, **kw)
            assert kept.found and kept.cost == r.cost


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), w=st.integers(1, 12), h=st.integers(1, 12),
       blocked=st.floats(0.0, 0.6))  # fmt: skip
def test_column_components_are_the_graphs_and_the_band_flood_its_reach(seed, w, h, blocked):
    """Two nodes are joined by a path exactly when their cells' column labels agree (scipy's
    Dijkstra on the reference graph says whether a path exists), and the band flood says
    whether one exists inside a band."""
    rng = np.random.default_rng(seed)
    floor, ceil = random_world(rng, w, h, blocked)
    grid = LayeredGrid(floor, ceil, cell_m=5.0)
    labels = column_components(grid)
    world = World(floor, ceil, 5.0, 5.0, 10.0, 1.0, 1.0)
    assert ((labels == 0) == (ceil < floor)).all()
    nodes = list(world.ids)
    if not nodes:
        return
    graph = world.graph()
    tp = projection((h, w), (0, 0), (0.6, 0.8))
    tmin, tmax = float(rng.uniform(-2, 4)), float(rng.uniform(4, 12))
    inside = ((tp >= tmin) & (tp <= tmax)).reshape(h + 2, w + 2)[1:-1, 1:-1]
    band = World(floor, ceil, 5.0, 5.0, 10.0, 1.0, 1.0, allowed=inside)
    gb = band.graph()
    flood = BandFlood(grid)
    for _ in range(6):
        s = nodes[rng.integers(len(nodes))]
        t = nodes[rng.integers(len(nodes))]
        d = dijkstra(graph, indices=world.ids[s])[world.ids[t]]
        assert (labels[s[1], s[0]] == labels[t[1], t[0]]) == math.isfinite(d)
        if band.ok(*s) and band.ok(*t):
            db = dijkstra(gb, indices=band.ids[s])[band.ids[t]]
            assert flood.connected(s[:2], t[:2], tp, tmin, tmax) == math.isfinite(db)
