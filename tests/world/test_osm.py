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
