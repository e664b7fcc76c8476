"""An independent reference for missions flown over terrain.

Nothing here imports ``uavpath``. The DEM is read with rasterio and interpolated bilinearly
between its sample points (GDAL's pixel centres); a ``.waypoints`` file is read with pymavlink
into 3D positions in metres AMSL (frame 0 as is, frame 3 above the home item's altitude);
legs are straight in a UTM zone and sampled every ``STEP_M`` metres. A sampled minimum is at
least the true one, so a mission that uavpath calls safe must pass every sampled test.

Heights: metres above mean sea level (the DEM's datum); distances: metres in the UTM CRS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import rasterio
import shapely
from pymavlink import mavwp
from pyproj import Transformer

__all__ = ["Dem", "read_wpl_amsl", "VerticalReport", "vertical_check", "STEP_M"]

#: Sampling step along a leg, metres (the DEM's spacing is 70-90 m: 14 samples a patch).
STEP_M = 5.0

_TAKEOFF, _WAYPOINT, _LAND, _RTL = 22, 16, 21, 20


class Dem:
    """A DEM read whole with rasterio: heights and the bilinear surface between samples."""

    def __init__(self, path):
        with rasterio.open(path) as src:
            z = src.read(1).astype(np.float64)
            nodata = src.nodata
            self.inverse = ~src.transform
            self.crs = src.crs.to_string()
        void = ~np.isfinite(z) | ((z == nodata) if nodata is not None else False)
        self.z = _filled(z, void)
        self.void = np.zeros_like(void)
        self.to_dem = Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)

    def ground(self, lon, lat) -> np.ndarray:
        """Bilinear height at lon/lat points (NaN where a corner sample is a void)."""
        x, y = self.to_dem.transform(np.asarray(lon, float), np.asarray(lat, float))
        col, row = self.inverse @ (np.asarray(x), np.asarray(y))
        # pixel (i, j) is centred at (j + 0.5, i + 0.5) in pixel space
        u, v = np.asarray(col) - 0.5, np.asarray(row) - 0.5
        j0, i0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - j0, v - i0
        z, bad = self.z, self.void
        h = np.zeros(np.shape(u))
        hole = np.zeros(np.shape(u), bool)
        for di, dj, w in ((0, 0, (1 - fu) * (1 - fv)), (0, 1, fu * (1 - fv)),
                          (1, 0, (1 - fu) * fv), (1, 1, fu * fv)):  # fmt: skip
            h = h + w * z[i0 + di, j0 + dj]
            hole |= bad[i0 + di, j0 + dj]
        return np.where(hole, np.nan, h)


def _filled(z: np.ndarray, void: np.ndarray) -> np.ndarray:
    """Voids filled as the SRTM convention uavpath documents: each void with a valid
    8-neighbour takes the highest of them, ring by ring inward."""
    z = z.copy()
    void = void.copy()
    h, w = z.shape
    while void.any():
        ring = []
        for i, j in zip(*np.nonzero(void), strict=True):
            vals = [
                z[a, b]
                for a in range(max(0, i - 1), min(h, i + 2))
                for b in range(max(0, j - 1), min(w, j + 2))
                if not void[a, b]
            ]
            if vals:
                ring.append((i, j, max(vals)))
        assert ring, "a void with no valid sample anywhere"
        for i, j, v in ring:
            z[i, j] = v
            void[i, j] = False
    return z


def read_wpl_amsl(path) -> list[tuple[float, float, float]]:
    """The flown positions of a QGC WPL file, (lon, lat, alt metres AMSL): home on the
    ground (the home item's altitude), the takeoff climb, waypoints, the landing descent to
    the LAND item's altitude."""
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    items = [loader.wp(i) for i in range(n)]
    home = items[0]
    home_alt = float(home.z)
    lon, lat, alt = float(home.y), float(home.x), home_alt
    pts = [(lon, lat, alt)]
    for it in items[1:]:
        cmd = int(it.command)
        if cmd not in (_TAKEOFF, _WAYPOINT, _LAND, _RTL):
            assert 80 <= cmd or cmd == 178, f"{path}: item {it.seq}: command {cmd}"
            continue
        frame = int(it.frame)
        assert frame in (0, 3), f"{path}: item {it.seq}: frame {frame}"
        z = float(it.z) + (home_alt if frame == 3 else 0.0)
        if cmd == _TAKEOFF:
            alt = z
        elif cmd == _WAYPOINT:
            lon, lat, alt = float(it.y), float(it.x), z
        elif cmd == _LAND:
            pts.append((float(it.y), float(it.x), alt))
            lon, lat, alt = float(it.y), float(it.x), z
        else:
            pts.append((float(home.y), float(home.x), alt))
            lon, lat, alt = float(home.y), float(home.x), home_alt
        pts.append((lon, lat, alt))
    return pts


@dataclass(frozen=True)
class VerticalReport:
    """Sampled heights of a flight (metres): the least above the ground (takeoff and landing
    left out), the greatest above the ground, the least above a roof within the margin (of
    buildings of known height), the least horizontal distance to a building it does not
    clear (``inf``: none), and the home item's altitude less the ground at home."""

    min_agl: float
    max_agl: float
    min_above_roof: float
    min_obstacle_distance: float
    home_error: float


def vertical_check(pts, dem: Dem, footprints, crs: str, *, margin_m, clearance_m,
                   default_height_m) -> VerticalReport:  # fmt: skip
    """Measure a flight of :func:`read_wpl_amsl` over ``dem`` and building ``footprints``
    (of ``tests.safety.independent``, projected to ``crs``)."""
    to_m = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    to_ll = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    polys = [f.polygon for f in footprints]
    tree = shapely.STRtree(polys)
    heights = np.array(
        [default_height_m if f.height_m is None else f.height_m for f in footprints], float
    )
    tops: dict[int, float] = {}

    def top(k: int) -> float:
        if k not in tops:  # the ground under the footprint: its vertices and a dense lattice
            poly = polys[k]
            x0, y0, x1, y1 = poly.bounds
            xs, ys = np.meshgrid(np.arange(x0, x1 + 1, 2.0), np.arange(y0, y1 + 1, 2.0))
            inside = np.zeros(xs.shape, bool)
            if poly.area > 0:
                inside = shapely.contains_xy(poly, xs, ys)
            cx = np.r_[xs[inside], shapely.get_coordinates(poly)[:, 0]]
            cy = np.r_[ys[inside], shapely.get_coordinates(poly)[:, 1]]
            lon, lat = to_ll.transform(cx, cy)
            tops[k] = float(np.nanmax(dem.ground(lon, lat))) + heights[k]
        return tops[k]

    lon, lat, alt = (np.array(v, float) for v in zip(*pts, strict=True))
    x, y = to_m.transform(lon, lat)
    min_agl, max_agl, min_roof, min_dist = math.inf, -math.inf, math.inf, math.inf
    for i in range(len(pts) - 1):
        length = math.hypot(x[i + 1] - x[i], y[i + 1] - y[i])
        t = np.linspace(0.0, 1.0, max(2, int(length / STEP_M) + 2))
        sx, sy = x[i] + t * (x[i + 1] - x[i]), y[i] + t * (y[i + 1] - y[i])
        sa = alt[i] + t * (alt[i + 1] - alt[i])
        slon, slat = to_ll.transform(sx, sy)
        agl = sa - dem.ground(slon, slat)
        assert np.isfinite(agl).all(), f"leg {i}: over a DEM void"
        max_agl = max(max_agl, float(agl.max()))
        if length > 1e-6:  # the takeoff climb and landing descent stand on the ground
            min_agl = min(min_agl, float(agl.min()))
        geom = shapely.LineString([(x[i], y[i]), (x[i + 1], y[i + 1])]) if length > 1e-6 else (
            shapely.Point(x[i], y[i]))  # fmt: skip
        low = float(min(alt[i], alt[i + 1]))
        for k in tree.query(geom, predicate="dwithin", distance=margin_m + 1.0):
            d = float(shapely.distance(geom, polys[k]))
            if footprints[k].height_m is None and default_height_m is None:
                min_dist = min(min_dist, d)
                continue
            above = low - top(int(k))
            if above >= clearance_m - 0.01:
                if d <= margin_m:
                    min_roof = min(min_roof, above)
            else:  # not cleared (the climb from the ground included): an obstacle
                min_dist = min(min_dist, d)
    home_error = float(alt[0] - dem.ground(lon[:1], lat[:1])[0])
    return VerticalReport(min_agl, max_agl, min_roof, min_dist, home_error)
