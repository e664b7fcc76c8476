"""Experiments under faults: damaged databases, kills, two processes on one database, bad
scheduler addresses and a Dask cluster of separate processes, all through the CLI."""

import os
import random
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uavpath.cli import main
from uavpath.experiments.report import table
from uavpath.experiments.runner import LocalPool, local_executor, run_experiment, shutdown
from uavpath.experiments.spec import load_spec
from uavpath.experiments.store import Store

from .test_experiments import SMALL, deterministic, write

CLI = [sys.executable, "-m", "uavpath.cli"]

# ADE runs of half a minute: a kill lands while every worker is in the middle of one
LONG = (
    SMALL.replace("runs = 3", "runs = 2")
    .replace("regions = [2, 5]", "regions = [2]")
    .replace("iterations = 4", "iterations = 20000")
    .replace("pop = 8", "pop = 80")
)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The SMALL spec run once in this process: (spec path, database, its rows)."""
    d = tmp_path_factory.mktemp("small")
    spec_path = d / "spec.toml"
    spec_path.write_text(SMALL)
    spec = load_spec(spec_path)
    ex, threads = local_executor(1)
    with ex, Store(d / "r.sqlite") as store:
        run_experiment(spec, store, ex, threads=threads)
        rows = store.rows(spec.hash)
    return spec_path, d / "r.sqlite", rows


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def _descendants(pid: int) -> set[int]:
    children = set()
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None and int(st[1]) == pid:
            children.add(int(d))
    return children.union(*(_descendants(c) for c in children))


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"  # a zombie nobody reaped has died all the same


# ---- report on damaged and foreign files -------------------------------------------------


def _corrupt_pages(db: Path) -> None:
    rnd = random.Random(0)
    size = db.stat().st_size
    with db.open("r+b") as f:
        for page in range(1, size // 4096):  # every page but the header's
            f.seek(page * 4096)
            f.write(rnd.randbytes(100))


def _update(sql: str, *params):
    def change(db: Path) -> None:
        with sqlite3.connect(db) as c:
            c.execute(sql, params)
        c.close()

    return change


def _foreign(db: Path) -> None:
    db.unlink()
    with sqlite3.connect(db) as c:
        c.execute("CREATE TABLE t (x)")
    c.close()


FEASIBLE = "(SELECT MIN(rowid) FROM runs WHERE status = 'exact')"


@pytest.mark.parametrize(
    "damage, cause",
    [
        (_corrupt_pages, "is damaged: database disk image is malformed"),
        (_update("UPDATE meta SET grid = ?", b"PK\x03\x04 not a zip"), "cannot read grid data"),
        (_update("UPDATE meta SET grid = 'text'"), "its grid is str"),
        (_update(f"UPDATE runs SET params = '{{x' WHERE rowid = {FEASIBLE}"), "params is not"),
        (_update(f"UPDATE runs SET path = '[[1,' WHERE rowid = {FEASIBLE}"), "path is not"),
        (_update("UPDATE meta SET labels = 'x'"), "labels is not valid JSON"),
        (_update(f"UPDATE runs SET cost = NULL WHERE rowid = {FEASIBLE}"), "cost is NULL"),
        # issue 22: impossible rows were accepted into the tables
        (_update(f"UPDATE runs SET steps = -3 WHERE rowid = {FEASIBLE}"), "steps is -3, below 0"),
        (_update("UPDATE runs SET seconds = -0.5 WHERE rowid = 1"), "seconds is -0.5, below 0"),
        (_update(f"UPDATE runs SET cost = -1.0 WHERE rowid = {FEASIBLE}"), "cost is -1.0, below"),
        (_update("UPDATE runs SET length_m = -2.0 WHERE rowid = 1"), "length_m is -2.0, below"),
        (_update(f"UPDATE runs SET cost = 'NaN' WHERE rowid = {FEASIBLE}"), "cost is 'NaN', not"),
        (_update("UPDATE runs SET seconds = 9e999 WHERE rowid = 1"), "seconds is inf, not"),
        (_update(f"UPDATE runs SET steps = 2.5 WHERE rowid = {FEASIBLE}"), "not a whole number"),
        (_foreign, "is not a uavpath results database: it has no table meta"),
        (lambda db: db.write_bytes(b""), "is not a uavpath results database"),
        (lambda db: db.write_bytes(b"hello " * 1000), "is not a uavpath results database"),
    ],
    ids=[
        "corrupted-page",
        "bad-grid-blob",
        "grid-not-a-blob",
        "bad-params-json",
        "bad-path-json",
        "bad-labels-json",
        "null-cost",
        "negative-steps",
        "negative-seconds",
        "negative-cost",
        "negative-length",
        "nan-cost",
        "infinite-seconds",
        "fractional-steps",
        "foreign-sqlite",
        "empty-file",
        "not-sqlite",
    ],
)
def test_report_on_a_bad_database_is_one_line_and_writes_nothing(
    small, tmp_path, capsys, damage, cause
):
    db = tmp_path / "bad.sqlite"
    shutil.copy(small[1], db)
    damage(db)
    before = db.read_bytes()
    out = tmp_path / "out"
    assert main(["report", "--db", str(db), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"uavpath: error: {db}"), err
    assert cause in err and "Traceback" not in err
    if "below 0" in cause:  # the row is named
        assert ": run " in err and " in scenario " in err
    assert not out.exists()  # nothing written, not even an empty table
    assert db.read_bytes() == before  # read-only: no table made in a foreign or empty file


def test_report_of_an_unknown_spec_hash_touches_nothing(small, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "table3.md").write_text("the previous table\n")
    assert main(["report", "--db", str(small[1]), "--out", str(out), "--spec-hash", "typo"]) == 2
    err = capsys.readouterr().err
    assert "has no spec typo (it holds: " in err and err.count("\n") == 1
    assert [p.name for p in out.iterdir()] == ["table3.md"]
    assert (out / "table3.md").read_text() == "the previous table\n"


def test_report_of_a_locked_database_says_it_is_locked(small, tmp_path, capsys, monkeypatch):
    from uavpath.experiments import report

    monkeypatch.setattr(report, "LOCK_TIMEOUT", 0.2)
    db = tmp_path / "locked.sqlite"
    shutil.copy(small[1], db)
    holder = sqlite3.connect(db, isolation_level=None)
    try:
        holder.execute("BEGIN EXCLUSIVE")  # as a writer in the middle of its commit
        code = main(["report", "--db", str(db), "--out", str(tmp_path / "out")])
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert code == 3, err  # the system, not the input: the same command works later
    assert "database is locked" in err and "not a uavpath results database" not in err
    assert err.count("\n") == 1 and str(db) in err


# ---- kills -------------------------------------------------------------------------------


@pytest.mark.slow(7)
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_killed_experiment_leaves_no_process_behind(tmp_path, sig):
    spec = tmp_path / "spec.toml"
    spec.write_text(LONG)
    cmd = [*CLI, "experiment", str(spec), "--out", str(tmp_path / "o"), "--workers", "2"]
    # pipes, as a caller that waits for the output would hold: an orphan keeps them open
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and len(kids) < 3:
            kids |= _descendants(proc.pid)  # two workers and the resource tracker
            time.sleep(0.05)
        time.sleep(1.0)  # the workers are importing or running by now
        kids |= _descendants(proc.pid)
        assert proc.poll() is None and len(kids) >= 3, "the experiment ended too early"
        proc.send_signal(sig)
        t0 = time.monotonic()
        # hangs while an orphan holds the pipes; SIGTERM must not wait for the runs either
        _, err = proc.communicate(timeout=20)
        took = time.monotonic() - t0
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        left = [k for k in kids if _alive(k)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in kids:  # whatever happened, leave nothing to the next test
            if _alive(k):
                os.kill(k, signal.SIGKILL)
    assert not left, f"processes left after {sig.name}: {left}"
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and took < 10  # not after the runs in flight (30 s)
        assert err.decode().strip() == "uavpath: interrupted"


def test_a_local_pool_knows_its_workers_and_stops_them_at_once():
    # without reaching into ProcessPoolExecutor's private _processes / _max_workers
    pool, threads = local_executor(2)
    assert isinstance(pool, LocalPool) and pool.workers == 2 and threads >= 1
    futures = [pool.submit(time.sleep, 60) for _ in range(2)]
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not all(f.running() for f in futures):
        time.sleep(0.05)
    procs = pool.processes()
    assert len(procs) == 2 and all(p.is_alive() for p in procs)
    t0 = time.monotonic()
    shutdown(pool, now=True)
    assert time.monotonic() - t0 < 10  # not after the 60 s sleeps
    assert not any(p.is_alive() for p in procs) and pool.processes() == []


def test_an_interrupted_experiment_stops_its_pool_without_a_thread_error(tmp_path, monkeypatch):
    # Runs queued behind the workers when the run is interrupted: cancelling them from
    # this thread raced with the pool's manager thread, which fails every queued run when
    # a worker dies ("InvalidStateError: CANCELLED" on stderr, and its clean-up never ran).
    import threading

    from uavpath.experiments import runner

    errors = []
    monkeypatch.setattr(threading, "excepthook", lambda a: errors.append(a.exc_value))
    monkeypatch.setattr(runner, "HEARTBEAT_SECONDS", 0.5)
    spec = load_spec(write(tmp_path, LONG.replace("runs = 2", "runs = 8")))

    def stop(done, total):
        raise KeyboardInterrupt

    pool, threads = local_executor(2)
    with Store(tmp_path / "r.sqlite") as store:
        try:
            run_experiment(spec, store, pool, threads=threads, progress=stop, window=12)
        except KeyboardInterrupt:
            procs = pool.processes()
            # A worker dies first (a kill sent to the whole process group, say): the pool
            # fails its runs as broken while this thread has not stopped it yet.
            os.kill(procs[0].pid, signal.SIGKILL)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and any(
                type(t).__name__ == "_ExecutorManagerThread" for t in threading.enumerate()
            ):
                time.sleep(0.05)
            shutdown(pool, now=True)
        else:
            pytest.fail("the progress callback's interrupt was lost")
    assert len(procs) == 2 and not any(p.is_alive() for p in procs)
    assert errors == []


# ---- two processes on one database ------------------------------------------------------


@pytest.mark.slow(19)
def test_two_experiments_at_once_split_the_runs(tmp_path):
    text = SMALL.replace("runs = 3", "runs = 4").replace("iterations = 4", "iterations = 8")
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(text)
    out = tmp_path / "o"
    cmd = [*CLI, "experiment", str(spec_path), "--out", str(out), "--workers", "1"]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (_, e) in zip(procs, outs, strict=True):
        assert p.returncode == 0 and "Traceback" not in e, e
    ran = [int(re.search(r": (\d+) runs now, (\d+) done before", o).group(1)) for o, _ in outs]
    spec = load_spec(spec_path)
    with sqlite3.connect(out / "results.sqlite") as c:
        keys = c.execute("SELECT config_key, scenario, run FROM runs").fetchall()
        claims = c.execute("SELECT COUNT(*) FROM claims").fetchone()[0]
    c.close()
    total = len(spec.configs) * spec.runs
    assert len(keys) == len(set(keys)) == total  # every run once
    assert sum(ran) == total, outs  # and each counted by the one that ran it
    assert claims == 0


def test_claims_are_exclusive_until_their_claimer_dies_or_goes_quiet(tmp_path):
    from uavpath.experiments import store as store_module

    keys = [("c", "s", r) for r in range(4)]
    with Store(tmp_path / "r.sqlite") as a, Store(tmp_path / "r.sqlite") as b:
        assert a.claim("h", keys, 2) == (keys[:2], set())
        assert b.claim("h", keys, 5) == (keys[2:], set())  # a is alive: its two stay its own
        row = dict(spec_hash="h", config_key="c", scenario="s", run=0, label="x", seed=1)
        row.update(algorithm="astar", params="{}", status="exact", seconds=0.0, finished="now")
        assert a.add(row) and not b.add(row)  # stored once: the second is told so
        # a's claim on run 1 looks like one of a process of this host that has died
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        with a.conn:
            a.conn.execute("UPDATE claims SET pid = ? WHERE run = 1", (dead.pid,))
        assert b.claim("h", keys, 5) == ([keys[1]], {keys[0]})  # taken over; run 0 is done
        # b's claims, refreshed long ago by another host, are stale too
        with b.conn:
            b.conn.execute(
                "UPDATE claims SET host = 'elsewhere', heartbeat = ?",
                (time.time() - store_module.STALE_SECONDS - 1,),
            )
        with Store(tmp_path / "r.sqlite") as c:
            assert c.claim("h", keys, 5) == (keys[1:], {keys[0]})
        b.heartbeat()  # b's rows are c's now: b refreshes nothing of them
        a.release()
        rows = a.conn.execute("SELECT run, host FROM claims ORDER BY run").fetchall()
        assert [r for r, _ in rows] == [1, 2, 3] and {h for _, h in rows} != {"elsewhere"}


# ---- Dask --------------------------------------------------------------------------------


@pytest.mark.parametrize("address", ["foo", "tls://127.0.0.1:9"])
def test_a_bad_scheduler_is_one_line_and_quick(small, address):
    pytest.importorskip("distributed", reason="--scheduler needs dask.distributed")
    t0 = time.monotonic()
    r = subprocess.run(
        [*CLI, "experiment", str(small[0]), "--scheduler", address, "--out", "unused"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert time.monotonic() - t0 < 8  # the connect timeout is 5 s; Client.__del__ took 10 more
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("uavpath: error: ") and address in r.stderr
    assert "Traceback" not in r.stderr and "__del__" not in r.stderr


def _stop(procs) -> None:
    for p in procs:  # each in a session of its own: the group holds its nannies' workers
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.slow(31)
def test_the_cli_on_a_cluster_of_separate_processes(small, tmp_path):
    distributed = pytest.importorskip(
        "distributed", reason="the cluster test needs dask.distributed (uavpath[experiments])"
    )
    dask = Path(sys.executable).parent / "dask"
    if not dask.exists():
        pytest.skip(f"no dask command beside {sys.executable}")
    sched_file = tmp_path / "scheduler.json"
    common = ["--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)]
    log = (tmp_path / "cluster.log").open("w")
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", *common],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )
        procs.append(
            subprocess.Popen(
                [str(dask), "worker", "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1"]
                + ["--local-directory", str(tmp_path / "dask"), *common],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )
        deadline = time.monotonic() + 30
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        with distributed.Client(scheduler_file=str(sched_file), timeout="20s") as client:
            client.wait_for_workers(2, timeout=30)
            address = client.scheduler.address
        out = tmp_path / "o"
        r = subprocess.run(
            [*CLI, "experiment", str(small[0]), "--scheduler", address, "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        _stop(procs)
        log.close()
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    spec = load_spec(small[0])
    with Store(out / "results.sqlite", readonly=True) as store:
        rows = store.rows(spec.hash)
    assert deterministic(rows) == deterministic(small[2])
    cluster = {(s.scenario, s.label): s for s in table(rows)}
    local = {(s.scenario, s.label): s for s in table(small[2])}
    assert cluster.keys() == local.keys()
    fields = ("runs", "feasible", "best_steps", "mean_steps", "sd_steps", "best_cost")
    fields += ("mean_cost", "sd_cost")
    for k, s in local.items():  # the same table, times aside (NaN SDs compare equal here)
        np.testing.assert_equal(
            [getattr(cluster[k], f) for f in fields], [getattr(s, f) for f in fields]
        )
    assert len((out / "table3.csv").read_text().splitlines()) == 1 + len(local)


# ---- the report's files as one set, with a manifest (issue 22) ----------------------------


@pytest.mark.slow(12)
def test_a_report_folder_has_a_manifest_and_refuses_files_no_report_wrote(small, tmp_path, capsys):
    # issue 22: experiment folders had no manifest, so a user's table3.md was overwritten
    import hashlib
    import json

    out = tmp_path / "out"
    assert main(["report", "--db", str(small[1]), "--out", str(out)]) == 0
    doc = json.loads((out / "report.json").read_text())
    assert set(doc["files"]) == {"table3.md", "table3.csv", "fig7.png", "fig8.png"}
    for name, entry in doc["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == entry["sha256"]
    assert main(["report", "--db", str(small[1]), "--out", str(out)]) == 0  # its own: replaced
    capsys.readouterr()
    (out / "table3.md").write_text("edited by hand\n")
    code = main(["report", "--db", str(small[1]), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"uavpath: error: {out / 'table3.md'}: changed since")
    assert err.count("\n") == 1 and (out / "table3.md").read_text() == "edited by hand\n"


def test_an_experiment_refuses_a_users_table_before_any_run(small, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "fig8.png").write_text("the user's own")
    code = main(["experiment", str(small[0]), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"uavpath: error: {out / 'fig8.png'}: in the way: no earlier")
    assert os.listdir(out) == ["fig8.png"]  # no database made, no run done


@pytest.mark.slow(7)
def test_a_report_killed_in_its_commit_is_put_back_by_the_next(small, tmp_path, capsys):
    # item 2's restore in a report's folder: its stage records report.json as its manifest
    import json

    from tests.helpers import snapshot
    from uavpath import io as uio

    out = tmp_path / "out"
    assert main(["report", "--db", str(small[1]), "--out", str(out)]) == 0
    before = snapshot(out)
    stage = Path(uio.tempfile.mkdtemp(prefix=".out.", suffix=".tmp", dir=tmp_path))
    owner = {"pid": 2**22 + 9, "host": uio.socket.gethostname(), "target": str(out),
             "manifest": "report.json"}  # fmt: skip
    (stage / uio._OWNER).write_text(json.dumps(owner))
    (stage / ".uavpath-old").mkdir()
    (stage / "report.json").write_text(json.dumps({"files": {}}))
    for n in ("report.json", "table3.md"):  # moved out, nothing moved in yet
        os.replace(out / n, stage / ".uavpath-old" / n)
    capsys.readouterr()
    from uavpath.io import check_output_set

    with pytest.warns(uio.RestoredWarning, match="put the older run's files back: report.json"):
        check_output_set(out, ["table3.md"], manifest="report.json")
    assert snapshot(out) == before
    assert main(["report", "--db", str(small[1]), "--out", str(out)]) == 0
