"""Missions planned over the real terrain of the dense city, judged independently.

Monaco's buildings with SRTM3 under them, a clearance of 10 m above ground and roofs, a 5 m
margin, 15 m for buildings without a height, in each way to fly: a fixed altitude of 60 m
above home (``--altitude 60``) and altitudes varying between 30 and 120 m above the ground
(``--agl 30:120``). For 30 random start/goal pairs each, plan, write the mission files, read
the ``.waypoints`` back with pymavlink, and measure every leg against the DEM read with
rasterio and the footprints read by the tests' own OSM reader
(``tests/safety/terrain_reference.py``, ``independent.py``).
"""

import warnings
from pathlib import Path

import numpy as np
import pytest

from tests.safety.terrain_reference import Dem, read_wpl_amsl, vertical_check
from uavpath import load_map
from uavpath.mission import make_mission, write_mission_files
from uavpath.mission.check import check_mission
from uavpath.planners import Problem, plan
from uavpath.planners.problem import components
from uavpath.world.envelope import fly_at

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"
DEM = SHARED / "data" / "dem" / "N43E007.hgt"
CRS = "EPSG:32632"
ALTITUDE, CLEARANCE, MARGIN, DEFAULT_HEIGHT, CEILING = 60.0, 10.0, 5.0, 15.0, 120.0
PAIRS = 30

pytestmark = pytest.mark.skipif(not DEM.exists(), reason="../shared/data not beside the clone")


AGL = (30.0, 120.0)
MODES = {"altitude": {"altitude": ALTITUDE}, "agl": {"agl": AGL}}


@pytest.fixture(scope="module", params=list(MODES))
def grid(request):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the DEM's filled voids
        return load_map(
            OSM,
            terrain=str(DEM),
            clearance=CLEARANCE,
            default_height=DEFAULT_HEIGHT,
            **MODES[request.param],
        )


def _pairs(grid, seed):
    """Random pairs: a start free on the map, a goal the flight from it can reach; both
    beyond the margin of every building (a takeoff and a landing pass at any height)."""
    rng = np.random.default_rng(seed)
    clear = grid.envelope.roof_max == -np.inf
    while True:
        s = (int(rng.integers(grid.width)), int(rng.integers(grid.height)))
        if grid.occupied[s[1], s[0]] or not clear[s[1], s[0]]:
            continue
        flown = fly_at(grid, s, ALTITUDE) if grid.options.agl is None else grid
        labels = components(flown.occupied)
        if labels[s[1], s[0]] == 0:
            continue
        ys, xs = np.nonzero((labels == labels[s[1], s[0]]) & clear)
        k = int(rng.integers(len(xs)))
        g = (int(xs[k]), int(ys[k]))
        if abs(g[0] - s[0]) + abs(g[1] - s[1]) < 200:
            continue
        yield s, g


@pytest.fixture(scope="module")
def reference(shared_footprints):
    return Dem(DEM), shared_footprints(OSM, CRS)


@pytest.mark.slow(70)
def test_missions_keep_clear_of_the_ground_roofs_and_ceiling(grid, reference, tmp_path):
    dem, footprints = reference
    band = grid.options.agl
    worst, climbs, tried = [], [], 0
    pairs = _pairs(grid, seed=21)
    while len(worst) < PAIRS:
        s, g = next(pairs)
        tried += 1
        problem = Problem(grid, s, g)
        r = plan(problem, "astar")
        if band is not None and r.status.value == "no_path":
            continue  # joined in 2D, not between the levels (a cliff): the search says so
        assert r.status.value == "exact", (s, g, r.message)
        m = make_mission(problem.grid, r.path, altitude_m=ALTITUDE,
                         altitudes_m=r.altitudes_m if band else None)  # fmt: skip
        assert check_mission(problem.grid, m).safe
        i = len(worst)
        write_mission_files(tmp_path, f"p{i}", m)
        pts = read_wpl_amsl(tmp_path / f"p{i}.waypoints")
        home = pts[0][2]
        alts = {round(p[2] - home, 6) for p in pts[2:-1]}
        if band is None:  # one altitude, 60 m above the ground at home
            assert alts == {ALTITUDE}
        else:
            climbs.append(len(alts))
        v = vertical_check(
            pts, dem, footprints, CRS,
            margin_m=MARGIN, clearance_m=CLEARANCE, default_height_m=DEFAULT_HEIGHT,
        )  # fmt: skip
        assert abs(v.home_error) < 1e-6, v
        assert abs(pts[-1][2] - dem.ground([pts[-1][0]], [pts[-1][1]])[0]) < 1e-6
        low, high = (CLEARANCE, CEILING) if band is None else (max(CLEARANCE, band[0]), band[1])
        assert v.min_agl >= low - 0.01, (i, s, g, v)
        assert v.max_agl <= high + 0.01, (i, s, g, v)
        assert v.min_above_roof >= CLEARANCE - 0.01, (i, s, g, v)
        assert v.min_obstacle_distance >= MARGIN - 0.01, (i, s, g, v)
        worst.append(v.min_agl)
    # the pairs do fly over real relief: some route comes within 20 m of its lowest
    assert min(worst) < (CLEARANCE if band is None else band[0]) + 20.0, worst
    if band is not None:  # and the flights at varying altitude do vary
        assert max(climbs) > 2, climbs
        assert tried < 3 * PAIRS, tried
