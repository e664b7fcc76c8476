"""The command line as a user meets it: exit codes, one-line errors, files written."""

import json
import subprocess
import sys
import time
import types

import numpy as np
import pytest

from uavpath.cli import main

FAST = ["--pop", "10", "--iterations", "5", "--seed", "3"]


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_grid_json_on_the_papers_grid(capsys):
    code, out, err = run(
        [
            "grid",
            "--cell",
            "1e-4deg",
            "--bbox",
            "26.93,60.52,26.97,60.54",
            "--margin",
            "1",
            "--raster",
            "centre",
            "--json",
        ],
        capsys,
    )
    assert code == 0
    d = json.loads(out)
    assert (d["width"], d["height"]) == (400, 200)
    assert d["cell"] == {"value": 1e-4, "unit": "deg"}
    assert d["bbox"] == [26.93, 60.52, 26.97, 60.54]
    assert d["buildings"] > 1600 and 0.1 < d["occupied_fraction"] < 0.3


def test_grid_writes_npz_and_png(tmp_path, capsys):
    code, out, _ = run(
        ["grid", "--out", str(tmp_path / "g.npz"), "--png", str(tmp_path / "g.png")], capsys
    )
    assert code == 0
    with np.load(tmp_path / "g.npz") as z:
        assert {"occupied", "buildings", "georef"} <= set(z.files)
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, match",
    [
        (["grid", "--map", "/nonexistent/city.osm.pbf"], "not found"),
        (["grid", "--bbox", "26.97,60.52,26.93,60.54"], "inverted"),
        (["grid", "--bbox", "1,1,2,2"], "outside the data"),
        (["grid", "--cell", "0m"], "cell size must be > 0"),
        (["grid", "--cell=-1deg"], "cell size must be > 0"),
        (["grid", "--cell", "0.01m"], "exceeds the limit"),
        (["grid", "--margin", "-2"], "margin"),
        (["plan", "--start=-5,3", "--algorithm", "astar"], "outside"),
        (["plan", "--start", "abc", "--algorithm", "astar"], "two numbers"),
        (["plan", "--start-lonlat", "10,10", "--algorithm", "astar"], "outside the map (map box"),
        (["plan", "--algorithm", "ade", "--regions", "0"], "regions"),
        (["plan", "--algorithm", "ade", "--F", "5"], "F must be in"),
        (["plan", "--algorithm", "de", "--CR", "2"], "CR must be in"),
        (["plan", "--algorithm", "de", "--pop", "2"], "NP"),
        (["plan", "--algorithm", "de", "--strategy", "DE/x/9"], "unknown DE strategy"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, match, capsys):
    code, out, err = run(args, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in err


def test_unknown_algorithm_is_refused_by_argparse_with_exit_code_2(capsys):
    # argparse rejects a value outside --algorithm's choices before main() runs a command:
    # it raises SystemExit(2), the same code as every other bad input, and names the choices.
    with pytest.raises(SystemExit) as e:
        main(["plan", "--algorithm", "rrt"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'rrt'" in err and "'astar'" in err and "Traceback" not in err


def test_corrupt_map_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.osm.pbf"
    p.write_bytes(b"garbage" * 50)
    code, _, err = run(["grid", "--map", str(p)], capsys)
    assert code == 2 and "cannot read OSM file" in err


def test_start_inside_a_building_names_the_nearest_free_cell(capsys, city):
    y, x = np.argwhere(city.buildings)[100]
    code, _, err = run(["plan", "--algorithm", "astar", "--start", f"{x},{y}"], capsys)
    assert code == 2 and "inside a building" in err and "nearest free cell" in err


def test_unreachable_goal_exits_1(tmp_path, capsys):
    from uavpath.world.movingai import write_map

    b = np.zeros((10, 10), bool)
    b[:, 5] = True
    write_map(tmp_path / "wall.map", b)
    for algo in ("astar", "ade"):
        code, _, err = run(
            [
                "plan",
                "--map",
                str(tmp_path / "wall.map"),
                "--start",
                "0,0",
                "--goal",
                "9,9",
                "--algorithm",
                algo,
                *(FAST if algo != "astar" else []),  # A* takes no DE flags: they are refused
            ],
            capsys,
        )
        assert code == 1 and "no collision-free path" in err


def test_plan_all_writes_figures_and_missions(tmp_path, capsys):
    code, out, err = run(
        [
            "plan",
            "--algorithm",
            "all",
            "--cell",
            "1e-4deg",
            "--out",
            str(tmp_path),
            "--smooth",
            *FAST,
        ],
        capsys,
    )
    assert code == 0, err
    assert "A*" in out and "ADE (D=4)" in out and "DE" in out
    for name in (
        "paths.png",
        "convergence.png",
        "astar.plan",
        "astar.kml",
        "astar.geojson",
        "astar.waypoints",
        "ade.plan",
        "ade.kml",
        "ade.geojson",
        "ade.waypoints",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not list(tmp_path.glob(".*.tmp"))


def test_plan_json_has_every_field(capsys):
    code, out, _ = run(["plan", "--algorithm", "all", "--cell", "1e-4deg", "--json", *FAST], capsys)
    docs = json.loads(out)
    assert [d["algorithm"] for d in docs] == ["astar", "de", "ade"]
    for d in docs:
        assert {
            "status",
            "path",
            "cost",
            "steps",
            "length_m",
            "seconds",
            "evaluations",
            "generations",
            "history",
            "seed",
            "algorithm",
            "params",
        } <= set(d)
    a, ade = docs[0], docs[2]
    assert ade["cost"] >= a["cost"] - 1e-9
    assert a["steps"] == len(a["path"]) - 1
    assert ade["params"]["regions"] == 4 and ade["seed"] == 3


def _default_cell(city, lon, lat):
    """The cell of the default grid (5 m UTM 35N cells) holding lon/lat, by pyproj alone."""
    from pyproj import Transformer

    geo = city.georef
    assert (geo.kind, geo.crs, geo.cell) == ("metric", "EPSG:32635", 5.0)
    u, v = Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True).transform(lon, lat)
    return int((u - geo.origin[0]) // 5.0), int((v - geo.origin[1]) // 5.0)


def test_plan_lonlat_endpoints(capsys, city):
    # Both points lie on free cells of the default grid: the path runs between the cells
    # that contain them.
    start, goal = (26.94, 60.526), (26.96, 60.535)
    code, out, err = run(
        [
            "plan",
            "--algorithm",
            "astar",
            "--start-lonlat",
            f"{start[0]},{start[1]}",
            "--goal-lonlat",
            f"{goal[0]},{goal[1]}",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    d = json.loads(out)
    assert d["status"] == "exact"
    assert tuple(d["path"][0]) == _default_cell(city, *start)
    assert tuple(d["path"][-1]) == _default_cell(city, *goal)


def test_plan_lonlat_on_a_building_exits_2_naming_the_cell(capsys, city):
    # 26.94, 60.525 falls on a building of the default grid: bad input, not a silent move.
    code, _, err = run(
        [
            "plan",
            "--algorithm",
            "astar",
            "--start-lonlat",
            "26.9400,60.5250",
            "--goal-lonlat",
            "26.9600,60.5350",
        ],
        capsys,
    )
    x, y = _default_cell(city, 26.94, 60.525)
    assert code == 2
    assert f"start ({x}, {y}) is inside a building" in err and "nearest free cell" in err


def test_console_script_runs_as_a_module():
    r = subprocess.run(
        [sys.executable, "-m", "uavpath.cli", "grid", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and json.loads(r.stdout)["width"] > 0


@pytest.mark.parametrize(
    "files, text",
    [
        (["--out", "{d}/g.png", "--png", "{d}/g.png"], "--out and --png name one file"),
        (["--png", "{d}/g.svg"], "--png writes a PNG picture"),
        (["--png", "{d}/g.jpg"], "--png writes a PNG picture"),
    ],
)
def test_grid_refuses_one_path_for_two_files_and_a_picture_that_is_not_png(
    files, text, tmp_path, capsys
):
    args = [a.format(d=tmp_path) for a in files]
    code, _, err = run(["grid", "--bbox", "26.935,60.525,26.945,60.530", *args], capsys)
    assert code == 2 and text in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing lost


def test_cli_errors_name_flags_not_python_keywords(capsys):
    # a library message names map options by their Python names; the CLI says the flags
    code, _, err = run(["plan", "--bbox", "26.935,60.525,26.945,60.530", "--risk-weight", "2"],
                       capsys)  # fmt: skip
    assert code == 2, err
    assert "--risk or --cost-raster" in err and "cost_raster" not in err, err


@pytest.mark.parametrize("to_file", [False, True])
def test_the_console_script_ends_without_teardown_and_loses_nothing(tmp_path, to_file):
    # plan, grid, check and view end with os._exit (the teardown took 0.6-1.1 s after a
    # plan over Monaco): the printed JSON (to a pipe or a file), the warnings on stderr, the
    # files written and the exit code are the command's. A mission that fails its check is
    # exit 1, whatever the way out.
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "uavpath.cli", "plan", "--algorithm", "all", "--seed", "3",
           "--iterations", "5", "--bbox", "26.935,60.525,26.945,60.530", "--json",
           "--out", str(out)]  # fmt: skip
    if to_file:
        with open(tmp_path / "stdout.json", "w") as f:
            r = subprocess.run(cmd, stdout=f, stderr=subprocess.PIPE, text=True, timeout=300)
        printed = (tmp_path / "stdout.json").read_text()
    else:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        printed = r.stdout
    assert r.returncode == 0, r.stderr
    rows = json.loads(printed)
    assert [row["algorithm"] for row in rows] == ["astar", "de", "ade"]
    manifest = json.loads((out / "run.json").read_text())
    for name, meta in manifest["files"].items():
        assert (out / name).stat().st_size == meta["bytes"]
    check = subprocess.run(
        [sys.executable, "-m", "uavpath.cli", "check", str(out / "astar.waypoints"),
         "--margin", "40m"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert check.returncode == 1 and "UNSAFE" in check.stdout.upper(), check.stdout


@pytest.mark.parametrize(
    "command, code, torn_down",
    [
        (["grid", "--json"], 0, False),
        (["check", "missing.waypoints"], 2, False),  # bad input ends at once too
        (["experiment", "missing.toml"], 2, True),  # process pools, Dask: the usual way
    ],
)
def test_which_commands_skip_the_interpreters_teardown(command, code, torn_down):
    script = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('torn down', file=sys.stderr))\n"
        "from uavpath.cli import main\n"
        f"sys.argv = ['uavpath', *{command!r}]\n"
        "sys.exit(main())\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == code, r.stderr
    assert ("torn down" in r.stderr) is torn_down


# Functions compiled as importlib's: ``cb`` and ``_get_module_lock`` take its global lock
# before their ``try``; ``acquire`` (a module lock's, waiting for another thread's import)
# does not.
_IMPORTLIB = compile(
    "".join(f"def {name}(f):\n    return f(sys._getframe())\n"
            for name in ("cb", "_get_module_lock", "acquire")),
    "<frozen importlib._bootstrap>",
    "exec",
)  # fmt: skip


def test_a_stop_inside_importlibs_own_code_is_sent_again_not_lost():
    # issue 22: a SIGTERM handled while the main thread ran importlib's module-lock callback
    # was swallowed there ("Exception ignored in ... cb") with the import lock held, and
    # the plan hung for ever (1 in ~70 SIGTERMs in its first two seconds). The handler
    # raises nowhere in importlib's code: it sends the signal again, and the stop comes
    # once the main thread is out of it.
    import signal

    from uavpath import cli

    ns = {"sys": sys}
    exec(_IMPORTLIB, ns)
    previous = signal.signal(signal.SIGTERM, cli._terminate)
    try:
        for name in ("cb", "_get_module_lock"):
            try:
                ns[name](lambda frame: cli._terminate(signal.SIGTERM, frame))
            except KeyboardInterrupt:  # not let through: it would stop the whole session
                pytest.fail(f"the stop was raised inside importlib's {name}")
            with pytest.raises(KeyboardInterrupt):
                time.sleep(5)  # the signal sent again ends this at once
    finally:
        signal.signal(signal.SIGTERM, previous)
    with pytest.raises(KeyboardInterrupt):  # waiting for another thread's import: at once
        ns["acquire"](lambda frame: cli._terminate(signal.SIGTERM, frame))
    with pytest.raises(KeyboardInterrupt):  # anywhere else: at once
        cli._terminate(signal.SIGTERM, sys._getframe())


def test_a_stop_sent_again_too_often_is_raised_where_it_lands(monkeypatch):
    # A bound on the sending again: should the main thread stay in importlib's locking
    # code, the stop is raised there after _AGAIN_TIMES tries rather than never.
    import signal

    from uavpath import cli

    ns = {"sys": sys}
    exec(_IMPORTLIB, ns)
    sent = []
    monkeypatch.setattr(cli.threading, "Timer", lambda *a: _Recorded(sent))
    monkeypatch.setattr(cli._Final, "again", 0)
    monkeypatch.setattr(cli._Final, "timer", None)
    monkeypatch.setattr(cli._Final, "pending", False)
    monkeypatch.setattr(cli._Final, "signum", None)
    for _ in range(cli._AGAIN_TIMES):
        ns["cb"](lambda frame: cli._terminate(signal.SIGTERM, frame))
    assert len(sent) == cli._AGAIN_TIMES
    with pytest.raises(KeyboardInterrupt):
        ns["cb"](lambda frame: cli._terminate(signal.SIGTERM, frame))
    assert cli._Final.again == cli._AGAIN_TIMES  # the stop sent again counts on
    with pytest.raises(KeyboardInterrupt):  # a new stop (none pending) starts afresh
        cli._terminate(signal.SIGTERM, sys._getframe())
    assert cli._Final.again == 0


class _StopInDel:
    """An object whose ``__del__`` receives the stop, where Python swallows exceptions."""

    def __del__(self):
        import signal

        from uavpath import cli

        cli._terminate(signal.SIGTERM, sys._getframe())


def test_a_stop_swallowed_in_a_finaliser_is_sent_again_not_lost(monkeypatch, capsys):
    # issue 22: a stop raised in a __del__ or a weakref callback (a ThreadPoolExecutor
    # leaves one) was handed to sys.unraisablehook ("Exception ignored in ...") and the
    # command ran on to its end as if never stopped. While a command runs, such a stop is
    # sent again.
    import signal

    from uavpath import cli

    def command(argv):  # the stop lands in a finaliser, then the command runs on
        _StopInDel()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            time.sleep(0.01)
        return 0, None

    swallowed = []  # the hook that was there (pytest's own, under pytest) hears nothing
    monkeypatch.setattr(sys, "unraisablehook", swallowed.append)
    monkeypatch.setattr(cli, "_start", command)
    t0 = time.monotonic()
    assert main(["plan"]) == 130
    assert time.monotonic() - t0 < 1.5
    assert swallowed == [] and "ran on" not in capsys.readouterr().err
    assert sys.unraisablehook == swallowed.append  # an in-process caller gets its hook back
    # other exceptions a finaliser raises still reach the hook that was there
    monkeypatch.setattr(cli._Final, "unraisable", swallowed.append)
    monkeypatch.setattr(cli._Final, "signum", signal.SIGTERM)
    cli._unraisable(types.SimpleNamespace(exc_value=ValueError("x")))
    assert [type(a.exc_value) for a in swallowed] == [ValueError]


def test_a_stop_swallowed_again_and_again_is_sent_a_bounded_number_of_times(monkeypatch, capsys):
    # A stop sent again that lands in a finaliser again counts on (it used to start the
    # count afresh each time it was raised, so it was sent every 10 ms for ever); past
    # _AGAIN_TIMES it is given to the hook that was there, and main() says it was lost.
    import signal

    from uavpath import cli

    sent, swallowed = [], []
    monkeypatch.setattr(cli.threading, "Timer", lambda *a: _Recorded(sent))
    stop = types.SimpleNamespace(exc_value=KeyboardInterrupt())

    def command(argv):
        for _ in range(cli._AGAIN_TIMES + 1):  # raised, swallowed, sent again, ...
            with pytest.raises(KeyboardInterrupt):
                cli._terminate(signal.SIGTERM, sys._getframe())
            cli._unraisable(stop)
        return 0, None

    monkeypatch.setattr(sys, "unraisablehook", swallowed.append)
    monkeypatch.setattr(cli, "_start", command)
    assert main(["plan"]) == 0
    assert len(sent) == cli._AGAIN_TIMES and swallowed == [stop]
    assert "a stop came inside finalisers" in capsys.readouterr().err
    assert not cli._Final.lost and cli._Final.again == 0  # the next run starts afresh


def test_a_main_inside_a_running_main_keeps_the_hook_chain(monkeypatch):
    # A main() called while one runs found our own hook and, keeping it as "the one that
    # was there", left sys.unraisablehook calling itself for ever (RecursionError).
    from uavpath import cli

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    inner = []

    def command(argv):
        if argv == ["outer"]:
            inner.append(main(["inner"]))
        assert sys.unraisablehook is cli._unraisable
        cli._unraisable(types.SimpleNamespace(exc_value=ValueError(argv[0])))
        return 0, None

    monkeypatch.setattr(cli, "_start", command)
    assert main(["outer"]) == 0 and inner == [0]
    assert sys.unraisablehook == seen.append
    assert [str(a.exc_value) for a in seen] == ["inner", "outer"]


class _Recorded:
    """A timer that records its start instead of running."""

    def __init__(self, sent):
        self.sent, self.daemon = sent, False

    def start(self):
        self.sent.append(self)

    def cancel(self):
        pass


def test_an_in_process_run_leaves_the_stop_handler_as_it_found_it(capsys):
    # A direct use of the handler after an in-process main() (tests) raises as before:
    # main() used to leave its "settled" flag set, so the handler then ignored the stop.
    import signal

    from uavpath import cli

    assert main(["grid", "--cell", "1e-3deg"]) == 0
    with pytest.raises(KeyboardInterrupt):
        cli._terminate(signal.SIGTERM, sys._getframe())
