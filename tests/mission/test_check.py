"""The vector check (library and ``uavpath check``) and the round trip of every format."""

import json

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
