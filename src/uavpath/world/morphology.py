"""Growing obstacles by a safety margin, and the distance layer behind it.

Distances are Euclidean between cell centres (:func:`inflate`, :func:`clearance_map`) or
between cell squares (:func:`inflate_squares`), in the units of the ``sampling`` given (row
and column spacing: cells by default, metres per cell on metric grids).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from ..errors import ParameterError

__all__ = ["clearance_map", "inflate", "inflate_squares"]


def clearance_map(buildings: np.ndarray, sy: float, sx: float) -> np.ndarray:
    """Distance from each cell centre to the nearest building cell's centre, in the units of
    the sampling ``(sy, sx)`` (row and column spacing); inf everywhere without buildings."""
    if not buildings.any():
        return np.full(buildings.shape, np.inf, dtype=np.float32)
    return ndimage.distance_transform_edt(~buildings, sampling=(sy, sx)).astype(np.float32)


def inflate(
    buildings: np.ndarray, margin: float, sampling: tuple[float, float] = (1.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Grow obstacles by a Euclidean safety margin.

    Parameters
    ----------
    buildings : bool array [height, width]
    margin : float
        Radius in the units of ``sampling`` (cells by default). A cell whose centre is at
        distance <= margin from a building cell's centre becomes occupied; margin 1 cell
        therefore adds the 4 orthogonal neighbours (the paper's "1 unit").
    sampling : (row spacing, column spacing)

    Returns
    -------
    occupied, clearance
    """
    if margin < 0:
        raise ParameterError(f"margin must be >= 0, got {margin}")
    clearance = clearance_map(buildings, *sampling)
    # A small tolerance so that a margin of exactly 1 cell catches cells at distance 1.0.
    occupied = buildings | (clearance <= margin * (1 + 1e-9))
    return occupied, clearance


def inflate_squares(
    buildings: np.ndarray, margin: float, sampling: tuple[float, float] = (1.0, 1.0)
) -> np.ndarray:
    """Grow raster obstacles by a margin measured between cell squares, not centres.

    For a grid that has lost its vectors (a Moving AI map, an ``.npz`` without footprints),
    each obstacle cell is taken as its whole square: a cell is occupied when any point of its
    square is within ``margin`` of an obstacle square. Two squares ``dx, dy`` cells apart are
    ``hypot(max(|dx| - 1, 0) sx, max(|dy| - 1, 0) sy)`` apart.

    Parameters
    ----------
    buildings : bool array [height, width]
    margin : float
        Radius in the units of ``sampling`` (metres per cell).
    sampling : (row spacing, column spacing)
    """
    if not margin >= 0:
        raise ParameterError(f"margin must be >= 0, got {margin}")
    sy, sx = sampling
    ry = int(math.floor(margin / sy)) + 1
    rx = int(math.floor(margin / sx)) + 1
    dy, dx = np.mgrid[-ry : ry + 1, -rx : rx + 1]
    gap = np.hypot(np.maximum(np.abs(dx) - 1, 0) * sx, np.maximum(np.abs(dy) - 1, 0) * sy)
    # A free cell exactly at the margin keeps the guarantee (distance >= margin).
    structure = gap < margin
    if not buildings.any():
        return buildings.copy()
    return ndimage.binary_dilation(buildings, structure=structure)
