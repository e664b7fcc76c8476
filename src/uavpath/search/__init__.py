"""Search kernels (numba).

Modules, each built only on the ones before it:

* :mod:`~uavpath.search.core`: the shared layout (padded grid, workspace, move table, heap,
  stamps, octile distance, band projection);
* :mod:`~uavpath.search.lines`: raster geometry of straight segments (digital lines,
  supercover, path cost), for the planners and the mission writer;
* :mod:`~uavpath.search.astar` and :mod:`~uavpath.search.jps`: the two exact searches;
* :mod:`~uavpath.search.regions`: ADE's batches of band-confined searches, on both;
* :mod:`~uavpath.search.layered`: the exact A* over (x, y, altitude level) nodes, on the
  core's move table and stamps only.

:mod:`~uavpath.search.nearest` (the free cell nearest a cell) stands apart: NumPy only.
"""

from __future__ import annotations

__all__ = ["warmup"]


def warmup(*, layered_only: bool = False) -> None:
    """Load (or compile, on first use) the search kernels, so later timings are pure runs.

    ``layered_only``: the kernels of a flight over altitude levels alone (the layered
    search with its band, limit and landmark fields, the fields, the column floods); a plan
    over levels runs no other, and loading the 2D ones took about 1 s of its start-up.
    """
    # Imported here, not at the top: importing the package must stay cheap and load no
    # numba kernel.
    import numpy as np

    if layered_only:
        _warm_layered()
        return

    from .astar import astar
    from .core import Prepared, Workspace, distance_fields, projection
    from .jps import jps
    from .regions import region_batch

    b = np.zeros((3, 3), dtype=bool)
    p = Prepared(b)
    ws = Workspace(b.shape)
    tp = projection(b.shape, (0, 0), (1.0, 0.0))
    lm = distance_fields(p, [(0, 0), (2, 2)])
    for fn in (astar, jps):
        for landmarks in (None, lm):
            fn(p, (0, 0), (2, 2), workspace=ws, landmarks=landmarks)
            fn(p, (0, 0), (2, 2), band=(tp, 0.0, 2.0), workspace=ws, landmarks=landmarks)
    jps(p, (0, 0), (2, 2), workspace=ws, landmarks=lm, within=10.0)  # ADE's corridor search
    q = np.array([[0, 0, 2, 2]], dtype=np.int64)
    for landmarks in (None, lm):
        region_batch(p, tp, q, np.array([0.0]), np.array([2.0]), [ws], landmarks=landmarks)
    # the weighted specialisations (a grid with a cost layer)
    pw = Prepared(b, np.ones(b.shape))
    lmw = distance_fields(pw, [(0, 0), (2, 2)])
    for landmarks in (None, lmw):
        astar(pw, (0, 0), (2, 2), workspace=ws, landmarks=landmarks)
        astar(pw, (0, 0), (2, 2), band=(tp, 0.0, 2.0), workspace=ws, landmarks=landmarks)
        region_batch(pw, tp, q, np.array([0.0]), np.array([2.0]), [ws], landmarks=landmarks)
    _warm_layered()


def _warm_layered() -> None:
    import numpy as np

    from .core import projection
    from .layered import BandFlood, LayeredGrid, column_components, layered_astar, layered_field

    lg = LayeredGrid(np.zeros((3, 3), np.int64), np.ones((3, 3), np.int64), cell_m=1.0)
    kw = dict(climb_cost=1.0, descent_cost=1.0)
    fields = (layered_field(lg, (0, 0, 0), **kw), layered_field(lg, (2, 1, 1), **kw, reverse=True))
    tp = projection(lg.shape, (0, 0), (1.0, 0.0))
    for window in (None, (0, 0, 3, 2)):  # the layered (3D) search, with and without a window
        layered_astar(lg, (0, 0, 0), (2, 1, 1), window=window, **kw)
    layered_astar(lg, (0, 0, 0), (2, 1, 1), band=(tp, 0.0, 2.0), limit=1.0, landmarks=fields, **kw)
    column_components(lg)
    BandFlood(lg).connected((0, 0), (2, 1), tp, 0.0, 2.0)
