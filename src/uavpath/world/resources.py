"""What this machine can hold: the memory left to this process (/proc, ``ulimit -v``, a
cgroup v2 limit) and the check that refuses a grid before its layers are allocated."""

from __future__ import annotations

import os

from ..errors import ResourceError

__all__ = [
    "MAX_CELLS",
    "PEAK_BYTES_PER_CELL",
    "NPZ_BYTES_PER_CELL",
    "MIN_ADDRESS_SPACE",
    "available_memory",
    "check_memory",
    "check_start",
]

#: Smallest address-space limit (``ulimit -v``, bytes) the command line starts under. Its
#: libraries (numpy, scipy, shapely, GDAL through rasterio, LLVM through numba) map about
#: 700 MB of virtual memory before any work: measured with ``ulimit -v`` on ``plan`` over the
#: sample city, 800 MB ends cleanly ("out of memory", exit 3) while 300-700 MB gave, by the
#: limit, a segfault, LLVM's abort (134), a GEOS ``bad_alloc``, an unloadable extension or
#: OpenBLAS spinning at start-up deaf to SIGTERM. 1 GiB leaves room for a small grid.
MIN_ADDRESS_SPACE = 1 << 30

#: Largest grid we build (cells). Bigger boxes are refused before any memory is taken.
MAX_CELLS = 400_000_000

#: Peak memory of building a grid, bytes per cell, for the memory check made before any
#: layer is allocated. Measured with /proc/self/status VmHWM (minus the resident size before
#: the call) on the sample city: OSM at 1 m, 0.5 m and 0.35 m cells (4.9 M to 40 M cells)
#: 38.8, 37.8 and 37.3 B/cell, at 2e-6 deg (200 M cells, margin in cells) 35.7; a Moving AI
#: .map of 20 M cells 36-37; an .npz re-rasterized for a new margin 42-45 (loading included).
#: The peak is the distance transform of the clearance layer (float64 distances and int32
#: feature indices) beside the occupancy, footprint and margin masks. 40 covers the builds
#: from vectors and rasters; the .npz figure below is for reading a saved grid as it is.
PEAK_BYTES_PER_CELL = 40
#: Peak of reading a saved ``.npz`` grid as it is (13.0 B/cell measured at 19.6 M cells:
#: the compressed layers, their decoded copies and the grid's own read-only copies).
NPZ_BYTES_PER_CELL = 16


def _proc_kib(path: str, key: str) -> int | None:
    """The ``key:  N kB`` figure of a /proc file, bytes; None where there is none."""
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def available_memory() -> int | None:
    """Bytes this process can still take, the least of what is known; None if nothing is.

    The machine's ``MemAvailable`` (free memory plus the caches the kernel can drop; else
    the free pages of ``sysconf``), the address space left under ``ulimit -v`` (the soft
    ``RLIMIT_AS`` less this process's virtual size), and the room left under a cgroup v2
    memory limit (a container's).
    """
    known = []
    avail = _proc_kib("/proc/meminfo", "MemAvailable")
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    if avail is not None and avail > 0:
        known.append(avail)
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        size = _proc_kib("/proc/self/status", "VmSize")
        if soft != resource.RLIM_INFINITY and size is not None:
            known.append(max(soft - size, 0))
    except (ImportError, OSError, ValueError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current", encoding="ascii") as f:
            current = int(f.read().strip())
        if limit != "max":
            known.append(max(int(limit) - current, 0))
    except (OSError, ValueError):
        pass
    return min(known) if known else None


def _address_space_limit() -> int | None:
    """The soft ``RLIMIT_AS`` (``ulimit -v``), bytes; None when there is none."""
    try:
        import resource
    except ImportError:  # not a POSIX system: no such limit
        return None
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    return None if soft == resource.RLIM_INFINITY else int(soft)


def check_start(minimum: int = MIN_ADDRESS_SPACE) -> None:
    """Make the process fit to start under an address-space limit, or refuse it.

    Call it before numpy is imported. Under ``ulimit -v`` OpenBLAS is limited to one thread
    (where the user has not chosen): its start-up maps a buffer per core, and when that
    fails it spins at full CPU, deaf to SIGTERM. uavpath does no dense linear algebra, so
    one thread costs nothing. A limit below ``minimum`` is refused, since loading the
    libraries alone would then crash in ways no handler can catch (LLVM aborts, segfaults).

    Raises
    ------
    ResourceError
        The soft ``RLIMIT_AS`` is below ``minimum`` bytes.
    """
    limit = _address_space_limit()
    if limit is None:
        return
    if limit < minimum:
        raise ResourceError(
            f"the address-space limit (ulimit -v) is {_gb(limit)}, below the {_gb(minimum)} "
            "uavpath needs to load its libraries; raise it (ulimit -v unlimited)"
        )
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _gb(n: float) -> str:
    """Bytes for a message: ``12.1 GB``, ``741 MB``, ``767 kB``."""
    if n >= 1e9:
        return f"{n / 1e9:.1f} GB"
    return f"{n / 1e6:.0f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB"


def check_memory(cells: float, what: str, hint: str, per_cell: float = PEAK_BYTES_PER_CELL):
    """Refuse, before anything is allocated, a grid whose build would not fit in memory.

    Parameters
    ----------
    cells : float
        Cells of the grid to build.
    what : str
        The grid, for the message (``"a grid of 400 x 200 cells"``).
    hint : str
        What the user can do instead (``"use a larger cell or a smaller box"``).
    per_cell : float
        Peak bytes per cell of the build (:data:`PEAK_BYTES_PER_CELL`).

    Raises
    ------
    ResourceError
        The estimated peak, ``cells * per_cell`` bytes, exceeds :func:`available_memory`.
    """
    need = float(cells) * per_cell
    free = available_memory()
    if free is not None and need > free:
        raise ResourceError(
            f"{what} needs about {_gb(need)} of memory at its peak ({per_cell:g} bytes per "
            f"cell), more than the {_gb(free)} available; {hint}"
        )
