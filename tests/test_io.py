"""The writers of uavpath.io: one file atomically, a set of files as one, modes, links, faults."""

import errno
import hashlib
import json
import os
import signal
import stat
from pathlib import Path

import pytest

import uavpath.io as uio
from tests.helpers import snapshot
from uavpath.errors import UavpathError
from uavpath.io import (
    OutputSet,
    atomic_write,
    atomic_write_text,
    check_output_dir,
    check_output_file,
)

DATA = Path(__file__).parent / "data"
ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False


def mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


def temporaries(folder):
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


@pytest.fixture
def umask():
    """Set the umask for a test, and put the old one back."""
    old = os.umask(0o022)
    yield os.umask
    os.umask(old)


# --- one file ---------------------------------------------------------------------------


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_new_file_gets_the_umasks_mode(tmp_path, umask, mask, expected):
    umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_write(tmp_path / "b.bin", lambda f: f.write(b"x"), binary=True)
    assert mode(tmp_path / "a.txt") == expected and mode(tmp_path / "b.bin") == expected


def test_a_replaced_file_keeps_its_mode(tmp_path, umask):
    p = tmp_path / "m.plan"
    p.write_text("old")
    os.chmod(p, 0o640)
    atomic_write_text(p, "new")
    assert p.read_text() == "new" and mode(p) == 0o640


def test_a_link_at_the_target_is_replaced_and_what_it_points_to_is_kept(tmp_path, umask):
    real = tmp_path / "elsewhere.txt"
    real.write_text("keep me")
    os.chmod(real, 0o600)
    link = tmp_path / "out.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert not link.is_symlink() and link.read_text() == "new" and mode(link) == 0o644
    assert real.read_text() == "keep me"


def test_a_folder_at_the_target_is_refused_naming_it(tmp_path):
    (tmp_path / "g.npz").mkdir()
    with pytest.raises(IsADirectoryError) as e:
        atomic_write_text(tmp_path / "g.npz", "x")
    assert e.value.filename == str(tmp_path / "g.npz")
    assert snapshot(tmp_path) == {"g.npz": None}


def test_a_file_in_place_of_the_folder_is_refused(tmp_path):
    (tmp_path / "f").write_text("a file")
    with pytest.raises(NotADirectoryError) as e:
        atomic_write_text(tmp_path / "f" / "x.txt", "x")
    assert e.value.errno == errno.ENOTDIR and "f" in str(e.value.filename)


def test_a_full_disk_names_the_file_and_leaves_the_old_one(tmp_path, monkeypatch):
    p = tmp_path / "m.plan"
    p.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as e:
        atomic_write_text(p, "new")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(p)
    assert snapshot(tmp_path) == {"m.plan": (b"old", mode(p))}


def test_a_read_only_folder_names_the_file_not_the_temporary_one(tmp_path, monkeypatch):
    # As root, permission bits do not stop a write: the refusal is simulated where the
    # temporary file is made.
    def refuse(path, *a, **k):
        raise OSError(errno.EROFS, "Read-only file system", path)

    monkeypatch.setattr(uio, "open", refuse, raising=False)
    with pytest.raises(OSError) as e:
        atomic_write_text(tmp_path / "m.plan", "x")
    assert e.value.errno == errno.EROFS and e.value.filename == str(tmp_path / "m.plan")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(ROOT, reason="root writes into a read-only folder")
def test_a_read_only_folder_for_real(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        with pytest.raises(PermissionError) as e:
            atomic_write_text(d / "m.plan", "x")
        assert e.value.filename == str(d / "m.plan")
    finally:
        d.chmod(0o755)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_device_is_written_in_place():
    # A device cannot be renamed over (and /dev/null must never be replaced by a file).
    atomic_write_text("/dev/null", "discarded")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    with pytest.raises(OSError) as e:
        atomic_write(
            "/dev/full", lambda f: f.write(b"x" * 100_000), binary=True
        )  # the buffer spills
    assert e.value.errno == errno.ENOSPC and e.value.filename == "/dev/full"


def test_sigterm_during_a_write_leaves_no_temporary_file(tmp_path):
    """The CLI turns SIGTERM into KeyboardInterrupt; the writer's cleanup must run."""
    from uavpath.cli import _terminate

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        p = tmp_path / "m.plan"
        p.write_text("old")

        def killed(f):
            f.write("half")
            os.kill(os.getpid(), signal.SIGTERM)

        with pytest.raises(KeyboardInterrupt):
            atomic_write(p, killed)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert [x.name for x in tmp_path.iterdir()] == ["m.plan"] and p.read_text() == "old"


def test_a_signal_while_the_temporary_file_is_made_is_held_then_delivered(tmp_path, monkeypatch):
    """A signal that arrives between the creation of the temporary file and the moment its
    name is known would leave the file behind: it is held back, then raised."""
    real = uio._create_temp

    def create_then_signal(path, binary):
        out = real(path, binary)
        os.kill(os.getpid(), signal.SIGINT)  # arrives inside the hold
        return out

    monkeypatch.setattr(uio, "_create_temp", create_then_signal)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(tmp_path / "m.plan", "x")
    assert list(tmp_path.iterdir()) == []


# --- checks of --out ----------------------------------------------------------------------


def test_output_checks(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "d").mkdir()
    for check in (check_output_dir, check_output_file):
        with pytest.raises(UavpathError, match="--out must name a"):
            check("")
    with pytest.raises(NotADirectoryError):
        check_output_dir(tmp_path / "f")
    with pytest.raises(NotADirectoryError):
        check_output_dir(tmp_path / "f" / "sub" / "deeper")
    with pytest.raises(IsADirectoryError):
        check_output_file(tmp_path / "d")
    with pytest.raises(NotADirectoryError):
        check_output_file(tmp_path / "f" / "g.npz")
    assert check_output_dir(tmp_path / "d") == tmp_path / "d"
    assert check_output_dir(tmp_path / "new" / "sub") == tmp_path / "new" / "sub"
    assert check_output_file(tmp_path / "d" / "g.npz") == tmp_path / "d" / "g.npz"


# --- a set of files -----------------------------------------------------------------------


def owns(name):
    return name.startswith("a.") or name == "fig.png"


def write_set(target, files, info=None):
    with OutputSet(target, owns=owns, info=info or {"run": 2}) as s:
        for name, text in files.items():
            atomic_write_text(s.path(name), text)
    return s


def test_a_set_replaces_the_old_one_and_removes_its_stale_files(tmp_path, umask):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a.plan", "a.kml", "fig.png", "b.plan", "notes.txt", "run.json"):
        (out / name).write_text("old " + name)
    os.chmod(out / "a.plan", 0o640)
    s = write_set(out, {"a.plan": "new plan", "c.plan": "new c"})
    assert s.files == ["a.plan", "c.plan", "run.json"]
    names = sorted(p.name for p in out.iterdir())
    # a.kml and fig.png were the old run's (owned, not written now): gone; others kept
    assert names == ["a.plan", "b.plan", "c.plan", "notes.txt", "run.json"]
    assert (out / "a.plan").read_text() == "new plan" and mode(out / "a.plan") == 0o640
    assert mode(out / "c.plan") == 0o644 and mode(out / "run.json") == 0o644
    doc = json.loads((out / "run.json").read_text())
    assert doc["run"] == 2 and set(doc["files"]) == {"a.plan", "c.plan"}
    for name, f in doc["files"].items():
        data = (out / name).read_bytes()
        assert f == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert not temporaries(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_set_into_a_new_folder_makes_it_and_an_interrupted_one_does_not(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(tmp_path / "new" / "out") as s:
            atomic_write_text(s.path("a.plan"), "x")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    write_set(tmp_path / "new" / "out", {"a.plan": "x"})
    assert sorted(p.name for p in (tmp_path / "new" / "out").iterdir()) == ["a.plan", "run.json"]


def test_a_link_in_the_folder_is_replaced_and_what_it_points_to_is_kept(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "elsewhere").write_text("keep")
    (out / "a.plan").symlink_to(tmp_path / "elsewhere")
    write_set(out, {"a.plan": "new"})
    assert not (out / "a.plan").is_symlink() and (out / "a.plan").read_text() == "new"
    assert (tmp_path / "elsewhere").read_text() == "keep"


def test_a_folder_that_is_a_link_gets_the_files(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "out").symlink_to(tmp_path / "real")
    write_set(tmp_path / "out", {"a.plan": "new"})
    assert (tmp_path / "real" / "a.plan").read_text() == "new"
    assert (tmp_path / "out").is_symlink() and not temporaries(tmp_path)


@pytest.fixture
def old_run(tmp_path):
    out = tmp_path / "out"
    write_set(out, {"a.plan": "old plan", "a.kml": "old kml", "fig.png": "old fig"}, {"run": 1})
    (out / "b.plan").write_text("not ours")
    return out, snapshot(out)


def test_a_file_name_taken_by_a_folder_is_refused_before_anything_moves(old_run):
    out, _ = old_run
    (out / "a.kml").unlink()
    (out / "a.kml").mkdir()
    before = snapshot(out)
    with pytest.raises(IsADirectoryError) as e:
        write_set(out, {"a.plan": "new", "a.kml": "new"})
    assert e.value.filename == str(out / "a.kml")
    assert snapshot(out) == before and not temporaries(out.parent)


# renames: 3 into the temporary folder (2 files, the manifest), then the commit's 7: the old
# manifest out, a.plan out and in, fig.png out and in, a.kml out, the manifest in
@pytest.mark.parametrize("at", range(10))
def test_an_interrupt_at_any_rename_of_the_commit_leaves_the_old_set(old_run, monkeypatch, at):
    out, before = old_run
    real, calls = os.replace, []

    def replace(a, b):
        calls.append(1)
        if len(calls) == at + 1:
            raise KeyboardInterrupt
        return real(a, b)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        write_set(out, {"a.plan": "new", "fig.png": "new"})  # a.kml is stale
    monkeypatch.undo()
    assert len(calls) > at, "the interrupt was never raised"
    assert snapshot(out) == before and not temporaries(out.parent)
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]


@pytest.mark.parametrize("failure", ["sigterm", "sigint", "disk"])
def test_a_signal_or_a_failure_during_the_commit_undoes_it(old_run, monkeypatch, failure):
    from uavpath.cli import _terminate

    out, before = old_run
    real, calls = os.replace, []

    def replace(a, b):
        calls.append(1)
        if len(calls) == 7:  # in the middle of the commit
            if failure == "disk":
                raise OSError(errno.EIO, "Input/output error", a)
            os.kill(os.getpid(), signal.SIGTERM if failure == "sigterm" else signal.SIGINT)
        return real(a, b)  # the signal is held: the moves go on, then are undone

    previous = signal.signal(signal.SIGTERM, _terminate)
    monkeypatch.setattr(os, "replace", replace)
    try:
        with pytest.raises(OSError if failure == "disk" else KeyboardInterrupt) as e:
            write_set(out, {"a.plan": "new", "fig.png": "new"})
    finally:
        signal.signal(signal.SIGTERM, previous)
    monkeypatch.undo()
    if failure == "disk":  # named by the file of the set, not the temporary one
        assert e.value.filename.startswith(str(out)) and ".tmp" not in e.value.filename
    # a failure stops the commit; a held signal lets it finish: both are undone after
    assert len(calls) > (7 if failure == "disk" else 10)
    assert snapshot(out) == before and not temporaries(out.parent)


def test_an_error_while_writing_the_set_leaves_the_old_one(old_run):
    out, before = old_run
    with pytest.raises(RuntimeError, match="a writer failed"):
        with OutputSet(out, owns=owns) as s:
            atomic_write_text(s.path("a.plan"), "new")
            raise RuntimeError("a writer failed")
    assert snapshot(out) == before and not temporaries(out.parent)


def test_a_set_stages_inside_the_folder_when_its_parent_cannot_take_it(old_run, monkeypatch):
    out, _ = old_run
    real = uio.tempfile.mkdtemp
    staged = []

    def mkdtemp(prefix, suffix, dir):
        if os.path.realpath(dir) != os.path.realpath(out):
            raise PermissionError(errno.EACCES, "Permission denied", dir)
        staged.append(real(prefix=prefix, suffix=suffix, dir=dir))
        return staged[-1]

    monkeypatch.setattr(uio.tempfile, "mkdtemp", mkdtemp)
    write_set(out, {"a.plan": "new"})
    assert staged and not os.path.exists(staged[0])
    assert (out / "a.plan").read_text() == "new" and not (out / "a.kml").exists()
    assert not temporaries(out.parent)
    assert set(json.loads((out / "run.json").read_text())["files"]) == {"a.plan"}


def test_a_killed_runs_temporary_folder_is_removed_by_the_next_run(old_run):
    # SIGKILL leaves a run no chance to remove its temporary folder: the next run into the
    # same target removes it, once its owner file shows that process gone. A live run's
    # folder, one without an owner file, and one whose commit had begun stay.
    import shutil
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    out, _ = old_run
    child = textwrap.dedent(
        f"""
        import os, sys, time
        from uavpath.io import OutputSet, atomic_write_text
        s = OutputSet({str(out)!r}).__enter__()
        atomic_write_text(s.path("a.plan"), "half")
        print(s.path(), flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    dead = Path(proc.stdout.readline().strip())
    assert dead.is_dir() and (dead / "a.plan").is_file()
    live = Path(uio.tempfile.mkdtemp(prefix=".out.", suffix=".tmp", dir=out.parent))
    uio._own(live)  # this process: alive
    anon = Path(uio.tempfile.mkdtemp(prefix=".out.", suffix=".tmp", dir=out.parent))
    proc.kill()
    proc.wait()
    proc.stdout.close()
    assert uio._abandoned(dead)
    assert not uio._abandoned(live) and not uio._abandoned(anon)
    write_set(out, {"a.plan": "new"})
    assert not dead.exists()
    assert live.is_dir() and anon.is_dir()
    assert (out / "a.plan").read_text() == "new"
    for d in (live, anon):
        shutil.rmtree(d)


# The moves of a commit of {a.plan, fig.png} over old_run's {a.plan, a.kml, fig.png}: run.json
# out, a.plan out and in, fig.png out and in, a.kml (stale) out, run.json in.
MOVES = 7

KILLED_IN_THE_COMMIT = """
import os, signal, sys
from uavpath.io import OutputSet, atomic_write_text
out, k = sys.argv[1], int(sys.argv[2])
real, moves = os.replace, []

def replace(a, b):  # SIGKILL before the k-th move of the commit (into out or out of it)
    if os.path.dirname(b) == out or os.path.basename(os.path.dirname(b)) == ".uavpath-old":
        moves.append(b)
        if len(moves) > k:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(a, b)

with OutputSet(out, owns=lambda n: n.startswith("a.") or n == "fig.png") as s:
    atomic_write_text(s.path("a.plan"), "new plan")
    atomic_write_text(s.path("fig.png"), "new fig")
    os.replace = replace
"""


def killed_in_the_commit(out, k):
    """Run a commit into ``out`` in another process and SIGKILL it after ``k`` moves."""
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", KILLED_IN_THE_COMMIT, str(out), str(k)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return r.returncode


@pytest.mark.parametrize("k", range(MOVES + 1))
def test_a_commit_killed_in_its_moves_is_undone_or_finished_by_the_next_run(old_run, k):
    # issue 22: a SIGKILL in the moves left the older set in .uavpath-old with nothing to
    # put it back; the next run into the folder now does, and says so in one warning
    out, before = old_run
    code = killed_in_the_commit(out, k)
    assert code == (-signal.SIGKILL if k < MOVES else 0)
    stages = [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]
    if k < MOVES:  # the half-done state: the older files aside, some of the new ones in
        assert len(stages) == 1 and (stages[0] / ".uavpath-old").is_dir()
        assert snapshot(out) != before or k == 0
    import warnings

    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        uio.check_output_set(out, ["a.plan", "fig.png"])  # the next run's check
    restored = [w for w in said if issubclass(w.category, uio.RestoredWarning)]
    if 0 < k < MOVES:  # put back as it was before the killed run
        assert snapshot(out) == before
        (line,) = [str(w.message) for w in restored]
        assert line.startswith(f"{out}: a uavpath run (pid ") and "\n" not in line
        assert "killed while moving its files in" in line and "run.json" in line
    elif k == 0:  # killed before the first move: nothing to put back, nothing said
        assert snapshot(out) == before and not restored
    else:  # every file moved in: the commit was complete
        assert not restored and (out / "a.plan").read_text() == "new plan"
        assert not (out / "a.kml").exists()
    assert not temporaries(out.parent)
    write_set(out, {"a.plan": "next"})  # and the next run commits as usual
    assert (out / "a.plan").read_text() == "next" and not temporaries(out.parent)


def test_a_half_done_commit_is_put_back_by_the_next_plan_with_one_line(tmp_path, capsys):
    # the same through the CLI: the next `plan` into the folder restores it, says so on
    # stderr in one line, and then writes its own run
    from uavpath.cli import main

    out = tmp_path / "out"
    args = ["plan", "--map", str(DATA / "courtyard.osm"), "--algorithm", "astar", "--out"]
    assert main([*args, str(out)]) == 0
    before = snapshot(out)
    stage = Path(uio.tempfile.mkdtemp(prefix=".out.", suffix=".tmp", dir=tmp_path))
    (stage / uio._OWNER).write_text(
        json.dumps({"pid": 2**22 + 7, "host": uio.socket.gethostname(), "target": str(out),
                    "manifest": "run.json"})
    )  # fmt: skip
    (stage / ".uavpath-old").mkdir()
    new = {"astar.plan": b"a newer plan"}
    (stage / "astar.plan").write_bytes(new["astar.plan"])
    (stage / "run.json").write_text(
        json.dumps({"files": {n: {"bytes": len(b), "sha256": hashlib.sha256(b).hexdigest()}
                              for n, b in new.items()}})
    )  # fmt: skip
    for n in ("run.json", "paths.png", "astar.plan"):  # the killed run had moved these out
        os.replace(out / n, stage / ".uavpath-old" / n)
    os.replace(stage / "astar.plan", out / "astar.plan")  # and this one in
    capsys.readouterr()
    assert main([*args, str(out)]) == 0
    err = capsys.readouterr().err
    said = [ln for ln in err.splitlines() if "killed while moving" in ln]
    assert said == [
        f"uavpath: warning: {out}: a uavpath run (pid {2**22 + 7}) was killed while moving its "
        "files in; put the older run's files back: astar.plan, paths.png, run.json (and took "
        "out the 1 new file(s) moved in)"
    ]
    # the new run replaced the older set as usual (refused nothing as "in the way")
    listed = json.loads((out / "run.json").read_text())["files"]
    assert set(listed) | {"run.json"} == set(snapshot(out)) == set(before)
    for n, entry in listed.items():
        assert hashlib.sha256((out / n).read_bytes()).hexdigest() == entry["sha256"]
    assert not temporaries(tmp_path)


# --- a set that replaces only what its manifest lists (owns=None: plan's) ------------------


def write_listed(target, files, info=None):
    with OutputSet(target, info=info or {"run": 2}) as s:
        for name, text in files.items():
            atomic_write_text(s.path(name), text)
    return s


@pytest.fixture
def listed_run(tmp_path):
    """A folder holding a run's a.plan, b.plan and fig.png with their manifest, and a file
    of the user's."""
    out = tmp_path / "out"
    write_listed(out, {"a.plan": "old a", "b.plan": "old b", "fig.png": "old fig"}, {"run": 1})
    (out / "notes.txt").write_text("the user's")
    return out


def test_a_set_replaces_and_removes_the_files_its_manifest_lists_and_no_other(listed_run):
    out = listed_run
    s = write_listed(out, {"a.plan": "new a", "fig.png": "new fig"})
    # b.plan was the older run's (whatever its name): removed, and said
    assert s.files == ["a.plan", "fig.png", "run.json"] and s.removed == ["b.plan"]
    assert sorted(p.name for p in out.iterdir()) == ["a.plan", "fig.png", "notes.txt", "run.json"]
    assert (out / "a.plan").read_text() == "new a"
    assert (out / "notes.txt").read_text() == "the user's"
    assert set(json.loads((out / "run.json").read_text())["files"]) == {"a.plan", "fig.png"}
    assert write_listed(out, {"a.plan": "3", "fig.png": "3"}).removed == []


@pytest.mark.parametrize("name", ["notes.txt", "c.plan"])
def test_a_file_the_manifest_does_not_list_is_refused_and_nothing_moves(listed_run, name):
    out = listed_run
    (out / "c.plan").write_text("the user's too")
    before = snapshot(out.parent)
    with pytest.raises(FileExistsError) as e:
        write_listed(out, {"a.plan": "new", name: "new"})
    assert e.value.filename == str(out / name)
    assert "no earlier uavpath run wrote it (run.json does not list it)" in e.value.strerror
    assert snapshot(out.parent) == before and not temporaries(out.parent)


@pytest.mark.parametrize("name", ["a.plan", "b.plan"])  # one the run rewrites, one it removes
@pytest.mark.parametrize("change", ["edit", "link"])
def test_a_listed_file_changed_since_is_refused(listed_run, tmp_path, name, change):
    out = listed_run
    if change == "edit":
        (out / name).write_text("old " + name[0] + " edited")
    else:
        (tmp_path / "elsewhere").write_text("old " + name[0])  # the same bytes, through a link
        (out / name).unlink()
        (out / name).symlink_to(tmp_path / "elsewhere")
    before = snapshot(tmp_path)
    with pytest.raises(FileExistsError) as e:
        write_listed(out, {"a.plan": "new", "fig.png": "new"})
    assert e.value.filename == str(out / name) and "changed since" in e.value.strerror
    assert snapshot(tmp_path) == before and not temporaries(tmp_path)


@pytest.mark.parametrize("text", ["old run.json", "[1]", '{"files": [1]}', ""])
def test_a_manifest_file_that_is_not_one_is_refused(tmp_path, text):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text(text)
    before = snapshot(tmp_path)
    with pytest.raises(FileExistsError) as e:
        write_listed(out, {"a.plan": "new"})
    assert e.value.filename == str(out / "run.json")
    assert "not the manifest of a uavpath run" in e.value.strerror
    assert snapshot(tmp_path) == before


def test_a_manifest_never_reaches_a_file_outside_its_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "victim").write_text("keep")
    (out / "sub").mkdir()
    (out / "sub" / "x").write_text("keep")
    entry = {"bytes": 4, "sha256": hashlib.sha256(b"keep").hexdigest()}
    names = ["../victim", str(tmp_path / "victim"), "sub/x", "sub", ".", ".."]
    (out / "run.json").write_text(json.dumps({"files": dict.fromkeys(names, entry)}))
    s = write_listed(out, {"a.plan": "new"})
    assert s.removed == [] and (tmp_path / "victim").read_text() == "keep"
    assert (out / "sub" / "x").read_text() == "keep"


def test_check_output_set_refuses_before_any_work_what_the_commit_would(listed_run, tmp_path):
    from uavpath.io import check_output_set

    out = listed_run
    assert check_output_set(tmp_path / "new", ["a.plan"]) == tmp_path / "new"
    assert not (tmp_path / "new").exists()
    check_output_set(out, ["a.plan", "c.plan", "fig.png"])  # c.plan is not there: fine
    (out / "c.plan").write_text("the user's")
    with pytest.raises(FileExistsError, match="does not list it") as e:
        check_output_set(out, ["a.plan", "c.plan"])
    assert e.value.filename == str(out / "c.plan")
    (out / "c.plan").unlink()
    (out / "b.plan").write_text("edited")  # listed, not to be written, but changed: refused
    with pytest.raises(FileExistsError, match="changed since") as e:
        check_output_set(out, ["a.plan"])
    assert e.value.filename == str(out / "b.plan")
    (out / "b.plan").unlink()
    (out / "a.plan").unlink()
    (out / "a.plan").mkdir()  # a folder in the way first, as the commit refuses it first
    (out / "notes.txt").rename(out / "fig.png")
    with pytest.raises(IsADirectoryError) as e:
        check_output_set(out, ["fig.png", "a.plan"])
    assert e.value.filename == str(out / "a.plan")
    with pytest.raises(UavpathError):
        check_output_set("", ["a.plan"])
