"""How soon a run stops on SIGTERM, sent at many moments of its life (issue 22).

    .venv/bin/python benchmarks/bench_signals.py [--step 0.05] [--dense 3] [--until 12] [--passes 2]

Writes ``docs/benchmarks/signals.md``. The run is the hostile pass's case: one building in
an OSM file whose header box is 0.5 x 1 degree, planned over that box
(``uavpath plan --map box.osm --bbox 24,60,25,60.5 --algorithm astar --out DIR``, a grid of
132 M cells at 5 m), each run a fresh process of the console script (the numba cache warm).
SIGTERM is sent ``t`` seconds after the start, for ``t`` every ``--step`` up to ``--dense``
(the imports, the map and the warm-up threads, where a stop once hung the run) and every
0.5 s from there to ``--until``, ``--passes`` times over with the times shifted by a
fraction of a step. Per run: the exit code and the seconds from the signal to the exit. A
run still alive 15 s after the signal is a hang: it is sent SIGABRT, and Python's fault
handler (``-X faulthandler``) prints every thread's stack, whose first lines the table
shows. A run that exits 0 although it was alive when the signal came either had its result
settled (its files written: the stop is then ignored, by design) or lost the stop: Python
swallowed it in a finaliser more often than uavpath sends it again ("a stop came inside
finalisers" on stderr; before uavpath sent it again, "Exception ignored in ...
KeyboardInterrupt") and the run went on. The issue asks that every run stop within a second.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import md_table, write_doc

BOX = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="bench_signals">
  <bounds minlat="60.0" minlon="24.0" maxlat="60.5" maxlon="25.0"/>
  <node id="1" lat="60.2500000" lon="24.2500000" version="1"></node>
  <node id="2" lat="60.2500000" lon="24.2502000" version="1"></node>
  <node id="3" lat="60.2501000" lon="24.2502000" version="1"></node>
  <node id="4" lat="60.2501000" lon="24.2500000" version="1"></node>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/>
    <tag k="building" v="yes"/></way>
</osm>
"""
HANG_S = 15.0


def one(cmd: list[str], at: float) -> tuple[int | None, float, str, bool]:
    """Start ``cmd``, SIGTERM it ``at`` seconds later: (exit code or None for a hang,
    seconds from the signal to the exit, the first lines of a hang's stacks, whether the
    run said a stop was swallowed)."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(at)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=HANG_S)
        swallowed = "a stop came inside finalisers" in err or (
            "Exception ignored" in err and "KeyboardInterrupt" in err
        )
        return p.returncode, time.perf_counter() - t0, "", swallowed
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGABRT)
        try:
            _, err = p.communicate(timeout=HANG_S)
        except subprocess.TimeoutExpired:  # not even SIGABRT: no stacks
            p.kill()
            _, err = p.communicate()
        lines = [ln.strip() for ln in err.splitlines() if ln.strip().startswith(("File", "Exc"))]
        return None, time.perf_counter() - t0, " / ".join(lines[:4]), False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.05)
    ap.add_argument("--dense", type=float, default=3.0)
    ap.add_argument("--until", type=float, default=12.0)
    ap.add_argument("--passes", type=int, default=2)
    a = ap.parse_args()
    console = Path(sys.executable).with_name("uavpath")
    work = Path(tempfile.mkdtemp(prefix="bench_signals_"))
    try:
        box = work / "box.osm"
        box.write_text(BOX, encoding="utf-8")
        cmd = [sys.executable, "-X", "faulthandler", str(console), "plan", "--map", str(box),
               "--bbox", "24,60,25,60.5", "--algorithm", "astar",
               "--out", str(work / "out")]  # fmt: skip
        rows, done, lost = [], [], []
        times = [i * a.step for i in range(1, round(a.dense / a.step) + 1)]
        times += [a.dense + 0.5 * i for i in range(1, round((a.until - a.dense) / 0.5) + 1)]
        for k in range(a.passes):
            for t in times:
                at = t + a.step * k / a.passes
                code, latency, stacks, swallowed = one(cmd, at)
                print(
                    f"at {at:6.2f} s: exit {code}, {latency:.2f} s {stacks}"
                    + (" (a stop swallowed)" if swallowed else ""),
                    flush=True,
                )
                rows.append((at, code, latency, stacks))
                if code == 0:
                    (lost if swallowed else done).append(at)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    stopped = [r for r in rows if r[1] not in (0, None)]
    hangs = [r for r in rows if r[1] is None]
    lat = [r[2] for r in stopped]
    slow = sorted(stopped, key=lambda r: -r[2])[:8]
    body = [
        f"{len(rows)} runs, SIGTERM every {a.step:g} s up to {a.dense:g} s after the start and "
        f"every 0.5 s up to {a.until:g} s, {a.passes} passes; {len(done)} had ended or "
        f"settled their result before it (exit 0); {len(lost)} lost it (exit 0 after a stop "
        "swallowed in a finaliser"
        + (f", sent at {', '.join(f'{t:.2f}' for t in lost)} s" if lost else "")
        + ").",
        "",
        md_table(
            ["stopped", "median s to exit", "max s to exit", "over 1 s", "hangs"],
            [
                [
                    len(stopped),
                    statistics.median(lat) if lat else float("nan"),
                    max(lat) if lat else float("nan"),
                    sum(x > 1.0 for x in lat),
                    len(hangs),
                ]
            ],
        ),  # fmt: skip
        "",
        "The slowest stops:",
        "",
        md_table(["sent at s", "exit", "s to exit"], [[r[0], r[1], r[2]] for r in slow]),
    ]
    if hangs:
        body += ["", "Hangs (first lines of the stacks):", ""]
        body += [f"- at {r[0]:.2f} s: {r[3]}" for r in hangs]
    doc = write_doc(
        "signals.md",
        "SIGTERM at every moment of a run",
        "python benchmarks/bench_signals.py",
        "\n".join(body),
    )
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
