"""Two-objective trade-offs: which points are not dominated, and the knee among them."""

from __future__ import annotations

import numpy as np

__all__ = ["front", "knee"]


def front(points) -> np.ndarray:
    """Indices of the points (n, 2) that no other point beats on both objectives (both
    minimised; ties kept), in the order given."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    keep = [
        i for i in range(len(p)) if not np.any(np.all(p <= p[i], axis=1) & np.any(p < p[i], axis=1))
    ]
    return np.array(keep, dtype=np.int64)


def knee(points) -> int:
    """Index of the point (n, 2) nearest the ideal point (each objective's minimum) once each
    objective is scaled to the points' range (an objective with no range counts as 0); the
    first of equals. Both objectives are minimised."""
    c = np.asarray(points, dtype=float).reshape(-1, 2)
    span = np.where(np.ptp(c, axis=0) > 0, np.ptp(c, axis=0), 1.0)
    return int(np.argmin(np.hypot(*((c - c.min(axis=0)) / span).T)))
