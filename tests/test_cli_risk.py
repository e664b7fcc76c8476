"""`uavpath plan/grid` with cost layers: the least-risk trade-off, its table, JSON and files."""

import contextlib
import io
import json
import re

import numpy as np
import pytest

from tests.world.test_risk import BOX
from uavpath import load_map
from uavpath.cli import main

ENDS = ["--start-lonlat", "26.9372,60.5262", "--goal-lonlat", "26.9531,60.5338"]


def run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err.strip().splitlines()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """One A* plan over four weights, with its files and JSON."""
    out = tmp_path_factory.mktemp("risk")
    args = ["plan", "--bbox", BOX, "--risk", "urban", "--risk-weight", "0,1,4,16", *ENDS]
    args += ["--algorithm", "astar", "--seed", "3", "--json", "--out", str(out)]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main(args)
    return code, json.loads(buf.getvalue()), out


def test_a_weight_sweep_trades_length_for_risk(sweep):
    code, doc, _ = sweep
    assert code == 0
    rows = doc["pareto"]
    assert [r["weight"] for r in rows] == [0.0, 1.0, 4.0, 16.0]
    assert sum(r["chosen"] for r in rows) == 1 and doc["risk_weight"] in (0.0, 1.0, 4.0, 16.0)
    # For exact least-cost paths, a larger weight never gives more risk (under one layer)
    # nor a shorter path: cost = length + w * risk, so swapping the two optima cannot help.
    risk = [r["risk"] for r in rows]
    steps_len = [r["length_m"] for r in rows]
    assert all(a >= b - 1e-9 for a, b in zip(risk, risk[1:], strict=False)), risk
    assert all(a <= b + 1e-6 for a, b in zip(steps_len, steps_len[1:], strict=False))
    assert risk[0] > risk[-1]  # the layer changes the path on this map
    assert all(r["cost"] >= r["steps"] for r in rows)  # every step costs >= 1


def test_the_sweep_writes_the_chosen_mission_and_a_pareto_figure(sweep):
    code, doc, out = sweep
    assert (out / "pareto.png").stat().st_size > 1000
    manifest = json.loads((out / "run.json").read_text())
    assert len(manifest["pareto"]) == 4 and manifest["risk"]["risk"] == "urban"
    gj = json.loads((out / "astar.geojson").read_text())
    props = gj["features"][0]["properties"]
    assert props["risk_cells"] == pytest.approx(doc["risk"], rel=1e-12)
    assert props["risk_weight"] == doc["risk_weight"]


def test_the_least_risk_mission_is_as_safe_as_the_shortest(sweep):
    # The cost layer changes which path is planned, never what is an obstacle: the flown
    # mission (read back by pymavlink) keeps the margin against footprints read by the
    # independent reader of tests/safety.
    from tests.safety.independent import clearances, read_footprints, read_wpl_legs, summary
    from uavpath import sample_city

    _, _, out = sweep
    crs = "EPSG:32635"
    su = summary(
        clearances(read_wpl_legs(out / "astar.waypoints"), crs, read_footprints(sample_city(), crs))
    )
    assert su["crossing_legs"] == 0 and su["min_clearance_m"] >= 5.0 - 0.01, su


def _sweep_table(capsys, weights: str) -> tuple[list[str], int]:
    """The table of an A* sweep over ``weights`` (exit 0), and the index of its
    "risk weights" line."""
    code, out, _ = run(
        ["plan", "--bbox", BOX, "--risk", "urban", "--risk-weight", weights, *ENDS,
         "--algorithm", "astar", "--seed", "1"],
        capsys,
    )  # fmt: skip
    assert code == 0
    lines = out.splitlines()
    return lines, next(i for i, line in enumerate(lines) if line.startswith("risk weights"))


def test_the_table_shows_risk_and_a_row_per_weight(capsys):
    lines, k = _sweep_table(capsys, "0,8")
    assert "risk" in lines[1]
    assert len([line for line in lines[k + 2 : k + 4] if "A*" in line]) == 2
    assert sum("*" in line.split()[0] for line in lines[k + 2 : k + 4]) == 1


@pytest.mark.parametrize(
    "args, text",
    [
        (["--risk-weight", "1,x"], "--risk-weight must be numbers"),
        (["--risk-weight", "1,-2"], "--risk-weight values must be finite numbers in [0, 1e+06]"),
        (["--risk-weight", "1e20"], "--risk-weight values must be finite numbers in [0, 1e+06]"),
        (["--risk", ""], "--risk must be a preset name or a file path"),
        (["--risk-weight", "1,1"], "lists a weight twice"),
        (["--risk-weight", "2"], "--risk-weight needs a cost layer"),
        (["--risk", "nope"], "--risk 'nope': not a preset"),
        (["--cost-scale", "2"], "--cost-scale needs a cost raster too"),
        (["--cost-raster", "/no/such.tif"], "cost raster not found"),
    ],
)
def test_bad_cost_options_exit_2_with_one_line(args, text, capsys):
    code, _, err = run(["plan", "--bbox", BOX, "--algorithm", "astar", *args], capsys)
    assert code == 2 and text in err[-1], err
    assert not any("Traceback" in e for e in err)


def test_grid_png_and_npz_carry_the_cost_layer(tmp_path, capsys):
    from uavpath.world.grid import Grid

    g, png = tmp_path / "g.npz", tmp_path / "g.png"
    code, _, _ = run(
        ["grid", "--bbox", BOX, "--risk", "urban", "--risk-weight", "2", "--out", str(g),
         "--png", str(png)],
        capsys,
    )  # fmt: skip
    assert code == 0 and png.stat().st_size > 1000
    grid = Grid.load(g)
    base = load_map(bbox=BOX, cell="5m", risk="urban").cost
    assert np.array_equal(grid.cost, 1 + 2 * (base - 1)) and base.max() > 1


@pytest.mark.slow(5)
def test_an_experiment_on_a_cost_layer_runs_and_draws(tmp_path, capsys):
    # a spec's [map] risk key: the runs plan on the layer and fig8 draws it (a stored run
    # has no risk field: the figure must not need one)
    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "risky"\nruns = 1\nseed = 3\n[map]\nbbox = "' + BOX + '"\nrisk = "urban"\n'
        '[[algorithms]]\nname = "astar"\n[[algorithms]]\nname = "ade"\nregions = 3\npop = 6\n'
        "iterations = 2\n"
    )
    code, _, err = run(
        ["experiment", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"], capsys
    )
    assert code == 0, err
    assert (tmp_path / "o" / "fig8.png").stat().st_size > 1000


def test_huge_factors_plan_exactly_and_too_large_ones_are_refused(capsys):
    from uavpath.planners import plan
    from uavpath.world.grid import MAX_COST_FACTOR

    g = load_map(bbox=BOX, cell="5m")
    s, goal = g.nearest_free(10, 10), g.nearest_free(200, 200)
    flat = plan(g, s, goal, "astar")
    big = plan(g.with_cost(np.full(g.shape, MAX_COST_FACTOR)), s, goal, "astar")
    assert big.status.value == "exact" and big.steps == flat.steps  # every path is scaled
    assert big.cost == pytest.approx(flat.cost * MAX_COST_FACTOR, rel=1e-9)
    with pytest.raises(Exception, match="at most 1e"):
        g.with_cost(np.full(g.shape, MAX_COST_FACTOR * 2))
    code, _, err = run(["plan", "--bbox", BOX, "--risk", "urban", "--risk-weight", "1e20"], capsys)
    assert code == 2 and "--risk-weight" in err[-1]


@pytest.mark.slow(6)
def test_a_tie_between_two_weights_goes_to_the_safer_and_files_say_the_weight(tmp_path):
    out = tmp_path / "o"
    args = ["plan", "--bbox", BOX, "--risk", "urban", "--risk-weight", "0,1", *ENDS]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        assert main([*args, "--algorithm", "astar", "--json", "--out", str(out)]) == 0
    doc = json.loads(buf.getvalue())
    assert doc["risk_weight"] == 1.0  # two points are equally near the ideal: the safer
    props = json.loads((out / "astar.geojson").read_text())["features"][0]["properties"]
    assert props["risk_weight"] == 1.0
    assert json.loads((out / "run.json").read_text())["risk"]["risk_weight"] == 1.0


def test_every_risk_says_the_weight_it_is_under(sweep, capsys):
    # The plan's risk is under the chosen weight, the sweep's under weight 1: a risk of 0.00
    # at weight 0 stood beside 344.55 for the same path with nothing to tell them apart.
    # The layer is 1 + w (c - 1), so a path's risk under w is w times its risk under 1: the
    # labels are checked against that, in the JSON, the run.json, the table and the page.
    _, doc, out = sweep
    w = doc["risk_weight"]
    row = next(r for r in doc["pareto"] if r["chosen"])
    assert all(r["risk_weight"] == 1.0 for r in doc["pareto"]) and row["weight"] == w
    assert doc["risk"] == pytest.approx(w * row["risk"], rel=1e-9, abs=1e-9)
    manifest = json.loads((out / "run.json").read_text())
    assert all(r["risk_weight"] == 1.0 for r in manifest["pareto"])
    lines, k = _sweep_table(capsys, "0,4")
    chosen = next(line for line in lines[k + 2 :] if "*" in line.split()[0])
    wc = chosen.split()[0].rstrip("*")
    assert f"risk (w={wc})" in lines[1], lines[1]  # the plan's: the chosen weight's
    assert "risk (w=1)" in lines[k + 1] and "risk under weight 1" not in lines[k], lines[k:]
    html = (out / "report.html").read_text()
    head = re.search(r"<table id='pareto'><tr>(.*?)</tr>", html)[1]
    assert "<th>risk (w=1)</th>" in head and "<th>cost (row's w)</th>" in head, head


def test_one_weight_labels_its_risk_and_json_says_it(capsys):
    code, text, _ = run(
        ["plan", "--bbox", BOX, "--risk", "urban", "--risk-weight", "4", *ENDS,
         "--algorithm", "astar", "--seed", "1"],
        capsys,
    )  # fmt: skip
    assert code == 0 and "risk (w=4)" in text.splitlines()[1], text
    code, text, _ = run(
        ["plan", "--bbox", BOX, "--risk", "urban", *ENDS, "--algorithm", "astar", "--json"],
        capsys,
    )
    doc = json.loads(text)
    assert code == 0 and doc["risk_weight"] == 1.0 and doc["risk"] > 0, doc
