"""Bad input as a hostile user gives it to the command line: one line, exit 2, nothing
dropped silently (issue 10, points 1, 2, 3, 9 and 10)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from uavpath import load_map
from uavpath.cli import main
from uavpath.errors import ParameterError, SpecError
from uavpath.experiments.spec import parse_spec
from uavpath.mission.waypoints import make_mission
from uavpath.world.movingai import write_map

# The courtyard map's free street (lon 10.0012..10.0020) walled by a zone open to the north.
WALL = [[10.0014, 49.9990], [10.0018, 49.9990], [10.0018, 50.0016], [10.0014, 50.0016]]
WEST, EAST = "10.0001,50.0010", "10.0029,50.0009"  # either side of the wall
IN_WALL = "10.0016,50.0008"


def run(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavpath: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory, data_dir):
    """A saved grid of the courtyard map, a Moving AI map, the wall zone, a mission."""
    d = tmp_path_factory.mktemp("inputs")
    load_map(data_dir / "courtyard.osm", cell="1m").save(d / "g.npz")
    write_map(d / "m.map", np.zeros((6, 8), bool))
    geom = {"type": "Polygon", "coordinates": [[*WALL, WALL[0]]]}
    (d / "wall.geojson").write_text(json.dumps({"type": "Feature", "geometry": geom}))
    wpl = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t50.0010\t10.0001\t0\t1"]
    wpl.append("1\t0\t3\t16\t0\t0\t0\t0\t50.0010\t10.0001\t30\t1")
    (d / "m.waypoints").write_text("\n".join(wpl) + "\n")
    return d


# --- point 1: options that cannot apply are refused, the rest applied ------------------


@pytest.mark.parametrize("command", ["grid", "plan"])
@pytest.mark.parametrize(
    "flag",
    [
        ["--bbox", "10,50,10.001,50.001"],
        ["--cell", "2m"],
        ["--altitude", "30"],
        ["--clearance", "2"],
        ["--default-height", "6"],
    ],
)
@pytest.mark.parametrize("name", ["g.npz", "m.map"])
def test_a_flag_a_grid_file_cannot_take_is_refused(files, capsys, command, flag, name):
    extra = ["--algorithm", "astar"] if command == "plan" else []
    code, _, err = run([command, "--map", files / name, *flag, *extra], capsys)
    assert code == 2
    assert f"{flag[0]} does not apply to" in one_error(err) and name in err


def test_no_fly_on_a_moving_ai_map_is_refused(files, capsys):
    args = ["grid", "--map", files / "m.map", "--no-fly", files / "wall.geojson"]
    code, _, err = run(args, capsys)
    assert code == 2 and "--no-fly does not apply" in one_error(err)


@pytest.mark.parametrize("name", ["g.npz", "m.map", None])
def test_a_missing_no_fly_file_is_an_error(files, capsys, name, data_dir):
    where = files / name if name else data_dir / "courtyard.osm"
    code, _, err = run(["plan", "--map", where, "--no-fly", files / "nope.geojson",
                        "--algorithm", "astar"], capsys)  # fmt: skip
    assert code == 2 and ("nope.geojson" in one_error(err) or "--no-fly does not" in err)


def test_no_fly_on_a_saved_grid_is_applied(files, tmp_path, capsys):
    g, wall = files / "g.npz", files / "wall.geojson"
    base = ["plan", "--map", g, "--algorithm", "astar", "--goal-lonlat", EAST]
    code, _, err = run([*base, "--start-lonlat", IN_WALL, "--no-fly", wall], capsys)
    assert code == 2 and "is inside no-fly zone 1" in one_error(err)
    # without the zone the path runs straight through it; with it, around it
    assert run([*base, "--start-lonlat", WEST, "--out", tmp_path / "a"], capsys)[0] == 0
    assert run([*base, "--start-lonlat", WEST, "--out", tmp_path / "b", "--no-fly", wall],
               capsys)[0] == 0  # fmt: skip
    check = ["check", "--map", g, "--no-fly", wall]
    assert run([*check[:1], tmp_path / "a" / "astar.waypoints", *check[1:]], capsys)[0] == 1
    assert run([*check[:1], tmp_path / "b" / "astar.waypoints", *check[1:]], capsys)[0] == 0
    plan = json.loads((tmp_path / "b" / "astar.plan").read_text())
    assert len(plan["geoFence"]["polygons"]) == 2  # the outline and the zone


def test_clearance_without_altitude_is_a_warning(capsys, data_dir):
    code, _, err = run(["grid", "--map", data_dir / "courtyard.osm", "--clearance", "2"], capsys)
    assert code == 0
    assert "uavpath: warning: clearance without an altitude has no effect" in err


# --- point 2: unsafe numbers ---------------------------------------------------------


@pytest.mark.parametrize(
    "flags, match",
    [
        (["--altitude=-10"], "--altitude must be a finite number of metres in (0, 10,000]"),
        (["--altitude", "nan"], "--altitude must be"),
        (["--altitude", "inf"], "--altitude must be"),
        (["--altitude", "20000"], "--altitude must be"),
        (["--altitude", "10", "--clearance=-5"], "--clearance must be"),
        (["--altitude", "10", "--clearance", "nan"], "--clearance must be"),
        (["--altitude", "10", "--clearance", "5000"], "--clearance must be"),
        (["--altitude", "10", "--default-height=-1"], "--default-height must be"),
        (["--altitude", "10", "--default-height", "nan"], "--default-height must be"),
    ],
)
def test_unsafe_numbers_exit_2(capsys, data_dir, flags, match):
    code, _, err = run(["plan", "--map", data_dir / "courtyard.osm", *flags,
                        "--algorithm", "astar"], capsys)  # fmt: skip
    assert code == 2 and match in one_error(err)


@pytest.mark.parametrize("altitude", [-10.0, 0.0, float("nan"), float("inf"), 10_001.0])
def test_mission_altitude_is_bounded(altitude, data_dir):
    g = load_map(data_dir / "courtyard.osm")
    with pytest.raises(ParameterError, match="mission altitude must be"):
        make_mission(g, [[1, 1], [2, 2]], altitude_m=altitude)


# --- point 3: damaged inputs -----------------------------------------------------------


def _npz(path, src, **changes):
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(path, **arrays)


@pytest.mark.parametrize("kind", ["empty", "random", "georef list", "unknown crs"])
@pytest.mark.parametrize("command", ["grid", "plan", "check"])
def test_a_damaged_npz_is_one_line_naming_it(files, tmp_path, capsys, kind, command):
    p = tmp_path / "d.npz"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "random":
        p.write_bytes(np.random.default_rng(0).bytes(3000))
    elif kind == "georef list":
        _npz(p, files / "g.npz", georef=np.array("[26.9, 60.5]"))
    else:
        geo = {"kind": "metric", "cell": 1.0, "origin": [0, 0], "crs": "EPSG:999999"}
        _npz(p, files / "g.npz", georef=np.array(json.dumps(geo)))
    args = {"grid": ["grid"], "plan": ["plan", "--algorithm", "astar"]}
    args["check"] = ["check", files / "m.waypoints"]
    code, _, err = run([*args[command], "--map", p], capsys)
    assert code == 2 and "cannot read grid file" in one_error(err) and "d.npz" in err


def test_a_params_file_that_is_not_utf8_is_one_line(tmp_path, capsys):
    p = tmp_path / "p.toml"
    p.write_bytes(b"\xff\xfe[[algorithms]]\nname = 'de'\n")
    code, _, err = run(["plan", "--params", p], capsys)
    assert code == 2 and "p.toml" in one_error(err)


def test_a_map_whose_header_is_smaller_than_its_data_is_refused(tmp_path, capsys):
    p = tmp_path / "h.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.....\n.....\n")
    code, _, err = run(["grid", "--map", p], capsys)
    assert code == 2 and "header does not match the map" in one_error(err)


# --- points 9 and 10: sizes and messages ---------------------------------------------


def test_an_absurd_cell_is_one_short_line(capsys):
    code, _, err = run(["grid", "--cell", "1e-300deg"], capsys)
    assert code == 2 and "exceeds the limit" in one_error(err) and len(err) < 160


def test_a_grid_beyond_the_address_space_is_refused_with_the_figure(tmp_path):
    # as under `ulimit -v`: refused before allocating, not a MemoryError
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_AS, (1_200_000_000, 1_200_000_000))\n"
        "from uavpath.cli import main\n"
        "sys.exit(main(['grid', '--cell', '0.4m']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr  # the system cannot (memory), not bad input
    assert "of memory at its peak (40 bytes per cell), more than the" in one_error(r.stderr)


SPEC = "[[algorithms]]\nname = 'astar'\n"


@pytest.mark.parametrize(
    "map_table, match",
    [
        ({"path": "g.npz", "cell": "2m"}, "map: cell does not apply to a saved grid"),
        ({"path": "g.npz", "altitude": 30.0}, "map: altitude does not apply"),
        ({"path": "m.map", "no_fly": "z.geojson"}, "map: no_fly does not apply"),
        ({"path": "m.map", "bbox": "1,2,3,4"}, "map: bbox does not apply"),
        ({"path": "city.txt"}, "map: unsupported map file"),
        ({"altitude": -10.0}, "map: altitude must be a finite number of metres"),
        ({"altitude": float("nan")}, "map: altitude must be"),
        ({"altitude": 10.0, "clearance": float("nan")}, "map: clearance must be"),
        ({"altitude": 10.0, "default_height": -1.0}, "map: default_height must be"),
    ],
)
def test_spec_map_keys_follow_the_same_rules(map_table, match):
    with pytest.raises(SpecError, match=match):
        parse_spec({"map": map_table, "algorithms": [{"name": "astar"}]})


def test_spec_runs_are_bounded():
    doc = {"algorithms": [{"name": "astar"}]}
    assert parse_spec({**doc, "runs": 10_000}).runs == 10_000
    with pytest.raises(SpecError, match=r"runs must be an integer in \[1, 10,000\]"):
        parse_spec({**doc, "runs": 10_001})


def test_spec_configurations_are_bounded_before_they_are_built():
    # five parameters of ten values: 100,000 configurations (issue 22, section 3)
    ten = {k: [v + i for i in range(10)] for k, v in
           (("pop", 10), ("iterations", 5), ("regions", 2))}  # fmt: skip
    ten["F"] = [0.1 + 0.05 * i for i in range(10)]
    ten["CR"] = [0.05 + 0.05 * i for i in range(10)]
    with pytest.raises(SpecError, match=r"algorithms\[0\] expands to 100,000 configurations"):
        parse_spec({"algorithms": [{"name": "ade", **ten}]})
    # 10,000 are allowed; entries of 6,000 and 5,000 are refused as a whole
    four = {k: v for k, v in ten.items() if k != "CR"}
    assert len(parse_spec({"algorithms": [{"name": "ade", **four}]}).configs) == 10_000
    six = {"pop": ten["pop"], "iterations": ten["iterations"], "regions": ten["regions"],
           "F": ten["F"][:6]}  # fmt: skip
    de = {"pop": ten["pop"], "iterations": ten["iterations"], "F": ten["F"], "CR": ten["CR"][:5]}
    with pytest.raises(SpecError, match=r"algorithms\[0..1\] expand to 11,000 configurations"):
        parse_spec({"algorithms": [{"name": "ade", **six}, {"name": "de", **de}]})


@pytest.mark.parametrize("name", ["a\nb", "", "  ", "tab\there", "bell\x07"])
def test_spec_and_scenario_names_are_one_printable_line(name):
    # issue 22, section 4: a scenario name with a newline broke table3.md
    doc = {"algorithms": [{"name": "astar"}]}
    with pytest.raises(SpecError, match=r"scenarios\[0\]: name must be a non-empty line"):
        parse_spec({**doc, "scenarios": [{"name": name}]})
    with pytest.raises(SpecError, match="spec: name must be a non-empty line"):
        parse_spec({**doc, "name": name})
    assert parse_spec({**doc, "scenarios": [{"name": "Rue de l'Église, 4e"}]}).scenarios
