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
        early = real(pool, path, opts, cell)
        early.box = (0.0, 0.0, 1.0, 1.0)
        return early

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


def test_the_map_is_refused_before_the_dem_as_in_the_serial_order(tmp_path):
    # the DEM is read before the map now, but its error must not come first: a damaged map
    # with a bbox (its box known without reading it) and a bad DEM is the map's error
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a raster")
    osm = tmp_path / "damaged.osm"
    osm.write_text('<?xml version="1.0"?><osm version="0.6"><node id="1" lat="43.75')
    with pytest.raises(MapError, match=r"cannot read OSM file .*damaged\.osm"):
        load_map(osm, bbox=BOUNDS, terrain=bad)


def test_a_grid_not_kept_lets_the_early_arrays_go(monkeypatch, tmp_path):
    # unused early ranges (16 bytes a cell) are not held through the grid's own pass
    import weakref

    real = load._early_ground
    refs = []

    def watched(pool, path, opts, cell):
        early = real(pool, path, opts, cell)
        refs.append(weakref.ref(early._ranges.result()[0]))  # ground_min
        return early

    seen = []
    real_env = envelope.envelope_and_cover

    def spy(*a, ground=None, **k):
        seen.append([r() is None for r in refs])
        return real_env(*a, ground=ground, **k)

    monkeypatch.setattr(load, "_early_ground", watched)
    monkeypatch.setattr(envelope, "envelope_and_cover", spy)
    load_map(_city(tmp_path, across_edge=True), terrain=HGT, agl="30:120", default_height=15)
    assert seen == [[True]]


def test_a_warning_of_the_dem_is_given_once(tmp_path):
    # read twice (early, over the grid's cells, then over the buildings' reach), warned once
    import warnings

    import rasterio
    from rasterio.windows import from_bounds

    with rasterio.open(HGT) as src:
        w, s, e, n = BOUNDS
        win = from_bounds(w - 0.01, s - 0.01, e + 0.01, n + 0.01, src.transform).round_offsets()
        win = win.round_lengths()
        z = src.read(1, window=win)
        profile = dict(driver="GTiff", width=z.shape[1], height=z.shape[0], count=2,
                       dtype=z.dtype, crs=src.crs, transform=src.window_transform(win),
                       nodata=src.nodata)  # fmt: skip
    two = tmp_path / "two_bands.tif"
    with rasterio.open(two, "w", **profile) as dst:
        dst.write(z, 1)
        dst.write(z, 2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_map(_city(tmp_path, across_edge=False), terrain=two, agl="30:120")
    bands = [str(c.message) for c in caught if "bands" in str(c.message)]
    assert len(bands) == 1 and "2 bands" in bands[0], bands
