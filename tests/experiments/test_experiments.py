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
        ("[[algorithms]]\nname='ade'\nregions=[1, 'x']", "regions must be a integer"),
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
    assert names == {"table3.md", "table3.csv", "fig7.png", "fig8.png"}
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
