"""The terrain's pass over the cells runs while the buildings are read
(``load._early_ground``): the grid is the one the serial order gives, bit for bit. The early
ranges are used only when the terrain read after the buildings has the same samples."""

from pathlib import Path

import numpy as np
import pytest

import uavpath.world.envelope as envelope
import uavpath.world.load as load
from tests.osmxml import write_osm
from uavpath import load_map
from uavpath.errors import MapError

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
HGT = SHARED / "dem" / "N43E007.hgt"
#: A header box on Monaco's hillside, with its first void (7.42833, 43.75917) inside.
BOUNDS = (7.421, 43.752, 7.434, 43.762)


def _square(nid, lon, lat, d):
    return {
        nid + k: (lon + dx, lat + dy) for k, (dx, dy) in enumerate([(0, 0), (d, 0), (d, d), (0, d)])
    }


def _city(tmp_path, *, across_edge: bool):
    """Two buildings inside the header box; with ``across_edge`` a third reaching 400 m past
    its east edge (its ground lies beyond the grid, so the terrain is read further)."""
    nodes = {**_square(1, 7.424, 43.754, 0.0005), **_square(11, 7.430, 43.759, 0.0004)}
    ways = {
        100: ([1, 2, 3, 4, 1], {"building": "yes", "height": "12"}),
        101: ([11, 12, 13, 14, 11], {"building": "yes"}),
    }
    if across_edge:
        nodes |= {
            21: (7.433, 43.755),
            22: (7.439, 43.755),
            23: (7.439, 43.756),
            24: (7.433, 43.756),
        }
        ways[102] = ([21, 22, 23, 24, 21], {"building": "yes", "height": "9"})
    return write_osm(tmp_path / "hill.osm", nodes, ways, bounds=BOUNDS)


def _grids(monkeypatch, path, **kw):
    """(grid with the early pass, grid without it, whether each took ranges computed early)."""
    used = []
    real = envelope.envelope_and_cover

    def spy(*a, ground=None, **k):
        used.append(ground is not None)
        return real(*a, ground=ground, **k)

    monkeypatch.setattr(envelope, "envelope_and_cover", spy)
    opts = dict(terrain=HGT, default_height=15, clearance=10, agl="30:120", **kw)
    early = load_map(path, **opts)
    with monkeypatch.context() as m:
        m.setattr(load, "_early_ground", lambda *a, **k: None)
        late = load_map(path, **opts)
    return early, late, used


def _same(a, b):
    for name in ("ground_max", "ground_min", "roof_max"):
        x, y = getattr(a.envelope, name), getattr(b.envelope, name)
        assert x.tobytes() == y.tobytes(), name
    assert np.array_equal(a.occupied, b.occupied)
    assert a.terrain.voids_filled == b.terrain.voids_filled > 0


def test_the_early_ground_pass_gives_the_serial_grid(monkeypatch, tmp_path):
    early, late, used = _grids(monkeypatch, _city(tmp_path, across_edge=False))
    assert used == [True, False]  # the first load took the early ranges, the second not
    _same(early, late)


def test_a_terrain_read_further_is_not_given_the_early_ranges(monkeypatch, tmp_path):
    # The building across the edge makes the late read's window wider: its surface agrees
    # with the early one to ~1e-10 m only, so the ranges are computed again, on it.
    early, late, used = _grids(monkeypatch, _city(tmp_path, across_edge=True))
    assert used == [False, False]
    _same(early, late)


def test_a_bbox_other_than_the_started_one_is_not_given_the_early_ranges(monkeypatch, tmp_path):
    real = load._early_ground

    def elsewhere(pool, path, opts, cell):
        return real(pool, path, opts, cell)._replace(box=(0.0, 0.0, 1.0, 1.0))

    monkeypatch.setattr(load, "_early_ground", elsewhere)
    early, late, used = _grids(monkeypatch, _city(tmp_path, across_edge=False))
    assert used == [False, False]
    _same(early, late)


def test_a_dem_that_fails_early_fails_in_the_serial_words(tmp_path):
    # the early read swallows its error; the late read gives the one it always gave
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a raster")
    with pytest.raises(MapError, match=r"cannot read terrain .*bad\.tif"):
        load_map(_city(tmp_path, across_edge=False), terrain=bad)
