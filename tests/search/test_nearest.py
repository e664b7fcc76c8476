"""nearest_free: the free cell nearest a cell, against a brute-force scan of every free cell."""

import numpy as np
import pytest

from uavpath.search.nearest import nearest_free


def _reference(occupied, x, y):
    """Every free cell's squared distance from the clamped (x, y); the least, then the
    lowest row, then the lowest column."""
    h, w = occupied.shape
    x, y = min(max(x, 0), w - 1), min(max(y, 0), h - 1)
    ys, xs = np.nonzero(~occupied)
    if len(xs) == 0:
        return None
    best = min(zip(((xs - x) ** 2 + (ys - y) ** 2).tolist(), ys.tolist(), xs.tolist(), strict=True))
    return (best[2], best[1])


def test_one_percent_free_in_a_far_corner_is_found():
    # The search used to double its square only while the radius stayed within the grid's
    # size, so from the far side of a 100 x 100 grid it never looked past radius 64 and said
    # "the grid has no free cell" with 1 % of the grid free.
    occ = np.ones((100, 100), bool)
    occ[90:, 90:] = False  # 100 cells of 10,000 free
    assert nearest_free(occ, 0, 0) == (90, 90)
    assert nearest_free(occ, 5, 50) == (90, 90)
    occ = np.ones((100, 100), bool)
    occ[99, 99] = False
    assert nearest_free(occ, 0, 0) == (99, 99)


def test_a_cell_found_in_the_whole_grid_is_returned_after_widening():
    # Radius 64 covers the whole 65 x 65 grid and finds the one free cell, 90.5 cells away;
    # the square then widens to that distance, beyond the grid's size, where the search
    # used to stop and return None.
    occ = np.ones((65, 65), bool)
    occ[0, 64] = False
    assert nearest_free(occ, 0, 64) == (64, 0) == _reference(occ, 0, 64)


@pytest.mark.parametrize("free_fraction", [0.0005, 0.01, 0.1, 0.6])
def test_matches_a_brute_force_scan(free_fraction):
    rng = np.random.default_rng(int(free_fraction * 1e4))
    for _ in range(40):
        h, w = (int(v) for v in rng.integers(1, 90, size=2))
        occ = rng.random((h, w)) >= free_fraction
        if rng.random() < 0.5:  # free cells in one clump, far from most queries
            occ[:] = True
            cy, cx = int(rng.integers(0, h)), int(rng.integers(0, w))
            occ[cy : cy + 3, cx : cx + 3] = False
        x, y = int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5))
        assert nearest_free(occ, x, y) == _reference(occ, x, y), (h, w, x, y)


def test_ties_go_to_the_lowest_row_then_the_lowest_column():
    occ = np.ones((9, 9), bool)
    for cx, cy in [(6, 4), (2, 4), (4, 6), (4, 2)]:  # all 2 cells from (4, 4)
        occ[cy, cx] = False
    assert nearest_free(occ, 4, 4) == (4, 2)
    occ[2, 4] = True
    assert nearest_free(occ, 4, 4) == (2, 4)


def test_a_free_cell_is_its_own_nearest_and_a_full_grid_has_none():
    occ = np.zeros((4, 5), bool)
    assert nearest_free(occ, 3, 2) == (3, 2)
    assert nearest_free(occ, 10, -3) == (4, 0)  # clamped onto the grid
    assert nearest_free(np.ones((4, 5), bool), 1, 1) is None
    assert nearest_free(np.ones((0, 0), bool), 0, 0) is None


def test_the_grid_and_the_paper_endpoints_find_the_far_free_cells():
    from uavpath.planners.problem import paper_cell
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    occ = np.ones((100, 100), bool)
    occ[95:, 95:] = False
    grid = Grid(occ, occ, np.zeros(occ.shape, np.float32), GeoRef("none", 1.0))
    assert grid.nearest_free(0, 0) == (95, 95)
    assert paper_cell(grid, "start")[0] == (95, 95)
