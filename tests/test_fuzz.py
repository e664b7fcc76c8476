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
import shapely
from hypothesis import HealthCheck, event, example, given, settings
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


@pytest.mark.slow(44)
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
    assert " encountered in " not in text, (args, text)  # numpy's floating-point warnings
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


# --- check: random mission files of every format -------------------------------------------

#: What mission/read.py's docstring promises the check flies or skips (written out again).
FLOWN = {16, 17, 18, 19, 20, 21, 22, 31, 93}
PASSIVE = {112, 114, 115, 178, 181, 182, 183, 184, 187, 189, 193, 195, 196, 197, 198, 200}
PASSIVE |= {201, 202, 203, 204, 205, 206, 207, 211, 214, 215, 216, 220, 530, 531, 532, 600}
PASSIVE |= {1000, 1001, 2000, 2001, 2003, 2500, 2501, 4501, 10001, 42600}
NAV_ABOVE = [213, 5000, 5001, 5002, 5003, 5004, 5100, 42702, 42703]
REFUSED_DO = [176, 177, 179, 180, 185, 186, 188, 190, 191, 192, 208, 212, 217, 218, 224, 601]

#: Points of the courtyard map (lon, lat): open ground, the yard, inside each building.
SPOTS = [
    (10.0016, 50.0010),
    (10.0016, 50.0018),
    (10.0007, 50.0007),
    (10.0004, 50.0010),
    (10.0023, 50.0004),
    (10.0023, 50.0014),
    (10.0028, 50.0009),
]
#: Mostly commands the check flies (so that examples get to the footprints), sometimes a
#: NAV or DO command it refuses, sometimes any number.
_SANE = [16, 16, 17, 18, 19, 31, 20, 21, 22, 178]
_ODD = [0, 30, 82, 84, 93, 111, 112, 113, 176, 177, 186, 192, 206, 601, 4242, 65535]
COMMANDS = st.integers(0, 9).flatmap(
    lambda i: (
        st.integers(0, 70000)
        if i == 9
        else st.sampled_from(_ODD + NAV_ABOVE + REFUSED_DO)
        if i == 8
        else st.sampled_from(_SANE)
    )
)
ITEM = st.fixed_dictionaries(
    {
        "cmd": COMMANDS,
        "frame": _mix([3, 3, 6], [0, 5, 10, 11, 2]),
        "spot": st.sampled_from([*SPOTS, (0.0, 0.0)]),
        "alt": st.sampled_from([0.0, 10.0, 30.0, 60.0]),
        "p2": st.sampled_from([0.0, 5.0, 20.0, 60.0]),
        "p3": st.sampled_from([0.0, 0.5, 5.0, 20.0, -20.0, 60.0, 400.0]),
    }
)


def _item(cmd, spot, *, frame=3, alt=30.0, p2=0.0, p3=0.0):
    return {"cmd": cmd, "frame": frame, "spot": spot, "alt": alt, "p2": p2, "p3": p3}


@pytest.fixture(scope="module")
def courtyard_footprints():
    from tests.safety.independent import read_footprints

    return [f.polygon for f in read_footprints(DATA / "courtyard.osm", "EPSG:32632")]


def _utm(points):
    import pyproj

    tr = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    return [tr.transform(lo, la) for lo, la in points]


def _mission_file(d: Path, fmt: str, items, fences, kml_lines, reference) -> Path:
    home = SPOTS[0]
    if fmt == "waypoints":
        rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home[1]}\t{home[0]}\t0\t1"]
        for i, it in enumerate(items, start=1):
            lo, la = it["spot"]
            ps = [1, it["p2"], it["p3"], 0, la, lo, it["alt"]]
            rows.append("\t".join(map(str, [i, 0, it["frame"], it["cmd"], *ps, 1])))
        (d / "m.waypoints").write_text("\n".join(rows) + "\n")
        return d / "m.waypoints"
    if fmt == "plan":
        simple = [
            {
                "type": "SimpleItem",
                "command": it["cmd"],
                "frame": it["frame"],
                "params": [1, it["p2"], it["p3"], None, it["spot"][1], it["spot"][0], it["alt"]],
            }
            for it in items
        ]
        polygons = [
            {"inclusion": inc, "polygon": [[la, lo] for lo, la in ring], "version": 1}
            for inc, ring in fences
        ]
        doc = {
            "fileType": "Plan",
            "geoFence": {"circles": [], "polygons": polygons, "version": 2},
            "mission": {"items": simple, "plannedHomePosition": [home[1], home[0], 0]},
            "rallyPoints": {"points": [], "version": 2},
        }
        (d / "m.plan").write_text(json.dumps(doc))
        return d / "m.plan"
    if fmt == "geojson":
        feats = [
            {
                "type": "Feature",
                "properties": {"altitude_reference": reference} if reference else {},
                "geometry": {"type": "LineString", "coordinates": [list(c) for c in line]},
            }
            for line in kml_lines
        ]
        (d / "m.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
        return d / "m.geojson"
    placemarks = "".join(
        "<Placemark><LineString><altitudeMode>relativeToGround</altitudeMode><coordinates>"
        + " ".join(",".join(map(str, c)) for c in line)
        + "</coordinates></LineString></Placemark>"
        for line in kml_lines
    )
    (d / "m.kml").write_text(
        f'<kml xmlns="http://www.opengis.net/kml/2.2"><Document>{placemarks}</Document></kml>'
    )
    return d / "m.kml"


@pytest.fixture(scope="module")
def dem(tmp_path_factory):
    """A 20 m hill on a 100 m plateau under the courtyard (GeoTIFF, EPSG:4326, 0.0005 deg)."""
    import rasterio
    from rasterio.transform import from_origin

    path = tmp_path_factory.mktemp("dem") / "hill.tif"
    lon = 9.99 + 0.0005 * np.arange(41)
    lat = 50.01 - 0.0005 * np.arange(41)
    gx, gy = np.meshgrid(lon, lat)
    z = 100.0 + 20.0 * np.exp(-(((gx - 10.002) / 0.001) ** 2 + ((gy - 50.001) / 0.0007) ** 2))
    with rasterio.open(
        path, "w", driver="GTiff", width=41, height=41, count=1, dtype="float32",
        crs="EPSG:4326", transform=from_origin(9.98975, 50.01025, 0.0005, 0.0005),
    ) as dst:  # fmt: skip
        dst.write(z.astype(np.float32), 1)
    return path


def _square(centre, half):
    lo, la = centre
    return [
        (lo - half, la - half),
        (lo + half, la - half),
        (lo + half, la + half),
        (lo - half, la + half),
    ]


@pytest.mark.parametrize("fmt", ["waypoints", "plan", "geojson", "kml"])
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)
@given(
    items=st.lists(ITEM, min_size=1, max_size=5),
    fences=st.lists(
        st.tuples(st.booleans(), st.sampled_from(SPOTS), st.sampled_from([3e-5, 1e-4, 3e-4])),
        max_size=2,
    ),
    lines=st.integers(0, 3).flatmap(
        lambda n: st.lists(
            st.lists(
                st.tuples(st.sampled_from(SPOTS), st.sampled_from([None, 0.0, 10.0, 40.0])),
                min_size=1,
                max_size=4,
            ),
            min_size=1 + (n == 3),
            max_size=1 + 2 * (n == 3),
        )
    ),
    reference=st.sampled_from(
        ["", "metres above the takeoff point (flat ground assumed)", "metres above mean sea level"]
    ),
    clearance=st.booleans(),
    terrain=st.booleans(),
)
# Cases every run tries whatever the draws: a 60 m loiter circle through the courtyard
# building (and two lines, the second into a building); a waypoint inside an exclusion fence.
@example(
    items=[_item(22, (0.0, 0.0)), _item(18, SPOTS[0], p3=60.0)],
    fences=[],
    lines=[[(SPOTS[0], 10.0), (SPOTS[1], 10.0)], [(SPOTS[1], 10.0), (SPOTS[4], 10.0)]],
    reference="",
    clearance=False,
    terrain=False,
)
@example(
    items=[_item(22, (0.0, 0.0)), _item(16, SPOTS[1]), _item(31, SPOTS[0], p2=20.0)],
    fences=[(False, SPOTS[1], 1e-4)],
    lines=[[(SPOTS[0], None), (SPOTS[4], None)]],
    reference="",
    clearance=True,
    terrain=True,
)
# Over the terrain: 30 m above home, over the hill's flank (passes); 30 m AMSL, under it.
@example(
    items=[_item(22, (0.0, 0.0)), _item(16, SPOTS[1]), _item(21, SPOTS[1], alt=0.0)],
    fences=[],
    lines=[[(SPOTS[0], 140.0), (SPOTS[1], 140.0)]],
    reference="metres above mean sea level",
    clearance=True,
    terrain=True,
)
@example(
    items=[_item(22, (0.0, 0.0), frame=0), _item(16, SPOTS[1], frame=0)],
    fences=[],
    lines=[[(SPOTS[0], 30.0), (SPOTS[1], 30.0)]],
    reference="metres above mean sea level",
    clearance=False,
    terrain=True,
)
def test_check_never_passes_what_it_cannot_verify(
    tmp_path_factory, courtyard_footprints, dem, fmt, items, fences, lines, reference, clearance,
    terrain,
):  # fmt: skip
    d = tmp_path_factory.mktemp("check")
    # The lines of GeoJSON/KML: all vertices with an altitude or none (mixing is allowed).
    vertex_lines = [
        [(lo, la) if z is None else (lo, la, z) for (lo, la), z in line] for line in lines
    ]
    rings = [(inc, _square(c, h)) for inc, c, h in fences]
    path = _mission_file(d, fmt, items, rings, vertex_lines, reference)
    args = ["check", str(path), "--map", str(DATA / "courtyard.osm"), "--margin", "1m"]
    if clearance:
        args += ["--clearance", "2", "--default-height", "5"]
    if terrain:
        args += ["--terrain", str(dem)]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(args)
        except SystemExit as e:
            code = e.code
    text = err.getvalue()
    loiters = fmt in ("waypoints", "plan") and any(it["cmd"] in (17, 18, 19, 31) for it in items)
    event(
        f"check {fmt} exit {code}" + (" with a loiter" if loiters else "")
        + (" over a terrain" if terrain else "")
    )  # fmt: skip
    assert code in (0, 1, 2), (args, code, text)
    assert "Traceback" not in text and "internal error" not in text, text
    assert " encountered in " not in text, text  # numpy's floating-point warnings
    lines_out = [ln for ln in text.splitlines() if not ln.startswith("uavpath: warning:")]
    if code == 2:
        assert len(lines_out) == 1 and lines_out[0].startswith("uavpath: error:"), text
    if fmt in ("waypoints", "plan"):
        cmds = [it["cmd"] for it in items]
        if any(c not in FLOWN | PASSIVE for c in cmds):
            assert code == 2, (items, text)  # an unmodelled or refused item: unverifiable
        used = [it for it in items if it["cmd"] in (16, 17, 18, 19, 22, 31)]
        if terrain and any(it["frame"] in (10, 11) for it in used):
            assert code != 0, (items, text)  # terrain following: no straight leg to check
        elif clearance and not terrain and any(it["frame"] in (0, 5, 10, 11) for it in used):
            assert code != 0, (items, text)  # an altitude in another datum, with --clearance
    elif len(lines) > 1:
        assert code == 2, (fmt, lines, text)  # a second line: which is flown is not known
    elif terrain and any(z is not None for _, z in lines[0]):
        if fmt == "kml" or not reference:
            assert code != 0, (fmt, lines, text)  # above the ground or the ellipsoid
    elif clearance and any(z is not None for _, z in lines[0]):
        if fmt == "kml" or reference != "metres above the takeoff point (flat ground assumed)":
            assert code != 0, (fmt, lines, text)  # altitudes not above home
    if terrain and fmt in ("waypoints", "plan") and items[1:] and items[1]["frame"] == 0:
        if items[1]["cmd"] == 16 and items[1]["alt"] == 30.0 and code != 2:
            assert code == 1, (items, text)  # 30 m AMSL: under the 100 m plateau
    if code != 0:
        return
    if terrain and fmt in ("waypoints", "plan"):
        # over the terrain every waypoint and loiter centre flown is the clearance above the
        # DEM's ground there (read with rasterio); relative altitudes stand on home's ground
        from tests.safety.terrain_reference import Dem

        ground = Dem(dem).ground
        home = float(ground([SPOTS[0][0]], [SPOTS[0][1]])[0])
        need = 2.0 if clearance else 0.0
        for it in items:
            if it["cmd"] in (16, 17, 18, 19, 31) and it["spot"] != (0.0, 0.0):
                amsl = it["alt"] + (0.0 if it["frame"] in (0, 5) else home)
                under = float(ground([it["spot"][0]], [it["spot"][1]])[0])
                assert amsl >= under + need - 0.02, (it, amsl, under)
    # Passed: an independent look at what must then hold. No loiter circle (the real
    # circle, buffered in UTM) comes within the margin of a footprint...
    if fmt in ("waypoints", "plan"):
        for it in items:
            r = abs(it["p2"] if it["cmd"] == 31 else it["p3"])
            if it["cmd"] in (17, 18, 19, 31) and r > 0 and it["spot"] != (0.0, 0.0):
                ((x, y),) = _utm([it["spot"]])
                ring = shapely.Point(x, y).buffer(r, quad_segs=64).exterior
                assert all(ring.distance(f) >= 1.0 - 0.02 for f in courtyard_footprints), it
    # ... and no given position of the mission enters an exclusion fence or leaves an
    # inclusion fence of the .plan.
    if fmt == "plan":
        spots = [
            it["spot"]
            for it in items
            if it["spot"] != (0.0, 0.0) and it["cmd"] in (16, 17, 18, 19, 31)
        ]
        for inc, ring in rings:
            poly = shapely.Polygon(_utm(ring))
            for p in _utm([SPOTS[0], *spots]):
                inside = poly.buffer(0.02).contains(shapely.Point(p))
                assert inside if inc else poly.distance(shapely.Point(p)) >= 1.0 - 0.02, (ring, p)
