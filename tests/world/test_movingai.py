import numpy as np
import pytest

from uavpath import load_map
from uavpath.errors import MapError
from uavpath.world.movingai import read_map, read_scen, write_map

MAPS = ["Berlin_1_256", "London_1_512", "Sydney_2_256"]


@pytest.mark.parametrize("name", MAPS)
def test_reads_real_maps(data_dir, name):
    raw = (data_dir / f"{name}.map").read_bytes()
    b = read_map(data_dir / f"{name}.map")
    size = int(name.rsplit("_", 1)[1])
    assert b.shape == (size, size)
    # compare with a count straight from the bytes: every '@' is blocked, every '.' free
    body = raw.split(b"map", 1)[1]
    assert b.sum() == body.count(b"@")
    assert (~b).sum() == body.count(b".")


def test_line_endings_and_final_newline(data_dir):
    assert b"\r\n" in (data_dir / "Berlin_1_256.map").read_bytes()
    assert not (data_dir / "Berlin_1_256.map").read_bytes().endswith(b"\n")
    assert b"\r\n" not in (data_dir / "London_1_512.map").read_bytes()


def test_row_zero_is_first_line(data_dir):
    b = read_map(data_dir / "Berlin_1_256.map")
    lines = (data_dir / "Berlin_1_256.map").read_text().splitlines()
    first = lines[4]
    assert "".join("@" if v else "." for v in b[0]) == first[:256]


def test_scenarios(data_dir):
    sc = read_scen(data_dir / "Berlin_1_256.map.scen")
    assert len(sc) == 910
    assert sc[0].map_name == "Berlin_1_256.map" and sc[0].width == 256
    b = read_map(data_dir / "Berlin_1_256.map")
    for s in sc:
        assert not b[s.start[1], s.start[0]] and not b[s.goal[1], s.goal[0]]


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    b = rng.random((7, 13)) < 0.3
    write_map(tmp_path / "t.map", b)
    assert np.array_equal(read_map(tmp_path / "t.map"), b)
    g = load_map(tmp_path / "t.map")
    assert np.array_equal(g.occupied, b) and g.georef.kind == "none"


@pytest.mark.parametrize("text", ["hello world\n", "type octile\nheight 3\nwidth 3\nmap\n...\n"])
def test_bad_map(tmp_path, text):
    p = tmp_path / "bad.map"
    p.write_text(text)
    with pytest.raises(MapError):
        read_map(p)


def test_bad_scen(tmp_path):
    p = tmp_path / "bad.scen"
    p.write_text("version 1\n1\tx.map\tabc\n")
    with pytest.raises(MapError):
        read_scen(p)
