"""report.html: file size, build time and load time in Chromium, and the README screenshot.

    .venv/bin/python benchmarks/fig_report.py [--repeat 3]

For the bundled city (2,219 footprints; A*, DE and ADE) and the dense city
(``../shared/data/osm/monaco.osm.pbf``, 23,329 footprints; A* and ADE; skipped when absent):
``uavpath plan --out`` into a temporary folder, then the page opened in Debian's Chromium
through Playwright; "load" is from navigation to the page's ready flag (every layer drawn),
median of the repeats. Writes docs/benchmarks/report.md and docs/benchmarks/report.png.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from _common import DOCS, SHARED, md_table, write_doc

from uavpath.cli import main as cli

MONACO = SHARED / "data" / "osm" / "monaco.osm.pbf"


def build(out: Path, args: list[str]) -> float:
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        cli(["plan", *args, "--seed", "1", "--out", str(out)])
    return time.perf_counter() - t0


def load_times(browser, page_path: Path, repeat: int, shot: Path | None = None) -> list[float]:
    times = []
    for _ in range(repeat):
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        t0 = time.perf_counter()
        page.goto(page_path.resolve().as_uri())
        page.wait_for_function("window.UAVPATH && window.UAVPATH.ready", timeout=60_000)
        times.append(time.perf_counter() - t0)
        if shot is not None:
            page.screenshot(path=str(shot))
            shot = None
        page.close()
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("no chromium: apt-get install chromium")
    cases = [("bundled city, 5 m", ["--algorithm", "all"], 2219, True)]
    if MONACO.is_file():
        cases.append(
            (
                "dense city (Monaco), 5 m",
                ["--map", str(MONACO), "--algorithm", "astar"],
                23329,
                False,
            )
        )
    else:
        print(f"dense city skipped: {MONACO} is absent")
    rows = []
    with sync_playwright() as p, tempfile.TemporaryDirectory() as tmp:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        version = browser.version
        for name, flags, n, screenshot in cases:
            out = Path(tmp) / name.split()[0]
            secs = build(out, flags)
            page = out / "report.html"
            size = page.stat().st_size
            shot = DOCS / "report.png" if screenshot else None
            times = load_times(browser, page, args.repeat, shot)
            med = statistics.median(times)
            print(f"{name}: {n} footprints, {size / 1e6:.2f} MB, plan + files {secs:.1f} s, "
                  f"load {med:.2f} s median ({', '.join(f'{t:.2f}' for t in times)})")  # fmt: skip
            rows.append([name, n, f"{size / 1e6:.2f}", f"{secs:.1f}", f"{med:.2f}"])
        browser.close()
    body = (
        f"Chromium {version} (headless, Playwright), 1400 x 900 viewport; load = navigation to "
        "the page's ready flag (all layers drawn), median of "
        f"{args.repeat}; 'plan + files' is the whole `uavpath plan --out` run.\n\n"
        + md_table(["map", "footprints", "report.html MB", "plan + files s", "load s"], rows)
    )
    print(f"wrote {write_doc('report.md', 'report.html', 'benchmarks/fig_report.py', body)}")


if __name__ == "__main__":
    main()
