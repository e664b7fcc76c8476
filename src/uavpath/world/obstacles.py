"""Obstacles as vectors: the footprints and no-fly zones a grid was built from.

The grid is a raster; safety is judged on vectors. A :class:`Obstacles` keeps every polygon
that made the grid's occupancy (building footprints that are obstacles at the flight
altitude, and no-fly zones) with its OSM id and height, so that a mission can be measured
against the real city after planning, and so that a saved grid can still be checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely

__all__ = ["Obstacles", "BUILDING", "NO_FLY"]

BUILDING = "building"
NO_FLY = "no_fly"


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Obstacle polygons in lon/lat with what is known of each.

    Attributes
    ----------
    geoms : object array (N,) of shapely Polygon / MultiPolygon
        Lon/lat degrees, WGS 84; holes (courtyards) are free space.
    ids : tuple of str
        ``w123`` / ``r45`` for OSM ways and relations, ``no-fly 1`` for the first zone.
    kinds : tuple of str
        ``"building"`` or ``"no_fly"``.
    heights : float array (N,)
        Building height, metres (``height`` tag, else levels x 3 m); NaN when unknown and
        for no-fly zones (which hold at every altitude).
    """

    geoms: np.ndarray
    ids: tuple[str, ...]
    kinds: tuple[str, ...]
    heights: np.ndarray

    def __post_init__(self):
        geoms = np.asarray(list(self.geoms), dtype=object)
        heights = np.asarray(self.heights, dtype=float).reshape(-1)
        if not (len(geoms) == len(self.ids) == len(self.kinds) == len(heights)):
            raise ValueError("obstacle arrays differ in length")
        object.__setattr__(self, "geoms", geoms)
        object.__setattr__(self, "ids", tuple(self.ids))
        object.__setattr__(self, "kinds", tuple(self.kinds))
        heights.setflags(write=False)
        object.__setattr__(self, "heights", heights)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls) -> Obstacles:
        return cls(np.zeros(0, dtype=object), (), (), np.zeros(0))

    @classmethod
    def concat(cls, *parts: Obstacles) -> Obstacles:
        return cls(
            np.concatenate([p.geoms for p in parts]) if parts else np.zeros(0, object),
            tuple(i for p in parts for i in p.ids),
            tuple(k for p in parts for k in p.kinds),
            np.concatenate([p.heights for p in parts]) if parts else np.zeros(0),
        )

    def count(self, kind: str) -> int:
        return sum(k == kind for k in self.kinds)

    def metric(self, crs: str) -> np.ndarray:
        """The polygons projected to ``crs`` (metres); computed once per CRS."""
        return _metric(self, crs)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez``: the WKB of every polygon in one byte buffer with
        offsets (fixed-width byte strings would drop trailing zero bytes), no pickling."""
        blobs = [bytes(b) for b in shapely.to_wkb(self.geoms)] if len(self) else []
        offsets = np.cumsum([0] + [len(b) for b in blobs]).astype(np.int64)
        return {
            "obstacle_wkb": np.frombuffer(b"".join(blobs), dtype=np.uint8),
            "obstacle_wkb_offsets": offsets,
            "obstacle_ids": np.array(self.ids, dtype=str),
            "obstacle_kinds": np.array(self.kinds, dtype=str),
            "obstacle_heights": self.heights.astype(float),
        }

    @classmethod
    def from_arrays(cls, z) -> Obstacles:
        """Inverse of :meth:`to_arrays` (``z`` maps the same keys to arrays)."""
        buf = np.asarray(z["obstacle_wkb"], dtype=np.uint8).tobytes()
        off = np.asarray(z["obstacle_wkb_offsets"], dtype=np.int64)
        blobs = [buf[off[i] : off[i + 1]] for i in range(len(off) - 1)]
        geoms = shapely.from_wkb(blobs) if blobs else np.zeros(0, object)
        return cls(
            geoms,
            tuple(str(v) for v in z["obstacle_ids"]),
            tuple(str(v) for v in z["obstacle_kinds"]),
            np.asarray(z["obstacle_heights"], float),
        )


@lru_cache(maxsize=8)
def _metric(obstacles: Obstacles, crs: str) -> np.ndarray:
    from .raster import to_metric

    return to_metric(obstacles.geoms, crs)
