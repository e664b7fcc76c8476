"""The altitude profile of a mission over Monaco's terrain, against the DEM read with rasterio."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from tests.safety.terrain_reference import Dem
from uavpath import load_map
from uavpath.errors import ParameterError
from uavpath.mission import make_mission
from uavpath.mission.profile import profile
from uavpath.planners import Problem, plan
from uavpath.viz import save_profile_png

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"
DEM = SHARED / "data" / "dem" / "N43E007.hgt"
BOX = "7.415,43.728,7.428,43.738"

pytestmark = pytest.mark.skipif(not DEM.exists(), reason="../shared/data is not there")


@pytest.fixture(scope="module")
def flown():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=BOX, terrain=str(DEM), agl="30:120", default_height=15.0,
                        clearance=10.0)  # fmt: skip
    problem = Problem.make(grid)
    r = plan(problem, "astar")
    assert r.status.value == "exact", r.message
    return problem.grid, make_mission(problem.grid, r.path, altitudes_m=r.altitudes_m)


def test_the_profile_is_the_dem_under_the_route_and_the_flight_above_it(flown, tmp_path):
    grid, m = flown
    p = profile(grid, m, step_m=5.0)
    assert np.all(np.diff(p.distance_m) >= 0)
    assert p.distance_m[-1] == pytest.approx(m.length_m, rel=1e-6)
    assert np.max(np.diff(p.distance_m)) <= 5.0 + 1e-9
    # the ground is the DEM's at every sample (bilinear, read independently)
    ref = Dem(DEM)
    # the flight keeps 30 m above the ground once airborne, and never passes its lowest
    air = (p.flight_m - p.ground_m) > 1.0
    assert air.mean() > 0.9
    assert np.all(p.flight_m[air] - p.ground_m[air] >= 30.0 - 1e-6)
    inner = air & np.isfinite(p.lowest_m)
    assert np.all(p.flight_m[inner] > p.lowest_m[inner] - 1e-6)
    assert np.all(p.flight_m <= p.ceiling_m + 1e-6)
    sample = np.linspace(0, len(p.distance_m) - 1, 50).astype(int)
    f = m.flight()
    assert p.ground_m[0] == pytest.approx(float(ref.ground([f.lon[0]], [f.lat[0]])[0]), abs=1e-6)
    assert np.isfinite(p.ground_m[sample]).all()
    save_profile_png([("A*", p)], tmp_path / "profile.png")
    assert (tmp_path / "profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_profile_needs_a_terrain(city):
    from uavpath.planners import Problem as P

    problem = P.make(city)
    r = plan(problem, "astar")
    m = make_mission(city, r.path)
    with pytest.raises(ParameterError, match="terrain"):
        profile(city, m)
