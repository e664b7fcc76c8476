"""Figures: what the pictures show, read back from matplotlib's artists."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib import pyplot as plt

from uavpath import viz
from uavpath.world.georef import GeoRef
from uavpath.world.grid import Grid


@pytest.mark.parametrize("shape,k", [((7, 9), 2), ((12, 12), 3), ((5, 4), 5), ((3, 8), 1)])
def test_pooling_keeps_the_most_occupied_cell_of_each_block(shape, k):
    rng = np.random.default_rng(sum(shape) + k)
    a = rng.integers(0, 3, shape).astype(np.uint8)
    got = viz._pool_max(a, k)
    h, w = shape
    ref = np.array(
        [[a[i : i + k, j : j + k].max() for j in range(0, w, k)] for i in range(0, h, k)]
    )
    assert np.array_equal(got, ref)


def test_a_wide_grid_is_drawn_pooled_without_losing_a_footprint(monkeypatch):
    # One isolated footprint cell per 3 x 3 block would vanish from a nearest-neighbour
    # picture 3 times coarser; pooled by the block maximum every one stays, and the axes
    # still span the grid's cells exactly.
    monkeypatch.setattr(viz, "PICTURE_CELLS", 10)
    h, w = 31, 40  # k = 4
    buildings = np.zeros((h, w), bool)
    buildings[1::7, 2::9] = True
    occupied = buildings.copy()
    occupied[0, :] = True  # a margin row
    grid = Grid(occupied, buildings, np.zeros((h, w), np.float32), GeoRef("none", 1.0))
    fig, ax = plt.subplots()
    viz.draw_grid(ax, grid)
    img = ax.images[0].get_array()
    assert img.shape == (8, 10)
    ys, xs = np.nonzero(buildings)
    assert np.all(img[ys // 4, xs // 4] == 2)  # every footprint cell's block shows it
    assert np.count_nonzero(img == 2) == len(set(zip(ys // 4, xs // 4, strict=True)))
    assert np.all(img[0][img[0] != 2] == 1)  # the margin row
    assert ax.get_xlim() == (-0.5, w - 0.5)
    assert ax.get_ylim() == (h - 0.5, -0.5)  # no georeference: first map line on top
    plt.close(fig)


def test_importing_and_drawing_changes_no_global_state_of_matplotlib(tmp_path):
    # viz once called matplotlib.use("Agg") on import: a program that had chosen another
    # backend lost it by importing uavpath. Now no backend is chosen, and pyplot (whose
    # figure manager keeps every figure until it is closed) is not even imported.
    import os
    import subprocess
    import sys

    code = f"""
import sys
import matplotlib
import numpy as np
from uavpath import viz
from uavpath.world.georef import GeoRef
from uavpath.world.grid import Grid
b = np.zeros((6, 8), bool)
b[2, 3] = True
grid = Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))
viz.save_grid_png(grid, {str(tmp_path / "g.png")!r})
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
"""
    env = {**os.environ, "MPLBACKEND": "svg"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
