"""MAVSDK reads uavpath's QGC .plan back with the altitudes that pymavlink reads from its
.waypoints (issue 21: "pymavlink and MAVSDK must read them back with the same altitudes").

MAVSDK-Python (the gRPC wrapper, ``mavsdk < 4``) imports a .plan through its bundled
``mavsdk_server``, which starts its gRPC service only once it has discovered a vehicle: a
thread here sends it an autopilot's HEARTBEAT with pymavlink (system 1, component 1), the
only part of a vehicle the import needs. The mission: A* between 30 and 120 m above
Monaco's SRTM ground on a crop of the city, in both altitude frames.
"""

import asyncio
import socket
import subprocess
import threading
import time
import warnings
from pathlib import Path

import pytest

from uavpath import load_map
from uavpath.mission import make_mission, write_mission_files
from uavpath.planners import Problem, plan

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the wrapper's notice that it was renamed mavsdk-grpc
    mavsdk = pytest.importorskip("mavsdk")
from pymavlink import mavutil, mavwp  # noqa: E402

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"
DEM = SHARED / "data" / "dem" / "N43E007.hgt"
BOX = "7.417,43.731,7.421,43.734"
SERVER = Path(mavsdk.__file__).parent / "bin" / "mavsdk_server"

pytestmark = pytest.mark.skipif(not DEM.exists(), reason="../shared/data is not there")


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mavsdk_items(plan_path: Path) -> list:
    """The mission items MAVSDK's ``mission_raw.import_qgroundcontrol_mission`` reads."""
    udp, grpc = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    stop = threading.Event()

    def heartbeat() -> None:
        link = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{udp}", source_system=1, source_component=1
        )
        while not stop.is_set():
            link.mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_QUADROTOR, mavutil.mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0
            )
            time.sleep(0.2)
        link.close()

    async def read() -> list:
        from mavsdk import System

        drone = System(mavsdk_server_address="127.0.0.1", port=grpc)
        await drone.connect()
        data = await drone.mission_raw.import_qgroundcontrol_mission(str(plan_path))
        return list(data.mission_items)

    beat = threading.Thread(target=heartbeat, daemon=True)
    beat.start()
    server = subprocess.Popen([str(SERVER), "-p", str(grpc), f"udpin://127.0.0.1:{udp}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        return asyncio.run(asyncio.wait_for(read(), 60))
    finally:
        stop.set()
        server.terminate()
        server.wait(10)
        beat.join(5)


@pytest.fixture(scope="module")
def flown():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=BOX, terrain=str(DEM), agl="30:120", default_height=15.0,
                        clearance=10.0)  # fmt: skip
    problem = Problem.make(grid)
    r = plan(problem, "astar")
    assert r.status.value == "exact", r.message
    return problem.grid, r


@pytest.mark.slow(7)
@pytest.mark.skipif(not SERVER.exists(), reason="this mavsdk has no bundled mavsdk_server")
@pytest.mark.parametrize("frame", ["amsl", "home"])
def test_mavsdk_reads_the_plan_with_the_altitudes_pymavlink_reads(flown, frame, tmp_path):
    grid, r = flown
    m = make_mission(grid, r.path, altitudes_m=r.altitudes_m, frame=frame)
    write_mission_files(tmp_path, "m", m)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(tmp_path / "m.waypoints"))
    wpl = [loader.wp(i) for i in range(1, n)]  # item 0 is home, which a .plan keeps apart
    items = mavsdk_items(tmp_path / "m.plan")
    assert len(items) == len(wpl) > 3
    for a, b in zip(items, wpl, strict=True):
        assert (a.command, a.frame) == (b.command, b.frame)
        assert a.frame == (0 if frame == "amsl" else 3)
        assert abs(a.x - round(b.x * 1e7)) <= 1 and abs(a.y - round(b.y * 1e7)) <= 1
        assert a.z == pytest.approx(b.z, abs=1e-3)  # float32 in MAVLink's MISSION_ITEM_INT
    # and the altitudes are the flight's: its levels, 10 m apart above sea level, each
    # waypoint at the mission's altitude for it
    home = float(loader.wp(0).z)
    assert home == pytest.approx(m.home_amsl_m, abs=1e-6)
    waypoints = [a for a in items if a.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT]
    amsl = [a.z + (home if frame == "home" else 0.0) for a in waypoints]
    levels = {round(z / 10.0) for z in amsl}
    assert len(levels) > 1
    assert all(abs(z - 10.0 * round(z / 10.0)) < 1e-3 for z in amsl), amsl
    expected = [float(z) + m.home_amsl_m for z in m.wp_alt_m]
    assert all(min(abs(z - e) for e in expected) < 1e-3 for z in amsl)
