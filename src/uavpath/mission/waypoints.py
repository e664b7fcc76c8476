"""Cell paths -> waypoints.

A mission's waypoints are the path's turn points: the start, every cell where the step
direction changes, and the goal. :func:`smooth_path` first replaces runs of the path by
straight shortcuts that stay collision-free on the grid with its margin (and cut no corner),
which removes most of a grid path's stair steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import MapError
from ..planners.common import line_cells
from ..search.astar import path_cost

__all__ = ["Mission", "make_mission", "smooth_path", "turn_points", "DEFAULT_ALTITUDE_M"]

#: Mission altitude above home when none is given, metres.
DEFAULT_ALTITUDE_M = 50.0


def turn_points(path: np.ndarray) -> np.ndarray:
    """Indices of the start, of every cell where the step direction changes, and of the goal."""
    p = np.asarray(path)
    if len(p) <= 2:
        return np.arange(len(p))
    d = np.diff(p, axis=0)
    change = np.any(d[1:] != d[:-1], axis=1)
    return np.concatenate([[0], np.nonzero(change)[0] + 1, [len(p) - 1]])


@njit(cache=True, nogil=True)
def _visible(blocked, ax, ay, bx, by):
    """True when the digital segment a -> b enters no blocked cell and cuts no corner."""
    cells = line_cells(float(ax), float(ay), float(bx), float(by))
    for i in range(cells.shape[0]):
        x = cells[i, 0]
        y = cells[i, 1]
        if blocked[y, x]:
            return False
        if i > 0:
            px = cells[i - 1, 0]
            py = cells[i - 1, 1]
            if px != x and py != y and (blocked[py, x] or blocked[y, px]):
                return False
    return True


@njit(cache=True, nogil=True)
def _shortcut(blocked, path):
    """Greedy line of sight: from each kept vertex, jump to the farthest visible path cell."""
    n = path.shape[0]
    keep = np.empty(n, dtype=np.int64)
    m = 0
    i = 0
    keep[m] = 0
    m += 1
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not _visible(blocked, path[i, 0], path[i, 1], path[j, 0], path[j, 1]):
            j -= 1
        keep[m] = j
        m += 1
        i = j
    return keep[:m]


def smooth_path(occupied: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shorten a cell path with collision-free line-of-sight shortcuts.

    Returns
    -------
    vertices : int64 (K, 2)
        The kept path cells, start and goal included: the smoothed polyline.
    cells : int64 (N', 2)
        The same polyline rasterized back into an 8-connected cell path (no corner cut).
    """
    p = np.ascontiguousarray(path, dtype=np.int64)
    if len(p) <= 2:
        return p.copy(), p.copy()
    blocked = np.ascontiguousarray(occupied, dtype=np.bool_)
    keep = _shortcut(blocked, p)
    verts = p[keep]
    legs = [
        line_cells(*map(float, verts[i]), *map(float, verts[i + 1])) for i in range(len(verts) - 1)
    ]
    cells = np.concatenate([legs[0]] + [leg[1:] for leg in legs[1:]])
    return verts, cells


@dataclass(frozen=True)
class Mission:
    """Waypoints of one flight.

    Attributes
    ----------
    lon, lat : float arrays (K,)
        Degrees, WGS 84; element 0 is the start (also the home position).
    alt_m : float
        Flight altitude above home (relative), metres.
    cells : int64 (K, 2)
        The grid cells (x, y) of the waypoints.
    name : str
    length_m : float
        Ground length of the waypoint polyline, metres.
    properties : dict
        Extra fields written into the files (algorithm, cost, ...).
    """

    lon: np.ndarray
    lat: np.ndarray
    alt_m: float
    cells: np.ndarray
    name: str
    length_m: float
    properties: dict


def make_mission(
    grid,
    path,
    *,
    altitude_m: float | None = None,
    smooth: bool = False,
    name: str = "uavpath",
    properties: dict | None = None,
) -> Mission:
    """Turn a cell path into a :class:`Mission` (turn points, optionally smoothed first)."""
    if grid.georef.kind == "none":
        raise MapError("this grid has no georeference (Moving AI or bare grid): no mission")
    path = np.asarray(path, dtype=np.int64)
    if smooth:
        verts, _ = smooth_path(grid.occupied, path)
    else:
        verts = path[turn_points(path)]
    lon, lat = grid.georef.cell_to_lonlat(verts[:, 0], verts[:, 1])
    props = dict(properties or {})
    props.setdefault("grid_path_cost_cells", path_cost(path))
    props.setdefault("grid_path_length_m", grid.georef.polyline_length_m(path))
    return Mission(
        lon=np.atleast_1d(np.asarray(lon, float)),
        lat=np.atleast_1d(np.asarray(lat, float)),
        alt_m=float(DEFAULT_ALTITUDE_M if altitude_m is None else altitude_m),
        cells=verts,
        name=name,
        length_m=grid.georef.polyline_length_m(verts),
        properties=props,
    )
