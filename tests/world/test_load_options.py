"""load_map's options per kind of input: applied, or refused with one line; never dropped.

Also the checks made before anything is allocated (the memory estimate) and the refusal of
damaged saved grids and Moving AI maps.
"""

import json
import math
import warnings

import numpy as np
import pytest

from uavpath import load_map
from uavpath.errors import MapError, ParameterError, ResourceError
from uavpath.planners.problem import check_endpoints
from uavpath.world import resources
from uavpath.world.georef import GeoRef
from uavpath.world.grid import Grid
from uavpath.world.load import check_map_options
from uavpath.world.movingai import read_map, write_map
from uavpath.world.obstacles import NO_FLY

# A wall of a zone across the courtyard map's free street (lon 10.0012..10.0020), open to
# the north: lon/lat degrees.
WALL = [[10.0014, 49.9990], [10.0018, 49.9990], [10.0018, 50.0016], [10.0014, 50.0016]]


def _zone(path, ring=WALL):
    geom = {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}
    path.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": geom}))
    return path


@pytest.fixture(scope="module")
def saved(tmp_path_factory, data_dir):
    """The courtyard map at 1 m cells, 3 m margin, saved as .npz; and a Moving AI map."""
    d = tmp_path_factory.mktemp("saved")
    load_map(data_dir / "courtyard.osm", cell="1m", margin="3m").save(d / "g.npz")
    write_map(d / "m.map", np.zeros((6, 8), bool))
    return d


@pytest.mark.parametrize(
    "key, value",
    [
        ("bbox", "10,50,10.001,50.001"),
        ("cell", "2m"),
        ("altitude", 10.0),
        ("clearance", 1.0),
        ("default_height", 5.0),
    ],
)
@pytest.mark.parametrize("name", ["g.npz", "m.map"])
def test_an_option_a_grid_file_cannot_take_is_refused(saved, name, key, value):
    with pytest.raises(ParameterError, match=rf"^{key} does not apply to .*\({name}\)"):
        load_map(saved / name, **{key: value})


def test_no_fly_and_raster_are_refused_on_a_moving_ai_map(saved, tmp_path):
    nf = _zone(tmp_path / "z.geojson")
    with pytest.raises(ParameterError, match="^no_fly does not apply .* no georeference"):
        load_map(saved / "m.map", no_fly=nf)
    with pytest.raises(ParameterError, match="^raster does not apply"):
        load_map(saved / "m.map", raster="centre")


@pytest.mark.parametrize("name", ["g.npz", "m.map", None])
def test_a_missing_no_fly_file_is_an_error_on_every_input(saved, name, data_dir):
    path = saved / name if name else data_dir / "courtyard.osm"
    # a .map takes no no-fly file at all; the others name the missing one
    match = "^no_fly does not apply" if name == "m.map" else "^no-fly file not found: .*missing"
    with pytest.raises((MapError, ParameterError), match=match):
        load_map(path, no_fly=saved / "missing.geojson")


def test_no_fly_on_a_saved_grid_is_the_same_as_on_its_osm_file(saved, data_dir, tmp_path):
    nf = _zone(tmp_path / "z.geojson")
    direct = load_map(data_dir / "courtyard.osm", cell="1m", margin="3m", no_fly=nf)
    on_npz = load_map(saved / "g.npz", no_fly=nf)
    for layer in ("occupied", "buildings", "clearance"):
        assert np.array_equal(getattr(on_npz, layer), getattr(direct, layer)), layer
    assert on_npz.obstacles.count(NO_FLY) == 1 and on_npz.meta["no_fly_zones"] == 1
    assert (on_npz.margin_m, on_npz.n_buildings) == (3.0, direct.n_buildings)
    # the zone added to a saved grid is saved with it, and kept on reading back
    on_npz.save(tmp_path / "z.npz")
    assert load_map(tmp_path / "z.npz").obstacles.count(NO_FLY) == 1
    # a start inside the zone is refused as being in a no-fly zone, not in a building
    x, y = (int(v) for v in on_npz.georef.lonlat_to_cell(10.0016, 50.0008))
    _, _, bad, why = check_endpoints(on_npz, (x, y), (1, 1))
    assert bad is not None and f"({x}, {y}) is inside no-fly zone 1" in why


def test_a_saved_grid_re_rasterized_with_its_own_margin_is_unchanged(saved, data_dir):
    g = Grid.load(saved / "g.npz")
    again = load_map(saved / "g.npz", raster="centre")
    assert again.raster == "centre" and again.margin_m == 3.0
    same = load_map(saved / "g.npz", raster="conservative")  # its own rule: as saved
    assert np.array_equal(same.occupied, g.occupied)
    cells = load_map(data_dir / "courtyard.osm", cell="1m", margin=2)
    cells.save(saved / "cells.npz")
    nf = _zone(saved / "z.geojson")
    assert np.array_equal(
        load_map(saved / "cells.npz", no_fly=nf).occupied,
        load_map(data_dir / "courtyard.osm", cell="1m", margin=2, no_fly=nf).occupied,
    )


def test_defaults_are_resolved_per_input(data_dir):
    a = load_map(data_dir / "courtyard.osm")
    with pytest.warns(UserWarning, match="no effect"):  # a clearance given, without altitude
        b = load_map(data_dir / "courtyard.osm", cell="5m", clearance=0.0)
    assert np.array_equal(a.occupied, b.occupied) and a.meta == b.meta
    assert a.meta["clearance_m"] == 0.0


@pytest.mark.parametrize(
    "key, value",
    [
        ("altitude", -10.0),
        ("altitude", 0.0),
        ("altitude", math.nan),
        ("altitude", math.inf),
        ("altitude", 10_001.0),
        ("altitude", "10"),
        ("clearance", -5.0),
        ("clearance", math.nan),
        ("clearance", 1_001.0),
        ("default_height", -1.0),
        ("default_height", math.nan),
        ("default_height", 1_001.0),
    ],
)
def test_unsafe_heights_are_refused(data_dir, key, value):
    opts = {"altitude": 20.0, key: value}
    with pytest.raises(ParameterError, match=rf"^{key} must be a finite number of metres in"):
        load_map(data_dir / "courtyard.osm", **opts)


def test_heights_at_the_bounds_are_taken(data_dir):
    check_map_options(altitude=10_000.0, clearance=1_000.0, default_height=0.0)


def test_clearance_or_default_height_without_altitude_is_a_warning(data_dir):
    with pytest.warns(UserWarning, match="clearance and default_height without an altitude"):
        load_map(data_dir / "courtyard.osm", clearance=2.0, default_height=6.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_map(data_dir / "courtyard.osm", altitude=20.0, clearance=2.0)


def test_the_error_for_an_absurd_cell_is_one_short_line():
    for cell in ("1e-300deg", "1e-320deg", "1e-300m"):
        with pytest.raises(ParameterError) as e:
            load_map(cell=cell)
        assert "exceeds the limit" in str(e.value) and len(str(e.value)) < 150


def test_a_grid_larger_than_the_memory_available_is_refused_first(monkeypatch, data_dir, saved):
    monkeypatch.setattr(resources, "available_memory", lambda: 500_000)
    with pytest.raises(ResourceError, match=r"needs about 2 MB of memory at its peak \(40 b"):
        load_map(data_dir / "courtyard.osm", cell="1m")  # 218 x 226 cells
    monkeypatch.setattr(resources, "available_memory", lambda: 1_000)
    with pytest.raises(ResourceError, match=r"m\.map \(up to 87 cells\) .* the 1 kB available"):
        load_map(saved / "m.map")
    monkeypatch.setattr(resources, "available_memory", lambda: 100_000)
    with pytest.raises(ResourceError, match=r"grid of .*g\.npz needs about 788 kB"):
        load_map(saved / "g.npz")
    monkeypatch.setattr(resources, "available_memory", lambda: None)  # unknown: no check
    g = load_map(saved / "g.npz")
    # its deferred clearance layer, a distance transform of the build's peak, on first read
    monkeypatch.setattr(resources, "available_memory", lambda: 100_000)
    with pytest.raises(ResourceError, match=r"the clearance layer of a grid of .* needs about"):
        _ = g.clearance
    assert "clearance" not in g.__dict__
    monkeypatch.setattr(resources, "available_memory", lambda: None)
    assert g.clearance.shape == g.occupied.shape
    # the CLI: exit 3, the code for "the system cannot", not 2 (bad input)
    monkeypatch.setattr(resources, "available_memory", lambda: 500_000)
    from uavpath.cli import main

    assert main(["grid", "--map", str(data_dir / "courtyard.osm"), "--cell", "1m"]) == 3


def test_available_memory_is_a_positive_figure():
    free = resources.available_memory()
    assert free is None or (isinstance(free, int) and free > 0)


@pytest.mark.parametrize(
    "georef, match",
    [
        ([1, 2, 3], "must be a JSON object, got a list"),
        ({"kind": "metric", "cell": 5.0, "crs": "EPSG:999999"}, "CRS 'EPSG:999999'"),
        ({"kind": "metric", "cell": 5.0, "crs": "EPSG:4326"}, "not a projected CRS"),
        ({"kind": "metric", "cell": 5.0}, "CRS None"),
        ({"kind": "polar", "cell": 5.0}, "kind 'polar'"),
        ({"kind": "degree", "cell": "x"}, "cell must be a finite number"),
        ({"kind": "degree", "cell": -1.0}, "cell must be > 0"),
        ({"kind": "degree", "cell": 1e-4, "origin": [1.0]}, "origin must be 2 finite"),
        ({"kind": "degree", "cell": 1e-4, "bbox": [1, 2]}, "bbox must be 4 finite"),
        ({"kind": "degree", "cell": 1e-4, "bbox": [1, 2, 0, 3]}, "not W < E"),
    ],
)
def test_a_damaged_georeference_is_refused(georef, match):
    with pytest.raises(MapError, match=match):
        GeoRef.from_dict(georef)


def _resave(src, dst, **changes):
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\x00garbage" * 100,
        b"PK\x03\x04 not really a zip",
        b"\x93NUMPY",
    ],
)
def test_a_file_that_is_no_saved_grid_is_refused_naming_it(tmp_path, content):
    p = tmp_path / "bad.npz"
    p.write_bytes(content)
    with pytest.raises(MapError, match=r"^cannot read grid file .*bad\.npz: ") as e:
        load_map(p)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"georef": np.array("[1, 2]")}, "georeference must be a JSON object"),
        ({"georef": np.array('{"kind": "metric", "cell": 1, "crs": "x"}')}, "CRS 'x'"),
        ({"info": np.array("[1]")}, "info must be a JSON object"),
        ({"info": np.array('{"margin_cells": [1]}')}, "cannot read"),
        ({"info": np.array('{"clearance_unit": "ft"}')}, "clearance unit 'ft'"),
        ({"clearance": np.zeros((0, 3), np.float32)}, "not a valid grid"),
        ({"occupied": np.zeros(5, bool)}, "inconsistent layers"),
        ({"obstacle_wkb": np.zeros(3, np.uint8)}, "cannot read"),
    ],
)
def test_a_damaged_saved_grid_is_refused_naming_it(saved, tmp_path, changes, match):
    p = _resave(saved / "g.npz", tmp_path / "d.npz", **changes)
    with pytest.raises(MapError, match=match) as e:
        load_map(p)
    assert "d.npz" in str(e.value)


@pytest.mark.parametrize(
    "text, match",
    [
        ("type octile\nheight 2\nwidth 3\nmap\n....\n...\n", "line 5 has more than the header"),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n...\n@@@\n", "line 7 lies past the header"),
    ],
)
def test_a_moving_ai_header_smaller_than_its_map_is_refused(tmp_path, text, match):
    p = tmp_path / "h.map"
    p.write_text(text)
    with pytest.raises(MapError, match=match):
        read_map(p)


def test_trailing_blanks_and_empty_lines_of_a_map_are_fine(tmp_path):
    p = tmp_path / "ok.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n...  \n.@.\n\n\n")
    assert read_map(p).tolist() == [[False, False, False], [False, True, False]]


def test_a_gzipped_osm_file_is_read_as_the_plain_one(tmp_path, data_dir):
    import gzip

    p = tmp_path / "c.osm.gz"
    p.write_bytes(gzip.compress((data_dir / "courtyard.osm").read_bytes()))
    a, b = load_map(p, cell="1m"), load_map(data_dir / "courtyard.osm", cell="1m")
    assert np.array_equal(a.occupied, b.occupied) and a.n_buildings == 3
