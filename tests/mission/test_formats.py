import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from uavpath.mission import make_mission, smooth_path, turn_points, write_mission_files
from uavpath.planners import plan


@pytest.fixture(scope="module")
def mission(city_deg, city_endpoints):
    s, g = city_endpoints
    r = plan(city_deg, s, g, "astar")
    return make_mission(
        city_deg,
        r.path,
        altitude_m=42.0,
        name="test <&> mission",
        properties={"algorithm": "astar"},
    ), r


def test_turn_points():
    p = np.array([[0, 0], [1, 0], [2, 0], [3, 1], [4, 2], [4, 3]])
    assert turn_points(p).tolist() == [0, 2, 4, 5]


def test_files_parse_back_to_the_same_flight(tmp_path, mission):
    m, _ = mission
    files = write_mission_files(tmp_path, "astar", m)
    assert [f.suffix for f in files] == [".geojson", ".kml", ".plan", ".waypoints"]
    # The flight: home on the ground, climb, waypoints after the start, land at the goal.
    ref = np.column_stack(
        [
            np.r_[m.lon[0], m.lon[0], m.lon[1:], m.lon[-1]],
            np.r_[m.lat[0], m.lat[0], m.lat[1:], m.lat[-1]],
            np.r_[0.0, np.full(len(m.lon), 42.0), 0.0],
        ]
    )

    gj = json.loads((tmp_path / "astar.geojson").read_text())
    coords = np.array(gj["features"][0]["geometry"]["coordinates"])
    assert gj["features"][0]["geometry"]["type"] == "LineString"
    assert np.array_equal(coords, ref)  # full precision
    props = gj["features"][0]["properties"]
    assert props["altitude_reference"].startswith("metres above the takeoff point")
    assert props["end"] == "land" and props["waypoints"] == len(m.lon)

    root = ET.parse(tmp_path / "astar.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    text = root.find(".//k:LineString/k:coordinates", ns).text.split()
    kml = np.array([[float(v) for v in t.split(",")] for t in text])
    assert np.array_equal(kml, ref)  # no rounding to 6 significant digits
    assert root.find(".//k:Document/k:name", ns).text == "test <&> mission"
    assert "above the takeoff point" in root.find(".//k:description", ns).text

    qgc = json.loads((tmp_path / "astar.plan").read_text())
    items = qgc["mission"]["items"]
    assert qgc["fileType"] == "Plan"
    cmds = [i["command"] for i in items]
    assert cmds == [22] + [16] * (len(m.lon) - 1) + [21]
    assert all(i["frame"] == 3 for i in items)
    latlon = np.array([[i["params"][5], i["params"][4]] for i in items])
    assert np.array_equal(
        latlon, np.column_stack([np.r_[m.lon, m.lon[-1]], np.r_[m.lat, m.lat[-1]]])
    )
    assert [i["params"][6] for i in items] == [42.0] * len(m.lon) + [0.0]
    home = qgc["mission"]["plannedHomePosition"]
    assert home[:2] == [m.lat[0], m.lon[0]]
    fences = qgc["geoFence"]["polygons"]
    assert [f["inclusion"] for f in fences] == [True]  # the grid outline, no no-fly zone here

    lines = (tmp_path / "astar.waypoints").read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    rows = [ln.split("\t") for ln in lines[1:]]
    assert all(len(r) == 12 for r in rows)
    assert rows[0][1] == "1" and rows[0][2] == "0"  # home: current, absolute frame
    assert [int(r[3]) for r in rows[1:]] == cmds
    wpl = np.array([[float(r[9]), float(r[8])] for r in rows[1:]])
    assert np.array_equal(wpl, latlon)
    assert [int(r[0]) for r in rows] == list(range(len(rows)))


@pytest.mark.parametrize(
    ("end", "speed", "tail"),
    [("land", None, [21]), ("rtl", 8.0, [20]), ("none", None, [])],
)
def test_takeoff_speed_and_end_items(tmp_path, city_deg, mission, end, speed, tail):
    _, r = mission
    m = make_mission(city_deg, r.path, altitude_m=30.0, end=end, speed_m_s=speed)
    write_mission_files(tmp_path, "m", m)
    items = json.loads((tmp_path / "m.plan").read_text())["mission"]
    cmds = [i["command"] for i in items["items"]]
    head = [22, 178] if speed else [22]
    assert cmds == head + [16] * (len(m.lon) - 1) + tail
    if speed:
        assert items["cruiseSpeed"] == speed
        change = items["items"][1]
        assert change["params"][:2] == [1.0, speed]
    f = m.flight()
    assert f.labels[:2] == ("home", "takeoff") and f.alt[0] == 0.0 and f.alt[1] == 30.0
    if end == "rtl":  # the straight leg home is part of the flight, then the landing there
        assert (f.lon[-1], f.lat[-1], f.alt[-1]) == (m.lon[0], m.lat[0], 0.0)
        assert f.alt[-2] == 30.0
    elif end == "none":
        assert f.alt[-1] == 30.0 and f.lon[-1] == m.lon[-1]


def test_bad_mission_options_are_refused(city_deg, mission):
    from uavpath.errors import ParameterError

    _, r = mission
    for kw in (
        {"altitude_m": -10.0},
        {"altitude_m": float("nan")},
        {"end": "crash"},
        {"speed_m_s": 0.0},
    ):
        with pytest.raises(ParameterError):
            make_mission(city_deg, r.path, **kw)


def test_waypoints_are_turn_points_in_order(mission, city_deg):
    m, r = mission
    assert tuple(m.cells[0]) == tuple(r.path[0]) and tuple(m.cells[-1]) == tuple(r.path[-1])
    assert len(m.cells) < len(r.path)
    assert m.length_m == pytest.approx(r.length_m, rel=1e-6)  # same polyline, fewer vertices


def test_smoothing_is_shorter_and_its_legs_touch_only_free_cells(city_deg, mission):
    import shapely

    _, r = mission
    verts, cells = smooth_path(city_deg.occupied, r.path)
    occ = city_deg.occupied
    assert not occ[cells[:, 1], cells[:, 0]].any()
    # Independent check: every cell square a leg touches (shapely, in cell coordinates).
    h, w = occ.shape
    ys, xs = np.nonzero(occ)
    blocked = shapely.STRtree(shapely.box(xs, ys, xs + 1, ys + 1))
    for a, b in zip(verts[:-1], verts[1:], strict=True):
        leg = shapely.LineString([a + 0.5, b + 0.5])
        assert len(blocked.query(leg, predicate="intersects")) == 0
    assert city_deg.georef.polyline_length_m(verts) < r.length_m
    assert len(verts) < len(turn_points(r.path))


def test_interrupted_write_leaves_no_partial_file(tmp_path):
    from uavpath.io import atomic_write

    target = tmp_path / "m.plan"
    target.write_text("old")

    def boom(f):
        f.write("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, boom)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["m.plan"]


def test_a_mission_planned_over_spot_heights_states_the_home_its_check_took(tmp_path, capsys):
    # issue 22 (hostile pass): without a terrain, `check` took a home altitude of 0 as
    # unknown and put home at the map's lowest spot height, so a relative flight from a coast
    # below every spot passed 13 m under Mont Gros' spot height. A 0 is now sea level, and
    # `plan` takes its own home there too (no map tells home's elevation), writes that into
    # every file, and `check` takes the same one.
    from pymavlink import mavwp

    from tests.osmxml import write_osm
    from uavpath.cli import main

    nodes = {1: (10.0045, 50.0040), 2: (10.0050, 50.0040), 3: (10.0050, 50.0044),
             4: (10.0045, 50.0044),
             901: (10.0095, 50.0048, {"natural": "hill", "ele": "40"}),
             902: (10.0050, 50.0025, {"natural": "peak", "name": "Top", "ele": "80"})}  # fmt: skip
    city = write_osm(tmp_path / "hills.osm", nodes, {10: ([1, 2, 3, 4, 1], {"building": "yes"})},
                     bounds=(10.0, 50.0, 10.01, 50.005))  # fmt: skip
    out = tmp_path / "o"
    base = ["--map", str(city)]
    ends = ["--start-lonlat", "10.001,50.0025", "--goal-lonlat", "10.009,50.0025", "--altitude"]
    # 60 m above a home at sea level is under the 80 m spot beside the line (with home at
    # the lowest spot, 40 m, it was 100 m AMSL and passed)
    code = main(["plan", *base, "--algorithm", "astar", *ends, "60", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "spot height n902 'Top'" in err and "at 60.0 m AMSL" in err, err
    assert not (out / "astar.waypoints").exists()
    code = main(["plan", *base, "--algorithm", "astar", *ends, "90", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    loader = mavwp.MAVWPLoader()
    loader.load(str(out / "astar.waypoints"))
    assert loader.wp(0).z == 0.0  # home: sea level, as the plan's check took it
    plan_doc = json.loads((out / "astar.plan").read_text())
    assert plan_doc["mission"]["plannedHomePosition"][2] == 0.0
    gj = json.loads((out / "astar.geojson").read_text())
    props = gj["features"][0]["properties"]
    assert props["home_amsl_m"] == 0.0 and "sea level" in props["home_amsl_from"]
    capsys.readouterr()
    for suffix in (".waypoints", ".plan", ".geojson", ".kml"):
        code = main(["check", str(out / f"astar{suffix}"), *base])
        assert code == 0, (suffix, capsys.readouterr())
    # a home the file states lower (a polder 20 m below the sea) lowers the flight with it
    lines = (out / "astar.waypoints").read_text().splitlines()
    home = lines[1].split("\t")
    home[10] = "-20.000000"
    lines[1] = "\t".join(home)
    (tmp_path / "polder.waypoints").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["check", str(tmp_path / "polder.waypoints"), *base]) == 1
    last = capsys.readouterr().out.splitlines()[-1]
    assert "at 70.0 m AMSL (home taken at the file's home altitude, -20 m)" in last, last
