"""Missions written by uavpath, judged as an independent reader would.

For 50 random lon/lat pairs spread over the bundled city, per configuration: plan, write the
mission files the way ``uavpath plan --out`` does, read the ``.waypoints`` back with
pymavlink, fly the legs as straight lines (takeoff and landing included) and measure them
with shapely in UTM against footprints read by ``independent.py``, not by uavpath.
"""

import json

import numpy as np
import pytest

from tests.safety.independent import clearances, read_footprints, read_wpl_legs, summary
from uavpath import load_map, sample_city
from uavpath.cli import main
from uavpath.mission import make_mission, write_mission_files
from uavpath.mission.check import check_mission
from uavpath.planners import plan

CRS = "EPSG:32635"
PAIRS = 50


@pytest.fixture(scope="module")
def footprints():
    return read_footprints(sample_city(), CRS)


def _pairs(grid, n, seed):
    """``n`` random start/goal pairs over the map box whose cells are free and joined."""
    from uavpath.planners.problem import components

    labels = components(grid.occupied)
    w, s, e, n_ = grid.georef.bbox
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        lon, lat = rng.uniform(w, e, 2), rng.uniform(s, n_, 2)
        xs, ys = grid.georef.lonlat_to_cell(lon, lat)
        if not all(grid.in_bounds(int(x), int(y)) for x, y in zip(xs, ys, strict=True)):
            continue
        la, lb = labels[ys[0], xs[0]], labels[ys[1], xs[1]]
        if la == 0 or la != lb or abs(int(xs[0]) - int(xs[1])) + abs(int(ys[0]) - int(ys[1])) < 40:
            continue
        out.append(((int(xs[0]), int(ys[0])), (int(xs[1]), int(ys[1]))))
    return out


@pytest.mark.slow(12)
@pytest.mark.parametrize(
    ("kw", "smooth", "end"),
    [
        ({}, False, "land"),
        ({}, True, "land"),
        ({"cell": "2m", "margin": "3m"}, False, "land"),
        ({"cell": "2m", "margin": "3m"}, True, "none"),
    ],
    ids=["defaults", "smooth", "2m-3m", "2m-3m-smooth"],
)
def test_random_missions_cross_nothing_and_keep_the_margin(tmp_path, footprints, kw, smooth, end):
    grid = load_map(**kw)
    margin = grid.margin_m
    worst = np.inf
    for k, (s, g) in enumerate(_pairs(grid, PAIRS, seed=7)):
        r = plan(grid, s, g, "astar")
        assert r.status.value == "exact"
        m = make_mission(grid, r.path, smooth=smooth, end=end)
        ours = check_mission(grid, m)
        assert ours.safe, ours.message()
        write_mission_files(tmp_path, f"m{k}", m.with_properties(clearance_m=ours.min_clearance_m))
        legs = read_wpl_legs(tmp_path / f"m{k}.waypoints")
        reports = clearances(legs, CRS, footprints)
        su = summary(reports)
        assert su["crossing_legs"] == 0
        assert su["min_clearance_m"] >= margin - 0.01, (k, su)
        # Our own check measures the same legs: it agrees with the independent one.
        assert ours.min_clearance_m == pytest.approx(su["min_clearance_m"], abs=0.01)
        worst = min(worst, su["min_clearance_m"])
    assert np.isfinite(worst)


@pytest.mark.parametrize("end", ["land", "rtl"])
def test_the_cli_writes_only_checked_missions(tmp_path, capsys, footprints, end, city):
    grid = city
    (s, g), *_ = _pairs(grid, 1, seed=11)
    lon, lat = grid.georef.cell_to_lonlat(np.array([s[0], g[0]]), np.array([s[1], g[1]]))
    out = tmp_path / "out"
    code = main(
        [
            "plan",
            "--algorithm",
            "astar",
            "--start-lonlat",
            f"{float(lon[0])!r},{float(lat[0])!r}",
            "--goal-lonlat",
            f"{float(lon[1])!r},{float(lat[1])!r}",
            "--smooth",
            "--end",
            end,
            "--out",
            str(out),
            "--json",
        ]
    )
    doc = json.loads(capsys.readouterr().out)
    legs = read_wpl_legs(out / "astar.waypoints") if (out / "astar.waypoints").exists() else None
    assert code == 0 or end == "rtl"
    if code == 0:
        su = summary(clearances(legs, CRS, footprints))
        assert su["crossing_legs"] == 0 and su["min_clearance_m"] >= 4.99
        assert doc["clearance_m"] == pytest.approx(su["min_clearance_m"], abs=0.01)
        assert doc["mission_check"]["safe"] is True
    else:  # the straight RTL leg home may cross the city: then nothing is written
        assert code == 1 and legs is None and doc["mission_check"]["safe"] is False


def test_the_cli_refuses_a_mission_that_cuts_a_building(tmp_path, capsys, footprints):
    """On the paper's grid (centre rule, 1 cell) some grid-free paths cut real footprints."""
    grid = load_map(cell="1e-4deg", margin=1, raster="centre")
    for s, g in _pairs(grid, 60, seed=5):
        m = make_mission(grid, plan(grid, s, g, "astar").path)
        if not check_mission(grid, m).safe:
            break
    else:
        pytest.fail("no unsafe pair found on the paper's grid")
    out = tmp_path / "out"
    args = ["plan", "--cell", "1e-4deg", "--margin", "1", "--raster", "centre"]
    args += ["--algorithm", "astar", "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}"]
    code = main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1
    assert "mission not written, unsafe: leg" in err and "building w" in err
    assert not list(out.glob("astar.*"))  # no mission file of it, not even a partial one
    assert not list(out.glob(".*.tmp"))
