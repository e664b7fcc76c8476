"""The command line as a user meets it: exit codes, one-line errors, files written."""

import json
import subprocess
import sys

import numpy as np
import pytest

from uavpath.cli import main

FAST = ["--pop", "10", "--iterations", "5", "--seed", "3"]


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_grid_json_on_the_papers_grid(capsys):
    code, out, err = run(
        [
            "grid",
            "--cell",
            "1e-4deg",
            "--bbox",
            "26.93,60.52,26.97,60.54",
            "--margin",
            "1",
            "--raster",
            "centre",
            "--json",
        ],
        capsys,
    )
    assert code == 0
    d = json.loads(out)
    assert (d["width"], d["height"]) == (400, 200)
    assert d["cell"] == {"value": 1e-4, "unit": "deg"}
    assert d["bbox"] == [26.93, 60.52, 26.97, 60.54]
    assert d["buildings"] > 1600 and 0.1 < d["occupied_fraction"] < 0.3


def test_grid_writes_npz_and_png(tmp_path, capsys):
    code, out, _ = run(
        ["grid", "--out", str(tmp_path / "g.npz"), "--png", str(tmp_path / "g.png")], capsys
    )
    assert code == 0
    with np.load(tmp_path / "g.npz") as z:
        assert {"occupied", "buildings", "georef"} <= set(z.files)
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, match",
    [
        (["grid", "--map", "/nonexistent/city.osm.pbf"], "not found"),
        (["grid", "--bbox", "26.97,60.52,26.93,60.54"], "inverted"),
        (["grid", "--bbox", "1,1,2,2"], "outside the data"),
        (["grid", "--cell", "0m"], "cell size must be > 0"),
        (["grid", "--cell=-1deg"], "cell size must be > 0"),
        (["grid", "--cell", "0.01m"], "exceeds the limit"),
        (["grid", "--margin", "-2"], "margin"),
        (["plan", "--start=-5,3", "--algorithm", "astar"], "outside"),
        (["plan", "--start", "abc", "--algorithm", "astar"], "two numbers"),
        (["plan", "--start-lonlat", "10,10", "--algorithm", "astar"], "outside the map (map box"),
        (["plan", "--algorithm", "ade", "--regions", "0"], "regions"),
        (["plan", "--algorithm", "ade", "--F", "5"], "F must be in"),
        (["plan", "--algorithm", "de", "--CR", "2"], "CR must be in"),
        (["plan", "--algorithm", "de", "--pop", "2"], "NP"),
        (["plan", "--algorithm", "de", "--strategy", "DE/x/9"], "unknown DE strategy"),
        (["plan", "--algorithm", "rrt"], "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, match, capsys):
    with pytest.raises(SystemExit) if "rrt" in args else _nullcontext():
        code, out, err = run(args, capsys)
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and match in lines[0] and "Traceback" not in err
        return
    err = capsys.readouterr().err
    assert match in err


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_corrupt_map_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.osm.pbf"
    p.write_bytes(b"garbage" * 50)
    code, _, err = run(["grid", "--map", str(p)], capsys)
    assert code == 2 and "cannot read OSM file" in err


def test_start_inside_a_building_names_the_nearest_free_cell(capsys):
    from uavpath import load_map

    g = load_map()
    y, x = np.argwhere(g.buildings)[100]
    code, _, err = run(["plan", "--algorithm", "astar", "--start", f"{x},{y}"], capsys)
    assert code == 2 and "inside a building" in err and "nearest free cell" in err


def test_unreachable_goal_exits_1(tmp_path, capsys):
    from uavpath.world.movingai import write_map

    b = np.zeros((10, 10), bool)
    b[:, 5] = True
    write_map(tmp_path / "wall.map", b)
    for algo in ("astar", "ade"):
        code, _, err = run(
            [
                "plan",
                "--map",
                str(tmp_path / "wall.map"),
                "--start",
                "0,0",
                "--goal",
                "9,9",
                "--algorithm",
                algo,
                *FAST,
            ],
            capsys,
        )
        assert code == 1 and "no collision-free path" in err


def test_plan_all_writes_figures_and_missions(tmp_path, capsys):
    code, out, err = run(
        [
            "plan",
            "--algorithm",
            "all",
            "--cell",
            "1e-4deg",
            "--out",
            str(tmp_path),
            "--smooth",
            *FAST,
        ],
        capsys,
    )
    assert code == 0, err
    assert "A*" in out and "ADE (D=4)" in out and "DE" in out
    for name in (
        "paths.png",
        "convergence.png",
        "astar.plan",
        "astar.kml",
        "astar.geojson",
        "astar.waypoints",
        "ade.plan",
        "ade.kml",
        "ade.geojson",
        "ade.waypoints",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not list(tmp_path.glob(".*.tmp"))


def test_plan_json_has_every_field(capsys):
    code, out, _ = run(["plan", "--algorithm", "all", "--cell", "1e-4deg", "--json", *FAST], capsys)
    docs = json.loads(out)
    assert [d["algorithm"] for d in docs] == ["astar", "de", "ade"]
    for d in docs:
        assert {
            "status",
            "path",
            "cost",
            "steps",
            "length_m",
            "seconds",
            "evaluations",
            "generations",
            "history",
            "seed",
            "algorithm",
            "params",
        } <= set(d)
    a, ade = docs[0], docs[2]
    assert ade["cost"] >= a["cost"] - 1e-9
    assert a["steps"] == len(a["path"]) - 1
    assert ade["params"]["regions"] == 4 and ade["seed"] == 3


def test_plan_lonlat_endpoints(capsys):
    code, out, _ = run(
        [
            "plan",
            "--algorithm",
            "astar",
            "--start-lonlat",
            "26.9400,60.5250",
            "--goal-lonlat",
            "26.9600,60.5350",
            "--json",
        ],
        capsys,
    )
    assert code in (0, 2)  # a lon/lat may fall on a building; then the message says so
    if code == 0:
        assert json.loads(out)["status"] == "exact"


def test_console_script_runs_as_a_module():
    r = subprocess.run(
        [sys.executable, "-m", "uavpath.cli", "grid", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and json.loads(r.stdout)["width"] > 0
