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
            polys.extend(g for g in getattr(fixed, "geoms", [fixed]) if isinstance(g, Polygon))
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
