import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
#: (seconds, failed parts) of the numba warm-up the controller ran.
WARM = pytest.StashKey[tuple]()


def pytest_configure(config):
    """Under pytest-xdist, fill numba's cache once, in the controller, before the workers
    start (``tests/warm.py``): on a fresh clone each worker would otherwise compile the
    same kernels at the same time, minutes of CPU each. Not in a worker, nor without
    xdist (a run of a few tests compiles only what they use). The parts run side by side
    with the same environment as the workers (so the same ``NUMBA_CACHE_DIR``)."""
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        if not os.environ.get("UAVPATH_TEST_READ_EACH"):  # set: every read is a real one
            _share_map_reads()  # in a process that runs tests
        return
    if config.getoption("collectonly") or os.environ.get("UAVPATH_TEST_NO_WARM"):
        return
    from tests.warm import PARTS

    t0 = time.perf_counter()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])]
    )
    procs = {
        part: subprocess.Popen(
            [sys.executable, "-m", "tests.warm", part],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for part in PARTS
    }
    failed = []
    for part, proc in procs.items():
        out, _ = proc.communicate()
        if proc.returncode:
            failed.append(f"{part} (exit {proc.returncode}): {out.strip()[-2000:]}")
    config.stash[WARM] = (time.perf_counter() - t0, failed)


def _share_map_reads() -> None:
    """Read each shared OSM file once per test process when a map is made or checked.

    A quarter of the suite's time went into ``load_map`` and ``check`` reading Monaco and
    Kotka again (575 reads, ~140 s). ``read_osm`` is a pure function of the file and returns
    frozen data (tuples of frozen dataclasses holding shapely geometries), so the map path
    (``uavpath.world.load.read_osm``) gets, for the read-only inputs (``../shared/data`` and
    the bundled city) and while the same file is there (path, inode, size, mtime), the
    result of the first read, and the warnings that read gave, again. Every other file (the
    tests' own, in ``tmp_path``), the reader's own tests (``uavpath.world.osm.read_osm``) and
    a test that replaces osmium's reader get a real read each time. Subprocesses are not
    affected."""
    import osmium

    from uavpath.world import load, osm

    real, processor = osm.read_osm, osmium.FileProcessor
    roots = tuple(str(d.resolve()) + os.sep for d in (SHARED, load.sample_city().parent))
    memo: dict = {}

    def read_osm(path):
        p = os.path.realpath(path)
        if osmium.FileProcessor is not processor or not p.startswith(roots):
            return real(path)
        try:
            st = os.stat(p)
        except OSError:
            return real(path)
        key = (p, st.st_ino, st.st_size, st.st_mtime_ns)
        if key not in memo:
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always")
                data = real(path)
            memo[key] = (data, said)
        data, said = memo[key]
        for w in said:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return data

    load.read_osm = read_osm


def pytest_terminal_summary(terminalreporter, config):
    if WARM not in config.stash:
        return
    seconds, failed = config.stash[WARM]
    terminalreporter.write_line(f"numba cache filled before the workers started: {seconds:.0f} s")
    for line in failed:  # only the compilation the workers then pay is lost, but say so
        terminalreporter.write_line(f"numba warm-up part failed: {line}", red=True)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def city():
    """The sample city at the default grid options (5 m UTM cells, a 5 m conservative margin),
    as ``uavpath plan`` builds it; once per test process (a Grid is read-only)."""
    from uavpath import load_map

    return load_map()


@pytest.fixture(scope="session")
def city_deg():
    """The sample city on the paper's grid: 1e-4 degree cells, centre rule, margin 1 (400 x 200)."""
    from uavpath import load_map

    return load_map(cell="1e-4deg", bbox="26.93,60.52,26.97,60.54", margin=1, raster="centre")


@pytest.fixture(scope="session")
def city_endpoints(city_deg):
    """The paper's relative start/goal on the sample city, snapped to free cells."""
    s = city_deg.nearest_free(73, 28)
    g = city_deg.nearest_free(335, 177)
    return s, g


@pytest.fixture(scope="session")
def shared_footprints(tmp_path_factory):
    """``read_footprints(path, crs)`` of the tests' own OSM reader, read once per test run for
    the read-only inputs (``../shared/data``, the bundled sample city): the workers of an
    xdist run share a cache directory of the run (``tests/safety/shared_reads.py``), and a
    process keeps what it read. Other files are read each time. Every test gets the same
    footprints, as a tuple (frozen footprints, immutable geometries), so no test can change
    what the next one reads."""
    from tests.safety.shared_reads import cached_read_footprints
    from uavpath import sample_city

    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):  # the run's directory, above each worker's
        base = base.parent
    roots = (SHARED, sample_city().parent)
    memo: dict = {}

    def read(path, crs):
        key = (os.path.realpath(path), crs)
        if key not in memo:
            memo[key] = tuple(cached_read_footprints(path, crs, base / "footprints", roots))
        return memo[key]

    return read
