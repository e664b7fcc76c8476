"""The outputs of a run as a set, and the CLI's answer to output faults.

A run's figures and missions go into the target folder together, with a manifest, and no
file of an older run stays beside them; a file that no run wrote, or one changed since, is
never overwritten nor removed; a bad ``--out``, a full or read-only disk, or a folder where
a file goes is one line and exit 2 or 3, with nothing half-written; SIGTERM during the write
leaves the folder as it was.
"""

import errno
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

import uavpath.io as uio
from tests.helpers import snapshot
from uavpath.cli import main
from uavpath.pipeline import Notice, make_missions, run_planners, write_outputs
from uavpath.planners import Problem

COURT = ["--map", "tests/data/courtyard.osm"]  # 44 x 46 cells: a run takes milliseconds
INSIDE = (9, 13)  # a free cell inside the closed courtyard: no path from outside
MISSION = ("astar.geojson", "astar.kml", "astar.plan", "astar.waypoints")


@pytest.fixture(autouse=True)
def _in_repo(monkeypatch, data_dir):
    monkeypatch.chdir(data_dir.parent.parent)


@pytest.fixture(scope="module")
def court(data_dir):
    from uavpath import load_map

    return load_map(data_dir / "courtyard.osm")


def fake_figures(monkeypatch):
    """Figures as a few bytes (through the same atomic writer): the tests here are about
    files, and matplotlib would take most of their time."""
    import uavpath.viz as viz

    def save(*args, **kw):
        path = args[2] if len(args) > 2 else args[1]
        uio.atomic_write(path, lambda f: f.write(b"\x89PNG fake"), binary=True)

    monkeypatch.setattr(viz, "save_paths_png", save)
    monkeypatch.setattr(viz, "save_convergence_png", save)


def run(grid, out, start=None, goal=None, algos=("astar",), edit=None):
    problem = Problem.make(grid, start, goal)
    results = run_planners(problem, {a: {} for a in algos}, seed=7)
    ms = make_missions(results, grid)
    if edit is not None:
        ms = edit(ms)
    return ms, write_outputs(out, ms, problem, title="t")


def temporaries(folder):
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def manifest(out):
    return json.loads((out / "run.json").read_text())


def cli(args, capsys):
    code = main(args)
    got = capsys.readouterr()
    return code, got.out, got.err


def one_line(err):
    """The one line of an error (notices and warnings about the map and options aside)."""
    aside = ("uavpath: notice:", "uavpath: warning:")
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(aside)]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- one set per run ----------------------------------------------------------------------


def test_a_run_writes_its_files_and_a_manifest_naming_it(court, tmp_path, monkeypatch):
    from uavpath import __version__
    from uavpath.mission import write_mission_files

    fake_figures(monkeypatch)
    out = tmp_path / "out"
    ms, written = run(court, out)
    assert [p.name for p in written] == ["paths.png", *MISSION, "report.html", "run.json"]
    doc = manifest(out)
    assert doc["uavpath"] == __version__ and doc["seed"] is None  # A* draws no number
    assert doc["start"] == [8, 2] and doc["goal"] == [36, 39]
    assert doc["algorithms"] == {"astar": "exact"} and doc["missions"] == ["astar"]
    assert set(doc["files"]) == {"paths.png", *MISSION, "report.html"}
    for name, f in doc["files"].items():
        data = (out / name).read_bytes()
        assert f == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    # the mission files are byte for byte those the mission writers write
    write_mission_files(tmp_path / "direct", "astar", ms.missions["astar"])
    for name in MISSION:
        assert (out / name).read_bytes() == (tmp_path / "direct" / name).read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["direct", "out"]  # no temporaries


def test_a_run_that_finds_no_path_removes_the_older_runs_missions(court, tmp_path, monkeypatch):
    fake_figures(monkeypatch)
    out = tmp_path / "out"
    run(court, out)
    (out / "notes.txt").write_text("the user's")  # not a file of a run: kept
    assert all((out / n).exists() for n in MISSION)
    ms, written = run(court, out, start=(0, 0), goal=INSIDE)
    assert ms.results[0].status.value == "no_path"
    names = sorted(p.name for p in out.iterdir())
    assert names == ["notes.txt", "paths.png", "report.html", "run.json"]
    doc = manifest(out)
    assert (
        doc["goal"] == list(INSIDE)
        and doc["missions"] == []
        and list(doc["files"]) == ["paths.png", "report.html"]
    )


def test_a_refused_mission_removes_every_file_of_the_older_run(court, tmp_path, monkeypatch):
    fake_figures(monkeypatch)
    out = tmp_path / "out"
    run(court, out, algos=("astar", "de"))
    assert manifest(out)["seed"] == 7
    (out / "ade.plan").write_text("the user's: no run.json lists it, left alone")

    def refuse(ms):  # as if the vector check had found the mission too close to a building
        return replace(ms, missions={}, unsafe={"astar": ms.checks["astar"]})

    notices = []
    problem = Problem.make(court)
    ms = refuse(make_missions(run_planners(problem, {"astar": {}}, seed=7), court))
    write_outputs(out, ms, problem, title="t", notice=notices.append)
    # astar.*, and the DE run's mission and convergence.png, are gone: the folder holds this
    # run's files only, and the user's file
    names = sorted(p.name for p in out.iterdir())
    assert names == ["ade.plan", "paths.png", "report.html", "run.json"]
    assert list(manifest(out)["files"]) == ["paths.png", "report.html"]
    gone = sorted({*MISSION, *(n.replace("astar", "de") for n in MISSION), "convergence.png"})
    assert notices == [
        Notice(
            "older_removed",
            f"removed the older run's {', '.join(gone)} from {out}: not written by this run",
        )
    ]


@pytest.mark.slow(9)
def test_a_new_run_removes_the_older_runs_missions_of_another_algorithm(tmp_path, capsys):
    # issue 22: an A* run, then an ADE run with a no-fly zone into the same folder: A*'s
    # mission, which enters the zone, stayed beside the new report and run.json
    zone = tmp_path / "zone.geojson"
    ring = [[10.0014, 49.9990], [10.0018, 49.9990], [10.0018, 50.0016], [10.0014, 50.0016]]
    zone.write_text(json.dumps({"type": "Polygon", "coordinates": [[*ring, ring[0]]]}))
    out = tmp_path / "out"
    code, _, _ = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 0
    code, _, _ = cli(["check", str(out / "astar.plan"), *COURT, "--no-fly", str(zone)], capsys)
    assert code == 1  # the older mission enters the zone
    code, _, err = cli(
        ["plan", *COURT, "--algorithm", "ade", "--seed", "3", "--no-fly", str(zone), "--out",
         str(out)], capsys,
    )  # fmt: skip
    assert code in (0, 1), err
    names = {p.name for p in out.iterdir()}
    assert not names & set(MISSION), names
    assert names - {"run.json"} == set(manifest(out)["files"])  # every file is this run's
    said = [ln for ln in err.splitlines() if "removed the older run's" in ln]
    assert said == [
        f"uavpath: notice: removed the older run's {', '.join(MISSION)} from {out}: not "
        "written by this run"
    ]
    # a run that writes every file of the older one says nothing
    code, _, err = cli(
        ["plan", *COURT, "--algorithm", "ade", "--seed", "3", "--no-fly", str(zone), "--out",
         str(out)], capsys,
    )  # fmt: skip
    assert "removed" not in err


@pytest.mark.parametrize("name", ["report.html", "paths.png", "astar.plan", "run.json"])
def test_a_file_no_run_wrote_is_refused_before_any_work(tmp_path, capsys, name):
    # issue 22: plan folders overwrote a user's own report.html or paths.png without a word
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("the user's own")
    (out / "notes.txt").write_text("another of the user's")
    before = snapshot(tmp_path)
    code, stdout, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    line = one_line(err)
    assert code == 2 and line.startswith(f"uavpath: error: {out / name}: "), line
    why = "not the manifest of a uavpath run" if name == "run.json" else "no earlier uavpath run"
    assert why in line and "move it away or write into another folder" in line
    assert stdout == ""  # refused before any work
    assert snapshot(tmp_path) == before
    (out / name).unlink()
    code, _, _ = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 0 and (out / "notes.txt").read_text() == "another of the user's"


@pytest.mark.parametrize("algorithm", ["astar", "ade"])
def test_a_file_changed_since_its_run_is_neither_overwritten_nor_removed(
    tmp_path, capsys, algorithm
):
    out = tmp_path / "out"
    assert cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)[0] == 0
    with (out / "astar.plan").open("a") as f:
        f.write("\n")  # edited in a ground station, say
    before = snapshot(tmp_path)
    code, _, err = cli(["plan", *COURT, "--algorithm", algorithm, "--out", str(out)], capsys)
    line = one_line(err)
    # the A* run would overwrite it, the ADE run remove it: both refused
    assert code == 2 and line.startswith(f"uavpath: error: {out / 'astar.plan'}: changed since")
    assert snapshot(tmp_path) == before


def test_a_file_put_in_the_way_during_the_run_is_refused_at_the_commit(
    court, tmp_path, monkeypatch
):
    # the check before the work is repeated under the commit's lock: nothing moves
    fake_figures(monkeypatch)
    out = tmp_path / "out"
    run(court, out)
    import uavpath.viz as viz

    real = viz.save_paths_png

    def meanwhile(*args, **kw):
        real(*args, **kw)
        (out / "report.html").write_text("written by someone else meanwhile")

    monkeypatch.setattr(viz, "save_paths_png", meanwhile)
    with pytest.raises(FileExistsError) as e:
        run(court, out, goal=(30, 40))
    assert e.value.filename == str(out / "report.html")
    assert (out / "report.html").read_text() == "written by someone else meanwhile"
    assert manifest(out)["goal"] == [36, 39] and not temporaries(tmp_path)


# paths.png, the 4 mission files, report.html, the manifest
@pytest.mark.parametrize("at", range(7))
def test_an_interrupt_at_any_write_leaves_the_folder_as_it_was(court, tmp_path, monkeypatch, at):
    fake_figures(monkeypatch)
    out = tmp_path / "out"
    run(court, out, goal=(30, 40))
    before = snapshot(tmp_path)
    real, calls = uio._create_temp, []

    def create(path, binary):
        calls.append(path.name)
        if len(calls) == at + 1:
            raise KeyboardInterrupt
        return real(path, binary)

    monkeypatch.setattr(uio, "_create_temp", create)
    with pytest.raises(KeyboardInterrupt):
        run(court, out)
    assert len(calls) == at + 1
    assert snapshot(tmp_path) == before and not temporaries(tmp_path)


def test_an_interrupted_first_run_leaves_no_folder(court, tmp_path, monkeypatch):
    fake_figures(monkeypatch)
    monkeypatch.setattr(uio, "_digest", lambda p: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        run(court, tmp_path / "a" / "out")
    assert list(tmp_path.iterdir()) == []


# --- the CLI's answer to output faults ----------------------------------------------------


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("mine")
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(f)], capsys)
    assert code == 2 and one_line(err) == f"uavpath: error: {f}: is a file, not a directory"
    assert f.read_text() == "mine"


@pytest.mark.parametrize("command", ["plan", "experiment", "tune", "report"])
@pytest.mark.parametrize("below", [False, True])
def test_out_that_is_a_dangling_link_is_named_as_one(tmp_path, capsys, command, below):
    # issue 22: a dangling symlink given as --out was called "a file"
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    out = link / "sub" if below else link
    args = {
        "plan": ["plan", *COURT, "--algorithm", "astar"],
        "experiment": ["experiment", "experiments/paper.toml"],
        "tune": ["tune", "experiments/paper.toml", "--budget", "2"],
        "report": ["report", "--db", str(tmp_path / "none.sqlite")],
    }[command]
    code, stdout, err = cli([*args, "--out", str(out)], capsys)
    assert code == 2 and stdout == "", err
    assert one_line(err) == (
        f"uavpath: error: {link}: is a dangling symbolic link (to {tmp_path / 'nowhere'}), "
        "not a directory"
    )
    assert sorted(os.listdir(tmp_path)) == ["link"] and not os.path.exists(link)


@pytest.mark.parametrize("exists", [False, True])
@pytest.mark.parametrize("length", [250, 255])
def test_a_long_out_name_works_whether_or_not_it_exists(tmp_path, capsys, exists, length):
    # issue 22: a 250-character --out that did not exist failed (exit 2: the temporary
    # names derived from it were too long), and worked when it existed
    out, g = tmp_path / ("d" * length), tmp_path / ("g" * length)
    if exists:
        out.mkdir()
        g.write_bytes(b"an older grid")
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 0, err
    assert "astar.plan" in manifest(out)["files"]
    code, _, err = cli(["grid", *COURT, "--out", str(g)], capsys)
    assert code == 0 and g.read_bytes()[:2] == b"PK", err
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 0 and not temporaries(tmp_path)


@pytest.mark.parametrize("command", ["plan", "grid"])
def test_an_out_name_too_long_for_the_filesystem_is_refused_before_any_work(
    tmp_path, capsys, command
):
    out = tmp_path / ("d" * 256) / "sub"
    args = ["plan", *COURT, "--algorithm", "astar"] if command == "plan" else ["grid", *COURT]
    code, stdout, err = cli([*args, "--out", str(out)], capsys)
    assert code == 2 and stdout == ""
    assert one_line(err) == (
        f"uavpath: error: {out.parent}: File name too long (256 bytes; a name may have at "
        "most 255 here)"
    )
    assert os.listdir(tmp_path) == []


def test_grid_out_that_is_a_folder_is_refused(tmp_path, capsys):
    d = tmp_path / "somedir"
    d.mkdir()
    for flag in ("--out", "--png"):
        code, _, err = cli(["grid", *COURT, flag, str(d)], capsys)
        assert code == 2 and one_line(err) == f"uavpath: error: {d}: is a directory"
    assert list(d.iterdir()) == []


def test_a_mission_name_taken_by_a_folder_is_refused_and_nothing_changes(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "astar.plan").mkdir(parents=True)
    (out / "paths.png").write_text("old")
    before = snapshot(tmp_path)
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    line = one_line(err)
    assert code == 2 and line == f"uavpath: error: {out / 'astar.plan'}: is a directory"
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(
    "args",
    [
        ["plan", *COURT],
        ["grid", *COURT],
        ["grid", *COURT, "--out", "x.npz", "--png"],
        ["tune", "missing.toml", "--budget", "1"],
        ["experiment", "missing.toml"],
        ["report", "--db", "missing.sqlite"],
    ],
)
def test_an_empty_out_is_refused(args, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    flag = [] if args[-1] == "--png" else ["--out"]
    code, _, err = cli([*args, *flag, ""], capsys)
    assert code == 2 and "must name a" in one_line(err) and "''" in err
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def old_out(tmp_path, capsys):
    """A folder holding a complete earlier run (another goal)."""
    out = tmp_path / "out"
    code, _, _ = cli(
        ["plan", *COURT, "--algorithm", "astar", "--goal", "30,40", "--out", str(out)], capsys
    )
    assert code == 0
    return out, snapshot(tmp_path)


def test_a_full_disk_is_one_line_exit_3_and_the_old_run_stays(old_out, capsys, monkeypatch):
    out, before = old_out

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    line = one_line(err)
    assert code == 3 and line == f"uavpath: error: {out / 'paths.png'}: No space left on device"
    assert snapshot(out.parent) == before


class _FullDisk(io.FileIO):
    """A file on a disk that fills after ``room`` bytes: each write beyond fails with ENOSPC,
    as the kernel's does; buffered above it as ``open`` buffers, so that the last flush (at
    ``close``) fails again."""

    room = 0

    def write(self, b):
        if type(self).room < len(b):
            raise OSError(errno.ENOSPC, "No space left on device")
        type(self).room -= len(b)
        return super().write(b)


@pytest.mark.parametrize("room", [0, 2_000, 5_000])
def test_a_disk_that_fills_during_grid_out_leaves_no_temporary_and_names_the_file(
    tmp_path, capsys, monkeypatch, room
):
    # issue 22: disk full during `grid --out` left .g.npz.*.tmp and the line named no file
    whole = tmp_path / "whole" / "g.npz"  # the file, written with room: larger than `room`
    assert cli(["grid", *COURT, "--cell", "0.5", "--out", str(whole)], capsys)[0] == 0
    assert whole.stat().st_size > room
    shutil.rmtree(whole.parent)
    real = uio._create_temp

    def create(path, binary):
        tmp, f = real(path, binary)
        f.close()
        _FullDisk.room = room
        return tmp, io.BufferedWriter(_FullDisk(tmp, "wb"))

    monkeypatch.setattr(uio, "_create_temp", create)
    g = tmp_path / "g.npz"
    g.write_bytes(b"an older grid")
    code, out, err = cli(["grid", *COURT, "--cell", "0.5", "--out", str(g)], capsys)
    assert code == 3 and one_line(err) == f"uavpath: error: {g}: No space left on device"
    assert os.listdir(tmp_path) == ["g.npz"] and g.read_bytes() == b"an older grid"


def test_a_read_only_disk_is_one_line_exit_3(old_out, capsys, monkeypatch):
    out, before = old_out

    def read_only(*a, dir=None, **k):
        raise OSError(errno.EROFS, "Read-only file system", dir)

    monkeypatch.setattr(uio.tempfile, "mkdtemp", read_only)
    code, _, err = cli(["plan", *COURT, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 3 and one_line(err) == f"uavpath: error: {out}: Read-only file system"
    assert snapshot(out.parent) == before

    def refuse(path, *a, **k):
        raise OSError(errno.EROFS, "Read-only file system", path)

    monkeypatch.setattr(uio, "open", refuse, raising=False)
    g = out / "g.npz"
    code, _, err = cli(["grid", *COURT, "--out", str(g)], capsys)
    assert code == 3 and one_line(err) == f"uavpath: error: {g}: Read-only file system"
    assert snapshot(out.parent) == before


@pytest.mark.slow(10)
@pytest.mark.parametrize(
    "args",
    [["grid", *COURT], ["grid", *COURT, "--json"], ["plan", *COURT, "--algorithm", "astar",
                                                   "--json"]],
)  # fmt: skip
def test_stdout_to_a_full_device_is_one_line_exit_3_naming_stdout(args):
    # issue 22: the line did not say that stdout was what failed
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        r = subprocess.run(
            [sys.executable, "-m", "uavpath.cli", *args],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    assert r.returncode == 3
    assert one_line(r.stderr) == "uavpath: error: stdout: No space left on device"


def test_a_large_json_on_a_full_stdout_names_stdout_in_process(capsys, monkeypatch):
    # a print that fills the buffer fails inside the command, not at the last flush
    class Full(io.StringIO):
        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sys, "stdout", Full())
    code = main(["grid", *COURT, "--json"])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == 3 and one_line(err) == "uavpath: error: stdout: No space left on device"


@pytest.mark.slow(11)
@pytest.mark.skipif(not hasattr(signal, "SIGTERM"), reason="no SIGTERM")
def test_sigterm_during_the_write_leaves_the_folder_as_it_was(tmp_path):
    """SIGTERM as soon as the run's temporary folder appears, while the figures are drawn
    (the sample city's take a few tenths of a second): exit 130, the older run intact."""
    out = tmp_path / "out"
    out.mkdir()
    files = {}
    for name in ("paths.png", *MISSION):  # an older run's files, and its manifest
        (out / name).write_text("old " + name)
        data = (out / name).read_bytes()
        files[name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (out / "run.json").write_text(json.dumps({"files": files}))
    before = snapshot(tmp_path)
    p = subprocess.Popen(
        [sys.executable, "-m", "uavpath.cli", "plan", "--algorithm", "astar", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".out.*")) and p.poll() is None:
            assert time.monotonic() < deadline, "the run never began to write"
            time.sleep(0.002)
        assert p.poll() is None, "the run ended before the signal could be sent"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and one_line(err) == "uavpath: interrupted"
    assert snapshot(tmp_path) == before and not temporaries(tmp_path)


@pytest.mark.slow(27)
@pytest.mark.skipif(not hasattr(signal, "SIGTERM"), reason="no SIGTERM")
def test_sigterm_after_the_run_has_printed_its_result_changes_no_exit(tmp_path):
    """issue 22: a SIGTERM after every file was written and the table printed (while the
    interpreter shuts down, a few tenths of a second after a plan) ended with 143, killed by
    the signal: the exit is the command's, 0 here, with no "interrupted"."""
    sent = 0
    for i in range(3):
        out = tmp_path / f"out{i}"
        p = subprocess.Popen(
            [sys.executable, "-m", "uavpath.cli", "plan", *COURT, "--algorithm", "astar",
             "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            lines = []
            for line in p.stdout:  # the table, then the files; run.json last
                lines.append(line)
                if line.strip() == f"wrote {out / 'run.json'}":
                    break
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                sent += 1
            rest, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
        assert p.returncode == 0, (p.returncode, err)
        assert "interrupted" not in err and manifest(out)["algorithms"] == {"astar": "exact"}
    assert sent, "every run ended before the signal could be sent"


def test_no_convergence_figure_without_generations(court, tmp_path):
    # ADE with D = 1 is one A* search: a one-value history draws no curve, so no
    # convergence.png (it was an empty plot, and matplotlib warned about its legend); with
    # generations the figure is there.
    import warnings

    problem = Problem.make(court, None, None)
    for params, want in (({"regions": 1}, False), ({"regions": 2, "iterations": 3}, True)):
        out = tmp_path / f"out{params['regions']}"
        results = run_planners(problem, {"ade": params}, seed=7)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no matplotlib warning either
            written = write_outputs(out, make_missions(results, court), problem, title="t")
        names = {p.name for p in written}
        assert ("convergence.png" in names) is want
        assert (out / "convergence.png").exists() is want
