"""The free cell nearest a given cell: where an occupied start or goal is moved to.

Cells are ``(x, y)`` with ``x`` the column and ``y`` the row of ``occupied[y, x]``; distances
are Euclidean, in cells, between cell centres.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["nearest_free"]


def nearest_free(occupied: np.ndarray, x: int, y: int) -> tuple[int, int] | None:
    """The free cell nearest ``(x, y)``, or None when no cell of ``occupied`` is free.

    Parameters
    ----------
    occupied : bool array [height, width]
        True where the UAV may not be.
    x, y : int
        The cell to start from; outside the grid it is first moved onto the nearest edge
        cell (clamped).

    Returns
    -------
    (x, y) or None
        The free cell at the least Euclidean distance (cells) from ``(x, y)``; of several at
        that distance, the one of the lowest row ``y``, then the lowest column ``x``. None
        only when every cell is occupied: a free cell anywhere on the grid is found.

    Notes
    -----
    The search looks in squares around ``(x, y)`` of radius 1, 2, 4, ... cells (Chebyshev
    distance), so a free cell close by costs only a small window. A free cell at squared
    distance ``d2`` found in a square does not end the search unless the square holds
    every cell as near: such a cell is at Chebyshev distance at most ``isqrt(d2)``, so the
    square is first widened to that radius. The doubling stops only once the square covers
    the whole grid.
    """
    occ = np.asarray(occupied, dtype=np.bool_)
    h, w = occ.shape
    if occ.size == 0 or occ.all():
        return None
    x = min(max(int(x), 0), w - 1)
    y = min(max(int(y), 0), h - 1)
    if not occ[y, x]:
        return (x, y)
    r = 1
    while True:
        y0, y1 = max(0, y - r), min(h, y + r + 1)
        x0, x1 = max(0, x - r), min(w, x + r + 1)
        ys, xs = np.nonzero(~occ[y0:y1, x0:x1])
        if len(xs):
            d2 = (xs + x0 - x) ** 2 + (ys + y0 - y) ** 2
            k = int(np.lexsort((xs, ys, d2))[0])
            reach = math.isqrt(int(d2[k]))  # Chebyshev radius of every cell as near
            if reach <= r:
                return (int(xs[k] + x0), int(ys[k] + y0))
            r = reach
            continue
        if x0 == 0 and y0 == 0 and x1 == w and y1 == h:  # pragma: no cover - occ.all() above
            return None
        r *= 2
