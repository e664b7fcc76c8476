"""The altitude profile of a mission over a terrain: ground, roofs, flight, clearance, ceiling.

What ``profile.png`` and the report draw under the map: along the horizontal route (the
flown positions of :meth:`~uavpath.mission.waypoints.Mission.flight`, legs straight in the
grid's metric CRS), every ``step_m`` metres, the ground under the route (the terrain's
surface at the point), the highest roof within the horizontal margin of the cell there (the
grid's envelope), the flight's altitude, the lowest altitude the clearance allows (the
highest ground or roof of the cell plus the clearance) and the ceiling (the lowest ground of
the cell plus the ceiling). Every height is metres above mean sea level in the terrain's
datum; distances are metres along the route.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyproj

from ..errors import ParameterError

__all__ = ["Profile", "profile"]


@dataclass(frozen=True)
class Profile:
    """Samples along a mission's route (see the module docstring).

    Attributes
    ----------
    distance_m : float64 (N,)
        Horizontal distance from home along the route, metres; non-decreasing (a climb or a
        descent on the spot repeats a distance).
    ground_m, flight_m : float64 (N,)
        The ground at the sample and the flight's altitude, metres AMSL.
    roof_m : float64 (N,)
        The highest roof within the margin of the sample's cell, metres AMSL; NaN where
        there is none, ``inf`` for a building of unknown height.
    lowest_m, ceiling_m : float64 (N,)
        The lowest altitude the clearance allows over the sample's cell (its highest ground
        or roof plus the clearance) and the highest the ceiling allows (its lowest ground
        plus the ceiling), metres AMSL.
    waypoints_m : float64 (K,)
        Distances of the mission's positions (home, takeoff, waypoints, landing).
    clearance, ceiling : float
        The vertical clearance and the ceiling above the ground, metres.
    datum : str
    """

    distance_m: np.ndarray
    ground_m: np.ndarray
    flight_m: np.ndarray
    roof_m: np.ndarray
    lowest_m: np.ndarray
    ceiling_m: np.ndarray
    waypoints_m: np.ndarray
    clearance: float
    ceiling: float
    datum: str


def profile(grid: Any, mission: Any, *, step_m: float = 5.0) -> Profile:
    """The profile of ``mission`` over the terrain of the ``grid`` it was planned on.

    Parameters
    ----------
    grid : Grid
        With a terrain (:attr:`~uavpath.world.grid.Grid.terrain`); the mission's positions
        lie on it.
    mission : Mission
        Planned over that terrain (its :attr:`~uavpath.mission.waypoints.Mission.home_amsl_m`
        set).
    step_m : float
        Sampling step along each leg, metres (> 0).

    Raises
    ------
    ParameterError
        A grid without a terrain, a mission without home's altitude, a bad step.
    """
    if grid.terrain is None or grid.envelope is None:
        raise ParameterError("an altitude profile needs a grid over a terrain")
    if mission.home_amsl_m is None:
        raise ParameterError("an altitude profile needs a mission planned over the terrain")
    if not (isinstance(step_m, int | float) and math.isfinite(step_m) and step_m > 0):
        raise ParameterError(f"step_m must be a finite number of metres > 0, got {step_m!r}")
    f = mission.flight()
    lon, lat = np.asarray(f.lon, float), np.asarray(f.lat, float)
    alt = np.asarray(f.alt, float) + float(mission.home_amsl_m)
    crs = grid.georef.metric_crs
    to_m = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    to_ll = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    x, y = (np.asarray(v, float) for v in to_m.transform(lon, lat))
    seg = np.hypot(np.diff(x), np.diff(y))
    at = np.concatenate([[0.0], np.cumsum(seg)])
    d, sx, sy, sa = [], [], [], []
    for i in range(len(x) - 1):
        n = max(2, int(math.ceil(seg[i] / step_m)) + 1)
        t = np.linspace(0.0, 1.0, n)
        d.append(at[i] + t * seg[i])
        sx.append(x[i] + t * (x[i + 1] - x[i]))
        sy.append(y[i] + t * (y[i + 1] - y[i]))
        sa.append(alt[i] + t * (alt[i + 1] - alt[i]))
    dist, mx, my, flight = (np.concatenate(v) for v in (d, sx, sy, sa))
    slon, slat = (np.asarray(v, float) for v in to_ll.transform(mx, my))
    ground = np.asarray(grid.terrain.ground_at(slon, slat), float)
    cx, cy = grid.georef.lonlat_to_cell(slon, slat)
    cx = np.clip(np.asarray(cx, int), 0, grid.width - 1)
    cy = np.clip(np.asarray(cy, int), 0, grid.height - 1)
    env = grid.envelope
    roof = env.roof_max[cy, cx].copy()
    roof[roof == -np.inf] = np.nan
    lowest, ceiling = env.lowest((cy, cx)), env.highest((cy, cx))  # the samples' cells only
    return Profile(
        dist, ground, flight, roof, lowest, ceiling, at,
        float(env.clearance_m), float(env.ceiling_m), env.datum,
    )  # fmt: skip
