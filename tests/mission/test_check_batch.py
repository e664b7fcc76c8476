"""The check's legs, measured in vectorised calls per group of legs that share a tree, equal
a plain per-leg measurement written here with shapely: clearance, nearest obstacle, the
buildings and zones entered, the roofs within the margin, under the overfly rule."""

import numpy as np
import pyproj
import shapely

from uavpath.mission.check import check_flight
from uavpath.mission.read import FlightPath
from uavpath.world.load import load_obstacles
from uavpath.world.obstacles import NO_FLY, Obstacles

MARGIN, CLEARANCE = 5.0, 5.0


def _city(rng):
    base, crs, _ = load_obstacles(None)  # the sample city's footprints
    lon, lat = shapely.get_coordinates(shapely.centroid(base.geoms)).T
    near = np.flatnonzero((np.abs(lon - lon.mean()) < 0.004) & (np.abs(lat - lat.mean()) < 0.002))
    geoms = list(base.geoms[near])
    ids = [base.ids[j] for j in near]
    heights = rng.choice([np.nan, 6.0, 12.0, 20.0, 35.0], len(near))
    zone = shapely.box(lon.mean() - 3e-4, lat.mean() - 2e-4, lon.mean() + 3e-4, lat.mean())
    obstacles = Obstacles(
        np.array(geoms + [zone], dtype=object),
        ids + ["no-fly 1"],
        ["building"] * len(geoms) + [NO_FLY],
        np.r_[heights, np.nan],
    )
    return obstacles, crs, (lon[near].mean(), lat[near].mean())


def test_every_leg_of_a_long_flight_equals_its_plain_measurement():
    rng = np.random.default_rng(7)
    obstacles, crs, (lon0, lat0) = _city(rng)
    n = 400
    lon = lon0 + rng.uniform(-0.004, 0.004, n)
    lat = lat0 + rng.uniform(-0.002, 0.002, n)
    alt = rng.choice([0.0, 10.0, 18.0, 30.0, 45.0], n) + rng.uniform(0, 3, n)
    lon[5] = lon[4]  # a vertical leg: a point
    lat[5] = lat[4]
    labels = tuple(f"v {i}" for i in range(n))
    flight = FlightPath(lon, lat, alt, (lon[0], lat[0]), "t", "geojson", labels)
    rep = check_flight(flight, obstacles, crs, MARGIN, overfly_clearance_m=CLEARANCE)
    assert len(rep.legs) == n - 1

    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = tr.transform(lon, lat)
    polys = obstacles.metric(crs)
    heights = np.asarray(obstacles.heights, float)
    nofly = np.array([k == NO_FLY for k in obstacles.kinds])
    seen_cross = seen_roof = seen_over = 0
    for i, leg in enumerate(rep.legs):
        a, b = (x[i], y[i]), (x[i + 1], y[i + 1])
        geom = shapely.LineString([a, b]) if a != b else shapely.Point(a)
        low = min(alt[i], alt[i + 1])
        keep = ~(heights < low - CLEARANCE) | nofly  # NaN heights: kept
        seen_over += int((~keep).any())
        dist = shapely.distance(geom, polys)
        dist[~keep] = np.inf
        hits = [j for j in np.flatnonzero(keep) if shapely.intersects(geom, polys[j])]
        crossed = sorted(obstacles.ids[j] for j in hits if not nofly[j])
        zones = sorted(obstacles.ids[j] for j in hits if nofly[j])
        roofs = sorted(
            obstacles.ids[j]
            for j in np.flatnonzero(keep & ~nofly)
            if dist[j] <= MARGIN and heights[j] >= low
        )
        assert leg.crossed == tuple(crossed), i
        assert leg.no_fly == tuple(zones), i
        assert leg.below_roof == tuple(roofs), i
        if hits:
            assert leg.clearance_m <= 0.0, i
            seen_cross += 1
        else:
            assert np.isclose(leg.clearance_m, dist.min(), rtol=0, atol=1e-9), i
            assert dist[obstacles.ids.index(leg.nearest)] == dist.min(), i
        seen_roof += bool(roofs)
        assert leg.length_m == geom.length
        assert leg.ok == (leg.clearance_m >= MARGIN - rep.tolerance_m and not hits)
    # the flight exercised every branch: legs that cross, pass below a roof, overfly
    assert seen_cross > 20 and seen_roof > 20 and seen_over > 20
