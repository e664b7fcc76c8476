"""Where the map has no data, no mission is written nor passed: one rule for plan and check.

A ``--bbox`` larger than the map's data makes a grid whose cells beyond the data are free for
want of data. ``plan`` used to write missions through them that ``check`` then refused
("buildings there are unknown"); a saved grid forgot where its data ended, so that ``check
--map grid.npz`` passed them. Now the grid records its data box (kept by ``.npz`` files), a
mission any of whose flown positions lies beyond it, or within the margin of its edge, is not
written (exit 2, naming the box), and ``check`` refuses it the same way; ``--unmapped
empty`` (both commands) says that the area beyond is known to hold no building.
"""

import json

import numpy as np
import pytest

from uavpath import load_map
from uavpath.cli import main
from uavpath.world.grid import Grid

#: The courtyard map's data: its header box (W, S, E, N degrees).
DATA = (10.0, 50.0, 10.003, 50.002)
#: 0.001 deg (72 m) of unmapped ground west of the data.
WIDE = "--bbox=9.999,50.0,10.003,50.002"
#: The goal: in the street north of the buildings, well inside the data.
GOAL = "--goal-lonlat=10.0028,50.0018"
#: Metres per degree of longitude at lat 50 (WGS 84), for placing starts near the edge.
M_PER_DEG_LON = 71_696.0


def cli(args, capsys):
    code = main([str(a) for a in args])
    got = capsys.readouterr()
    return code, got.out, got.err


def plan(court, out, start_lon, *extra, grid_map=None):
    where = ["--map", grid_map] if grid_map is not None else ["--map", court, WIDE]
    return [
        "plan", *where, "--algorithm", "astar", f"--start-lonlat={start_lon},50.0018", GOAL,
        "--out", out, *extra,
    ]  # fmt: skip


@pytest.fixture
def court(data_dir):
    return data_dir / "courtyard.osm"


def test_plan_does_not_write_a_mission_beyond_the_data_and_check_agrees(court, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = cli(plan(court, out, 9.9995), capsys)  # the start 36 m beyond the data
    last = err.strip().splitlines()[-1]
    assert code == 2, err
    assert last.startswith("uavpath: error: the mission of A* not written: it flies beyond")
    assert "courtyard.osm (W,S,E,N 10.00000,50.00000,10.00300,50.00200)" in last
    assert "--unmapped empty" in last and "Traceback" not in err
    assert "A* " in stdout  # the run was done and reported: only the mission is missing
    assert sorted(p.name for p in out.iterdir()) == ["paths.png", "report.html", "run.json"]
    doc = json.loads((out / "run.json").read_text())
    assert doc["missions"] == [] and "outside the map box" in doc["unmapped"]["astar"]
    assert "mission not written: position 0 (home)" in (out / "report.html").read_text()

    # Said to be empty: written, with no warning that buildings there are unknown ...
    code, _, err = cli(plan(court, out, 9.9995, "--unmapped", "empty"), capsys)
    assert code == 0 and "reaches beyond the data" not in err, err
    mission = out / "astar.plan"
    assert mission.is_file() and "unmapped" not in json.loads((out / "run.json").read_text())
    # ... and check takes the same word for it, or refuses the mission as plan did
    code, _, err = cli(["check", mission, "--map", court], capsys)
    assert code == 2 and "outside the map box 10.00000,50.00000,10.00300,50.00200" in err
    assert "--unmapped empty" in err
    code, stdout, _ = cli(["check", mission, "--map", court, "--unmapped", "empty"], capsys)
    assert code == 0 and "safe" in stdout


# Starts far and just beyond the data's west edge, just and well inside it: the start
# cells' centres (the missions' homes) lie 19.4 m and 4.4 m beyond it, 0.56 m and 30.6 m
# inside.
@pytest.mark.parametrize("inside_m", [-20.0, -3.0, 1.0, 30.0])
def test_plan_and_check_refuse_the_same_missions(court, tmp_path, capsys, inside_m):
    lon = DATA[0] + inside_m / M_PER_DEG_LON
    code, _, err = cli(plan(court, tmp_path / "a", lon, "--unmapped", "empty"), capsys)
    assert code == 0, err
    mission = tmp_path / "a" / "astar.waypoints"
    flown = np.loadtxt(mission, skiprows=1, usecols=9)  # the longitudes of the file's items
    home_m = (flown[0] - DATA[0]) * M_PER_DEG_LON  # metres east of the data's west edge
    assert abs(home_m - inside_m) <= 2.5 + 0.01 and abs(home_m) > 0.5  # the start's cell
    beyond = bool(home_m < 0)
    assert beyond is (inside_m < 0)
    code_plan, _, err = cli(plan(court, tmp_path / "b", lon), capsys)
    code_check, _, err_check = cli(["check", mission, "--map", court], capsys)
    assert (code_plan == 2) is beyond and (code_check == 2) is beyond, (err, err_check)
    assert (tmp_path / "b" / "astar.waypoints").is_file() is not beyond
    if beyond:
        assert "position 0 (home) at" in err and "position 0 (home) at" in err_check


def test_a_saved_grid_keeps_its_data_box(court, tmp_path, capsys):
    g = tmp_path / "wide.npz"
    code, _, err = cli(["grid", "--map", court, WIDE, "--out", g, "--json"], capsys)
    assert code == 0 and "reaches beyond the data of courtyard.osm" in err  # grid: a warning
    grid = Grid.load(g)
    assert grid.data_bbox == pytest.approx(DATA)
    assert grid.georef.bbox == pytest.approx((9.999, 50.0, 10.003, 50.002))
    # the same box from the OSM file, and through a re-rasterization of the saved grid
    with pytest.warns(UserWarning, match="reaches beyond the data"):
        assert load_map(court, bbox=WIDE.split("=")[1]).data_bbox == pytest.approx(DATA)
    assert load_map(g, margin="2m").data_bbox == pytest.approx(DATA)
    # A mission through the unmapped part: plan on the saved grid does not write it, and
    # check against the saved grid refuses it (it used to take the grid's box as mapped).
    code, _, err = cli(plan(court, tmp_path / "a", 9.9995, "--unmapped=empty"), capsys)
    assert code == 0, err
    code, _, err = cli(plan(court, tmp_path / "b", 9.9995, grid_map=g), capsys)
    assert code == 2 and "beyond the data of courtyard.osm" in err, err
    code, _, err = cli(["check", tmp_path / "a" / "astar.plan", "--map", g], capsys)
    assert code == 2 and "outside the map box 10.00000,50.00000" in err and "wide.npz" in err


def test_without_a_header_box_the_data_is_the_extent_of_the_buildings(court, tmp_path):
    p = tmp_path / "nohead.osm"
    p.write_text("".join(ln for ln in court.open() if "<bounds" not in ln))
    # the three buildings of the file (see its comments): lon 10.0002..10.0026, lat
    # 50.0002..50.0016
    assert load_map(p).data_bbox == pytest.approx((10.0002, 50.0002, 10.0026, 50.0016))


def test_a_damaged_data_box_in_a_saved_grid_is_refused(court, tmp_path):
    from uavpath.errors import MapError

    g = tmp_path / "g.npz"
    load_map(court).save(g)
    with np.load(g) as z:
        parts = {k: z[k] for k in z.files}
    for bad in ([10.003, 50.0, 10.0, 50.002], [1, 2, 3], [0, 0, float("nan"), 1], "x"):
        info = json.loads(str(parts["info"]))
        info["data_bbox"] = bad
        d = tmp_path / "d.npz"
        np.savez_compressed(d, **{**parts, "info": np.array(json.dumps(info))})
        with pytest.raises(MapError, match=r"d\.npz.*data bbox"):
            Grid.load(d)


def test_a_grid_without_a_recorded_data_box_is_checked_against_its_own_box(court, tmp_path):
    # An .npz of an older uavpath has no data box: its own box stands for it, as before;
    # one that has it is checked against it.
    from uavpath.mission import write_mission_files
    from uavpath.mission.read import read_mission
    from uavpath.pipeline import make_missions, run_planners
    from uavpath.planners import Problem
    from uavpath.world.load import UnmappedError, load_obstacles

    with pytest.warns(UserWarning, match="reaches beyond the data"):
        wide = load_map(court, bbox=WIDE.split("=")[1])
    wide.save(tmp_path / "new.npz")
    wide.replace(data_bbox=None).save(tmp_path / "old.npz")
    assert Grid.load(tmp_path / "old.npz").data_bbox is None
    problem = Problem.make(wide, start_lonlat=(9.9995, 50.0018), goal_lonlat=(10.0028, 50.0018))
    results = run_planners(problem, {"astar": {}})
    ms = make_missions(results, wide, unmapped="empty")
    write_mission_files(tmp_path, "astar", ms.missions["astar"])
    flight = read_mission(tmp_path / "astar.plan")
    load_obstacles(tmp_path / "old.npz", near=flight)
    with pytest.raises(UnmappedError, match="position 0 .* of new.npz: buildings there are"):
        load_obstacles(tmp_path / "new.npz", near=flight)
    load_obstacles(tmp_path / "new.npz", near=flight, unmapped="empty")
    # and plan's rule is the same
    assert "astar" in make_missions(results, wide).unmapped
    assert not make_missions(results, Grid.load(tmp_path / "old.npz")).unmapped


def test_a_bad_unmapped_value_is_refused(court):
    from uavpath.errors import ParameterError
    from uavpath.pipeline import make_missions
    from uavpath.world.load import load_obstacles

    with pytest.raises(ParameterError, match="unmapped must be one of unknown, empty"):
        make_missions([], load_map(court), unmapped="none")
    with pytest.raises(ParameterError, match="unmapped must be one of unknown, empty"):
        load_obstacles(court, unmapped="maybe")
