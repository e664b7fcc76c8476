"""report.html: self-contained, offline, and showing what the run computed, in a real browser.

The browser tests drive Debian's Chromium (``/usr/bin/chromium``, installed by ``make test``
when missing) through Playwright, with no browser download; they are skipped, with the
reason, only when no Chromium or no Playwright can be found. The mission files are read back
with pymavlink, not with uavpath.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
from pathlib import Path

import pytest

from uavpath.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLOW = ["plan", "--algorithm", "all", "--seed", "5", "--iterations", "20", "--json"]


def _plan(out: Path, *extra: str) -> list[dict]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main([*FLOW, *extra, "--out", str(out)])
    assert code in (0, 1)
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return out, _plan(out)


def test_the_page_is_one_file_that_asks_for_nothing(run):
    out, _ = run
    html = (out / "report.html").read_text()
    manifest = json.loads((out / "run.json").read_text())
    assert "report.html" in manifest["files"]
    # no external script, stylesheet, image or font: everything is inline
    assert not re.search(r"<script[^>]+src=", html) and "<link" not in html
    assert not re.search(r"url\((?!#default#VML)", html.split("<script>")[0])
    assert "(c) OpenStreetMap contributors, ODbL" in html
    assert "Leaflet 1.9.4" in html  # the vendored library, with its notice


def test_view_opens_the_report_and_refuses_a_folder_without_one(run, tmp_path, monkeypatch):
    out, _ = run
    opened = []
    monkeypatch.setattr("webbrowser.open", lambda uri: opened.append(uri) or True)
    assert main(["view", str(out)]) == 0
    assert main(["view", str(out / "report.html")]) == 0
    assert opened == [(out / "report.html").resolve().as_uri()] * 2
    assert main(["view", str(tmp_path)]) == 2  # a folder without a report
    assert main(["view", str(out / "run.json")]) == 2  # a file that is not a page
    assert main(["view", str(tmp_path / "nothing")]) == 2


# --- in a real browser -------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.skip("no Chromium on this machine (make test installs Debian's chromium)")
    sync = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    with sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, run):
    out, _ = run
    pg = browser.new_page(viewport={"width": 1400, "height": 900})
    errors, requests = [], []
    pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("request", lambda r: requests.append(r.url))
    url = (out / "report.html").resolve().as_uri()
    pg.goto(url)
    pg.wait_for_function("window.UAVPATH && window.UAVPATH.ready", timeout=20_000)
    pg.errors, pg.requests, pg.url_ = errors, requests, url
    yield pg
    pg.close()


def test_the_page_loads_without_errors_or_requests_and_can_be_seen(page, tmp_path):
    assert page.errors == []
    outside = [u for u in page.requests if u != page.url_ and not u.startswith("data:")]
    assert outside == []
    shot = tmp_path / "report.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 50_000  # a drawn map, not a blank page


def _cells(page, algorithm):
    return page.eval_on_selector(
        f"tr[data-algorithm='{algorithm}']", "tr => [...tr.cells].map(c => c.textContent)"
    )


def test_the_table_shows_the_numbers_of_json(page, run):
    _, docs = run
    for d in docs:
        label, status, cost, steps, length, clearance, seconds = _cells(page, d["algorithm"])
        assert status == d["status"]
        assert cost == (f"{d['cost']:.2f}" if d["cost"] is not None else "-")
        assert int(steps) == d["steps"]
        assert length == (f"{d['length_m']:.1f}" if d["length_m"] is not None else "-")
        want = "-" if d["clearance_m"] is None else f"{d['clearance_m']:.2f}"
        assert clearance == want
        assert seconds == f"{d['seconds']:.3f}"
    seed = page.text_content("#seed")
    assert int(seed) == next(d["seed"] for d in docs if d["seed"] is not None) == 5


def _flown(path: Path) -> list[tuple[float, float]]:
    """Positions the mission flies through (takeoff and waypoints), read by pymavlink."""
    from pymavlink import mavutil, mavwp

    w = mavwp.MAVWPLoader()
    w.load(str(path))
    items = [w.wp(i) for i in range(1, w.count())]  # item 0 is home
    keep = (mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, mavutil.mavlink.MAV_CMD_NAV_WAYPOINT)
    return [(it.y, it.x) for it in items if it.command in keep]


def test_each_path_has_the_vertices_of_its_mission(page, run):
    out, docs = run
    flown_any = False
    for d in docs:
        f = out / f"{d['algorithm']}.waypoints"
        if not f.exists():
            continue
        flown = _flown(f)
        verts = page.evaluate(
            "a => window.UAVPATH.paths[a].getLatLngs().map(p => [p.lng, p.lat])", d["algorithm"]
        )
        assert len(verts) == len(flown)
        for (lon, lat), (flon, flat) in zip(verts, flown, strict=True):
            assert abs(lon - flon) < 1e-6 and abs(lat - flat) < 1e-6
        flown_any = True
    assert flown_any


def _click_latlng(page, lat, lon):
    box = page.locator("#map").bounding_box()
    pt = page.evaluate(
        "ll => { const p = window.UAVPATH.map.latLngToContainerPoint(ll); return [p.x, p.y]; }",
        [lat, lon],
    )
    page.mouse.click(box["x"] + pt[0], box["y"] + pt[1])


def test_clicking_a_waypoint_shows_its_lon_lat(page, run):
    out, _ = run
    flown = _flown(out / "astar.waypoints")
    k = len(flown) // 2
    lon, lat = flown[k]
    hide = "g => Object.entries(window.UAVPATH.groups).forEach(([a, l]) => a === g || l.remove())"
    page.evaluate(hide, "astar")  # the other paths' markers could lie on top
    _click_latlng(page, lat, lon)
    popup = page.wait_for_selector(".wp-popup", timeout=5_000)
    text = popup.text_content()
    assert f"lon {lon:.7f}" in text and f"lat {lat:.7f}" in text, text
    assert "waypoint" in text and "altitude 50" in text
    page.evaluate(
        "() => { const u = window.UAVPATH; u.map.closePopup();"
        " Object.values(u.groups).forEach(l => l.addTo(u.map)); }"
    )


def test_clicking_the_map_gives_the_cell_and_lon_lat(page, run, city):
    grid = city
    x, y = 200, 150  # a cell; click its centre
    lon, lat = grid.georef.cell_to_lonlat(x, y)
    page.evaluate("() => { window.UAVPATH.layers.buildings.remove(); }")  # click the map
    _click_latlng(page, float(lat), float(lon))
    popup = page.wait_for_selector(".click-popup", timeout=5_000)
    text = popup.text_content()
    m = re.search(r"cell \((\d+), (\d+)\)", text)
    assert m and (int(m[1]), int(m[2])) == (x, y), text
    m = re.search(r"--start-lonlat (-?[\d.]+),(-?[\d.]+)", text)
    # the click lands on a whole pixel (about 1.3 m here), and the lon/lat shown is in the
    # cell shown, by the grid's own projection
    assert m and abs(float(m[1]) - lon) < 6e-5 and abs(float(m[2]) - lat) < 6e-5
    cx, cy = grid.georef.lonlat_to_cell(float(m[1]), float(m[2]))
    assert (int(cx), int(cy)) == (x, y)
    page.evaluate(
        "() => { const u = window.UAVPATH; u.map.closePopup(); u.layers.buildings.addTo(u.map); }"
    )


def test_the_convergence_plot_is_drawn_from_the_histories(page, run):
    _, docs = run
    for d in docs:
        if len(d["history"]) > 1:
            n = page.evaluate(
                "a => document.querySelector('#convergence .conv-' + a)"
                ".getAttribute('d').split(/[ML]/).filter(Boolean).length",
                d["algorithm"],
            )
            assert n == len(d["history"])


def test_the_images_pixels_sit_on_the_cells_an_exact_projection_gives(monkeypatch):
    # The pixel -> cell projection is exact on a lattice and bilinear between: compared
    # with pyproj at every pixel (here through the grid's own transform) on the sample city,
    # no pixel may land more than one cell off, and hardly any off at all.
    import numpy as np

    from uavpath import load_map
    from uavpath import webreport as wr

    grid = load_map(cell="2m")  # 1099 x 1115 cells: 1099 x 1115 pixels, lattice of 16
    fast = wr._pixels(grid, grid.georef)
    monkeypatch.setattr(wr, "PIXEL_LATTICE", 10**9)  # every pixel projected
    exact = wr._pixels(grid, grid.georef)
    assert fast.x.shape == exact.x.shape == (1115, 1099)
    dx, dy = np.abs(fast.x - exact.x), np.abs(fast.y - exact.y)
    assert dx.max() <= 1 and dy.max() <= 1
    assert np.count_nonzero(dx + dy) <= 1e-4 * dx.size
    assert np.array_equal(fast.inside, exact.inside) or (
        np.count_nonzero(fast.inside != exact.inside) <= 1e-4 * dx.size
    )


def test_map_text_cannot_end_the_data_or_inject_markup():
    # a file name or command line with markup in it stays text: the title is escaped and
    # no "</script>" inside the data can close the data's script element early
    from uavpath import load_map
    from uavpath.pipeline import make_missions, run_planners
    from uavpath.planners import Problem
    from uavpath.webreport import report_html

    grid = load_map(bbox="26.935,60.525,26.945,60.530")
    pb = Problem.paper(grid)
    ms = make_missions(run_planners(pb, {"astar": {}}), grid, altitude_m=None)
    cmd = "uavpath plan --out 'a<!--<script>' </script><i>"
    html = report_html(pb, ms, title="<b>x</b>", command=cmd)
    assert "<h1>&lt;b&gt;x&lt;/b&gt;</h1>" in html
    data = html.split("window.UAVPATH_DATA = ", 1)[1].split("</script>", 1)[0]
    assert "<" not in data  # not even "<!--", which would swallow the next script
    assert json.loads(data.rstrip().rstrip(";"))["command"] == cmd


def test_a_small_screen_a_smoothed_run_and_its_notes(browser, tmp_path):
    # --smooth adds the smoothed length; DE's approximate path and any refused mission are
    # said in the panel; on a phone-sized viewport the panel goes under a full-width map
    out = tmp_path / "s"
    docs = _plan(out, "--smooth")
    pg = browser.new_page(viewport={"width": 600, "height": 400})
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto((out / "report.html").resolve().as_uri())
    pg.wait_for_function("window.UAVPATH && window.UAVPATH.ready", timeout=20_000)
    assert errors == []
    assert pg.locator("#map").bounding_box()["width"] >= 500
    for d in docs:
        cells = _cells(pg, d["algorithm"])
        want = d.get("smoothed_length_m")
        assert cells[-1] == (f"{want:.1f}" if want is not None else "-")
    notes = pg.text_content("#notes")
    de = next(d for d in docs if d["algorithm"] == "de")
    if de["status"] != "exact":
        assert de["message"] in notes
    pg.close()


@pytest.mark.slow(10)
def test_buildings_below_the_flight_altitude_are_drawn_as_flown_over(browser, tmp_path):
    # with --altitude the grid leaves out the buildings lower than the flight; the page must
    # not draw them as obstacles. Which ones are low is read from the OSM file by the tests'
    # own reader (tagged height < 20 m; untagged ones count as 30 m here, so they block).
    from tests.safety.independent import read_footprints, utm_crs
    from uavpath.world.load import sample_city

    out = tmp_path / "alt"
    _plan(out, "--altitude", "20", "--default-height", "30")
    low = {
        f.osm_id
        for f in read_footprints(sample_city(), utm_crs(26.94, 60.47))
        if f.height_m is not None and f.height_m < 20
    }
    assert low  # the sample city has tagged low buildings
    pg = browser.new_page(viewport={"width": 1200, "height": 800})
    pg.goto((out / "report.html").resolve().as_uri())
    pg.wait_for_function("window.UAVPATH && window.UAVPATH.ready", timeout=20_000)
    drawn = pg.evaluate(
        """() => { const r = [];
        window.UAVPATH.layers.buildings.eachLayer(l => r.push([l.feature.properties.id,
            l.options.fillOpacity, l.options.dashArray || null]));
        return r; }"""
    )
    flown = {i for i, _, dash in drawn if dash}
    assert flown == low & {i for i, _, _ in drawn}
    assert all(op < 0.5 for i, op, _ in drawn if i in flown)
    assert all(op > 0.5 for i, op, _ in drawn if i not in flown)
    label = pg.text_content(".leaflet-control-layers")
    assert f"{len(flown)} flown over" in label
    pg.close()


def test_a_64_bit_seed_is_shown_exactly(browser, tmp_path):
    # drawn seeds have 64 bits, a JavaScript number 53: the page must show the seed that
    # run.json holds, digit for digit, or a user who copies it gets another path
    seed = 8202277628773327866
    out = tmp_path / "big"
    args = ["plan", "--algorithm", "de", "--seed", str(seed), "--pop", "10", "--iterations", "2"]
    args += ["--bbox", "26.935,60.525,26.945,60.530", "--out", str(out)]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(args)
    assert code in (0, 1)
    assert json.loads((out / "run.json").read_text())["seed"] == seed
    pg = browser.new_page()
    pg.goto((out / "report.html").resolve().as_uri())
    pg.wait_for_function("window.UAVPATH && window.UAVPATH.ready", timeout=20_000)
    assert pg.text_content("#seed") == str(seed)
    pg.close()


def test_the_shaded_terrain_takes_numpys_gradient_at_its_cells_bit_for_bit():
    # The slopes at the image's cells only are np.gradient's over the whole grid, edges too.
    import numpy as np

    from uavpath.webreport import _gradient_at

    rng = np.random.default_rng(4)
    for shape in [(300, 410), (2, 7), (5, 2)]:
        z = np.cumsum(rng.normal(0, 3, shape), axis=0) + rng.uniform(-50, 900, shape)
        y = rng.integers(0, shape[0], (40, 60))
        x = rng.integers(0, shape[1], (40, 60))
        y[0], x[:, 0] = 0, shape[1] - 1  # rows and columns on the edges
        y[1], x[:, 1] = shape[0] - 1, 0
        want_y, want_x = np.gradient(z, 5.0, 4.7)
        got_y, got_x = _gradient_at(z, y, x, 5.0, 4.7)
        assert got_y.tobytes() == want_y[y, x].tobytes()
        assert got_x.tobytes() == want_x[y, x].tobytes()
    with pytest.raises(ValueError):  # numpy's refusal of a grid one cell across
        _gradient_at(np.zeros((1, 5)), np.zeros(1, int), np.zeros(1, int), 5.0, 5.0)


def test_the_written_page_is_the_one_made_in_one_thread(tmp_path, monkeypatch):
    # write_outputs makes the map layers in a second thread while it draws the figures, on
    # a grid with a georeference of its own; the page must be the serial one byte for byte
    import threading

    from uavpath import load_map
    from uavpath import webreport as wr
    from uavpath.pipeline import make_missions, run_planners, write_outputs
    from uavpath.planners import Problem

    threads = []
    real = wr.map_layers

    def spy(grid, georef=None):
        threads.append((threading.current_thread(), georef))
        return real(grid, georef)

    monkeypatch.setattr(wr, "map_layers", spy)
    grid = load_map(bbox="26.935,60.525,26.945,60.530", margin="5m")
    pb = Problem.paper(grid)
    ms = make_missions(run_planners(pb, {"astar": {}}), grid, altitude_m=None)
    files = write_outputs(tmp_path, ms, pb, title="t", command="c")
    ((thread, georef),) = threads
    assert thread is not threading.main_thread()
    assert georef == grid.georef and georef is not grid.georef
    names = [p.name for p in files if p.name != "report.html"]  # the page lists the others
    want = real(grid)
    page = wr.report_html(pb, ms, title="t", files=names, command="c", layers=want)
    assert (tmp_path / "report.html").read_text() == page
    assert page == wr.report_html(pb, ms, title="t", files=names, command="c")
