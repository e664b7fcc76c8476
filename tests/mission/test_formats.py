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


def test_files_parse_back_to_the_same_waypoints(tmp_path, mission):
    m, _ = mission
    files = write_mission_files(tmp_path, "astar", m)
    assert [f.suffix for f in files] == [".geojson", ".kml", ".plan", ".waypoints"]
    ref = np.column_stack([m.lon, m.lat])

    gj = json.loads((tmp_path / "astar.geojson").read_text())
    coords = np.array(gj["features"][0]["geometry"]["coordinates"])
    assert gj["features"][0]["geometry"]["type"] == "LineString"
    assert np.allclose(coords[:, :2], ref, atol=1e-12) and np.all(coords[:, 2] == 42.0)

    root = ET.parse(tmp_path / "astar.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    text = root.find(".//k:LineString/k:coordinates", ns).text.split()
    kml = np.array([[float(v) for v in t.split(",")] for t in text])
    assert np.allclose(kml[:, :2], ref, atol=1e-8) and np.all(kml[:, 2] == 42.0)
    assert root.find(".//k:Document/k:name", ns).text == "test <&> mission"

    qgc = json.loads((tmp_path / "astar.plan").read_text())
    items = qgc["mission"]["items"]
    assert qgc["fileType"] == "Plan" and len(items) == len(m.lon)
    assert all(i["command"] == 16 and i["frame"] == 3 for i in items)
    latlon = np.array([[i["params"][5], i["params"][4]] for i in items])
    assert np.allclose(latlon, ref, atol=1e-12)
    home = qgc["mission"]["plannedHomePosition"]
    assert home[:2] == pytest.approx([m.lat[0], m.lon[0]])

    lines = (tmp_path / "astar.waypoints").read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    rows = [ln.split("\t") for ln in lines[1:]]
    assert all(len(r) == 12 for r in rows)
    assert rows[0][1] == "1" and rows[0][2] == "0"  # home: current, absolute frame
    wpl = np.array([[float(r[9]), float(r[8])] for r in rows[1:]])
    assert np.allclose(wpl, ref, atol=1e-8)
    assert all(r[3] == "16" and float(r[10]) == 42.0 for r in rows[1:])
    assert [int(r[0]) for r in rows] == list(range(len(rows)))


def test_waypoints_are_turn_points_in_order(mission, city_deg):
    m, r = mission
    assert tuple(m.cells[0]) == tuple(r.path[0]) and tuple(m.cells[-1]) == tuple(r.path[-1])
    assert len(m.cells) < len(r.path)
    assert m.length_m == pytest.approx(r.length_m, rel=1e-6)  # same polyline, fewer vertices


def test_smoothing_is_shorter_and_collision_free(city_deg, mission):
    _, r = mission
    verts, cells = smooth_path(city_deg.occupied, r.path)
    occ = city_deg.occupied
    assert not occ[cells[:, 1], cells[:, 0]].any()
    d = np.diff(cells, axis=0)
    for (x, y), (dx, dy) in zip(cells[:-1], d, strict=True):
        assert abs(dx) <= 1 and abs(dy) <= 1
        if dx and dy:
            assert not occ[y, x + dx] and not occ[y + dy, x]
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
