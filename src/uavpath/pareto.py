"""Two-objective trade-offs: the knee of a set of points."""

from __future__ import annotations

import numpy as np

__all__ = ["knee"]


def knee(points) -> int:
    """Index of the point (n, 2) nearest the ideal point (each objective's minimum) once each
    objective is scaled to the points' range (an objective with no range counts as 0); the
    first of equals. Both objectives are minimised."""
    c = np.asarray(points, dtype=float).reshape(-1, 2)
    span = np.where(np.ptp(c, axis=0) > 0, np.ptp(c, axis=0), 1.0)
    return int(np.argmin(np.hypot(*((c - c.min(axis=0)) / span).T)))
