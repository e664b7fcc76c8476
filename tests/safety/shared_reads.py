"""One read of ``independent.read_footprints`` per read-only input file and test run.

Reading Monaco's footprints takes seconds, and several modules (and, under pytest-xdist,
several worker processes) need them. ``cached_read_footprints`` keeps the result of the
first read in a directory the caller gives (the conftest gives one the workers of a run
share) as a pickle, written to a temporary file and moved into place, so that a reader never
sees half a file; a lock file makes a second process wait for the first read instead of
repeating it. The key is the file (real path, inode, size, modification time), the CRS and
the source of ``independent.py`` and the versions of the libraries it uses: a changed
file, reader or library is read again.

Only files under ``roots`` (the shared data and the bundled sample city: inputs no test
writes) are cached; any other file is read each time. Like ``independent.py``, nothing here
imports ``uavpath``.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import pickle
import tempfile
from collections.abc import Sequence
from pathlib import Path

from tests.safety import independent
from tests.safety.independent import Footprint, read_footprints

_READER = hashlib.sha256(Path(independent.__file__).read_bytes()).hexdigest()[:16]


@functools.cache
def _libraries() -> str:
    """The versions of what the reader's result depends on (a cache kept under a fixed
    ``--basetemp`` outlives the run: an upgraded osmium, shapely, GEOS, pyproj or PROJ must
    read again)."""
    from importlib.metadata import version

    import pyproj
    import shapely

    return "|".join(
        [version("osmium"), shapely.__version__, shapely.geos_version_string,
         pyproj.__version__, pyproj.proj_version_str]
    )  # fmt: skip


def cached_read_footprints(
    osm_path: str | Path, crs: str, cache_dir: Path, roots: Sequence[Path]
) -> list[Footprint]:
    """``read_footprints(osm_path, crs)``, from ``cache_dir`` when read there before.

    Parameters
    ----------
    osm_path : the ``.osm`` / ``.osm.pbf`` file.
    crs : the projected CRS of the footprints (metres), as ``read_footprints`` takes it.
    cache_dir : where the pickles and their lock files are kept (created if absent).
    roots : directories of read-only inputs; a file elsewhere is read without the cache.
    """
    real = os.path.realpath(osm_path)
    if not any(real.startswith(os.path.realpath(r) + os.sep) for r in roots):
        return read_footprints(osm_path, crs)
    st = os.stat(real)
    key = f"{real}|{st.st_ino}|{st.st_size}|{st.st_mtime_ns}|{crs}|{_READER}|{_libraries()}"
    name = hashlib.sha256(key.encode()).hexdigest()[:32]
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"{name}.pickle"
    with open(cache_dir / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
        if path.exists():
            with open(path, "rb") as f:
                return pickle.load(f)
        footprints = read_footprints(osm_path, crs)
        fd, tmp = tempfile.mkstemp(dir=cache_dir, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                pickle.dump(footprints, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        return footprints
