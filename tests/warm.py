"""Fill numba's on-disk cache before pytest-xdist starts its workers.

On a fresh clone the cache is empty, and every worker would compile the same kernels at the
same time (minutes of CPU each on this machine). ``tests/conftest.py`` runs the parts below,
one process each and side by side, in the controller process only; the workers then load the
kernels from the cache. Nothing here is a test: a part that fails only costs the workers the
compilation it would have saved (conftest reports it).

Run one part by hand: ``python -m tests.warm searches`` (or ``planners``).
"""

import sys
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def searches() -> None:
    """The exact searches, uniform and weighted: about half of the compile time."""
    import numpy as np

    from uavpath.search.astar import astar
    from uavpath.search.core import Prepared, Workspace, distance_fields, projection
    from uavpath.search.jps import jps

    b = np.zeros((3, 3), dtype=bool)
    p = Prepared(b)
    ws = Workspace(b.shape)
    tp = projection(b.shape, (0, 0), (1.0, 0.0))
    lm = distance_fields(p, [(0, 0), (2, 2)])
    for fn in (jps, astar):
        for landmarks in (None, lm):
            fn(p, (0, 0), (2, 2), workspace=ws, landmarks=landmarks)
            fn(p, (0, 0), (2, 2), band=(tp, 0.0, 2.0), workspace=ws, landmarks=landmarks)
    jps(p, (0, 0), (2, 2), workspace=ws, landmarks=lm, within=10.0)
    pw = Prepared(b, np.ones(b.shape))  # the weighted specialisations (a cost layer)
    lmw = distance_fields(pw, [(0, 0), (2, 2)])
    for landmarks in (None, lmw):
        astar(pw, (0, 0), (2, 2), workspace=ws, landmarks=landmarks)
        astar(pw, (0, 0), (2, 2), band=(tp, 0.0, 2.0), workspace=ws, landmarks=landmarks)


def planners() -> None:
    """ADE's region batches (uniform and weighted), DE, ADE and the layered search: the other
    half, in about uavpath's warm-up order from its end, so that the two parts meet."""
    import numpy as np

    from uavpath.planners import ADEOptions, DEOptions, Problem, plan
    from uavpath.search.core import Prepared, Workspace, distance_fields, projection
    from uavpath.search.layered import LayeredGrid, layered_astar
    from uavpath.search.regions import region_batch
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    lg = LayeredGrid(np.zeros((3, 3), np.int64), np.ones((3, 3), np.int64), cell_m=1.0)
    for window in (None, (0, 0, 3, 2)):
        layered_astar(lg, (0, 0, 0), (2, 1, 1), climb_cost=1.0, descent_cost=1.0, window=window)
    b = np.zeros((3, 3), dtype=bool)
    ws = Workspace(b.shape)
    tp = projection(b.shape, (0, 0), (1.0, 0.0))
    q = np.array([[0, 0, 2, 2]], dtype=np.int64)
    for p in (Prepared(b, np.ones(b.shape)), Prepared(b)):
        for landmarks in (distance_fields(p, [(0, 0), (2, 2)]), None):
            region_batch(p, tp, q, np.array([0.0]), np.array([2.0]), [ws], landmarks=landmarks)
    b = np.zeros((8, 8), dtype=bool)
    b[3, 1:7] = True
    problem = Problem(
        Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0)), (0, 0), (7, 7)
    )
    plan(problem, options=DEOptions(pop=5, iterations=1), algorithm="de", rng=0)
    ade = ADEOptions(pop=5, iterations=1, regions=3, workers=1)
    plan(problem, options=ade, algorithm="ade", rng=0)


def extra() -> None:
    """The kernels tests use beyond the planners' warm-up (after the searches, in their
    part): the path geometry of the mission writer, and the terrain's surface, cell maxima
    and leg clearances (on a corner of the shared Monaco DEM, when it is there)."""
    import numpy as np

    from uavpath.mission.waypoints import smooth_path
    from uavpath.search.lines import leg_cost, path_cost, supercover, visible

    b = np.zeros((6, 6), dtype=bool)
    b[2, 1:5] = True
    path = np.array([[0, 0], [1, 1], [2, 1], [3, 1], [4, 1], [5, 2], [5, 3]], dtype=np.int64)
    smooth_path(b, path)
    supercover((0, 0), (5, 3))
    visible(b, 0, 0, 5, 5)
    path_cost(path, np.ones(b.shape))
    for cost in (None, np.ones(b.shape)):
        leg_cost(b, cost, 0.5, 0.5, 5.0, 4.5, True)

    hgt = SHARED / "dem" / "N43E007.hgt"
    if not hgt.exists():
        return
    import shapely

    from uavpath.world.georef import make_georef
    from uavpath.world.terrain import grid_lonlat_box, read_terrain

    box = (7.41, 43.73, 7.415, 43.735)
    for cell, unit in ((20.0, "m"), (1e-4, "deg")):
        geo, width, height = make_georef(box, cell, unit)
        terrain = read_terrain(hgt, bbox=grid_lonlat_box(geo, (height, width)))
        terrain.cell_max(geo, (height, width))
    terrain.max_over([shapely.box(7.411, 43.731, 7.412, 43.732)])
    lon = np.array([7.411, 7.412])
    lat = np.array([43.731, 43.733])
    terrain.min_clearance_along(lon[0], lat[0], 100.0, lon[1], lat[1], 120.0)
    terrain.ground_at(lon, lat)


def everything() -> None:
    """uavpath's own warm-up, last in the planners' part: it loads what the parts compiled
    (what the other part has written by then) and compiles whatever they missed, so a kernel
    added to uavpath's list is warmed here too."""
    from uavpath.planners import warmup

    warmup()


#: The parts run side by side, of about equal compile time. CPU seconds measured cold
#: (NUMBA_CACHE_DIR empty, the two parts side by side on the 2-core machine): searches ~49,
#: extra ~35, planners ~70, everything ~5; with extra beside planners the parts were 49
#: and 114 s of CPU, one core idle for a minute, with extra beside searches 87 and 75.
PARTS = {"searches": (searches, extra), "planners": (planners, everything)}


def main(part: str) -> None:
    for fn in PARTS[part]:
        fn()


if __name__ == "__main__":
    main(sys.argv[1])
