"""The vector check (library and ``uavpath check``) and the round trip of every format."""

import json
import math

import numpy as np
import pytest
import shapely

from tests.safety.independent import read_footprints
from uavpath import sample_city
from uavpath.cli import main
from uavpath.mission import make_mission, write_mission_files
from uavpath.mission.check import check_flight, check_mission
from uavpath.mission.read import read_mission
from uavpath.planners import plan
from uavpath.world.load import load_obstacles


@pytest.fixture(scope="module")
def big_building():
    """The largest footprint of the city (independent reader): id and lon/lat centroid."""
    import pyproj

    fps = read_footprints(sample_city(), "EPSG:32635")
    f = max(fps, key=lambda f: f.polygon.area)
    c = f.polygon.representative_point()
    lon, lat = pyproj.Transformer.from_crs("EPSG:32635", "EPSG:4326", always_xy=True).transform(
        c.x, c.y
    )
    return f.osm_id, lon, lat, f.polygon


def _wpl(path, points, alt=30.0):
    """A QGC WPL mission written by hand: home, takeoff, waypoints, land."""
    rows = ["QGC WPL 110"]
    lon0, lat0 = points[0]
    rows.append(f"0\t1\t0\t16\t0\t0\t0\t0\t{lat0}\t{lon0}\t0\t1")
    rows.append(f"1\t0\t3\t22\t0\t0\t0\t0\t{lat0}\t{lon0}\t{alt}\t1")
    for i, (lon, lat) in enumerate(points[1:], start=2):
        rows.append(f"{i}\t0\t3\t16\t0\t0\t0\t0\t{lat}\t{lon}\t{alt}\t1")
    rows.append(f"{len(points) + 1}\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_check_flags_a_mission_through_a_known_building(tmp_path, capsys, big_building):
    osm_id, lon, lat, poly = big_building
    # Fly straight through the building: from 0.003 deg west of it to 0.003 deg east.
    mission = _wpl(tmp_path / "cut.waypoints", [(lon - 0.003, lat), (lon + 0.003, lat)])
    code = main(["check", str(mission), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["safe"] is False
    assert osm_id in doc["crossed"]
    leg = doc["legs"][doc["worst_leg"]]
    assert leg["from"] == "takeoff" and osm_id in leg["crossed"]
    assert leg["clearance_m"] < -1.0  # reported as a depth inside the footprint
    assert doc["message"].startswith("unsafe: leg 1 (takeoff -> wp 2) enters")
    # the table form says the same in one verdict line, exit 1
    code = main(["check", str(mission)])
    out = capsys.readouterr().out
    assert code == 1 and f"building {osm_id}" in out.splitlines()[-1]


def test_check_accepts_what_plan_wrote_in_every_format(tmp_path, capsys, city):
    r = plan(city, (80, 62), (371, 392), "astar")
    m = make_mission(city, r.path, altitude_m=40.0)
    rep = check_mission(city, m)
    assert rep.safe and rep.min_clearance_m >= 5.0
    write_mission_files(tmp_path, "a", m)
    for suffix in (".waypoints", ".plan", ".geojson", ".kml"):
        code = main(["check", str(tmp_path / f"a{suffix}"), "--json"])
        doc = json.loads(capsys.readouterr().out)
        assert code == 0 and doc["safe"], suffix
        assert doc["min_clearance_m"] == pytest.approx(rep.min_clearance_m, abs=1e-3)
        assert len(doc["legs"]) == len(rep.legs)
    # a stricter margin than the mission keeps: unsafe, exit 1
    assert main(["check", str(tmp_path / "a.plan"), "--margin", "20m"]) == 1
    capsys.readouterr()


@pytest.mark.parametrize("end", ["land", "rtl", "none"])
@pytest.mark.parametrize("speed", [None, 7.5])
def test_every_format_reads_back_as_the_same_flight(tmp_path, city, end, speed):
    r = plan(city, (80, 62), (371, 392), "astar")
    m = make_mission(city, r.path, altitude_m=35.5, smooth=True, end=end, speed_m_s=speed)
    ref = m.flight()
    write_mission_files(tmp_path, "m", m)
    for suffix in (".waypoints", ".plan", ".geojson", ".kml"):
        f = read_mission(tmp_path / f"m{suffix}")
        assert np.array_equal(f.lon, ref.lon), suffix  # full precision, same positions
        assert np.array_equal(f.lat, ref.lat), suffix
        assert np.array_equal(f.alt, ref.alt), suffix
        if suffix in (".waypoints", ".plan"):
            assert f.labels == ref.labels
        assert f.home == ref.home


def test_no_fly_zone_entry_and_roof_height(tmp_path, capsys, big_building):
    osm_id, lon, lat, _ = big_building
    zone = shapely.box(lon + 0.001, lat - 0.001, lon + 0.002, lat + 0.001)
    nf = tmp_path / "zone.geojson"
    nf.write_text(
        json.dumps({"type": "Feature", "properties": {}, "geometry": zone.__geo_interface__})
    )
    mission = _wpl(
        tmp_path / "m.waypoints", [(lon + 0.0005, lat + 0.0005), (lon + 0.0025, lat + 0.0005)]
    )
    code = main(["check", str(mission), "--no-fly", str(nf), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["no_fly"] == ["no-fly 1"]
    # Overflying: with --clearance a building lower than the leg may be flown over.
    obstacles, crs, _ = load_obstacles(None)
    flight = read_mission(
        _wpl(tmp_path / "over.waypoints", [(lon - 0.003, lat), (lon + 0.003, lat)], alt=500.0)
    )
    strict = check_flight(flight, obstacles, crs, 5.0)
    lenient = check_flight(
        flight, obstacles, crs, 5.0, overfly_clearance_m=5.0, default_height_m=30.0
    )
    assert osm_id in strict.crossed
    cruise = [leg for leg in lenient.legs if leg.alt_m == (500.0, 500.0)]
    assert cruise and all(leg.ok for leg in cruise)  # 500 m is above every roof of the city
    assert not all(leg.ok for leg in strict.legs if leg.alt_m == (500.0, 500.0))


def test_legs_below_a_known_roof_are_named():
    from uavpath.mission.read import FlightPath
    from uavpath.world.obstacles import Obstacles

    tall = shapely.box(26.950, 60.530, 26.951, 60.531)
    obstacles = Obstacles(
        np.array([tall, tall.buffer(0)], dtype=object),
        ["w1", "w2"],
        ["building"] * 2,
        [40.0, np.nan],
    )

    def flight(alt):
        lon = np.array([26.949, 26.952])
        return FlightPath(
            lon,
            np.array([60.5305] * 2),
            np.array([alt, alt]),
            (26.949, 60.5305),
            "t",
            "mission",
            ("a", "b"),
        )

    low = check_flight(flight(30.0), obstacles, "EPSG:32635", 5.0)
    assert low.below_roof == ("w1",)  # w2 has no known height
    assert low.crossed == ("w1", "w2") and not low.safe
    high = check_flight(flight(50.0), obstacles, "EPSG:32635", 5.0, overfly_clearance_m=5.0)
    assert high.below_roof == () and high.crossed == ("w2",)  # unknown height: still an obstacle


def test_check_refuses_bad_input(tmp_path, capsys):
    missing = tmp_path / "nope.waypoints"
    assert main(["check", str(missing)]) == 2
    far = _wpl(tmp_path / "far.waypoints", [(10.0, 50.0), (10.01, 50.0)])
    assert main(["check", str(far)]) == 2  # outside the map: its buildings are unknown
    err = capsys.readouterr().err
    assert "outside the map box" in err and "Traceback" not in err
    for bad in ("-1m", "nanm", "3"):
        assert main(["check", str(far), f"--margin={bad}"]) == 2
    assert main(["check", str(far), "--clearance=-5"]) == 2
    err = capsys.readouterr().err
    assert err.count("uavpath: error:") == 4


def test_plan_with_altitude_still_checks_the_climb_past_low_buildings(tmp_path, capsys):
    # Start inside a low building: the grid at 50 m ignores it, the climb does not.
    out = tmp_path / "o"
    args = ["plan", "--altitude", "50", "--default-height", "10", "--algorithm", "astar"]
    args += ["--start-lonlat", "26.945222,60.523015", "--goal-lonlat", "26.932640,60.530214"]
    assert main([*args, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "leg 0 (home -> takeoff) enters building w122049500" in err
    assert not list(out.glob("astar.*"))


def test_empty_map_and_single_points(tmp_path, capsys, big_building):
    empty = tmp_path / "empty.osm"
    empty.write_text('<?xml version="1.0"?><osm version="0.6"></osm>')
    osm_id, lon, lat, _ = big_building
    point = tmp_path / "p.geojson"
    geom = {"type": "LineString", "coordinates": [[lon, lat, 10.0], [lon, lat, 10.0]]}
    point.write_text(json.dumps(geom))
    assert main(["check", str(point), "--map", str(empty)]) == 2  # nothing to check against
    code = main(["check", str(point), "--json"])
    doc = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert code == 1 and doc["crossed"] == [osm_id]  # one position inside a building


def test_grazing_a_corner_is_unsafe_even_with_no_margin(big_building):
    from uavpath.mission.read import FlightPath

    osm_id, lon, lat, poly_utm = big_building
    obstacles, crs, _ = load_obstacles(None)
    # A leg that clips the building's outline by a few centimetres near one vertex.
    import pyproj

    x, y = poly_utm.exterior.coords[0]
    cx, cy = poly_utm.centroid.coords[0]
    ux, uy = (cx - x) / np.hypot(cx - x, cy - y), (cy - y) / np.hypot(cx - x, cy - y)
    px, py = x + 0.05 * ux, y + 0.05 * uy  # 5 cm inside, near the vertex
    a = (px - 0.1 * uy, py + 0.1 * ux)
    b = (px + 0.1 * uy, py - 0.1 * ux)
    back = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    (lo, la) = back.transform([a[0], b[0]], [a[1], b[1]])
    f = FlightPath(
        np.array(lo),
        np.array(la),
        np.array([20.0, 20.0]),
        (lo[0], la[0]),
        "t",
        "mission",
        ("a", "b"),
    )
    rep = check_flight(f, obstacles, crs, 0.0)
    assert osm_id in rep.crossed and not rep.safe


def test_a_building_cut_by_the_extract_edge_is_an_obstacle(tmp_path, capsys, city):
    # w180464601, a school on the sample extract's south-west edge: some of its nodes lie
    # outside the extract, so it cannot be assembled as an area. A mission through the part
    # that is known must still be refused, and the grid must block it.
    import pyproj

    cut = {f.osm_id: f for f in read_footprints(sample_city(), "EPSG:32635")}["w180464601"]
    assert cut.polygon.area == 0  # known only as pieces of its outline
    to_ll = pyproj.Transformer.from_crs("EPSG:32635", "EPSG:4326", always_xy=True)
    xy = shapely.get_coordinates(cut.polygon)
    lon, lat = to_ll.transform(xy[:, 0], xy[:, 1])
    west, east = float(np.min(lon)), float(np.max(lon))
    mid = float(np.median(lat))
    mission = _wpl(tmp_path / "edge.waypoints", [(west - 1e-4, mid), (east + 0.002, mid)])
    code = main(["check", str(mission), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and "w180464601" in doc["crossed"]
    for x_lon, y_lat in zip(lon, lat, strict=True):
        cx, cy = city.georef.lonlat_to_cell(x_lon, y_lat)
        if 0 <= cx < city.width and 0 <= cy < city.height:
            assert city.buildings[cy, cx]


# --- issue 22: what the check must not pass ------------------------------------------------

#: A spot of the sample city about 24 m from the nearest footprint, whose 400 m circle
#: crosses 14 of them (found with the independent reader).
OPEN_LON, OPEN_LAT = 26.94982218723326, 60.52998589970633


def _rows(path, *items, home=(OPEN_LON, OPEN_LAT)):
    """A QGC WPL file: home, then ``(command, frame, p1, p2, p3, p4, lat, lon, alt)`` rows."""
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home[1]}\t{home[0]}\t0\t1"]
    for i, it in enumerate(items, start=1):
        cmd, frame, *ps = it
        lines.append("\t".join(map(str, [i, 0, frame, cmd, *ps, 1])))
    path.write_text("\n".join(lines) + "\n")
    return path


def _check(capsys, *args):
    code = main(["check", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code in (0, 1) else None), err


def test_a_loiter_circle_through_buildings_is_unsafe(tmp_path, capsys):
    # Takeoff and a 400 m LOITER_TURNS "here": every straight leg is vertical over an open
    # spot; the circle crosses buildings. On main: exit 0 with a note.
    for cmd in (17, 18, 19):
        m = _rows(
            tmp_path / f"l{cmd}.waypoints",
            (22, 3, 0, 0, 0, 0, 0, 0, 30),
            (cmd, 3, 2, 0, 400, 0, 0, 0, 30),
        )
        code, doc, _ = _check(capsys, m)
        assert code == 1 and not doc["safe"], cmd
        area = [leg for leg in doc["legs"] if leg["kind"] == "area"]
        assert [a["from"] for a in area] == ["loiter 2 circle"] and area[0]["crossed"]
        assert doc["message"].startswith("unsafe: area ") and "loiter 2 circle" in doc["message"]
    # The same without a radius (17, 19: a hover; a copter ignores their radius) is safe.
    m = _rows(
        tmp_path / "hover.waypoints", (22, 3, 0, 0, 0, 0, 0, 0, 30), (19, 3, 5, 0, 0, 0, 0, 0, 30)
    )
    code, doc, _ = _check(capsys, m)
    assert code == 0 and doc["safe"] and all(leg["kind"] == "leg" for leg in doc["legs"])


def test_a_loiter_is_checked_with_its_ways_out(tmp_path):
    # A 40 x 40 m building; a 40 m circle centred 40 m west of it and 20 m north of its top,
    # then a waypoint 60 m east of it at the same northing. The leg from the centre passes
    # 20 m from the building, but a way out from the circle's southern side cuts its corner.
    import pyproj

    from uavpath.world.obstacles import Obstacles

    crs = "EPSG:32635"
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    back = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    ox, oy = fwd.transform(26.95, 60.53)

    def ll(x, y):
        return back.transform(ox + x, oy + y)

    box = shapely.Polygon([ll(0, 0), ll(40, 0), ll(40, 40), ll(0, 40)])
    obstacles = Obstacles(np.array([box], dtype=object), ["w1"], ["building"], [np.nan])
    (clon, clat), (glon, glat) = ll(-40, 60), ll(100, 60)

    def mission(radius, name):
        return read_mission(
            _rows(
                tmp_path / name,
                (22, 3, 0, 0, 0, 0, 0, 0, 30),
                (18, 3, 1, 0, radius, 0, clat, clon, 30),
                (16, 3, 0, 0, 0, 0, glat, glon, 30),
                home=(clon, clat),
            )
        )

    rep = check_flight(mission(40, "r40.waypoints"), obstacles, crs, 5.0)
    legs = [leg for leg in rep.legs if leg.kind == "leg"]
    assert all(leg.ok for leg in legs) and min(leg.clearance_m for leg in legs) > 19.9
    (area,) = [leg for leg in rep.legs if leg.kind == "area"]
    assert (area.start, area.end, area.crossed) == ("loiter 2 circle", "wp 3", ("w1",))
    assert not rep.safe and rep.message().startswith("unsafe: area 2 (loiter 2 circle -> wp 3)")
    # A 10 m circle: its ways out stay clear (the lower tangent passes 13 m above the corner).
    rep = check_flight(mission(10, "r10.waypoints"), obstacles, crs, 5.0)
    assert rep.safe, rep.message()
    (area,) = [leg for leg in rep.legs if leg.kind == "area"]
    # The nearest point of the hull: its lower tangent, about 13.6 m from the top-left corner
    # (computed with the exact tangent; the polygon reaches at most 2 cm beyond the circle).
    cx, cy, gx, gy = -40.0, 60.0, 100.0, 60.0
    theta = math.asin(10 / math.hypot(gx - cx, gy - cy))
    tangent = shapely.LineString(
        [(gx, gy), (gx - 200 * math.cos(theta), gy - 200 * math.sin(theta))]
    )
    exact = shapely.Point(0, 40).distance(tangent)
    assert exact - 0.03 <= area.clearance_m <= exact + 1e-6


def test_loiters_without_a_known_flight_are_refused(tmp_path, capsys):
    cases = {
        "turns0": ((18, 3, 1, 0, 0, 0, 0, 0, 30), "CIRCLE_RADIUS"),
        "alt0": ((31, 3, 0, 0, 0, 0, OPEN_LAT, OPEN_LON, 30), "WP_LOITER_RAD"),
        "spline": ((82, 3, 0, 0, 0, 0, OPEN_LAT, OPEN_LON, 30), "NAV_SPLINE_WAYPOINT"),
        "jump": ((177, 0, 1, 2, 0, 0, 0, 0, 0), "DO_JUMP"),
        "jumptag": ((601, 0, 1, 2, 0, 0, 0, 0, 0), "DO_JUMP_TAG"),
        "mode": ((176, 0, 1, 6, 0, 0, 0, 0, 0), "DO_SET_MODE"),
        "unknown": ((4242, 0, 0, 0, 0, 0, 0, 0, 0), "command 4242"),
    }
    for name, (item, needle) in cases.items():
        m = _rows(tmp_path / f"{name}.waypoints", (22, 3, 0, 0, 0, 0, 0, 0, 30), item)
        code, _, err = _check(capsys, m)
        assert code == 2 and "item 2" in err and needle in err, (name, err)
    # After a circle, an item that flies from "here" starts at an unknown point of it.
    m = _rows(
        tmp_path / "after.waypoints",
        (22, 3, 0, 0, 0, 0, 0, 0, 30),
        (18, 3, 1, 0, 20, 0, 0, 0, 30),
        (21, 3, 0, 0, 0, 0, 0, 0, 0),
    )
    code, _, err = _check(capsys, m)
    assert code == 2 and "item 3" in err and "loiter 2 circle" in err
    # A circle that reaches beyond the map's box: its buildings there are unknown.
    m = _rows(
        tmp_path / "wide.waypoints", (22, 3, 0, 0, 0, 0, 0, 0, 30), (18, 3, 1, 0, 2000, 0, 0, 0, 30)
    )
    code, _, err = _check(capsys, m)
    assert code == 2 and "(loiter 2 circle) at " in err and "outside the map box" in err


def test_a_second_kml_line_is_refused(tmp_path, capsys, big_building):
    osm_id, lon, lat, _ = big_building
    ok = f"{OPEN_LON},{OPEN_LAT},30 {OPEN_LON},{OPEN_LAT + 1e-5},30"
    cut = f"{lon - 0.003},{lat},30 {lon + 0.003},{lat},30"
    ls = (
        "<LineString><altitudeMode>relativeToGround</altitudeMode>"
        "<coordinates>{}</coordinates></LineString>"
    )
    for name, body in (
        ("two", f"<Placemark>{ls.format(ok)}</Placemark><Placemark>{ls.format(cut)}</Placemark>"),
        (
            "multi",
            f"<Placemark><MultiGeometry>{ls.format(ok)}{ls.format(cut)}</MultiGeometry></Placemark>",
        ),
    ):
        path = tmp_path / f"{name}.kml"
        path.write_text(
            f'<kml xmlns="http://www.opengis.net/kml/2.2"><Document>{body}</Document></kml>'
        )
        code, _, err = _check(capsys, path)
        assert code == 2 and "2 LineStrings found" in err, err  # main: exit 0, the first line


def _plan_with_fence(tmp_path, city, polygons=(), circles=()):
    """The mission plan writes for a path across the city, with extra fences in its file."""
    r = plan(city, (80, 62), (371, 392), "astar")
    m = make_mission(city, r.path, altitude_m=40.0)
    write_mission_files(tmp_path, "f", m)
    path = tmp_path / "f.plan"
    doc = json.loads(path.read_text())
    doc["geoFence"]["polygons"] += list(polygons)
    doc["geoFence"]["circles"] += list(circles)
    path.write_text(json.dumps(doc))
    return path, m


def test_the_plans_own_geofence_is_checked(tmp_path, capsys, city):
    path, m = _plan_with_fence(tmp_path, city)
    code, doc, _ = _check(capsys, path)
    assert code == 0  # uavpath's own fence (outline, no zones) is kept
    # An exclusion polygon around the third waypoint, as uavpath writes its no-fly zones.
    lo, la = float(m.lon[2]), float(m.lat[2])
    d = 2e-4
    square = [[la - d, lo - d], [la - d, lo + d], [la + d, lo + d], [la + d, lo - d]]
    path, _ = _plan_with_fence(
        tmp_path, city, polygons=[{"inclusion": False, "polygon": square, "version": 1}]
    )
    code, doc, _ = _check(capsys, path)
    assert code == 1 and doc["no_fly"] == ["exclusion fence 2"]  # main: exit 0
    # An exclusion circle of 5 m there: entered too.
    circle = {"circle": {"center": [la, lo], "radius": 5.0}, "inclusion": False, "version": 1}
    path, _ = _plan_with_fence(tmp_path, city, circles=[circle])
    code, doc, _ = _check(capsys, path)
    assert code == 1 and doc["no_fly"] == ["exclusion circle 1"]
    # A second inclusion polygon holding only the start: the path leaves it.
    lo0, la0 = float(m.lon[0]), float(m.lat[0])
    small = [[la0 - d, lo0 - d], [la0 - d, lo0 + d], [la0 + d, lo0 + d], [la0 + d, lo0 - d]]
    path, _ = _plan_with_fence(
        tmp_path, city, polygons=[{"inclusion": True, "polygon": small, "version": 1}]
    )
    code, doc, _ = _check(capsys, path)
    assert code == 1 and doc["outside"] == ["inclusion fence 2"]
    assert "leaves inclusion fence 2" in doc["message"]


@pytest.mark.parametrize("frame", [0, 5, 10, 11])
def test_clearance_refuses_altitudes_in_another_datum(tmp_path, capsys, big_building, frame):
    # 10 m over the big building with --clearance 5 and every building taken as 3 m high:
    # on main, frame 0 (AMSL) or 10 (terrain) passed (exit 0) as if 10 m above home.
    osm_id, lon, lat, _ = big_building
    items = [(22, frame, 0, 0, 0, 0, 0, 0, 10), (16, frame, 0, 0, 0, 0, lat, lon + 0.002, 10)]
    m = _rows(tmp_path / "amsl.waypoints", *items, home=(lon - 0.002, lat))
    opts = ["--clearance", "5", "--default-height", "3"]
    code, _, err = _check(capsys, m, *opts)
    assert code == 2 and f"frame {frame}" in err and "--clearance" in err, err
    # Without --clearance every building is an obstacle: unsafe, exit 1, as before.
    assert _check(capsys, m)[0] == 1
    # In frame 3 (above home) the same mission is verifiable, and overflies the 3 m roofs.
    rel = [(c, 3, *rest) for c, _, *rest in items]
    m = _rows(tmp_path / "rel.waypoints", *rel, home=(lon - 0.002, lat))
    code, doc, _ = _check(capsys, m, *opts)
    assert code == 0 and doc["safe"]


def test_clearance_and_the_datum_of_geojson_and_kml(tmp_path, capsys, big_building):
    osm_id, lon, lat, _ = big_building
    coords = [[lon - 0.002, lat, 10.0], [lon + 0.002, lat, 10.0]]
    opts = ["--clearance", "5", "--default-height", "3"]
    bare = tmp_path / "bare.geojson"
    bare.write_text(json.dumps({"type": "LineString", "coordinates": coords}))
    code, _, err = _check(capsys, bare, *opts)
    assert code == 2 and "RFC 7946" in err  # ellipsoidal heights: not above home
    ours = tmp_path / "ours.geojson"
    feat = {
        "type": "Feature",
        "properties": {
            "altitude_reference": "metres above the takeoff point (flat ground assumed)"
        },
        "geometry": {"type": "LineString", "coordinates": coords},
    }
    ours.write_text(json.dumps(feat))
    code, doc, _ = _check(capsys, ours, *opts)
    assert code == 0 and doc["safe"]  # stated above home: the 3 m roofs are overflown
    text = " ".join(f"{a},{b},{c}" for a, b, c in coords)
    for mode in ("absolute", "relativeToGround", "clampToGround"):
        k = tmp_path / f"{mode}.kml"
        k.write_text(
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><LineString>'
            f"<altitudeMode>{mode}</altitudeMode><coordinates>{text}</coordinates>"
            "</LineString></Placemark></kml>"
        )
        code, _, err = _check(capsys, k, *opts)
        assert code == 2 and f"altitudeMode {mode}" in err, err
        assert _check(capsys, k)[0] == 1  # without --clearance: every building, unsafe


def _check_actions():
    from uavpath.cliargs import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return {a.dest: a for a in sub.choices["check"]._actions if a.dest != "help"}


def test_check_keeps_every_flag_it_had_with_its_default_and_type():
    # check's flags as its hand-written table made them (main at bf878c3): dest -> (flag,
    # default, type, choices, takes a value)
    had = {
        "mission": (None, None, None, None, True),
        "map": ("--map", None, None, None, True),
        "margin": ("--margin", "5m", None, None, True),
        "no_fly": ("--no-fly", None, None, None, True),
        "clearance": ("--clearance", None, float, None, True),
        "default_height": ("--default-height", None, float, None, True),
        "unmapped": ("--unmapped", "unknown", None, ("unknown", "empty"), True),
        "terrain": ("--terrain", None, None, None, True),
        "terrain_voids": ("--terrain-voids", None, None, ("unknown", "fill", "error"), True),
        "ceiling": ("--ceiling", None, float, None, True),
        "assume_flat": ("--assume-flat", None, None, None, False),
        "json": ("--json", False, None, None, False),
    }
    now = {
        d: (
            a.option_strings[0] if a.option_strings else None,
            a.default,
            a.type,
            None if a.choices is None else tuple(a.choices),
            a.nargs != 0,
        )
        for d, a in _check_actions().items()
    }
    assert now == had


def test_check_says_the_map_options_in_plans_words():
    from uavpath.world.mapoptions import map_fields

    helps = {f.name: f.metadata["help"] for f in map_fields()}
    acts = _check_actions()
    for name in ("no_fly", "default_height", "terrain_voids", "ceiling", "assume_flat"):
        assert acts[name].help == helps[name]
    assert acts["terrain"].help.startswith(helps["terrain"])


@pytest.mark.parametrize(
    "flags, text",
    [
        (["--clearance", "2000"], "--clearance must be a finite number of metres in [0, 1,000]"),
        (["--default-height", "5000"], "--default-height must be a finite number of metres in"),
        (["--margin", "900m"], "--margin must be between 0 and 500 m"),
        (["--no-fly", "nowhere.geojson"], "no-fly file not found: nowhere.geojson"),
        (["--ceiling", "50"], "ceiling needs a terrain (--terrain DEM files) too"),
    ],
)
def test_check_refuses_what_plan_refuses_in_the_same_words(tmp_path, capsys, data_dir, flags, text):
    mission = _wpl(tmp_path / "m.waypoints", [(10.0001, 50.0001), (10.0025, 50.0015)])
    court = str(data_dir / "courtyard.osm")
    assert main(["check", str(mission), "--map", court, *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0], err
    assert main(["plan", "--map", court, "--altitude", "30", *flags]) == 2
    assert text in capsys.readouterr().err


@pytest.mark.parametrize("seed", range(4))
def test_the_overfly_rule_keeps_for_each_leg_exactly_the_obstacles_a_brute_force_keeps(seed):
    """Random obstacles (heights known, repeated, unknown; no-fly zones; copies of one box,
    for equal distances) and random legs at many altitudes, each leg against every
    obstacle one by one: a building is overflown when its height is below the leg's lowest
    altitude less the clearance, and of the rest the leg's clearance, nearest (the first of
    equally near ones), crossed and below-roof obstacles are those shapely gives."""
    import pyproj

    from uavpath.mission.read import FlightPath
    from uavpath.world.obstacles import Obstacles

    rng = np.random.default_rng(seed)
    n = 150
    x0, y0 = rng.uniform(26.94, 26.96, n), rng.uniform(60.52, 60.54, n)
    boxes = [shapely.box(x, y, x + w, y + h) for x, y, w, h in zip(
        x0, y0, rng.uniform(1e-4, 6e-4, n), rng.uniform(5e-5, 3e-4, n), strict=True)]  # fmt: skip
    boxes[1::9] = [boxes[0]] * len(boxes[1::9])  # equally near to every leg
    heights = rng.integers(0, 80, n).astype(float)  # many repeated
    heights[::11] = np.nan
    kinds = ["building"] * n
    kinds[5::23] = ["no_fly"] * len(kinds[5::23])
    heights[5::23] = np.nan
    obstacles = Obstacles(np.array(boxes, dtype=object), [f"w{i}" for i in range(n)], kinds,
                          heights)  # fmt: skip
    m = 60
    lon, lat = rng.uniform(26.935, 26.965, m), rng.uniform(60.515, 60.545, m)
    alt = rng.uniform(0.0, 90.0, m).round(1)
    flight = FlightPath(lon, lat, alt, (lon[0], lat[0]), "t", "mission",
                        tuple(f"wp {i}" for i in range(m)))  # fmt: skip
    crs, margin, clearance = "EPSG:32635", 5.0, 4.0
    rep = check_flight(flight, obstacles, crs, margin, overfly_clearance_m=clearance)
    polys = obstacles.metric(crs)
    x, y = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(lon, lat)
    assert len(rep.legs) == m - 1
    seen_ranks = set()
    for i, leg in enumerate(rep.legs):
        seg = shapely.LineString([(x[i], y[i]), (x[i + 1], y[i + 1])])
        low = min(alt[i], alt[i + 1])
        over = [kinds[j] == "building" and heights[j] < low - clearance for j in range(n)]
        kept = [j for j in range(n) if not over[j]]
        seen_ranks.add(sum(over))
        dist = np.array([shapely.distance(seg, polys[j]) for j in kept])
        hit = sorted(obstacles.ids[j] for j, d in zip(kept, dist, strict=True) if d == 0
                     and kinds[j] == "building")  # fmt: skip
        assert sorted(leg.crossed) == hit, i
        assert leg.nearest == obstacles.ids[kept[int(np.argmin(dist))]], i
        if not hit and not leg.no_fly:
            assert leg.clearance_m == dist.min(), i
        roof = sorted(obstacles.ids[j] for j, d in zip(kept, dist, strict=True)
                      if d <= margin and kinds[j] == "building" and heights[j] >= low)  # fmt: skip
        assert list(leg.below_roof) == roof, i
    assert len(seen_ranks) > 20  # many groups of kept obstacles: blocks of many sizes


def test_a_leg_whose_kept_obstacles_are_all_empty_has_no_nearest():
    # An empty geometry (possible through the library API) is kept and gives the nearest
    # query nothing: the leg has no clearance limit, as before the tree blocks.
    from uavpath.mission.read import FlightPath
    from uavpath.world.obstacles import Obstacles

    box = shapely.box(26.950, 60.530, 26.951, 60.531)
    obstacles = Obstacles(np.array([shapely.Polygon(), box], dtype=object), ["w1", "w2"],
                          ["building"] * 2, [np.nan, 10.0])  # fmt: skip
    lon = np.array([26.945, 26.946])
    flight = FlightPath(lon, np.array([60.5305] * 2), np.array([50.0, 50.0]), (lon[0], 60.5305),
                        "t", "mission", ("a", "b"))  # fmt: skip
    rep = check_flight(flight, obstacles, "EPSG:32635", 5.0, overfly_clearance_m=4.0)
    (leg,) = rep.legs
    assert leg.clearance_m == math.inf and leg.nearest is None and rep.safe
    kept = check_flight(flight, obstacles, "EPSG:32635", 5.0)  # w2 kept: it is the nearest
    assert kept.legs[0].nearest == "w2" and math.isfinite(kept.legs[0].clearance_m)


def _no_obstacles():
    from uavpath.world.obstacles import Obstacles

    return Obstacles(np.zeros(0, object), [], [], [])


def _spot_flight(alt, frames, home_alt, fmt="waypoints"):
    from uavpath.mission.read import FlightPath

    lon = np.array([7.40, 7.40, 7.41])
    lat = np.full(3, 43.73)
    return FlightPath(
        lon, lat, np.array([0.0, alt, alt]), (7.40, 43.73), "t", fmt,
        labels=("home", "takeoff", "wp 2"), altitude_frames=frames, home_alt=home_alt,
    )  # fmt: skip


@pytest.mark.parametrize(
    "alt, frames, home_alt, fmt, safe",
    [
        # above home, home stated at 20 m AMSL (a coast below every spot): the flight at
        # 120 m AMSL, at the 120 m spot; taken at the lowest spot (50 m) it passed
        (100.0, ("home",), 20.0, "waypoints", False),
        (110.0, ("home",), 20.0, "waypoints", True),  # 130 m: over it
        # a home of 0 (what ground stations write when they do not know it) is sea level,
        # and so is none: 80 m AMSL is under the spot. Taken as unknown, the lowest spot
        # counted (50 + 80 = 130 m): a flight from a coast below every spot passed under it
        (80.0, ("home",), 0.0, "waypoints", False),
        (80.0, ("home",), 0.0, "geojson", False),
        (80.0, ("home",), math.nan, "plan", False),
        (125.0, ("home",), math.nan, "plan", True),
        # stated at or above the lowest spot (uavpath writes the lowest spot, the home its
        # check assumed): the lowest spot counts, 50 + 80 = 130 m over the spot
        (80.0, ("home",), 50.0, "waypoints", True),
        (80.0, ("home",), 60.0, "waypoints", True),
        (60.0, ("home",), 60.0, "geojson", False),
        # AMSL altitudes are AMSL: 115 m (alt 105 above a home at 10 m) is under the spot,
        # 130 m over it; with the lowest spot added they were 155 and 170 m
        (105.0, ("amsl",), 10.0, "waypoints", False),
        (120.0, ("amsl",), 10.0, "waypoints", True),
        (115.0, ("amsl",), 0.0, "kml", False),
    ],
)
def test_spot_heights_are_compared_with_the_flights_lowest_amsl(alt, frames, home_alt, fmt, safe):
    # issue 22 (hostile pass): without a terrain, home was taken at the map's lowest spot
    # height whatever the file said, and that was added to AMSL altitudes too: a flight
    # 13 m under Mont Gros, or 1 m into it, passed.
    from uavpath.world.osm import Spot

    spots = [Spot("n1", 7.45, 43.70, 50.0, "low"), Spot("n2", 7.405, 43.7305, 120.0, "top")]
    f = _spot_flight(alt, frames, home_alt, fmt)
    rep = check_flight(f, _no_obstacles(), "EPSG:32632", 5.0, spots=spots)
    assert rep.safe == safe, rep.message()
    if not safe:
        assert "n2 'top'" in rep.message()


def test_altitudes_no_spot_height_can_be_compared_with_are_refused():
    from uavpath.errors import ParameterError
    from uavpath.world.osm import Spot

    spots = [Spot("n2", 7.405, 43.7305, 120.0, "top")]
    for frames in (("ellipsoid",), ("terrain",)):
        with pytest.raises(ParameterError, match="spot heights"):
            check_flight(_spot_flight(500.0, frames, 0.0, "geojson"), _no_obstacles(),
                         "EPSG:32632", 5.0, spots=spots)  # fmt: skip


def test_a_long_leg_is_checked_as_flown_straight_in_latitude_and_longitude_too():
    # issue 22 (hostile pass): a leg was checked as a straight line in UTM only, while
    # ArduPilot flies it straight in latitude and longitude; 104 km along 60.54 N the two
    # are 376 m apart, and a building on the parallel, which the vehicle flies through,
    # was 376 m off the checked line.
    from uavpath.mission.read import FlightPath
    from uavpath.world.obstacles import BUILDING, Obstacles

    lat, d = 60.53666, 1e-4
    on_parallel = shapely.box(26.95 - d, lat - d / 4, 26.95 + d, lat + d / 4)
    one = Obstacles(np.array([on_parallel], dtype=object), ["w7"], [BUILDING], [float("nan")])

    def leg(lon0, lon1):
        return FlightPath(np.array([lon0, lon1]), np.full(2, lat), np.array([50.0, 50.0]),
                          (lon0, lat), "t", "waypoints", labels=("wp 1", "wp 2"),
                          altitude_frames=("home",), home_alt=0.0)  # fmt: skip

    rep = check_flight(leg(26.0, 27.9), one, "EPSG:32635", 5.0)
    assert not rep.safe and rep.legs[0].crossed == ("w7",), rep.message()
    import pyproj

    tr = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True)
    chord = shapely.LineString(np.column_stack(tr.transform([26.0, 27.9], [lat, lat])))
    assert rep.legs[0].length_m == pytest.approx(chord.length, rel=1e-12)  # not the hull's
    # a leg of a city's scale (330 m) is its straight line: its clearance from the building
    # (on its line, 160 m beyond its end) is the plain distance from the metric segment
    rep = check_flight(leg(26.941, 26.947), one, "EPSG:32635", 5.0)
    assert rep.legs[0].clearance_m > 100.0
    seg = shapely.LineString(np.column_stack(tr.transform([26.941, 26.947], [lat, lat])))
    box_m = shapely.transform(on_parallel, lambda c: np.column_stack(tr.transform(*c.T)))
    assert rep.safe and rep.legs[0].clearance_m == pytest.approx(shapely.distance(seg, box_m))


def test_a_geojsons_descent_that_ends_in_the_air_is_no_landing():
    # review (session 14): a GeoJSON's vertical last leg was exempt from the spot heights as
    # a landing even when it ended in the air, 5 m above home beside an 80 m spot, while the
    # same flight as a .waypoints (its last item a waypoint) was refused
    from uavpath.mission.read import FlightPath
    from uavpath.world.osm import Spot

    spots = [Spot("n2", 7.4101, 43.7301, 80.0, "top")]

    def gj(last):
        return FlightPath(
            np.array([7.40, 7.40, 7.41, 7.41]), np.full(4, 43.73),
            np.array([0.0, 300.0, 300.0, last]), (7.40, 43.73), "t", "geojson",
            labels=("v 0", "v 1", "v 2", "v 3"), altitude_frames=("home",), home_alt=0.0,
        )  # fmt: skip

    rep = check_flight(gj(5.0), _no_obstacles(), "EPSG:32632", 5.0, spots=spots)
    assert not rep.safe and "leg 2" in rep.message() and "n2 'top'" in rep.message()
    landed = check_flight(gj(0.0), _no_obstacles(), "EPSG:32632", 5.0, spots=spots)
    assert landed.safe, landed.message()
