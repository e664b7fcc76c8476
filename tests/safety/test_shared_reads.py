"""The cache of the tests' own OSM reader gives what a fresh read gives."""

import os
import pickle

import shapely

from tests.safety.independent import read_footprints
from tests.safety.shared_reads import cached_read_footprints
from uavpath import sample_city

CRS = "EPSG:32635"


def _same(a, b):
    return (
        [f.osm_id for f in a] == [f.osm_id for f in b]
        and [f.height_m for f in a] == [f.height_m for f in b]
        and shapely.to_wkb([f.polygon for f in a]).tolist()
        == shapely.to_wkb([f.polygon for f in b]).tolist()
    )


def test_a_cached_read_of_the_sample_city_is_a_fresh_read(tmp_path):
    city = sample_city()
    roots = [city.parent]
    first = cached_read_footprints(city, CRS, tmp_path, roots)
    (pickled,) = tmp_path.glob("*.pickle")
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*"))
    second = cached_read_footprints(city, CRS, tmp_path, roots)  # from the pickle
    fresh = read_footprints(city, CRS)
    assert len(fresh) > 2000 and any(f.height_m is not None for f in fresh)
    assert _same(first, fresh) and _same(second, fresh)
    assert second is not first
    # it is the pickle that answers: a planted one comes back, another CRS is another entry
    with open(pickled, "wb") as f:
        pickle.dump(fresh[:3], f)
    assert _same(cached_read_footprints(city, CRS, tmp_path, roots), fresh[:3])
    other = cached_read_footprints(city, "EPSG:32636", tmp_path, roots)
    assert len(list(tmp_path.glob("*.pickle"))) == 2
    assert [f.osm_id for f in other] == [f.osm_id for f in fresh]
    assert not shapely.equals_exact(other[0].polygon, fresh[0].polygon, 1.0)  # other metres


def test_a_file_outside_the_roots_or_changed_is_read_again(tmp_path, data_dir, monkeypatch):
    osm = data_dir / "courtyard.osm"
    got = cached_read_footprints(osm, "EPSG:32632", tmp_path / "c", [tmp_path / "elsewhere"])
    assert _same(got, read_footprints(osm, "EPSG:32632"))
    assert not (tmp_path / "c").exists()  # nothing cached
    # a copy under the roots is cached; touched (a new mtime) it is read again
    root = tmp_path / "root"
    root.mkdir()
    copy = root / "courtyard.osm"
    copy.write_bytes(osm.read_bytes())
    cached_read_footprints(copy, "EPSG:32632", tmp_path / "c", [root])
    (pickled,) = (tmp_path / "c").glob("*.pickle")
    with open(pickled, "wb") as f:
        pickle.dump([], f)
    assert cached_read_footprints(copy, "EPSG:32632", tmp_path / "c", [root]) == []
    st = os.stat(copy)
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    again = cached_read_footprints(copy, "EPSG:32632", tmp_path / "c", [root])
    assert len(again) == 3 and _same(again, read_footprints(osm, "EPSG:32632"))
    # another version of a library the reader uses (a cache kept under a fixed --basetemp
    # outlives the run): read again, into an entry of its own
    from tests.safety import shared_reads

    real = shared_reads._libraries()
    assert shapely.__version__ in real and shapely.geos_version_string in real
    monkeypatch.setattr(shared_reads, "_libraries", lambda: real + "|upgraded")
    anew = cached_read_footprints(copy, "EPSG:32632", tmp_path / "c", [root])
    assert _same(anew, again) and len(list((tmp_path / "c").glob("*.pickle"))) == 3
