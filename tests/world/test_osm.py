import numpy as np
import pytest
import shapely

from uavpath.errors import MapError
from uavpath.world.osm import parse_height_m, read_osm


@pytest.mark.parametrize(
    "text, metres",
    [
        ("12", 12.0),
        ("12 m", 12.0),
        ("12,5", 12.5),
        ("12.5m", 12.5),
        ("40 ft", 40 * 0.3048),
        (" 7 metres", 7.0),
        ("tall", None),
        ("", None),
        (None, None),
        ("10-12", None),
    ],
)
def test_parse_height(text, metres):
    got = parse_height_m(text)
    assert got == pytest.approx(metres) if metres is not None else got is None


def test_reads_ways_and_multipolygon_relations(data_dir):
    data = read_osm(data_dir / "courtyard.osm")
    by_id = {b.osm_id: b for b in data.buildings}
    # building=no and the highway are not buildings; the untagged ring ways are relation members
    assert set(by_id) == {"r200", "w110", "w120"}
    assert by_id["w110"].height_m == pytest.approx(12.5)
    assert by_id["w120"].levels == 4 and by_id["w120"].height_m == pytest.approx(12.0)
    assert by_id["r200"].height_m == pytest.approx(20.0)
    court = by_id["r200"].polygon
    assert len(court.interiors) == 1
    # the courtyard centre is not in the building, a point of the ring is
    assert not court.contains(court.interiors[0].centroid)
    assert court.area == pytest.approx(1e-6 - 1.6e-7)
    assert data.header_bbox == pytest.approx((10.0, 50.0, 10.003, 50.002))


def test_sample_city_keeps_every_building_the_independent_reader_finds():
    from pyproj import Transformer

    from tests.safety.independent import read_footprints
    from uavpath import sample_city

    data = read_osm(sample_city())
    ref = {f.osm_id: f for f in read_footprints(sample_city(), "EPSG:32635")}
    ours = {b.osm_id: b for b in data.buildings}
    assert len(ours) == len(data.buildings)  # no building twice
    assert set(ours) == set(ref)  # buildings cut by the extract's edge included
    assert [i for i, b in ours.items() if b.height_m is not None] == [
        i for i, f in ref.items() if f.height_m is not None
    ]
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True)
    for osm_id, f in ref.items():
        mine = shapely.transform(
            ours[osm_id].polygon, lambda xy: np.column_stack(to_utm.transform(*xy.T))
        )
        if f.polygon.area == 0:  # cut: what is known of the outline lies in our footprint
            assert mine.buffer(1e-3).covers(f.polygon), osm_id
        else:
            assert mine.symmetric_difference(f.polygon).area < 1e-6 * f.polygon.area, osm_id


def test_missing_file(tmp_path):
    with pytest.raises(MapError, match="not found"):
        read_osm(tmp_path / "nope.osm.pbf")


@pytest.mark.parametrize(
    "name, content",
    [
        ("broken.osm.pbf", b"\x00\x01this is not a pbf file at all" * 10),
        ("broken.osm", b"<osm><node id='1' lat='x'"),
    ],
)
def test_corrupt_file(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(MapError, match="cannot read OSM file"):
        read_osm(p)


def test_bz2_and_no_header_box_use_the_buildings_extent(tmp_path, data_dir):
    import bz2

    from uavpath import load_map

    text = (data_dir / "courtyard.osm").read_text()
    no_bounds = "\n".join(ln for ln in text.splitlines() if "<bounds" not in ln)
    p = tmp_path / "city.osm.bz2"
    p.write_bytes(bz2.compress(no_bounds.encode()))
    data = read_osm(p)
    assert len(data.buildings) == 3 and data.header_bbox is None
    g = load_map(p, cell="1e-4deg", margin=0)
    # the box is the buildings' extent: lon 10.0002..10.0026, lat 50.0002..50.0016
    assert g.georef.bbox == pytest.approx((10.0002, 50.0002, 10.0026, 50.0016))
    assert (g.width, g.height) == (24, 14) and g.n_buildings == 3


# --- The bulk WKB path against the node-by-node reading it replaced -------------------------


def _old_rule(outers):
    """The footprint rule read_osm applied node by node, kept as a slow reference: a shell or
    hole under 4 points dropped, an invalid part repaired with make_valid (polygons kept)."""
    from shapely.geometry import MultiPolygon, Polygon

    polys = []
    for shell, holes in outers:
        if len(shell) < 4:
            continue
        poly = Polygon(shell, [h for h in holes if len(h) >= 4])
        if not poly.is_valid:
            fixed = shapely.make_valid(poly)
            # a collection may hold a MultiPolygon (and lines): its polygons count
            for g in getattr(fixed, "geoms", [fixed]):
                polys.extend(getattr(g, "geoms", [g]) if g.geom_type == "MultiPolygon" else [])
                polys.extend([g] if isinstance(g, Polygon) else [])
            continue
        polys.append(poly)
    if not polys:
        return None
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def _old_areas(path):
    """(osm_id, footprint, height, levels) of every area, read node by node from pyosmium."""
    import osmium

    from uavpath.world.osm import LEVEL_HEIGHT_M

    fp = (
        osmium.FileProcessor(str(path))
        .with_areas(osmium.filter.KeyFilter("building"))
        .with_filter(osmium.filter.EntityFilter(osmium.osm.AREA))
        .with_filter(osmium.filter.KeyFilter("building"))
    )
    out = []
    for area in fp:
        if area.tags.get("building", "no") == "no":
            continue

        def ring(r):
            return [(n.lon, n.lat) for n in r]

        poly = _old_rule(
            (ring(o), [ring(i) for i in area.inner_rings(o)]) for o in area.outer_rings()
        )
        if poly is None or poly.is_empty:
            continue
        levels = parse_height_m(area.tags.get("building:levels"))
        height = parse_height_m(area.tags.get("height"))
        if height is None and levels is not None:
            height = levels * LEVEL_HEIGHT_M
        out.append((f"{'w' if area.from_way() else 'r'}{area.orig_id()}", poly, height, levels))
    return out


@pytest.mark.parametrize("which", ["sample", "courtyard"])
def test_bulk_footprints_equal_the_node_by_node_reading(which, data_dir):
    from uavpath import sample_city

    path = sample_city() if which == "sample" else data_dir / "courtyard.osm"
    ref = _old_areas(path)
    got = read_osm(path).buildings[: len(ref)]  # the areas, then the cut ways
    assert [b.osm_id for b in got] == [r[0] for r in ref]
    assert [(b.height_m, b.levels) for b in got] == [(r[2], r[3]) for r in ref]
    assert [shapely.to_wkb(b.polygon) for b in got] == [shapely.to_wkb(r[1]) for r in ref]
    assert len(ref) > (2000 if which == "sample" else 2)


def test_footprints_from_wkb_follow_the_ring_rule_on_odd_areas():
    """Short rings, invalid parts, several parts, holes: the cases the bulk path hands to the
    ring rule or keeps as read, each against the reference rule on the same rings."""
    from uavpath.world.osm import _footprints

    sq = [(0, 0), (4, 0), (4, 4), (0, 4), (0, 0)]
    hole = [(1, 1), (1, 2), (2, 2), (2, 1), (1, 1)]
    far = [(10, 0), (12, 0), (12, 2), (10, 2), (10, 0)]
    over = [(3, 3), (6, 3), (6, 6), (3, 6), (3, 3)]
    bowtie = [(0, 0), (2, 2), (2, 0), (0, 2), (0, 0)]
    spike = [(0, 0), (1, 0), (0, 0)]
    cases = [
        [(sq, [])],
        [(sq, [hole])],
        [(sq, [hole]), (far, [])],  # two valid parts: kept as read
        [(sq, []), (over, [])],  # overlapping parts, each valid: kept (no union)
        [(bowtie, [])],  # invalid: repaired into two triangles
        [(bowtie, []), (far, [])],
        [(sq, [spike])],  # a hole under 4 points is dropped
        [(spike, []), (far, [])],  # so is a shell
        [(spike, [])],  # nothing left
        [(sq, [[(1, 1), (3, 3), (3, 1), (1, 3), (1, 1)]])],  # a bow-tie hole: invalid part
        # a bow-tie with a spike: make_valid gives a MultiPolygon and a line in a collection
        [([(0, 0), (2, 2), (2, 0), (0, 2), (0, 0.5), (-1, 0.5), (0, 0.5), (0, 0)], [])],
    ]

    def wkb(outers):
        # The multipolygon WKB of the rings as they are (3-point rings included), as
        # pyosmium's factory writes it: shapely checks no ring size on this path.
        import struct

        out = struct.pack("<BII", 1, 6, len(outers))
        for shell, holes in outers:
            out += struct.pack("<BII", 1, 3, 1 + len(holes))
            for r in [shell, *holes]:
                out += struct.pack("<I", len(r)) + b"".join(struct.pack("<dd", *p) for p in r)
        return out

    got = _footprints([wkb(c) for c in cases] + [None])
    assert got[-1] is None
    for outers, mine in zip(cases, got[:-1], strict=True):
        ref = _old_rule(outers)
        if ref is None:
            assert mine is None
        else:
            assert shapely.to_wkb(mine) == shapely.to_wkb(ref), outers
    assert got[4].geom_type == "MultiPolygon" and got[3].geom_type == "MultiPolygon"
    assert got[-2].geom_type == "MultiPolygon" and got[-2].area == pytest.approx(2.0)


# --- Every OSM building form: nodes, building:part, type=building relations -----------------

FORMS_IDS = {"n900", "w20", "r50", "w40", "w50", "w70", "w71", "w80"}


@pytest.fixture
def forms(tmp_path):
    from tests.osmxml import forms_city

    return forms_city(tmp_path / "forms.osm")


def test_every_building_form_is_read_once(forms):
    data = read_osm(forms)
    by_id = {b.osm_id: b for b in data.buildings}
    assert len(by_id) == len(data.buildings)  # no building twice
    assert set(by_id) == FORMS_IDS
    forms_of = {i: b.form for i, b in by_id.items()}
    assert forms_of == {
        "n900": "node",
        "w20": "part",
        "r50": "relation",
        "w40": "way",
        "w50": "way",
        "w70": "way",
        "w71": "part",
        "w80": "way",
    }
    # A part's top is its own height; a building's the tallest of its own and its parts'.
    heights = {i: b.height_m for i, b in by_id.items()}
    assert heights == {
        "n900": None,
        "w20": 12.0,
        "r50": 40.0,  # the relation's 15 m and its part w31's 40 m
        "w40": 30.0,  # 10 m, with the 30 m part w41 (and the building node n901) in it
        "w50": 20.0,  # the outline's relation r60 says 18 m, its part w51 20 m
        "w70": None,  # unknown: its 50 m part w71 does not cover it, so w71 stays its own
        "w71": 50.0,
        "w80": 9.0,  # covered by its parts of 6 m and 9 m
    }
    assert by_id["w40"].merged == ("w41", "n901")
    assert by_id["r50"].merged == ("w31",) and by_id["w50"].merged == ("w51",)
    assert by_id["w80"].merged == ("w81", "w82") and by_id["w70"].merged == ()
    # The node is a point obstacle: a disc of 1e-6 deg (about 0.1 m) around it.
    node = by_id["n900"].polygon
    assert node.contains(shapely.Point(10.001, 50.001)) and node.area < 4e-12
    # The relation's footprint is its untagged outline w30.
    assert by_id["r50"].polygon.equals(shapely.box(10.005, 50.0008, 10.0054, 50.0012))


def _mission(path, lon, lat, alt=20.0):
    """A QGC WPL mission flying east-west through (lon, lat), 0.0006 deg (43 m) each side."""
    rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{lat}\t{lon - 6e-4}\t0\t1"]
    rows.append(f"1\t0\t3\t22\t0\t0\t0\t0\t{lat}\t{lon - 6e-4}\t{alt}\t1")
    rows.append(f"2\t0\t3\t16\t0\t0\t0\t0\t{lat}\t{lon + 6e-4}\t{alt}\t1")
    rows.append("3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1")
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(
    "spot, extra, crossed",
    [
        ("node", [], "n900"),
        ("part", [], "w20"),
        ("relation", [], "r50"),
        # flown at 20 m, overflying what is 5 m lower: the 10 m building is, its 30 m part not
        ("tower", ["--clearance", "5"], "w40"),
        # at 20 m with a 10 m default for unknown heights: w70 is overflown, its 50 m part not
        ("tall part", ["--clearance", "5", "--default-height", "10"], "w71"),
    ],
)
def test_check_refuses_a_leg_through_every_building_form(
    forms, tmp_path, capsys, spot, extra, crossed
):
    import json

    from tests.osmxml import FORMS_SPOTS
    from uavpath.cli import main

    spots = {**FORMS_SPOTS, "tall part": ((10.00115, 50.00295), "w71")}
    (lon, lat), _ = spots[spot]
    mission = _mission(tmp_path / "m.waypoints", lon, lat)
    code = main(["check", str(mission), "--map", str(forms), "--json", *extra])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["safe"] is False
    assert crossed in doc["crossed"]


def test_grid_blocks_every_building_form_and_counts_each_once(forms):
    from tests.osmxml import FORMS_SPOTS
    from uavpath import load_map

    g = load_map(forms, cell="1m", margin="3m")
    for spot, ((lon, lat), osm_id) in FORMS_SPOTS.items():
        x, y = g.georef.lonlat_to_cell(lon, lat)
        assert g.buildings[y, x], spot
        assert osm_id in g.obstacles.ids
    # the node keeps the metric margin: the cells 2.5 m from it are occupied, 4 m off free
    x, y = g.georef.lonlat_to_cell(10.001, 50.001)
    assert g.occupied[y, x + 2] and g.occupied[y - 2, x] and not g.occupied[y, x + 4]
    n = len(FORMS_IDS)
    assert g.n_buildings == n
    assert (g.meta["buildings_in_file"], g.meta["buildings_on_grid"]) == (n, n)
    # at 20 m with 5 m of clearance, the 30 m part of the 10 m building w40 is an obstacle
    high = load_map(forms, cell="1m", margin="3m", altitude=20, clearance=5)
    (lon, lat), _ = FORMS_SPOTS["tower"]
    x, y = high.georef.lonlat_to_cell(lon, lat)
    assert high.buildings[y, x]


def test_free_cells_keep_the_margin_from_every_form_read_independently(forms):
    from tests.osmxml import FORMS_CRS
    from tests.safety.independent import read_footprints
    from uavpath import load_map
    from uavpath.world.raster import cell_squares

    fps = read_footprints(forms, FORMS_CRS)
    assert {"n900", "n901", "w20", "w31", "r50", "w41", "w71", "w81"} <= {f.osm_id for f in fps}
    for cell, margin in (("2m", "3m"), ("4m", "5m"), ("2e-5deg", "2m")):
        g = load_map(forms, cell=cell, margin=margin)
        assert g.georef.metric_crs == FORMS_CRS
        squares = cell_squares(g.georef, 0, g.width, 0, g.height)
        tree = shapely.STRtree([f.polygon for f in fps])
        close = tree.query(squares[~g.occupied], predicate="dwithin", distance=g.margin_m - 1e-6)
        assert close.shape[1] == 0, (cell, margin)


def _one_building(path, lat=50.001, node_tags=None, way_lat=None):
    from tests.osmxml import write_osm

    nodes = {1: (10.001, lat, node_tags or {"building": "yes"})}
    ways = {}
    if way_lat is not None:
        nodes.update({2: (10.002, 50.001), 3: (10.0022, 50.001), 4: (10.0022, way_lat)})
        ways = {7: ([2, 3, 4, 2], {"building": "yes"})}
    return write_osm(path, nodes, ways, bounds=(10.0, 50.0, 10.003, 50.002))


@pytest.mark.parametrize(
    "kw, what",
    [
        ({"lat": 95.0}, r"node n1 .*lat 95"),
        ({"way_lat": 95.0}, r"node 4 of w7 .*lat 95"),
        ({"lat": 50.001, "way_lat": -91.5}, r"node 4 of w7 .*lat -91.5"),
    ],
)
def test_a_building_position_out_of_range_is_refused(tmp_path, kw, what):
    p = _one_building(tmp_path / "far.osm", **kw)
    with pytest.raises(MapError, match=what):
        read_osm(p)


@pytest.mark.parametrize("where", ["node", "bounds"])
def test_a_nan_coordinate_is_a_map_error(tmp_path, where):
    p = _one_building(tmp_path / "nan.osm")
    text = p.read_text()
    text = text.replace('lat="50.0010000"', 'lat="nan"') if where == "node" else text
    text = text.replace('minlat="50.0"', 'minlat="nan"') if where == "bounds" else text
    p.write_text(text)
    with pytest.raises(MapError, match="cannot read OSM file.*nan"):
        read_osm(p)


def test_a_building_relation_cut_by_the_extract_is_read_from_its_known_ways(tmp_path):
    # A multipolygon building whose outer ring is two ways, one of them missing from the
    # extract: not an area, so it is kept as its known way, as a cut building way is.
    from tests.osmxml import write_osm

    nodes = {1: (10.001, 50.001), 2: (10.002, 50.001), 3: (10.002, 50.0015)}
    ways = {5: ([1, 2, 3], {})}
    rels = {
        8: ([("way", 5, "outer"), ("way", 6, "outer")], {"type": "multipolygon", "building": "yes"})
    }
    data = read_osm(
        write_osm(tmp_path / "cut.osm", nodes, ways, rels, (10.0, 50.0, 10.003, 50.002))
    )
    (b,) = data.buildings
    assert b.osm_id == "r8" and b.form == "multipolygon"
    assert b.polygon.covers(
        shapely.LineString([(10.001, 50.001), (10.002, 50.001), (10.002, 50.0015)])
    )


def test_a_building_that_cannot_be_placed_is_warned_about(tmp_path):
    from tests.osmxml import write_osm

    rels = {
        8: ([("way", 5, "outline"), ("way", 6, "part")], {"type": "building", "building": "yes"})
    }
    nodes = {1: (10.001, 50.001, {"building": "yes"})}
    p = write_osm(tmp_path / "lost.osm", nodes, {}, rels, (10.0, 50.0, 10.003, 50.002))
    with pytest.warns(UserWarning, match=r"1 building of lost.osm .* r8"):
        data = read_osm(p)
    assert [b.osm_id for b in data.buildings] == ["n1"]


@pytest.mark.parametrize(
    "error",
    [
        RuntimeError("std::bad_alloc"),
        RuntimeError("Resource temporarily unavailable"),
        OSError(12, "Cannot allocate memory"),
    ],
)
def test_running_out_of_memory_while_reading_is_the_system_failing(monkeypatch, tmp_path, error):
    # issue 22: out of memory while reading OSM was "cannot read OSM file", exit 2 (bad
    # input); the file is fine, the machine failed: exit 3, one line.
    from pathlib import Path

    from uavpath.cli import main
    from uavpath.errors import MapError, ResourceError
    from uavpath.world import osm

    def fail(*a, **k):
        raise error

    monkeypatch.setattr(osm.osmium, "FileProcessor", fail)
    kotka = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "osm" / "kotka.osm.pbf"
    with pytest.raises(ResourceError, match="out of memory reading OSM file"):
        osm.read_osm(kotka)
    assert main(["grid", "--map", str(kotka), "--out", str(tmp_path / "g.npz")]) == 3
    # a damaged file is still bad input
    monkeypatch.setattr(
        osm.osmium,
        "FileProcessor",
        lambda *a, **k: (_ for _ in ()).throw(RuntimeError("PBF error: invalid BlobHeader size")),
    )
    with pytest.raises(MapError) as e:
        osm.read_osm(kotka)
    assert not isinstance(e.value, ResourceError)


def test_hazards_that_are_not_buildings_are_counted_in_a_warning(tmp_path, capsys):
    # hostile pass (session 14): a mission through two pylons of a mapped power line passed
    # `check`; nothing said the map held what uavpath does not read as an obstacle
    from tests.osmxml import write_osm

    nodes = {1: (10.0, 50.0, {"power": "tower"}), 2: (10.001, 50.0, {"power": "tower"}),
             3: (10.002, 50.0, {"man_made": "mast"}), 4: (10.0, 50.001), 5: (10.001, 50.001),
             6: (10.001, 50.0015), 7: (10.0, 50.0015),
             8: (10.003, 50.0, {"power": "pole"})}  # fmt: skip
    ways = {10: ([1, 2], {"power": "line"}),
            11: ([4, 5, 6, 7, 4], {"man_made": "chimney", "building": "yes"})}  # fmt: skip
    path = write_osm(tmp_path / "line.osm", nodes, ways, bounds=(9.99, 49.99, 10.01, 50.01))
    with pytest.warns(UserWarning) as got:
        data = read_osm(path)
    (msg,) = [str(w.message) for w in got if "not obstacles" in str(w.message)]
    assert msg == (
        "line.osm maps 3 power towers and poles, 1 power line and 1 mast, tower, chimney or "
        "crane, which are not obstacles (only buildings are): keep the route clear of them"
    )
    assert [b.osm_id for b in data.buildings] == ["w11"]  # the chimney mapped as a building
    # at the command line: said after a run, not beside an error (which stays one line)
    from uavpath.cli import main

    assert main(["grid", "--map", str(path)]) == 0
    assert "uavpath: warning: line.osm maps 3 power towers" in capsys.readouterr().err
    assert main(["grid", "--map", str(path), "--cell", "5 furlongs"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_spot_heights_beyond_any_ground_are_not_read(tmp_path):
    # review (session 14): an `ele` of "1" followed by 310 zeros parsed as inf, and a spot of
    # 2.6e37 m reached the terrain's kernels (NaN cells, which the envelope took as free)
    from tests.osmxml import write_osm

    nodes = {1: (10.0, 50.0, {"ele": "8848"}), 2: (10.001, 50.0, {"ele": "1" + "0" * 310}),
             3: (10.002, 50.0, {"ele": "9500"}), 4: (10.003, 50.0, {"ele": "-430"})}  # fmt: skip
    path = write_osm(tmp_path / "ele.osm", nodes, bounds=(9.99, 49.99, 10.01, 50.01))
    with pytest.warns(UserWarning, match=r"2 spot heights of ele.osm beyond -500 to 9000 m"):
        data = read_osm(path)
    assert [(p.osm_id, p.ele_m) for p in data.spots] == [("n1", 8848.0), ("n4", -430.0)]
