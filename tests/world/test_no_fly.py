"""No-fly zones: placed where their lon/lat edges run, repaired or refused with one line."""

import json
import warnings

import numpy as np
import pytest
import shapely

from uavpath import load_map
from uavpath.cli import main
from uavpath.errors import MapError
from uavpath.world.obstacles import NO_FLY


def _zones(path, *rings):
    feats = [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [r]}}
        for r in rings
    ]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


# A triangle whose long edges (up to 4 degrees) cross the sample city: GeoJSON edges are
# straight in lon/lat (RFC 7946); projected by their end points alone they would bow away.
TRIANGLE = [[24.0, 60.40], [30.0, 60.62], [26.95, 60.5305], [24.0, 60.40]]


@pytest.mark.parametrize("cell", ["5m", "1e-4deg"])
def test_a_zone_lies_where_its_lon_lat_edges_run(tmp_path, cell):
    nf = _zones(tmp_path / "tri.geojson", TRIANGLE)
    g0 = load_map(cell=cell, margin="0m")
    g = load_map(cell=cell, margin="0m", no_fly=nf)
    zone = g.buildings & ~g0.buildings
    tri = shapely.Polygon(TRIANGLE)  # judged in lon/lat, as the file means it
    ys, xs = np.mgrid[0 : g.height, 0 : g.width]
    lon, lat = g.georef.cell_to_lonlat(xs.ravel(), ys.ravel())
    pts = shapely.points(np.asarray(lon), np.asarray(lat))
    inside = shapely.contains(tri, pts).reshape(g.shape)
    near = shapely.dwithin(tri, pts, 1.2e-4).reshape(g.shape)  # about a cell's diagonal
    assert inside.sum() > 1000
    assert np.all(g.buildings[inside])  # every cell centre in the zone is blocked ...
    assert not np.any(zone & ~near)  # ... and the zone blocks nothing well outside it


def test_a_long_east_west_edge_stays_on_its_parallel(tmp_path):
    # The zone's north edge is the parallel 60.53 N, 14 degrees long. Straight in UTM between
    # its clipped end points it would bow by metres off the parallel over the map's width.
    south = [[20.0, 60.0], [34.0, 60.0], [34.0, 60.53], [20.0, 60.53], [20.0, 60.0]]
    g = load_map(margin="0m", no_fly=_zones(tmp_path / "south.geojson", south))
    g0 = load_map(margin="0m")
    ys, xs = np.mgrid[0 : g.height, 0 : g.width]
    # the 4 corners of each 5 m cell: the cell meets the zone iff its southmost corner does
    lats = [
        np.asarray(g.georef.cell_to_lonlat(xs + dx, ys + dy)[1])
        for dx in (-0.5, 0.5)
        for dy in (-0.5, 0.5)
    ]
    south_lat = np.min(lats, axis=0)
    zone = g.buildings & ~g0.buildings
    assert np.all(g.buildings[south_lat < 60.53 - 1e-6])  # 0.1 m of slack
    assert not np.any(zone[south_lat > 60.53 + 1e-6])


def test_a_zone_with_a_crossed_ring_is_repaired(tmp_path):
    bowtie = [[26.94, 60.525], [26.95, 60.53], [26.94, 60.53], [26.95, 60.525], [26.94, 60.525]]
    g = load_map(margin="0m", no_fly=_zones(tmp_path / "bow.geojson", bowtie))
    for lon, lat in [(26.945, 60.5265), (26.945, 60.5285)]:  # both lobes
        x, y = g.georef.lonlat_to_cell(lon, lat)
        assert g.buildings[y, x]


def test_a_zone_off_the_map_is_ignored_with_a_warning(tmp_path):
    nf = _zones(tmp_path / "far.geojson", [[0, 0], [1, 0], [1, 1], [0, 0]])
    with pytest.warns(UserWarning, match="no-fly zone 1 of far.geojson lies off the map"):
        g = load_map(no_fly=nf)
    assert g.obstacles.count(NO_FLY) == 0


def test_a_zone_over_the_whole_globe_blocks_the_whole_map(tmp_path):
    globe = [[-180, -90], [180, -90], [180, 90], [-180, 90], [-180, -90]]
    g = load_map(margin="0m", no_fly=_zones(tmp_path / "globe.geojson", globe))
    assert g.occupied.all()


@pytest.mark.parametrize(
    "text, why",
    [
        ('{"type":"Polygon","coordinates":[[[0,0],[1e300,0],[1e300,1],[0,0]]]}', "not a finite"),
        ('{"type":"Polygon","coordinates":[[[0,0],[NaN,0],[1,1],[0,0]]]}', "not a finite"),
        (
            '{"type":"Polygon","coordinates":[[[26.95,95],[26.96,95],[26.96,96],[26.95,95]]]}',
            "not a finite",
        ),
        (
            '{"type":"Polygon","coordinates":[[[26.95,60.53],[26.96,60.53],[26.97,60.53],'
            "[26.95,60.53]]]}",
            "encloses no area",
        ),
        ('{"type":"Polygon","coordinates":[[[0,0],[1,1]]]}', "cannot read no-fly"),
        ('{"type":"Point","coordinates":[26.95,60.53]}', "must be Polygon"),
    ],
)
def test_bad_zones_are_refused_with_one_line(tmp_path, capsys, text, why):
    nf = tmp_path / "bad.geojson"
    nf.write_text(text)
    with pytest.raises(MapError, match=why):
        load_map(no_fly=nf)
    assert main(["plan", "--no-fly", str(nf), "--algorithm", "astar", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0] and "Traceback" not in err[0]


def test_a_bbox_beyond_the_data_is_warned_about():
    with pytest.warns(UserWarning, match="reaches beyond the data of kotka.osm.pbf"):
        load_map(bbox="26.92,60.52,26.95,60.53")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the extract's own box (stored to 1e-7 deg) is inside
        from uavpath.world.osm import HazardWarning

        warnings.simplefilter("ignore", HazardWarning)  # its power lines, not the box
        load_map(bbox="26.93,60.52,26.97,60.54")
