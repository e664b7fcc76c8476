"""The CLI under random options and corrupted files: an exit code that means something, never
a traceback, no temporary file left, no file of another run in the output folder.

Each example runs ``uavpath.cli.main`` in this process on small inputs (the courtyard OSM
file, a 24 x 24 Moving AI map, and corruptions of them), so that a hundred examples take
seconds. An exception escaping ``main`` is what a user would see as a traceback.
"""

import contextlib
import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from uavpath.cli import main
from uavpath.world.movingai import write_map

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Good and broken inputs, made once."""
    d = tmp_path_factory.mktemp("fuzz-inputs")
    osm = (DATA / "courtyard.osm").read_bytes()
    b = np.zeros((24, 24), bool)
    b[5:19, 11] = True
    write_map(d / "wall.map", b)
    out = {
        "osm": DATA / "courtyard.osm",
        "map": d / "wall.map",
        "missing": d / "missing.osm.pbf",
    }
    (d / "cut.osm").write_bytes(osm[: len(osm) // 2])
    (d / "noise.osm.pbf").write_bytes(np.random.default_rng(0).bytes(3000))
    (d / "empty.npz").write_bytes(b"")
    (d / "noise.npz").write_bytes(np.random.default_rng(1).bytes(500))
    np.savez(d / "wrong.npz", occupied=np.array(["a", "b"]), georef=np.array([1, 2, 3]))
    with zipfile.ZipFile(d / "half.npz", "w") as z:
        z.writestr("occupied.npy", b"\x93NUMPY garbage")
    (d / "bad.map").write_text("type octile\nheight 30\nwidth 30\nmap\n....\n")
    (d / "bad.toml").write_text("[[algorithms]\nname = ")
    (d / "nonutf.toml").write_bytes(b"\xff\xfe[[algorithms]]\nname = 'de'\n")
    (d / "params.toml").write_text('[[algorithms]]\nname = "de"\npop = 7\niterations = 2\n')
    (d / "bad.geojson").write_text('{"type": "Polygon", "coordinates": [[[0, 0], [1e400, 1]]]}')
    (d / "zone.geojson").write_text(
        json.dumps(
            {
                "type": "Polygon",
                "coordinates": [
                    [[10.0015, 50.0015], [10.002, 50.0015], [10.002, 50.0018], [10.0015, 50.0015]]
                ],
            }
        )
    )
    (d / "mission.waypoints").write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tnan\tx\n")
    for name in ("cut.osm", "noise.osm.pbf", "empty.npz", "noise.npz", "wrong.npz", "half.npz"):
        out[name] = d / name
    for name in ("bad.map", "bad.toml", "nonutf.toml", "params.toml", "bad.geojson"):
        out[name] = d / name
    out["zone.geojson"] = d / "zone.geojson"
    out["mission.waypoints"] = d / "mission.waypoints"
    return out


def _mix(good, bad):
    """Mostly good values (so that examples get past the parser into planning and
    writing), sometimes a bad one. Hypothesis favours small integers and first elements, so
    the good values are the small end."""
    return st.integers(0, 9).flatmap(
        lambda i: st.sampled_from(bad) if i == 9 else st.sampled_from(good)
    )


@pytest.fixture(scope="module")
def shared_out(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-out")


NUMBERS = _mix(["1", "2", "5", "3.5"], ["0", "-1", "1e308", "-1e308", "nan", "inf", "x", ""])
MAPS = _mix(
    ["osm", "map"],
    ["missing", "cut.osm", "noise.osm.pbf", "empty.npz", "noise.npz", "wrong.npz", "half.npz",
     "bad.map"],
)  # fmt: skip
CELLS = _mix(["1m", "2m", "1e-5deg"], ["1e-300deg", "0m", "-1m", "5", "1e9m"])
MARGINS = _mix(["0m", "1m", "0", "1"], ["-1m", "nanm", "600m", "1e9", "x"])
PAIRS = _mix(["1,1", "3,20", "20,3", "22,22"], ["-1,5", "999,999", "a,b", "1", ""])
LONLAT = _mix(["10.0001,50.0001", "10.0028,50.0019"], ["0,0", "nan,nan", "10,95"])


@st.composite
def argv(draw, files, out: Path):
    command = draw(st.sampled_from(["grid", "plan", "plan", "plan", "check"]))
    if command == "check":
        args = ["check", str(files[draw(st.sampled_from(["mission.waypoints", "osm"]))])]
        if draw(st.booleans()):
            args += ["--map", str(files[draw(MAPS)])]
        if draw(st.booleans()):
            args += ["--margin", draw(MARGINS)]
        if draw(st.booleans()):
            args += ["--clearance", draw(NUMBERS)]
        return args + (["--json"] if draw(st.booleans()) else [])
    args = [command, "--map", str(files[draw(MAPS)])]
    optional = {
        "--cell": CELLS,
        "--margin": MARGINS,
        "--altitude": NUMBERS,
        "--clearance": NUMBERS,
        "--default-height": NUMBERS,
        "--raster": _mix(["conservative", "centre"], ["other"]),
        "--no-fly": _mix(["zone.geojson"], ["bad.geojson", "missing"]),
    }
    algorithm = draw(_mix(["astar", "ade", "de", "all"], ["rrt"]))
    if command == "plan":
        args += ["--algorithm", algorithm]
        optional.update({"--start": PAIRS, "--goal": PAIRS, "--start-lonlat": LONLAT})
    if command == "plan" and (algorithm != "astar" or draw(st.integers(0, 9)) == 0):
        optional.update(
            {
                "--pop": _mix(["5", "7"], ["4", "1e9", "x", "True"]),
                "--iterations": _mix(["0", "1", "2"], ["-1", "1e9"]),
                "--regions": _mix(["1", "2", "3"], ["0", "65"]),
                "--F": NUMBERS,
                "--CR": _mix(["0.1", "0.9"], ["2", "nan"]),
                "--seed": _mix(["0", "1"], ["-1", "x"]),
                "--params": _mix(["params.toml"], ["bad.toml", "nonutf.toml", "missing"]),
            }
        )
    if command == "plan":
        optional.update(
            {
                "--speed": NUMBERS,
                "--end": _mix(["land", "rtl", "none"], ["fly"]),
                "--smooth": st.just(None),
            }
        )
    for flag, values in optional.items():
        if draw(st.integers(0, 3)) == 3:  # each option in some examples
            value = draw(values)
            if flag in ("--no-fly", "--params"):
                value = str(files[value]) if value in files else str(out / "missing")
            args += [flag] if value is None else [f"{flag}={value}"]  # "=": "-1" is a value
    if command == "plan" and algorithm not in ("astar", "rrt"):
        if not any(a.startswith("--pop") for a in args):  # keep DE and ADE runs small
            args += ["--pop", "6"]
        if not any(a.startswith("--iterations") for a in args):
            args += ["--iterations", "2"]
    if draw(st.integers(0, 2)):
        args += ["--out", str(out / ("grid.npz" if command == "grid" else "run"))]
    return args + (["--json"] if draw(st.booleans()) else [])


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,  # the same examples on every run: a failure is reproducible
)
@given(data=st.data())
def test_the_cli_never_crashes(files, shared_out, data):
    out = shared_out
    args = data.draw(argv(files, out))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(args)
        except SystemExit as e:  # argparse's own refusals
            code = e.code
    text = err.getvalue()
    event(f"{args[0]} exit {code}")
    assert code in (0, 1, 2, 3), (args, code, text)
    assert "Traceback" not in text, (args, text)
    assert "internal error" not in text, (args, text)  # the catch-all of main() is for bugs
    if code in (2, 3):
        assert text.strip() and "error" in text, (args, text)
    left = [p.name for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert not left, (args, left)
    run = out / "run"
    if run.is_dir() and (run / "run.json").exists():
        # One folder takes every example's run: the manifest must describe the files there
        # now (all of them this run's, byte for byte), whatever earlier runs left.
        manifest = json.loads((run / "run.json").read_text())
        for name, meta in manifest["files"].items():
            data = (run / name).read_bytes()
            assert len(data) == meta["bytes"], (args, name)
            assert hashlib.sha256(data).hexdigest() == meta["sha256"], (args, name)
