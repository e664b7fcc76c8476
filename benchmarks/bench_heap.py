"""A/B of the A* kernel's heap pop: written out in the loop vs. a call to ``heap_pop``.

``uavpath.search.astar.astar_kernel`` either has the pop written out or calls
``uavpath.search.core.heap_pop`` (``inline="always"``). This script compiles both forms from
the kernel's current source (same flags, same process, no cache), plus a second copy of the
written-out form as an A/A control whose ratio shows the noise, checks that all return the same
costs and expansions, and times them on many Moving AI queries: rounds interleaved, the order
rotated each round; medians of the round totals and of the per-round ratios are printed.

    .venv/bin/python benchmarks/bench_heap.py [--rounds 15] [--per-map 40] [--maps 12]

Not part of ``make bench``: it informs one comment in the kernel.
"""

from __future__ import annotations

import argparse
import inspect
import math
import re
import statistics
import textwrap
import time
from pathlib import Path

from _common import MOVINGAI, ROOT, machine
from numba import njit

import uavpath.search.astar as astar_mod
from uavpath.search.core import Workspace, heap_pop, prepare
from uavpath.world.movingai import read_map, read_scen

# The pop as written out in the kernel (8 spaces: the body of its ``while n > 0`` loop).
WRITTEN_OUT = """\
        cur = hi[0]
        n -= 1
        if n > 0:
            lk = hk[n]
            li = hi[n]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= n:
                    break
                if c + 1 < n and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] < lk:
                    hk[k] = hk[c]
                    hi[k] = hi[c]
                    k = c
                else:
                    break
            hk[k] = lk
            hi[k] = li
"""
CALL = "        cur, n = heap_pop(hk, hi, n)\n"
# The written-out pop in the kernel's source, whatever its comments say.
WRITTEN_OUT_RE = re.compile(
    r"        cur = hi\[0\]\n        n -= 1\n        if n > 0:.*?\n            hi\[k\] = li\n",
    re.DOTALL,
)


def variants() -> dict:
    """Both forms of the kernel (and an A/A copy), compiled from its current source."""
    src = textwrap.dedent(inspect.getsource(astar_mod.astar_kernel))
    src = src[src.index("def ") :]  # drop the decorator: compiled below without the cache
    if WRITTEN_OUT_RE.search(src):
        written, call = src, WRITTEN_OUT_RE.sub(lambda _: CALL, src, count=1)
    elif CALL in src:
        written, call = src.replace(CALL, WRITTEN_OUT, 1), src
    else:
        raise SystemExit("astar_kernel has neither form of the heap pop: update this script")
    ns = dict(vars(astar_mod))
    ns["heap_pop"] = heap_pop  # the kernel module does not import it while it writes it out
    out = {}
    for name, code in (("written", written), ("written_AA", written), ("call", call)):
        scope = dict(ns)
        exec(compile(code, f"<astar_kernel {name}>", "exec"), scope)
        out[name] = njit(nogil=True)(scope["astar_kernel"])
    return out


def queries(per_map: int, maps: int) -> list:
    """(prepared, workspace, scenarios) for the test maps and up to ``maps`` street maps."""
    paths = sorted((ROOT / "tests" / "data").glob("*.map"))
    if MOVINGAI.is_dir():
        street = sorted(MOVINGAI.glob("*.map"))
        paths += street[:: max(1, len(street) // maps)][:maps]
    out = []
    for mp in paths:
        blocked = read_map(mp)
        scen = read_scen(mp.with_name(mp.name + ".scen"))
        scen = scen[:: max(1, len(scen) // per_map)][:per_map]  # every bucket, short to long
        p = prepare(blocked)
        out.append((mp.stem, p, Workspace(blocked.shape, heap_capacity=1 << 16), scen))
    return out


def run(kernel, qs) -> tuple[float, list]:
    """Seconds for every query, and (cost, expanded) of each."""
    res = []
    t0 = time.perf_counter()
    for _, p, ws, scen in qs:
        for s in scen:
            (sx, sy), (gx, gy) = s.start, s.goal
            # no band, no landmarks, no limit, no corner cutting
            args = astar_mod.astar_args.py_func(
                p.layout, (None, 0.0, 0.0), None, math.inf, (sx, sy, gx, gy)
            )
            cost = ws.solve(kernel, *args)
            res.append((cost, int(ws.state[1])))
    return time.perf_counter() - t0, res


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--per-map", type=int, default=40, help="scenarios per map")
    ap.add_argument("--maps", type=int, default=12, help="street maps from ../shared, if there")
    args = ap.parse_args()
    ks = variants()
    qs = queries(args.per_map, args.maps)
    n = sum(len(q[3]) for q in qs)
    ref = None
    for name, k in ks.items():  # compile, warm, and check every form gives the same answers
        _, res = run(k, qs)
        if ref is None:
            ref = res
        elif res != ref:
            raise SystemExit(f"{name} differs from the written-out kernel")
    names = list(ks)
    times: dict[str, list[float]] = {k: [] for k in names}
    for r in range(args.rounds):
        order = names[r % 3 :] + names[: r % 3]
        for name in order:
            times[name].append(run(ks[name], qs)[0])
    med = {k: statistics.median(v) for k, v in times.items()}
    paired = {
        k: sorted(a / b for a, b in zip(times[k], times["written"], strict=True))
        for k in ("call", "written_AA")
    }

    def q(v, f):
        return v[round(f * (len(v) - 1))]

    print(machine())
    print(
        f"{len(qs)} maps ({', '.join(Path(x[0]).name for x in qs)}), {n} queries, "
        f"{args.rounds} rounds"
    )
    for k in names:
        print(f"  {k:11s} median {med[k]:.4f} s per round ({med[k] / n * 1e3:.4f} ms a query)")
    for k, v in paired.items():
        print(
            f"  {k} / written: ratio of medians {med[k] / med['written']:.4f}, per-round "
            f"ratios median {statistics.median(v):.4f} "
            f"(quartiles {q(v, 0.25):.4f}-{q(v, 0.75):.4f})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
