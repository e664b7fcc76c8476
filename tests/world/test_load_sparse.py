"""A header box that the file's buildings barely fill is refused unless a bbox names the
part to plan over: a 553-byte file announcing half a degree by one took 268 s and 6.3 GB to
plan by ADE (11,488 x 11,552 cells) before this rule."""

import pytest

from uavpath import load_map
from uavpath.errors import MapError
from uavpath.world import load

from ..osmxml import write_osm


def _square(nid: int, lon: float, lat: float, d: float = 2e-4):
    nodes = {
        nid + i: (lon + dx, lat + dy) for i, (dx, dy) in enumerate([(0, 0), (d, 0), (d, d), (0, d)])
    }
    return nodes, ([nid, nid + 1, nid + 2, nid + 3, nid], {"building": "yes"})


def _city(tmp_path, corners: list[tuple[float, float]], bounds):
    nodes, ways = {}, {}
    for i, (lon, lat) in enumerate(corners):
        n, way = _square(100 * (i + 1), lon, lat)
        nodes.update(n)
        ways[i + 1] = way
    return write_osm(tmp_path / "city.osm", nodes, ways, bounds=bounds)


def test_a_huge_header_box_with_one_building_is_refused_naming_both_boxes(tmp_path):
    path = _city(tmp_path, [(24.25, 60.25)], bounds=(24.0, 60.0, 25.0, 60.5))
    with pytest.raises(MapError) as e:
        load_map(path)
    text = str(e.value)
    assert "header box of city.osm (24,60,25,60.5)" in text
    assert "its 1 building lies in 24.25000,60.25000,24.25020,60.25020" in text
    assert "bbox" in text and "\n" not in text
    # a bbox says which part is meant: then the same file is a map
    grid = load_map(path, bbox=(24.245, 60.245, 24.255, 60.255))
    assert grid.occupied.any()


def test_the_rule_weighs_the_buildings_box_against_the_header_box(tmp_path, monkeypatch):
    monkeypatch.setattr(load, "SPARSE_CELLS", 1_000)  # small files, the same rule
    bounds = (24.0, 60.0, 24.02, 60.01)  # about 222 x 222 cells at 5 m
    # buildings at two opposite corners fill the whole header box: a map
    spread = _city(tmp_path, [(24.0005, 60.0005), (24.019, 60.009)], bounds)
    assert load_map(spread).occupied.any()
    # one building in the middle fills far under 1 %: refused
    lone = _city(tmp_path, [(24.01, 60.005)], bounds)
    with pytest.raises(MapError, match="under 1% of it"):
        load_map(lone)
    # no building at all: refused too, saying so
    empty = write_osm(tmp_path / "empty.osm", {1: (24.01, 60.005)}, bounds=bounds)
    with pytest.raises(MapError, match="it holds no building"):
        load_map(empty)
    # a grid no larger than the limit is never refused
    monkeypatch.setattr(load, "SPARSE_CELLS", 10_000_000)
    assert not load_map(lone).occupied.all()
