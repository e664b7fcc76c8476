"""Map, no-fly and saved-grid files that are not what they should be: one line naming the file
and what is wrong with it, exit 2 (issue 22, section 4: Python internals in errors)."""

import contextlib
import json
import os
import signal

import pytest

from uavpath import load_map
from uavpath.cli import main
from uavpath.errors import MapError
from uavpath.world.load import load_obstacles

RING = [[26.95, 60.52], [26.96, 60.52], [26.96, 60.53], [26.95, 60.52]]
POLY = {"type": "Polygon", "coordinates": [RING]}


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpath: error: "), err
    return err[0]


@pytest.mark.parametrize(
    "doc, why",
    [
        (
            {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": None}]},
            "feature 1 has no geometry (null)",
        ),
        ({"type": "Feature", "geometry": None, "properties": {}}, "feature 1 has no geometry"),
        ([POLY], "the top level is a JSON array"),
        ({"type": "FeatureCollection", "features": [None]}, "feature 1 is not a JSON object"),
        ({"type": "FeatureCollection", "features": {"a": 1}}, "features must be an array"),
        ({"type": "FeatureCollection"}, "has no features array"),
        ("hello", "the top level is a JSON string"),
        (
            {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": POLY}, 3]},
            "feature 2 is not a JSON object",
        ),
        ({"type": "Feature", "geometry": "x"}, "feature 1's geometry is not a JSON object"),
        ({"type": "Feature", "geometry": {"type": "Polygon"}}, "feature 1: no coordinates"),
        (  # strings are no coordinates (they were taken as numbers)
            {"type": "Polygon", "coordinates": [[[str(v) for v in p] for p in RING]]},
            'feature 1: position ["26.95", "60.52"] is not [lon, lat]',
        ),
        ({"type": "GeometryCollection", "geometries": []}, "feature 1 is a GeometryCollection"),
    ],
)
def test_a_no_fly_file_of_the_wrong_shape_is_named_in_one_line(tmp_path, capsys, doc, why):
    nf = tmp_path / "zones.geojson"
    nf.write_text(json.dumps(doc))
    with pytest.raises(MapError, match="cannot read no-fly GeoJSON") as e:
        load_map(no_fly=nf)
    assert why in str(e.value) and str(nf) in str(e.value)
    assert "object has no attribute" not in str(e.value) and "NoneType" not in str(e.value)
    with pytest.raises(MapError) as e:
        load_obstacles(no_fly=nf)
    assert why in str(e.value)
    assert main(["grid", "--no-fly", str(nf), "--out", str(tmp_path / "g.npz")]) == 2
    line = _one_line(capsys)
    assert why in line and "zones.geojson" in line


@contextlib.contextmanager
def _deadline(seconds: int = 30):
    """Fail instead of hanging: a FIFO read as a grid used to block forever."""

    def stop(signum, frame):
        raise TimeoutError("blocked reading a FIFO")

    previous = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def odd_files(tmp_path):
    """A folder and a FIFO under each map suffix."""
    out = {}
    for suffix in (".osm", ".osm.pbf", ".map", ".npz"):
        d = tmp_path / f"folder{suffix}"
        d.mkdir()
        f = tmp_path / f"fifo{suffix}"
        os.mkfifo(f)
        out[suffix] = (d, f)
    return out


@pytest.mark.parametrize("suffix", [".osm", ".osm.pbf", ".map", ".npz"])
def test_a_map_that_is_a_folder_or_a_fifo_is_named_as_such(odd_files, suffix, tmp_path, capsys):
    folder, fifo = odd_files[suffix]
    with _deadline():
        _refused_as(folder, fifo, tmp_path, capsys)


def _refused_as(folder, fifo, tmp_path, capsys):
    for path, state in (
        (folder, "is not a regular file (a folder)"),
        (fifo, "is not a regular file (a FIFO)"),
    ):
        with pytest.raises(MapError) as e:
            load_map(path)
        assert str(e.value) == f"map file {state}: {path}"
        code = main(["grid", "--map", str(path), "--out", str(tmp_path / "g.npz")])
        assert code == 2
        line = _one_line(capsys)
        assert line == f"uavpath: error: map file {state}: {path}"
        assert "Errno" not in line and "not found" not in line


def test_check_names_a_map_that_is_a_folder_or_a_fifo(odd_files):
    for suffix in (".osm", ".npz"):
        folder, fifo = odd_files[suffix]
        with _deadline():
            with pytest.raises(
                MapError, match=rf"map file is not a regular file \(a folder\): {folder}"
            ):
                load_obstacles(folder)
            with pytest.raises(
                MapError, match=rf"map file is not a regular file \(a FIFO\): {fifo}"
            ):
                load_obstacles(fifo)


def test_a_missing_map_is_still_not_found(tmp_path):
    with pytest.raises(MapError, match="map file not found: "):
        load_map(tmp_path / "none.osm")
