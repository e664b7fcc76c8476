"""Tests of the independent mission checker itself (no uavpath code involved).

Distances are in metres of the projected (UTM) CRS, angles in degrees.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import shapely
from pyproj import Transformer

from tests.safety.independent import (
    Footprint,
    LegReport,
    clearances,
    read_footprints,
    read_wpl_legs,
    summary,
    utm_crs,
)

DATA = Path(__file__).resolve().parents[1] / "data"
KOTKA = Path(__file__).resolve().parents[2] / "src" / "uavpath" / "data" / "kotka.osm.pbf"
COURTYARD = DATA / "courtyard.osm"

KOTKA_CRS = "EPSG:32635"
COURTYARD_CRS = "EPSG:32632"

# A compact building in the sample city whose centroid is ~20 m deep inside it.
KOTKA_BUILDING = "w369849776"

# WGS84 ellipsoid, for hand computations of east-west distances.
WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563


def east_west_m(dlon_deg: float, lat_deg: float) -> float:
    """Length (m) of dlon_deg of longitude along a parallel on the WGS84 ellipsoid."""
    e2 = WGS84_F * (2 - WGS84_F)
    phi = math.radians(lat_deg)
    n = WGS84_A / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    return n * math.cos(phi) * math.radians(dlon_deg)


def write_wpl(path: Path, home: tuple[float, float], items: list[tuple]) -> Path:
    """Write a QGC WPL 110 file: home (lat, lon) then (command, frame, lat, lon, alt[, p1..p4])."""
    row = "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.10f}\t{:.10f}\t{:.3f}\t1"
    lines = ["QGC WPL 110", row.format(0, 1, 0, 16, 0, 0, 0, 0, home[0], home[1], 0.0)]
    for seq, item in enumerate(items, start=1):
        cmd, frame, lat, lon, alt, *params = item
        p = [*params, 0, 0, 0, 0][:4]
        lines.append(row.format(seq, 0, frame, cmd, *p, lat, lon, alt))
    path.write_text("\n".join(lines) + "\n")
    return path


def flat(points) -> list[float]:
    """[(lon, lat, alt), ...] -> [lon, lat, alt, ...] for pytest.approx."""
    return [v for p in points for v in p]


@pytest.fixture(scope="module")
def kotka() -> list[Footprint]:
    return read_footprints(KOTKA, KOTKA_CRS)


@pytest.fixture(scope="module")
def courtyard() -> list[Footprint]:
    return read_footprints(COURTYARD, COURTYARD_CRS)


# ------------------------------------------------------------------------- CRS


@pytest.mark.parametrize(
    ("lon", "lat", "crs"),
    [
        (26.95, 60.53, "EPSG:32635"),  # Kotka
        (10.0, 50.0, "EPSG:32632"),
        (-0.1, 51.5, "EPSG:32630"),  # London, just west of Greenwich
        (151.2, -33.9, "EPSG:32756"),  # Sydney
        (-180.0, -10.0, "EPSG:32701"),
        (179.999, 10.0, "EPSG:32660"),
    ],
)
def test_utm_crs(lon, lat, crs):
    assert utm_crs(lon, lat) == crs


# ------------------------------------------------------------------------- footprints


def test_kotka_footprints(kotka):
    # 2,219 building ways (SOURCE.md), 48 of them cut by the extract's edge (nodes missing):
    # those are kept as the known pieces of their outline
    assert len(kotka) == 2219
    ids = [f.osm_id for f in kotka]
    assert len(set(ids)) == len(ids)
    assert all(i[0] == "w" and i[1:].isdigit() for i in ids)
    assert KOTKA_BUILDING in ids
    cut = [f for f in kotka if f.polygon.geom_type == "GeometryCollection"]
    assert len(cut) == 48 and "w180464601" in {f.osm_id for f in cut}  # a school at the edge
    for f in kotka:
        if f.polygon.geom_type == "GeometryCollection":
            assert f.polygon.area == 0 and not f.polygon.is_empty
            continue
        assert f.polygon.geom_type in ("Polygon", "MultiPolygon")
        assert f.polygon.is_valid and f.polygon.area > 0
    # projected to UTM 35N: metres, around 497 km east / 6710 km north
    minx, miny, maxx, maxy = shapely.total_bounds([f.polygon for f in kotka])
    assert 494_000 < minx < maxx < 500_000
    assert 6_706_000 < miny < maxy < 6_714_000
    # no `height` tags; the 10 `building:levels` buildings get levels x 3 m
    heights = [f.height_m for f in kotka if f.height_m is not None]
    assert len(heights) == 10
    assert all(h > 0 and h % 3 == 0 for h in heights)


def test_courtyard_footprints(courtyard):
    by_id = {f.osm_id: f for f in courtyard}
    # the relation is the building, not its untagged ways; building=no and the road are out
    assert set(by_id) == {"r200", "w110", "w120"}
    assert by_id["r200"].height_m == pytest.approx(20.0)  # "20 m"
    assert by_id["w110"].height_m == pytest.approx(12.5)  # "12,5"
    assert by_id["w120"].height_m == pytest.approx(12.0)  # 4 levels
    # areas in degree units: ring 10x10 - 4x4 = 84, rectangles 6x4 = 24
    ring, rect = by_id["r200"].polygon.area, by_id["w110"].polygon.area
    assert ring / rect == pytest.approx(84 / 24, rel=0.01)
    # rectangle 6e-4 deg lon x 4e-4 deg lat at lat 50: about 43 m x 44.5 m
    assert 1800 < rect < 2000


def test_courtyard_hole_is_respected(courtyard):
    # home in the middle of the courtyard, take off, land in place: two vertical legs
    pts = [(10.0007, 50.0007, 0.0), (10.0007, 50.0007, 30.0), (10.0007, 50.0007, 0.0)]
    reports = clearances(pts, COURTYARD_CRS, courtyard)
    assert [r.index for r in reports] == [0, 1]
    for r in reports:
        assert r.crossed_ids == () and r.depth_m == 0.0
        assert r.nearest_id == "r200"
        # to the inner ring's east/west walls, 2e-4 deg of longitude away
        assert r.clearance_m == pytest.approx(east_west_m(2e-4, 50.0007), abs=0.05)
    assert reports[0].length_m == pytest.approx(30.0)

    # in the ring between the walls: inside, 1e-4 deg lon from the outer wall
    (r,) = clearances([(10.0003, 50.0007), (10.0003, 50.0007)], COURTYARD_CRS, courtyard)
    assert r.crossed_ids == ("r200",)
    assert r.clearance_m == 0.0
    assert r.depth_m == pytest.approx(east_west_m(1e-4, 50.0007), abs=0.05)


# ------------------------------------------------------------------------- missions


def test_wpl_takeoff_waypoints_land(tmp_path):
    path = write_wpl(
        tmp_path / "m.waypoints",
        (50.0, 10.0),
        [
            (22, 3, 0.0, 0.0, 25.0),  # takeoff to 25 m where we stand
            (16, 3, 50.001, 10.001, 30.0),
            (178, 2, 0.0, 0.0, 0.0, 0, 8.0, -1),  # DO_CHANGE_SPEED: not a position
            (16, 3, 50.002, 10.001, 35.0),
            (21, 3, 50.003, 10.002, 0.0),  # land there: fly over at 35 m, then descend
        ],
    )
    assert flat(read_wpl_legs(path)) == pytest.approx(
        flat(
            [
                (10.0, 50.0, 0.0),
                (10.0, 50.0, 25.0),
                (10.001, 50.001, 30.0),
                (10.001, 50.002, 35.0),
                (10.002, 50.003, 35.0),
                (10.002, 50.003, 0.0),
            ]
        ),
        rel=0,
        abs=1e-9,
    )


def test_wpl_land_in_place_and_rtl(tmp_path):
    land = write_wpl(
        tmp_path / "land.waypoints",
        (50.0, 10.0),
        [(22, 3, 0.0, 0.0, 20.0), (16, 3, 50.001, 10.002, 20.0), (21, 3, 0.0, 0.0, 0.0)],
    )
    assert flat(read_wpl_legs(land)) == pytest.approx(
        flat(
            [(10.0, 50.0, 0.0), (10.0, 50.0, 20.0), (10.002, 50.001, 20.0), (10.002, 50.001, 0.0)]
        ),
        rel=0,
        abs=1e-9,
    )
    rtl = write_wpl(
        tmp_path / "rtl.waypoints",
        (50.0, 10.0),
        [(22, 3, 0.0, 0.0, 20.0), (16, 3, 50.001, 10.002, 40.0), (20, 3, 0.0, 0.0, 0.0)],
    )
    assert flat(read_wpl_legs(rtl)) == pytest.approx(
        flat(
            [
                (10.0, 50.0, 0.0),
                (10.0, 50.0, 20.0),
                (10.002, 50.001, 40.0),
                (10.0, 50.0, 40.0),  # home at the current altitude
                (10.0, 50.0, 0.0),
            ]
        ),
        rel=0,
        abs=1e-9,
    )


@pytest.mark.parametrize(
    "item",
    [
        (19, 3, 50.001, 10.001, 20.0),  # LOITER_TIME: not understood
        (16, 0, 50.001, 10.001, 20.0),  # absolute altitude frame
    ],
)
def test_wpl_rejects_what_it_does_not_understand(tmp_path, item):
    path = write_wpl(tmp_path / "bad.waypoints", (50.0, 10.0), [(22, 3, 0, 0, 20.0), item])
    with pytest.raises(AssertionError):
        read_wpl_legs(path)


# ------------------------------------------------------------------------- clearances


def synthetic_city(tmp_path: Path) -> Path:
    """Two isolated rectangles near lon 24, lat 60 (UTM 35N), corners on the 1e-7 deg grid.

    w1: lon 24.0000..24.0008, lat 60.0000..60.0002 (about 44.6 m x 22.3 m).
    w2: lon 24.0000..24.0004, lat 60.0010..60.0012 (about 90 m north of w1).
    """
    nodes = {
        1: (24.0, 60.0),
        2: (24.0008, 60.0),
        3: (24.0008, 60.0002),
        4: (24.0, 60.0002),
        5: (24.0, 60.001),
        6: (24.0004, 60.001),
        7: (24.0004, 60.0012),
        8: (24.0, 60.0012),
    }
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    for nid, (lon, lat) in nodes.items():
        lines.append(f'  <node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}" version="1"/>')
    for wid, ring in ((1, [1, 2, 3, 4, 1]), (2, [5, 6, 7, 8, 5])):
        nds = "".join(f'<nd ref="{n}"/>' for n in ring)
        lines.append(f'  <way id="{wid}" version="1">{nds}<tag k="building" v="yes"/></way>')
    lines.append("</osm>")
    path = tmp_path / "synthetic.osm"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_parallel_leg_clearance_matches_offset(tmp_path):
    crs = "EPSG:32635"
    fps = read_footprints(synthetic_city(tmp_path), crs)
    assert sorted(f.osm_id for f in fps) == ["w1", "w2"]
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    # south edge of w1 in UTM, its unit direction u and the unit normal n pointing south
    (x1, y1), (x2, y2) = fwd.transform(24.0, 60.0), fwd.transform(24.0008, 60.0)
    edge = math.hypot(x2 - x1, y2 - y1)
    ux, uy = (x2 - x1) / edge, (y2 - y1) / edge
    nx, ny = uy, -ux
    assert ny < -0.99
    offset = 15.0
    a = (x1 + 5 * ux + offset * nx, y1 + 5 * uy + offset * ny)
    b = (x2 - 5 * ux + offset * nx, y2 - 5 * uy + offset * ny)
    (alon, alat), (blon, blat) = inv.transform(*a), inv.transform(*b)

    path = write_wpl(
        tmp_path / "parallel.waypoints",
        (alat, alon),
        [(22, 3, 0, 0, 20.0), (16, 3, blat, blon, 20.0), (21, 3, 0, 0, 0.0)],
    )
    reports = clearances(read_wpl_legs(path), crs, fps)
    assert len(reports) == 3  # climb, the parallel leg, descent
    for r in reports:
        assert isinstance(r, LegReport)
        assert r.nearest_id == "w1"
        assert r.crossed_ids == () and r.depth_m == 0.0
        assert abs(r.clearance_m - offset) < 0.01
    assert reports[0].length_m == pytest.approx(20.0)
    assert reports[1].length_m == pytest.approx(edge - 10.0, abs=1e-3)
    s = summary(reports)
    assert abs(s["min_clearance_m"] - offset) < 0.01
    assert s["crossing_legs"] == 0 and s["max_depth_m"] == 0.0


def test_perpendicular_crossing_depth(tmp_path):
    crs = "EPSG:32635"
    fps = read_footprints(synthetic_city(tmp_path), crs)
    w1 = next(f.polygon for f in fps if f.osm_id == "w1")
    c = w1.centroid
    # straight south -> north through the middle of w1, stopping short of w2
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    south = inv.transform(c.x, c.y - 30.0)
    north = inv.transform(c.x, c.y + 30.0)
    (r,) = clearances([south, north], crs, fps)
    assert r.crossed_ids == ("w1",) and r.nearest_id == "w1"
    assert r.clearance_m == 0.0
    assert r.length_m == pytest.approx(60.0, abs=1e-3)
    # deepest point is the middle: half the rectangle's north-south extent (~11.1 m)
    half = c.distance(w1.boundary)
    assert 10.5 < half < 11.5
    assert half - 0.125 <= r.depth_m <= half + 1e-3
    # touching a corner: crossed, but no depth
    corner = inv.transform(*w1.exterior.coords[0])
    (t,) = clearances([corner, (corner[0] - 1e-4, corner[1] - 1e-4)], crs, fps)
    assert t.crossed_ids == ("w1",) and t.clearance_m == 0.0
    assert t.depth_m == pytest.approx(0.0, abs=1e-6)


def test_kotka_leg_through_a_building(tmp_path, kotka):
    target = next(f.polygon for f in kotka if f.osm_id == KOTKA_BUILDING)
    c = target.centroid
    assert c.within(target)
    inv = Transformer.from_crs(KOTKA_CRS, "EPSG:4326", always_xy=True)
    west = inv.transform(c.x - 60.0, c.y)
    east = inv.transform(c.x + 60.0, c.y)
    path = write_wpl(
        tmp_path / "through.waypoints",
        (west[1], west[0]),
        [(22, 3, 0, 0, 40.0), (16, 3, east[1], east[0], 40.0), (20, 3, 0, 0, 0.0)],
    )
    reports = clearances(read_wpl_legs(path), KOTKA_CRS, kotka)
    assert len(reports) == 4  # climb, out, back (RTL), descent
    inside = c.distance(target.boundary)
    for r in (reports[1], reports[2]):
        assert KOTKA_BUILDING in r.crossed_ids
        assert r.clearance_m == 0.0
        assert r.depth_m >= inside - 0.125 > 0
        assert r.length_m == pytest.approx(120.0, abs=1e-3)
    s = summary(reports)
    assert s["crossing_legs"] >= 2 and s["min_clearance_m"] == 0.0
    assert s["max_depth_m"] >= inside - 0.125


def test_no_footprints_and_empty_summary():
    (r,) = clearances([(10.0, 50.0, 0.0), (10.001, 50.0, 0.0)], COURTYARD_CRS, [])
    assert r.clearance_m == math.inf and r.nearest_id is None and r.crossed_ids == ()
    assert summary([]) == {"min_clearance_m": math.inf, "crossing_legs": 0, "max_depth_m": 0.0}


# ------------------------------------------------------------------------- building forms


def test_every_building_form_is_a_footprint_of_its_own(tmp_path):
    from tests.osmxml import FORMS_CRS, forms_city

    fps = {f.osm_id: f for f in read_footprints(forms_city(tmp_path / "forms.osm"), FORMS_CRS)}
    # each node, way, part and relation outline once; the check is 2D, so nothing is merged
    assert set(fps) == {
        "n900", "n901", "w20", "r50", "w31", "w40", "w41", "w50", "w51",
        "w70", "w71", "w80", "w81", "w82",
    }  # fmt: skip
    assert len(fps) == 14
    fwd = Transformer.from_crs("EPSG:4326", FORMS_CRS, always_xy=True)
    inv_xy = Transformer.from_crs(FORMS_CRS, "EPSG:4326", always_xy=True).transform
    node = fps["n900"].polygon
    assert node.geom_type == "Point"
    assert (node.x, node.y) == pytest.approx(fwd.transform(10.001, 50.001), abs=1e-6)
    # the untagged outline w30 of relation r50 is the relation's, with its 15 m height
    ring = fps["r50"].polygon
    corners = [(10.005, 50.0008), (10.0054, 50.0008), (10.0054, 50.0012), (10.005, 50.0012)]
    square = shapely.Polygon([fwd.transform(*c) for c in corners])
    assert ring.geom_type == "Polygon" and ring.symmetric_difference(square).area < 1e-6
    assert fps["r50"].height_m == 15.0
    # a part keeps its own height
    heights = {i: fps[i].height_m for i in ("w20", "w31", "w41", "w71", "w81", "w82")}
    assert heights == {"w20": 12.0, "w31": 40.0, "w41": 30.0, "w71": 50.0, "w81": 6.0, "w82": 9.0}
    # a leg through the node passes 0 m from it (to rounding: a point is rarely exactly on a
    # line in floating point); one 3 m north of it passes 3 m off
    (r,) = clearances(
        [inv_xy(node.x - 40, node.y), inv_xy(node.x + 40, node.y)], FORMS_CRS, fps.values()
    )
    assert r.nearest_id == "n900" and r.clearance_m < 1e-6
    (r,) = clearances(
        [inv_xy(node.x - 40, node.y + 3), inv_xy(node.x + 40, node.y + 3)], FORMS_CRS, fps.values()
    )
    assert r.nearest_id == "n900" and r.clearance_m == pytest.approx(3.0, abs=1e-6)


def test_a_multipolygon_cut_by_the_extract_is_kept_as_its_known_ways(tmp_path):
    from tests.osmxml import write_osm

    nodes = {1: (10.001, 50.001), 2: (10.002, 50.001), 3: (10.002, 50.0015)}
    rels = {
        8: ([("way", 5, "outer"), ("way", 6, "outer")], {"type": "multipolygon", "building": "yes"})
    }
    path = write_osm(tmp_path / "cut.osm", nodes, {5: ([1, 2, 3], {})}, rels)
    (f,) = read_footprints(path, COURTYARD_CRS)
    assert f.osm_id == "r8" and f.polygon.area == 0
    assert f.polygon.length == pytest.approx(east_west_m(1e-3, 50.001) + 55.6, abs=0.5)
