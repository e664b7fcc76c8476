"""tune's study storage: a folder that takes no file is a system failure (exit 3, one line),
and two runs that create one fresh storage at once both open it (issue 22)."""

import errno
import os
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from uavpath.cli import main

SPEC = """
name = "store"
runs = 1
seed = 4
[map]
path = "{map}"
margin = 1
[[algorithms]]
name = "ade"
iterations = 2
"""


@pytest.fixture
def spec(tmp_path, data_dir):
    p = tmp_path / "spec.toml"
    p.write_text(SPEC.format(map=data_dir / "courtyard.osm"))
    return p


def one_line(err):
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("uavpath: notice:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_read_only_out_is_exit_3_in_one_line(spec, tmp_path, capsys, monkeypatch):
    # issue 22: exit 2 with two lines of SQLAlchemy ("unable to open database file", then
    # "(Background on this error at: ...)")
    out = tmp_path / "out"
    out.mkdir()
    real = os.open

    def read_only(path, flags, *a, **k):  # as on a file system mounted read-only
        if str(path).startswith(str(out)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", read_only)
    code = main(["tune", str(spec), "--budget", "2", "--out", str(out)])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == 3
    assert one_line(err) == f"uavpath: error: {out / 'tune.sqlite'}: Read-only file system"
    assert os.listdir(out) == []


def test_a_read_only_out_is_refused_before_the_map_is_loaded(spec, tmp_path, capsys, monkeypatch):
    # it was found only when the study opened, after the map (seconds on a large one)
    import uavpath.world.load as load

    out = tmp_path / "out"
    out.mkdir()
    real_access, real_statvfs = os.access, os.statvfs

    class ReadOnly:
        f_flag = os.ST_RDONLY

    def inside(p):
        return str(p).startswith(str(out))

    monkeypatch.setattr(
        os, "access", lambda p, m, **k: not (inside(p) and m & os.W_OK) and real_access(p, m, **k)
    )
    monkeypatch.setattr(os, "statvfs", lambda p: ReadOnly() if inside(p) else real_statvfs(p))
    monkeypatch.setattr(load, "load_map", lambda **k: pytest.fail("the map was loaded"))
    code = main(["tune", str(spec), "--budget", "2", "--out", str(out)])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == 3 and one_line(err) == (
        f"uavpath: error: cannot open optuna storage sqlite:///{out / 'tune.sqlite'}: {out}: "
        "read-only file system"
    )
    assert os.listdir(out) == []


def test_a_storage_in_a_missing_folder_is_refused_before_the_map_is_loaded(
    spec, tmp_path, capsys, monkeypatch
):
    # the folder of a storage the user names is not made: it was found only on opening
    import uavpath.world.load as load

    monkeypatch.setattr(load, "load_map", lambda **k: pytest.fail("the map was loaded"))
    db = tmp_path / "missing" / "study.sqlite"
    code = main(["tune", str(spec), "--budget", "2", "--storage", f"sqlite:///{db}",
                 "--out", str(tmp_path / "out")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and one_line(err) == f"uavpath: error: {db}: No such file or directory"
    assert not db.parent.exists()


def test_a_database_that_fails_to_open_is_one_line_exit_3(spec, tmp_path, capsys, monkeypatch):
    # what SQLite says of a file it cannot open comes through SQLAlchemy in two lines
    import optuna
    from sqlalchemy.exc import OperationalError

    def fails(**kw):
        orig = sqlite3.OperationalError("unable to open database file")
        raise OperationalError("PRAGMA foreign_keys", {}, orig)

    monkeypatch.setattr(optuna, "create_study", fails)
    out = tmp_path / "out"
    code = main(["tune", str(spec), "--budget", "2", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 3 and one_line(err) == (
        f"uavpath: error: cannot open optuna storage sqlite:///{out / 'tune.sqlite'}: unable "
        "to open database file"
    )


def test_a_storage_url_of_no_known_database_is_bad_input_in_one_line(spec, tmp_path, capsys):
    code = main(["tune", str(spec), "--budget", "2", "--storage", "nosuchdb://x/y", "--out",
                 str(tmp_path / "out")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and one_line(err).startswith(
        "uavpath: error: cannot open optuna storage nosuchdb://x/y: "
    )


# Each of two processes opens, in turn, the study of each of ROUNDS fresh storages, both at
# once: a file each writes when ready, and both go when both are there.
ROUNDS = 6
CHILD = textwrap.dedent(
    """
    import os, sys, time
    import optuna
    from uavpath.experiments.tune import _open_study
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    root, me, other = sys.argv[1], sys.argv[2], sys.argv[3]
    for i in range({rounds}):
        open(os.path.join(root, f"ready-{{i}}-{{me}}"), "w").close()
        while not os.path.exists(os.path.join(root, f"ready-{{i}}-{{other}}")):
            time.sleep(0.0002)
        db = os.path.join(root, f"s{{i}}.sqlite")
        study = _open_study(f"sqlite:///{{db}}", "one", directions=["minimize"])
        assert study.study_name == "one"
    print("ok")
    """
).format(rounds=ROUNDS)


@pytest.mark.slow(9)
def test_two_runs_creating_one_fresh_storage_at_once_both_open_it(tmp_path):
    # issue 22: two tune runs into a fresh --out sometimes died on "IntegrityError ...
    # alembic_version" (optuna's schema created twice); without the lock this loop fails in
    # most of its rounds
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, str(tmp_path), me, other],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for me, other in (("a", "b"), ("b", "a"))
    ]
    results = []
    for p in procs:
        try:
            results.append(p.communicate(timeout=60))
        finally:
            if p.poll() is None:
                p.kill()
    for p, (out, err) in zip(procs, results, strict=True):
        assert p.returncode == 0 and out.strip() == "ok", err[-2000:]
    for i in range(ROUNDS):  # one study in each storage, created once
        with sqlite3.connect(tmp_path / f"s{i}.sqlite") as db:
            assert db.execute("select count(*) from studies").fetchone() == (1,)
            assert db.execute("select count(*) from alembic_version").fetchone() == (1,)


def test_a_killed_runs_trial_is_marked_failed_and_not_counted(spec, tmp_path, monkeypatch, capsys):
    # issue 22: a SIGKILLed tune trial stayed RUNNING in the study for ever. Here a trial
    # is left running with one heartbeat, as a killed run leaves it; once it is older than
    # the grace period, the next run marks it failed, says so, and runs to its budget.
    import time
    import warnings

    import optuna

    from uavpath.experiments import tune as tune_module

    out = tmp_path / "out"
    assert main(["tune", str(spec), "--budget", "1", "--out", str(out)]) == 0
    url = f"sqlite:///{out / 'tune.sqlite'}"
    (name,) = optuna.get_all_study_names(url)
    with warnings.catch_warnings():  # experimental; and "heartbeat ... with optimize"
        warnings.simplefilter("ignore")
        storage = optuna.storages.RDBStorage(url, heartbeat_interval=1, grace_period=1)
        dead = optuna.load_study(study_name=name, storage=storage).ask()
    storage.record_heartbeat(dead._trial_id)
    monkeypatch.setattr(tune_module, "GRACE_S", 1, raising=False)
    time.sleep(2.5)  # SQLite's timestamps are whole seconds: 2 of them past the beat
    capsys.readouterr()
    assert main(["tune", str(spec), "--budget", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    trials = optuna.load_study(study_name=name, storage=url).get_trials()
    states = [t.state for t in trials]
    assert states[dead.number] == optuna.trial.TrialState.FAIL
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert len(trials) == 3 and sum(s in done for s in states) == 2
    assert "3 trials" in text and "1 failed, interrupted or running elsewhere" in text, text


def test_a_trial_another_run_marked_failed_is_left_failed_and_the_run_goes_on(
    spec, tmp_path, monkeypatch, capsys
):
    # Another run on the storage fails a live trial whose heartbeat came late (this process
    # suspended, say): optuna then refuses the trial's report. That used to end the run as
    # "internal error ... Cannot tell a FAIL trial", exit 3.
    import optuna

    from uavpath import planners

    out = tmp_path / "out"
    url = f"sqlite:///{out / 'tune.sqlite'}"
    real, failed = planners.plan, []

    def plan(problem, *args, **kw):
        algo = args[0] if args else kw.get("algorithm")
        # within the first trial (not the warm-up's or the optimum's runs): fail it
        if algo not in (None, "astar") and not failed and (out / "tune.sqlite").exists():
            storage = optuna.storages.RDBStorage(url)
            for study in storage.get_all_studies():
                running = optuna.trial.TrialState.RUNNING
                for t in storage.get_all_trials(study._study_id, states=(running,)):
                    storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
                    failed.append(t.number)
        return real(problem, *args, **kw)

    monkeypatch.setattr(planners, "plan", plan)  # tune imports it when it runs
    assert main(["tune", str(spec), "--budget", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert failed == [0]
    trials = optuna.load_study(study_name=optuna.get_all_study_names(url)[0], storage=url)
    assert trials.trials[0].state == optuna.trial.TrialState.FAIL
    assert "1 failed, interrupted or running elsewhere" in text, text
