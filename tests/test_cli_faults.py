"""Faults a hostile tester found after the first round of fixes: each one line, the right code."""

import json

import numpy as np
import pytest

from uavpath.cli import main


def run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err.strip().splitlines()


def test_a_grid_whose_georef_is_off_its_footprints_is_bad_input(tmp_path, capsys):
    g = tmp_path / "g.npz"
    assert main(["grid", "--cell", "1e-4deg", "--out", str(g)]) == 0
    z = dict(np.load(g))
    geo = json.loads(str(z["georef"]))
    geo["origin"] = [179.99, 89.99]
    z["georef"] = np.array(json.dumps(geo))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **z)
    capsys.readouterr()
    code, _, err = run(["plan", "--map", str(bad), "--algorithm", "astar"], capsys)
    assert code == 2 and "cannot be placed" in err[-1], err
    assert not any("Traceback" in e for e in err) and sum("error" in e for e in err) == 1


@pytest.mark.parametrize(
    "args, text",
    [
        (["plan", "--algorithm", "astar", "--speed=1e9"], "speed must be in (0, 100] m/s"),
        (["plan", "--map", ""], "--map is empty"),
        (["experiment", "experiments/paper.toml", "--workers", "100000"], "--workers must be"),
    ],
)
def test_out_of_range_values_are_refused(args, text, capsys, tmp_path):
    code, _, err = run(args, capsys)
    assert code == 2 and text in err[-1]


def test_params_for_another_algorithm_are_refused_not_dropped(tmp_path, capsys):
    p = tmp_path / "best.toml"
    p.write_text('[[algorithms]]\nname = "ade"\npop = 9\n')
    code, _, err = run(["plan", "--params", str(p), "--algorithm", "astar"], capsys)
    assert code == 2 and err == [
        f"uavpath: error: --params {p} holds ade parameters, not for --algorithm astar"
    ]


def test_a_waypoint_below_the_takeoff_point_is_unsafe(tmp_path, capsys):
    m = tmp_path / "m.waypoints"
    m.write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t60.53\t26.95\t0\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t60.53\t26.95\t50\t1\n"
        "2\t0\t3\t16\t0\t0\t0\t0\t60.5301\t26.9501\t-50\t1\n"
    )
    code, out, _ = run(["check", str(m)], capsys)
    assert code == 1 and "50 m below the takeoff point" in out.splitlines()[-1]


def test_warnings_come_before_the_error_line(tmp_path, capsys):
    code, _, err = run(["plan", "--clearance", "3", "--speed=-1"], capsys)
    assert code == 2 and err[-1].startswith("uavpath: error:")
    assert any("warning" in e for e in err[:-1])  # --clearance without --altitude


def test_a_no_fly_path_that_is_a_folder_is_named_as_such(tmp_path, capsys):
    code, _, err = run(["grid", "--no-fly", str(tmp_path)], capsys)
    assert code == 2 and "is not a regular file" in err[-1]


def test_a_spec_with_a_missing_file_creates_nothing(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[map]\nno_fly = "nope.geojson"\n[[algorithms]]\nname = "astar"\n')
    out = tmp_path / "out"
    code, _, err = run(["experiment", str(spec), "--out", str(out)], capsys)
    assert code == 2 and not out.exists(), err


@pytest.mark.parametrize("where", ["a folder", "through a file"])
def test_a_db_that_cannot_be_a_file_is_bad_input_before_any_run(where, tmp_path, capsys):
    # issue 22, section 4: `experiment --db DIR` exited 3 ("unable to open database file")
    spec = tmp_path / "s.toml"
    spec.write_text('runs = 1\n[[algorithms]]\nname = "astar"\n')
    (tmp_path / "f").write_text("")
    db = tmp_path if where == "a folder" else tmp_path / "f" / "r.sqlite"
    out = tmp_path / "out"
    code, _, err = run(["experiment", str(spec), "--out", str(out), "--db", str(db)], capsys)
    assert code == 2 and len(err) == 1, err
    assert ("is a directory" if where == "a folder" else "is a file") in err[0]
    assert not out.exists()


def test_a_bug_still_ends_in_one_line_and_exit_3(monkeypatch, capsys):
    import uavpath.cli as cli

    def boom(args):
        raise RuntimeError("something impossible")

    monkeypatch.setattr(cli, "cmd_grid", boom)
    code, _, err = run(["grid"], capsys)
    assert code == 3 and len(err) == 1 and "internal error (RuntimeError" in err[0]

    def cannot_import(args):
        raise ImportError("libopenblas: cannot allocate memory", name="numpy")

    monkeypatch.setattr(cli, "cmd_grid", cannot_import)
    code, _, err = run(["grid"], capsys)
    assert code == 3 and err == [
        "uavpath: error: cannot load numpy: libopenblas: cannot allocate memory"
    ]


@pytest.mark.parametrize("cause", ["interrupt", "interrupted import", "broken import"])
def test_a_stop_while_the_parser_loads_its_modules_is_one_line(monkeypatch, capsys, cause):
    # The parser loads the planners' options and the mission module (numba, about 0.5 s):
    # a Ctrl-C or SIGTERM landing then (as a KeyboardInterrupt, or an ImportError caused by
    # one inside a C extension) is a stop, exit 130; a module that cannot load is exit 3.
    import uavpath.cli as cli

    def build():
        if cause == "interrupt":
            raise KeyboardInterrupt
        try:
            if cause == "interrupted import":
                raise KeyboardInterrupt
            raise OSError("libfoo.so: cannot open shared object file")
        except BaseException as e:
            raise ImportError("initialization failed", name="numba") from e

    monkeypatch.setattr(cli, "build_parser", build)
    code = main(["grid"])
    err = capsys.readouterr().err.strip().splitlines()
    if cause == "broken import":
        assert code == 3 and err == ["uavpath: error: cannot load numba: initialization failed"]
    else:
        assert code == 130 and err == ["uavpath: interrupted"]
