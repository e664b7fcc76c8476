"""Experiments: spec validation, statistics, resume after SIGKILL, executors, tuning."""

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from uavpath.errors import UavpathError
from uavpath.experiments.report import table, write_report
from uavpath.experiments.runner import dask_executor, local_executor, run_experiment
from uavpath.experiments.spec import load_spec, parse_spec, run_seeds
from uavpath.experiments.store import DatabaseMismatch, Store

SMALL = """
name = "small"
runs = 3
seed = 11
[map]
cell = "1e-4deg"
margin = 1
[[algorithms]]
name = "astar"
[[algorithms]]
name = "ade"
regions = [2, 5]
pop = 8
iterations = 4
"""


def write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def deterministic(rows):
    keep = (
        "config_key",
        "scenario",
        "run",
        "seed",
        "status",
        "cost",
        "steps",
        "length_m",
        "evaluations",
        "generations",
        "path",
    )
    return sorted(tuple(r[k] for k in keep) for r in rows)


def run_small(tmp_path, executor, threads=1, db="r.sqlite", text=SMALL):
    spec = load_spec(write(tmp_path, text))
    with Store(tmp_path / db) as store:
        ran, skipped = run_experiment(spec, store, executor, threads=threads)
        rows = store.rows(spec.hash)
    return spec, rows, ran, skipped


# ---- spec ------------------------------------------------------------------------------


def test_expansion_seeds_and_labels(tmp_path):
    spec = load_spec(write(tmp_path, SMALL))
    assert [c.algorithm for c in spec.configs] == ["astar", "ade", "ade"]
    assert sorted(spec.labels().values()) == ["A*", "ADE (D=2)", "ADE (D=5)"]
    seeds = run_seeds(11, 3)
    assert seeds == run_seeds(11, 3) and len(set(seeds)) == 3
    assert run_seeds(11, 5)[:3] == seeds  # more runs later: the first ones keep their seeds
    more = load_spec(write(tmp_path, SMALL.replace("runs = 3", "runs = 7"), "more.toml"))
    assert more.hash == spec.hash  # so raising runs resumes the same experiment


@pytest.mark.parametrize(
    "text, match",
    [
        ("runs = 2\nfoo = 1\n[[algorithms]]\nname='astar'", "unknown key 'foo'"),
        ("runs = 'many'\n[[algorithms]]\nname='astar'", "runs must be an integer"),
        ("[[algorithms]]\nname='rrt'", "name must be one of astar, de, ade"),
        ("[[algorithms]]\nname='ade'\nregion=3", "unknown key 'region'; allowed keys: CR, F"),
        ("[[algorithms]]\nname='ade'\nregions=[1, 'x']", "regions must be an integer"),
        ("[[algorithms]]\nname='ade'\nregions=0", "regions \\(D\\) must be an integer in"),
        ("[[algorithms]]\nname='de'\nF=3.0", "F must be in \\(0, 2\\]"),
        ("[[algorithms]]\nname='de'\nCR=[0.5, 1.5]", "CR must be in \\[0, 1\\]"),
        ("[[algorithms]]\nname='de'\npop=3", "NP"),
        ("[[algorithms]]\nname='de'\nstrategy='DE/x/1'", "unknown DE strategy"),
        ("[map]\ncolour='red'\n[[algorithms]]\nname='astar'", "map: unknown key 'colour'"),
        ("[[scenarios]]\nstart=[1]\n[[algorithms]]\nname='astar'", "start must be"),
        ("[[scenarios]]\nwhere='x'\n[[algorithms]]\nname='astar'", "unknown key 'where'"),
        ("runs = 2", "algorithms must be a non-empty array"),
        ("this is = not toml [", "not valid TOML"),
    ],
)
def test_bad_specs_name_the_key(tmp_path, text, match):
    with pytest.raises(UavpathError, match=match):
        load_spec(write(tmp_path, text))


def test_start_in_a_building_is_a_spec_error(tmp_path):
    from uavpath import load_map

    g = load_map(cell="1e-4deg")
    y, x = np.argwhere(g.buildings)[10]
    text = SMALL + f"\n[[scenarios]]\nname='bad'\nstart=[{x}, {y}]\ngoal='paper'\n"
    spec = load_spec(write(tmp_path, text))
    with Store(tmp_path / "r.sqlite") as store, pytest.raises(UavpathError, match="inside"):
        run_experiment(spec, store, local_executor(1)[0])


def test_paper_spec_is_the_papers_protocol():
    from pathlib import Path

    spec = load_spec(Path(__file__).resolve().parents[2] / "experiments" / "paper.toml")
    assert spec.runs == 20
    ade = [c for c in spec.configs if c.algorithm == "ade"]
    assert [c.params["regions"] for c in ade] == list(range(1, 10))
    for c in spec.configs:
        if c.algorithm != "astar":
            p = c.params
            assert (p["pop"], p["F"], p["CR"], p["strategy"], p["iterations"]) == (
                80,
                1.0,
                0.2,
                "rand1bin",
                100,
            )
    assert spec.map == {"cell": "1e-4deg", "margin": 1, "raster": "centre"}


# ---- runs, statistics, resume ------------------------------------------------------------


@pytest.mark.slow(8)
def test_table_statistics_match_the_rows(tmp_path):
    ex, threads = local_executor(1)
    with ex:
        spec, rows, ran, skipped = run_small(tmp_path, ex)
    assert (ran, skipped) == (9, 0) and len(rows) == 9
    stats = {s.label: s for s in table(rows)}
    for label, st in stats.items():
        rs = [r for r in rows if r["label"] == label and r["status"] == "exact"]
        cost = np.array([r["cost"] for r in rs])
        assert st.runs == 3 and st.feasible == len(rs)
        assert st.mean_cost == pytest.approx(cost.mean())
        assert st.sd_cost == pytest.approx(cost.std(ddof=1))
        assert st.best_cost == pytest.approx(cost.min())
        secs = np.array([r["seconds"] for r in rows if r["label"] == label])
        assert st.sd_seconds == pytest.approx(secs.std(ddof=1))
    # A* rows carry no DE seed effect: all equal
    assert stats["A*"].sd_cost == 0.0
    files = write_report(Store(tmp_path / "r.sqlite"), tmp_path / "out")
    names = {f.name for f in files}
    assert names == {"table3.md", "table3.csv", "fig7.png", "fig8.png", "report.json"}
    md = (tmp_path / "out" / "table3.md").read_text()
    assert "ADE (D=5)" in md and "3/3" in md
    csv = (tmp_path / "out" / "table3.csv").read_text().splitlines()
    assert len(csv) == 4 and csv[0].startswith("scenario,algorithm,label")


def test_rerun_skips_done_runs_and_refuses_another_spec(tmp_path):
    ex, _ = local_executor(1)
    with ex:
        spec, rows, ran, _ = run_small(tmp_path, ex)
        _, rows2, ran2, skipped2 = run_small(tmp_path, ex)
        assert (ran2, skipped2) == (0, 9) and len(rows2) == 9
        other = SMALL.replace("seed = 11", "seed = 12")
        with pytest.raises(DatabaseMismatch, match="another spec"):
            run_small(tmp_path, ex, text=other)
        spec3 = load_spec(write(tmp_path, other, "other.toml"))
        with Store(tmp_path / "r.sqlite") as store:
            run_experiment(spec3, store, ex, force=True)
            assert len(store.specs()) == 2


@pytest.mark.slow(21)
def test_sigkill_mid_way_then_resume_gives_the_same_rows(tmp_path):
    # heavy enough (about 20 ADE runs of 0.1 s or more) that the kill lands mid-way
    text = (
        SMALL.replace("runs = 3", "runs = 10")
        .replace("iterations = 4", "iterations = 60")
        .replace("pop = 8", "pop = 24")
    )
    spec_path = write(tmp_path, text)
    db = tmp_path / "killed.sqlite"
    cmd = [
        sys.executable,
        "-m",
        "uavpath.cli",
        "experiment",
        str(spec_path),
        "--out",
        str(tmp_path / "k"),
        "--db",
        str(db),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    n = 0
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
        if db.exists():
            try:
                with sqlite3.connect(db) as c:
                    n = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            except sqlite3.OperationalError:
                n = 0
            if n >= 4:
                break
    assert proc.poll() is None, "the experiment ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with sqlite3.connect(db) as c:
        partial = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    assert 4 <= partial < 30
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    spec = load_spec(spec_path)
    with Store(db) as store:
        resumed = store.rows(spec.hash)
    ex, _ = local_executor(1)
    with ex, Store(tmp_path / "clean.sqlite") as store:
        run_experiment(spec, store, ex)
        clean = store.rows(spec.hash)
    assert len(resumed) == len(clean) == 30
    assert len({(r["config_key"], r["run"]) for r in resumed}) == 30  # no duplicate row
    assert deterministic(resumed) == deterministic(clean)
    a, b = table(resumed), table(clean)
    for x, y in zip(a, b, strict=True):
        assert (x.label, x.best_cost, x.mean_cost, x.sd_cost, x.best_steps) == (
            y.label,
            y.best_cost,
            y.mean_cost,
            y.sd_cost,
            y.best_steps,
        )


# ---- the store ------------------------------------------------------------------------


def test_store_grid_reads_back_the_registered_grid(tmp_path, data_dir):
    from uavpath import load_map

    g = load_map(data_dir / "courtyard.osm", cell="1m", margin="3m")
    with Store(tmp_path / "r.sqlite") as store:
        store.register("abc", {"name": "x"}, {}, g, force=False)
    with Store(tmp_path / "r.sqlite") as store:  # a fresh connection: only the file is left
        back = store.grid("abc")
    assert np.array_equal(back.occupied, g.occupied)
    assert np.array_equal(back.buildings, g.buildings)
    assert np.array_equal(back.clearance, g.clearance)
    assert back.georef == g.georef and back.georef.kind == "metric"
    assert (back.margin_cells, back.margin_m) == (g.margin_cells, g.margin_m) == (3.0, 3.0)
    assert len(back.obstacles) == len(g.obstacles) == 3


def test_store_grid_reads_a_database_of_the_older_layout(tmp_path, city_deg):
    # Databases written before the store used Grid.save hold only occupied, buildings and
    # the georeference: they must still give their grid (clearance rebuilt, in cells).
    import io

    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        occupied=city_deg.occupied,
        buildings=city_deg.buildings,
        georef=np.array(json.dumps(city_deg.georef.to_dict())),
    )
    with Store(tmp_path / "old.sqlite") as store, store.conn:
        store.conn.execute(
            "INSERT INTO meta VALUES (?, ?, ?, ?, ?)",
            ("old", "{}", "{}", buf.getvalue(), "2024-01-01T00:00:00+00:00"),
        )
    with Store(tmp_path / "old.sqlite") as store:
        back = store.grid("old")
    assert np.array_equal(back.occupied, city_deg.occupied)
    assert np.array_equal(back.buildings, city_deg.buildings)
    assert back.georef == city_deg.georef
    # a building cell is at distance 0, its free 4-neighbour at distance 1 (cells)
    y, x = np.argwhere(city_deg.buildings & ~np.roll(city_deg.buildings, -1, axis=1))[0]
    assert back.clearance[y, x] == 0.0 and back.clearance[y, x + 1] == 1.0


def test_store_without_a_grid_or_with_a_broken_one_says_so(tmp_path):
    from uavpath.errors import MapError

    with Store(tmp_path / "r.sqlite") as store:
        store.register("none", {}, {}, None, force=False)
        with pytest.raises(UavpathError, match="stores no grid for spec none"):
            store.grid("none")
        with store.conn:
            store.conn.execute("UPDATE meta SET grid = ? WHERE spec_hash = 'none'", (b"junk",))
        with pytest.raises(MapError, match="r.sqlite, spec none: cannot read grid data"):
            store.grid("none")


def test_database_mismatch_names_the_problem_not_the_cli(tmp_path):
    import pickle

    from uavpath import errors
    from uavpath.experiments import store as store_module

    assert store_module.DatabaseMismatch is errors.DatabaseMismatch  # still importable there
    with Store(tmp_path / "r.sqlite") as store:
        store.register("first", {}, {}, None, force=False)
        with pytest.raises(errors.DatabaseMismatch) as e:
            store.register("second", {}, {}, None, force=False)
        assert str(e.value) == f"{tmp_path / 'r.sqlite'} holds runs of another spec (first)"
        assert "--" not in str(e.value)  # the CLI, not the library, names its flags
        assert (e.value.path, e.value.other) == (str(tmp_path / "r.sqlite"), "first")
        again = pickle.loads(pickle.dumps(e.value))  # it may cross a process boundary
        assert (str(again), again.other) == (str(e.value), "first")
        store.register("second", {}, {}, None, force=True)
        assert store.specs() == ["first", "second"]


# ---- start_lonlat in specs ---------------------------------------------------------------


def _lonlat_spec(**ends):
    scenario = {"name": "ll", **ends}
    return parse_spec({"scenarios": [scenario], "algorithms": [{"name": "astar"}]})


def test_start_lonlat_is_parsed_and_changes_the_spec_hash():
    spec = _lonlat_spec(start_lonlat=[26.94, 60.53], goal="paper")
    (sc,) = spec.scenarios
    assert sc.start_lonlat == (26.94, 60.53) and sc.start is None and sc.goal == "paper"
    other = _lonlat_spec(start_lonlat=[26.94, 60.531], goal="paper")
    assert other.hash != spec.hash  # another start is another experiment


@pytest.mark.parametrize(
    "ends, match",
    [
        ({"start": [1, 2], "start_lonlat": [26.94, 60.53]}, "give start or start_lonlat"),
        ({"goal_lonlat": [26.94]}, r"goal_lonlat must be \[a, b\]"),
        ({"start_lonlat": ["26.94", 60.53]}, r"start_lonlat must be \[a, b\]"),
        ({"start_lonlat": [True, 60.53]}, r"start_lonlat must be \[a, b\]"),
    ],
)
def test_bad_lonlat_in_a_spec_names_the_key(ends, match):
    with pytest.raises(UavpathError, match=match):
        _lonlat_spec(**ends)


def test_start_lonlat_resolves_to_the_cell_that_contains_it(city_deg, city_endpoints):
    from uavpath.experiments.runner import resolve_scenarios

    # city_deg is the paper's grid: cell (x, y) spans lon [26.93 + x c, 26.93 + (x + 1) c)
    # and lat [60.52 + y c, ...) with c = 1e-4 deg. Points 0.8 and 0.3 of a cell into their
    # cells: rounding to the nearest cell centre would pick a neighbour.
    (sx, sy), (gx, gy) = city_endpoints
    c = 1e-4
    start = [26.93 + (sx + 0.8) * c, 60.52 + (sy + 0.3) * c]
    goal = [26.93 + (gx + 0.3) * c, 60.52 + (gy + 0.8) * c]
    spec = _lonlat_spec(start_lonlat=start, goal_lonlat=goal)
    assert resolve_scenarios(spec, city_deg) == {"ll": ((sx, sy), (gx, gy))}


def test_start_lonlat_on_a_building_or_a_bare_grid_is_a_spec_error(city_deg):
    from uavpath.experiments.runner import resolve_scenarios
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    y, x = np.argwhere(city_deg.buildings)[0]
    lonlat = [26.93 + (x + 0.5) * 1e-4, 60.52 + (y + 0.5) * 1e-4]
    spec = _lonlat_spec(start_lonlat=lonlat, goal="paper")
    with pytest.raises(UavpathError, match=f"scenario ll: start \\({x}, {y}\\) is inside"):
        resolve_scenarios(spec, city_deg)
    b = np.zeros((10, 10), bool)
    bare = Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))
    with pytest.raises(UavpathError, match="start_lonlat needs a georeferenced map"):
        resolve_scenarios(spec, bare)


@pytest.mark.slow(32)
def test_one_worker_two_workers_and_a_dask_cluster_give_identical_rows(tmp_path):
    from distributed import LocalCluster

    ex1, t1 = local_executor(1)
    with ex1:
        _, rows1, _, _ = run_small(tmp_path, ex1, t1, db="one.sqlite")
    ex2, t2 = local_executor(2)
    with ex2:
        _, rows2, _, _ = run_small(tmp_path, ex2, t2, db="two.sqlite")
    with LocalCluster(
        n_workers=1, threads_per_worker=2, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        ex3, client = dask_executor(cluster.scheduler_address)
        try:
            _, rows3, _, _ = run_small(tmp_path, ex3, 1, db="dask.sqlite")
        finally:
            client.close()
    assert deterministic(rows1) == deterministic(rows2) == deterministic(rows3)
    assert len(rows1) == 9


def test_unreachable_scheduler_fails_fast():
    t0 = time.perf_counter()
    with pytest.raises(UavpathError, match="cannot reach the Dask scheduler"):
        dask_executor("tcp://127.0.0.1:9", timeout=2)
    assert time.perf_counter() - t0 < 15


def test_report_cli_rebuilds_from_the_database_alone(tmp_path):
    from uavpath.cli import main

    ex, _ = local_executor(1)
    with ex:
        run_small(tmp_path, ex)
    (tmp_path / "spec.toml").unlink()  # nothing but the database is left
    assert main(["report", "--db", str(tmp_path / "r.sqlite"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "fig8.png").stat().st_size > 0
    assert main(["report", "--db", str(tmp_path / "nope.sqlite")]) == 2


# ---- tuning ---------------------------------------------------------------------------

TUNE = """
name = "tune"
runs = 6
seed = 3
[map]
cell = "1e-4deg"
margin = 1
raster = "centre"
[[algorithms]]
name = "ade"
regions = [1, 9]
iterations = 3
"""


@pytest.mark.slow(8)
def test_tune_finds_a_configuration_resumes_and_prunes(tmp_path):
    from uavpath.experiments.tune import read_params, tune

    spec = parse_spec(__import__("tomllib").loads(TUNE))
    storage = f"sqlite:///{tmp_path / 'study.sqlite'}"
    good = {"pop": 10, "F": 0.5, "CR": 0.5, "strategy": 1, "regions": 1}  # plain A*: optimal
    bad = {"pop": 5, "F": 2.0, "CR": 0.1, "strategy": 2, "regions": 9}  # 9 regions, 3 gens
    rep = tune(spec, 2, storage=storage, initial=[good, bad])
    assert rep.complete + rep.pruned == 2 and rep.pruned >= 1  # the bad one was raced out
    assert rep.best_params["regions"] == 1 and rep.best_value == pytest.approx(1.0)
    rep2 = tune(spec, 4, storage=storage)
    assert rep2.complete + rep2.pruned == 4 and rep2.trials == 4  # resumed, 2 more trials
    frag = tmp_path / "best.toml"
    frag.write_text(rep2.toml())
    name, params = read_params(frag)
    assert name == "ade" and params["regions"] == 1 and params["iterations"] == 3
    parse_spec({"algorithms": [{"name": name, **params}]})  # experiment accepts it


def test_plan_accepts_the_tuned_fragment(tmp_path, capsys):
    from uavpath.cli import main

    frag = tmp_path / "best.toml"
    frag.write_text(
        '[[algorithms]]\nname = "ade"\npop = 9\nF = 0.7\nCR = 0.3\n'
        'strategy = "DE/best/1"\nregions = 3\niterations = 4\n'
    )
    assert main(["plan", "--cell", "1e-4deg", "--params", str(frag), "--seed", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["algorithm"] == "ade" and d["params"]["pop"] == 9
    assert d["params"]["strategy"] == "best1bin" and d["params"]["regions"] == 3
    assert math.isfinite(d["cost"])
