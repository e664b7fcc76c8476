"""The check in three dimensions, on a DEM whose surface is known in closed form.

The DEM is a plane rising 1 m per 0.001 degree of longitude (about 80 m) eastwards, written
as a GeoTIFF with rasterio; its bilinear surface is that plane, so every height above the
ground along an east-west leg is known by hand.
"""

import math

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin

from uavpath.errors import ParameterError
from uavpath.mission.check import check_flight
from uavpath.mission.read import FlightPath
from uavpath.world.obstacles import BUILDING, Obstacles
from uavpath.world.terrain import read_terrain

W, N, STEP = 7.39, 43.74, 0.001  # the DEM's north-west sample, degrees
CRS = "EPSG:32632"


def ground(lon):
    return 1000.0 * (lon - 7.40)  # metres AMSL


@pytest.fixture(scope="module")
def terrain(tmp_path_factory):
    path = tmp_path_factory.mktemp("dem") / "plane.tif"
    cols, rows = 60, 60
    lon = W + STEP * np.arange(cols)  # sample centres
    z = np.tile(ground(lon), (rows, 1)).astype(np.float32)
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
        crs="EPSG:4326", transform=from_origin(W - STEP / 2, N + STEP / 2, STEP, STEP),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return read_terrain(path)


def flight(lon, alt, labels, frames=("amsl",), home_alt=0.0):
    lat = np.full(len(lon), 43.72)
    return FlightPath(
        lon=np.array(lon), lat=lat, alt=np.array(alt), home=(lon[0], 43.72), source="t",
        format="waypoints", labels=tuple(labels), altitude_frames=frames, home_alt=home_alt,
    )  # fmt: skip


NONE = Obstacles(np.zeros(0, object), [], [], [])


def test_a_level_leg_over_rising_ground_is_measured_exactly(terrain):
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"])
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_ground_m == pytest.approx(40.0 - ground(7.425), abs=1e-3)
    assert rep.vertical.max_agl_m == pytest.approx(40.0 - ground(7.405), abs=1e-3)
    strict = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=20.0)
    assert not strict.safe
    assert "passes 15.00 m above the ground, under the clearance of 20 m" in strict.message()


def test_a_leg_into_the_hillside_and_one_over_the_ceiling_are_unsafe(terrain):
    deep = flight([7.405, 7.445], [20.0, 20.0], ["wp 1", "wp 2"])
    rep = check_flight(deep, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "25.00 m under the ground" in rep.message()
    high = flight([7.405, 7.425], [140.0, 140.0], ["wp 1", "wp 2"])
    rep = check_flight(high, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "135.00 m above the ground, over the ceiling of 120 m" in rep.message()
    assert check_flight(high, NONE, CRS, 5.0, terrain=terrain, ceiling_m=150.0).safe


def test_altitudes_above_home_stand_on_the_ground_at_home(terrain):
    # home at 7.405 stands on 5 m AMSL: 35 m above home is 40 m AMSL
    rel = flight(
        [7.405, 7.405, 7.425, 7.425], [0.0, 35.0, 35.0, 20.0],
        ["home", "takeoff", "wp 2", "land"], frames=("home",), home_alt=math.nan,
    )  # fmt: skip
    rep = check_flight(rel, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_ground_m == pytest.approx(15.0, abs=1e-3)
    contacts = [leg for leg in rep.legs if leg.contact]
    assert [(c.start, c.end) for c in contacts] == [("home", "takeoff"), ("wp 2", "land")]
    # the same flight 10 m lower is too low, whatever home's altitude the file states
    low = flight([7.405, 7.405, 7.425], [0.0, 25.0, 25.0], ["home", "takeoff", "wp 2"],
                 frames=("home",), home_alt=500.0)  # fmt: skip
    assert not check_flight(low, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0).safe


def test_a_landing_under_the_ground_is_unsafe(terrain):
    f = flight([7.405, 7.405, 7.425, 7.425], [5.0, 40.0, 40.0, 10.0],
               ["home", "takeoff", "wp 2", "wp 3"])  # fmt: skip
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "under the ground" in rep.message()  # wp 3 is 15 m under


def test_roofs_are_cleared_by_their_top_on_the_ground(terrain):
    # a 10 m building whose east wall stands at 7.416 (ground 16 m): its top is 26 m AMSL
    box = shapely.box(7.4140, 43.7199, 7.4160, 43.7201)
    one = Obstacles(np.array([box], dtype=object), ["w1"], [BUILDING], [10.0])
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"])
    rep = check_flight(f, one, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_roof_m == pytest.approx(40.0 - 26.0, abs=0.01)
    tall = Obstacles(np.array([box], dtype=object), ["w1"], [BUILDING], [20.0])
    rep = check_flight(f, tall, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert not rep.safe and "w1" in rep.crossed  # 36 + 10 > 40: it is in the way


@pytest.mark.parametrize("frames", [("terrain",), ("ellipsoid",)])
def test_altitudes_in_a_datum_a_leg_cannot_be_drawn_in_are_refused(terrain, frames):
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"], frames=frames)
    with pytest.raises(ParameterError, match="terrain"):
        check_flight(f, NONE, CRS, 5.0, terrain=terrain)
