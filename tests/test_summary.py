"""What ``plan``, ``check`` and ``tune`` print and write, built by the library without the CLI.

The CLI only prints these: the JSON and the table of a plan made by ``plan_run`` are what
``uavpath plan`` prints, the notices carry codes, the report is skipped by one rule, and
``tune``'s file set is written by ``experiments.tune``.
"""

import contextlib
import io
import json
import re

import pytest

from uavpath import load_map
from uavpath.cli import main
from uavpath.pipeline import Notice, check_file, plan_run, write_outputs, writes_report
from uavpath.planners import Problem
from uavpath.summary import PARETO_HEADING, plan_table

COURT = "tests/data/courtyard.osm"
BERLIN = "tests/data/Berlin_1_256.map"
FAST = {"pop": 10, "iterations": 5}


def cli(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def timeless(doc):
    """A plan's JSON without its run times (the one thing two runs differ in)."""
    if isinstance(doc, list):
        return [timeless(d) for d in doc]
    return {k: v for k, v in doc.items() if k != "seconds"}


def seconds_masked(lines):
    return [re.sub(r"\s\d+\.\d{3}(?=\s|$)", " S", line) for line in lines]


def court_run(algos=("astar", "ade"), **kw):
    grid = load_map(COURT)
    params = {a: (FAST if a != "astar" else {}) for a in algos}
    return plan_run(Problem.make(grid), params, seed=3, **kw)


def test_the_json_of_a_plan_built_without_the_cli_is_what_the_cli_prints():
    run = court_run()
    code, out, _ = cli(["plan", "--map", COURT, "--algorithm", "all", "--pop", "10",
                        "--iterations", "5", "--seed", "3", "--json"])  # fmt: skip
    printed = json.loads(out)
    assert code == 0 and [d["algorithm"] for d in printed] == ["astar", "de", "ade"]
    mine = timeless(court_run(("astar", "de", "ade")).to_json())
    assert mine == timeless(printed)
    assert mine[0]["mission_check"]["safe"] is True and mine[0]["start"] == [8, 2]
    one = run.to_json()  # two planners: a list; one planner: the object itself
    assert isinstance(one, list) and len(one) == 2
    assert isinstance(court_run(("astar",)).to_json(), dict)


def test_the_table_of_a_plan_built_without_the_cli_is_what_the_cli_prints(tmp_path):
    code, out, _ = cli(["plan", "--map", COURT, "--algorithm", "astar", "--out", tmp_path])
    assert code == 0
    run = court_run(("astar",))
    names = ["paths.png", *(f"astar{s}" for s in (".geojson", ".kml", ".plan", ".waypoints"))]
    written = [tmp_path / n for n in (*names, "report.html", "run.json")]
    assert seconds_masked(run.table(written)) == seconds_masked(out.splitlines())


def test_the_sweep_rows_go_after_the_seed_and_before_the_files():
    run = court_run(("ade",))
    rows = [
        {"weight": w, "algorithm": "ade", "label": "ADE", "status": "exact", "cost": 1.0,
         "risk": 2.0, "risk_weight": 1.0, "length_m": 3.0, "steps": 4, "seconds": 0.1,
         "chosen": w == 4.0}
        for w in (0.0, 4.0)
    ]  # fmt: skip
    lines = plan_table(run.problem, run.missions, ["a/run.json"], rows)
    k = lines.index(PARETO_HEADING)
    assert lines[k - 1].startswith("seed 3") and lines[-1] == "  wrote a/run.json"
    assert lines[k + 2].startswith("      0   ADE") and lines[k + 3].startswith("      4*  ADE")
    assert len(lines) == k + 5


def test_notices_carry_codes_and_the_cli_decides_by_them(tmp_path):
    said = []
    grid = load_map(BERLIN)  # a Moving AI map: no georeference
    run = plan_run(Problem.make(grid), {"astar": {}}, notice=said.append)
    assert (
        said
        == run.missions.notices
        == [Notice("missions_skipped", "the map has no georeference: mission files skipped")]
    )
    skip = writes_report(grid)
    assert skip == Notice("report_skipped", "report.html skipped: the map has no georeference")
    assert writes_report(load_map(COURT)) is None
    told = []
    files = write_outputs(tmp_path / "o", run.missions, run.problem, notice=told.append)
    assert told == [skip] and [p.name for p in files] == ["paths.png", "run.json"]
    # the CLI says the skipped missions only when files were to be written
    _, _, err = cli(["plan", "--map", BERLIN, "--algorithm", "astar"])
    assert "mission files skipped" not in err
    _, _, err = cli(["plan", "--map", BERLIN, "--algorithm", "astar", "--out", tmp_path / "p"])
    assert err.splitlines() == [f"uavpath: notice: {skip.message}" for skip in
                                (run.missions.notices[0], writes_report(grid))]  # fmt: skip


def test_write_outputs_takes_the_grid_from_the_problem(tmp_path):
    run = court_run(("astar",))
    files = run.write(tmp_path / "o", title="t")
    assert {p.name for p in files} >= {"report.html", "astar.plan", "run.json"}
    doc = json.loads((tmp_path / "o" / "run.json").read_text())
    assert doc["start"] == [8, 2] and doc["missions"] == ["astar"]


def test_the_check_of_a_file_built_without_the_cli_is_what_the_cli_prints(tmp_path):
    from uavpath.mission.read import read_mission

    assert cli(["plan", "--map", COURT, "--algorithm", "astar", "--out", tmp_path])[0] == 0
    plan = tmp_path / "astar.plan"
    checked = check_file(plan, read_mission(plan), COURT, 5.0)
    code, out, _ = cli(["check", plan, "--map", COURT, "--json"])
    assert code == 0 and checked.to_json() == json.loads(out)
    code, out, _ = cli(["check", plan, "--map", COURT])
    assert checked.lines() == out.splitlines() and checked.report.safe


@pytest.mark.parametrize("front", [False, True])
def test_tune_writes_its_set_of_files(tmp_path, front):
    from uavpath.experiments.tune import TUNE_FILES, TuneReport, write_tune

    rep = TuneReport(
        "s", "sqlite:///x", "ade", 3, 2, 1, 1.01, {"pop": 10}, 4,
        objective="both" if front else "cost", best_seconds=0.5 if front else None,
        front=({"params": {"pop": 10}, "cost": 1.01, "seconds": 0.5},) if front else (),
    )  # fmt: skip
    files = write_tune(rep, tmp_path)
    names = [p.name for p in files]
    assert names[-1] == "tune.json" and set(names[:-1]) <= TUNE_FILES
    assert ("tune-pareto.png" in names) is front
    manifest = json.loads((tmp_path / "tune.json").read_text())
    assert set(manifest["files"]) == set(names[:-1]) and manifest["trials"] == 3
    assert (tmp_path / "best.toml").read_text() == rep.toml()


def test_no_fly_zones_are_not_counted_as_buildings(tmp_path):
    from uavpath import load_map
    from uavpath.summary import grid_line, grid_summary

    box = "26.935,60.525,26.945,60.530"
    zone = tmp_path / "z.geojson"
    ring = [[26.9400, 60.5270], [26.9405, 60.5270], [26.9405, 60.5273], [26.9400, 60.5270]]
    zone.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    plain, zoned = (
        grid_summary(load_map(bbox=box)),
        grid_summary(load_map(bbox=box, no_fly=str(zone))),
    )
    assert zoned["buildings"] == plain["buildings"] and zoned["no_fly_zones"] == 1
    assert f"{plain['buildings']} on the grid" in grid_line(zoned)


def test_no_knee_is_marked_when_no_weight_finds_a_path():
    import numpy as np

    from uavpath.pipeline import WeightRun, pareto_rows
    from uavpath.planners import Problem, plan
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    occ = np.zeros((5, 5), bool)
    occ[:, 2] = True  # a wall: start and goal are not joined
    grid = Grid(occ, occ, np.zeros((5, 5)), GeoRef("none", 1.0))
    pb = Problem(grid, (0, 0), (4, 4))
    r = plan(pb, "astar")
    assert r.status.value == "no_path"
    runs = [WeightRun(w, pb, [r], [float("inf")]) for w in (0.0, 1.0)]
    assert not any(row["chosen"] for row in pareto_rows(runs, 0))


def test_a_grid_in_cells_gives_its_lengths_in_cells():
    # A Moving AI map has no georeference: its lengths are cells, and the table said
    # "length m", "clearance m", "smoothed m" (issue 22)
    grid = load_map(BERLIN)
    assert grid.georef.cell_size_m == (1.0, 1.0)  # one cell counts as one unit of length
    run = plan_run(Problem.make(grid), {"astar": {}}, smooth=True)
    head = run.table()[1].split()
    assert head[head.index("length") + 1] == "cells", head
    assert head[head.index("clearance") + 1] == "cells" and "m" not in head, head
    assert head[-2:] == ["smoothed", "cells"], head
    doc = run.to_json()
    assert doc["length_unit"] == "cell" and doc["length_m"] > 0
    # a georeferenced grid keeps its metres
    run = court_run(("astar",))
    assert "length m" in run.table()[1] and run.to_json()["length_unit"] == "m"
