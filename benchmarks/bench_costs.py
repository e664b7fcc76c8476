"""Weighted A* (a cost layer) against the libraries people would use instead, in one process.

    .venv/bin/python benchmarks/bench_costs.py [--pairs 20] [--repeats 5] [--seeds 5]

Grids: the bundled sample city (bbox 26.93,60.52,26.97,60.54, centre raster) at the paper's
1e-4 deg cells (400 x 200, margin 1 cell) and 4x finer (2.5e-5 deg, 1600 x 800, margin 4
cells: the same distance on the ground). The cost layer is the OSM ``urban`` risk preset
(``load_map(..., risk="urban")``) when load_map accepts that keyword; otherwise a
deterministic synthetic layer (1 + 9 x smoothed noise, seed 0), and the output says so.

Peers, each on the same cost array:

* uavpath weighted A*, ``corner_cutting=True``: step a -> b costs length x (c_a + c_b) / 2;
* scikit-image ``MCP_Geometric(fully_connected=True)``: the same rule (obstacles inf);
* scipy ``csgraph.dijkstra`` on that weighted graph (built outside the timing);
* python-tcod ``AStar`` (float32 costs) and ``Pathfinder`` + ``SimpleGraph`` (integer costs):
  tcod's own rule, length x c_b (the cell entered), so its costs are reported as ratios.

Then uavpath's plain (non-JPS) unweighted A* against weighted A* with an all-ones layer (the
default no-corner-cutting rule) and ADE D = 4 with the paper's defaults on 400 x 200.
Prints and writes docs/benchmarks/costs.md.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np
import tcod.path
from _common import md_table, write_doc
from scipy.ndimage import gaussian_filter, map_coordinates
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from uavpath import load_map
from uavpath.planners import Problem, plan, warmup
from uavpath.search.astar import astar
from uavpath.search.core import Prepared, Workspace

SQRT2 = math.sqrt(2.0)
BBOX = "26.93,60.52,26.97,60.54"
GRIDS = [("400 x 200", "1e-4deg", 1), ("1600 x 800", "2.5e-5deg", 4)]
SYNTH_SHAPE = (200, 400)  # the synthetic field lives on the paper's grid, resampled finer
REL = 1e-6


# --- the cost layer ------------------------------------------------------------------------


def synthetic_layer(shape: tuple[int, int]) -> np.ndarray:
    """1 + 9 x smoothed uniform noise (seed 0) on the 400 x 200 grid, normalised to [0, 1]
    and resampled bilinearly to ``shape``: the same field over the same area on every grid."""
    f = gaussian_filter(np.random.default_rng(0).random(SYNTH_SHAPE), sigma=4.0, mode="reflect")
    f = (f - f.min()) / (f.max() - f.min())
    if tuple(shape) != SYNTH_SHAPE:
        h, w = shape
        ys = (np.arange(h) + 0.5) * SYNTH_SHAPE[0] / h - 0.5
        xs = (np.arange(w) + 0.5) * SYNTH_SHAPE[1] / w - 0.5
        yy, xx = np.meshgrid(ys, xs, indexing="ij")
        f = map_coordinates(f, [yy, xx], order=1, mode="nearest")
    return 1.0 + 9.0 * np.clip(f, 0.0, 1.0)


def load(cell: str, margin: int):
    """The grid with its cost layer and one line saying where the layer came from."""
    kw = dict(bbox=BBOX, cell=cell, margin=margin, raster="centre")
    try:
        grid = load_map(**kw, risk="urban")
    except TypeError as e:
        if "risk" not in str(e):
            raise
        grid = load_map(**kw)
        why = f"load_map does not accept risk= yet ({e})"
    else:
        if grid.cost is not None:
            return grid, "OSM `urban` risk preset: load_map(..., risk='urban')"
        why = "load_map(risk='urban') returned no cost layer"
    note = f"SYNTHETIC cost layer (1 + 9 x smoothed noise, seed 0), not the urban preset: {why}"
    return grid.with_cost(synthetic_layer(grid.shape)), note


# --- references and helpers ----------------------------------------------------------------


def weighted_graph(blocked, cost, rule: str = "mean") -> csr_matrix:
    """8-connected graph with corner cutting, both directions. ``rule`` "mean": a -> b costs
    length x (c_a + c_b) / 2 (uavpath, MCP); "dest": length x c_b (tcod)."""
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        x0, x1 = max(0, -dx), w - max(0, dx)
        a = (slice(0, h - dy), slice(x0, x1))
        b = (slice(dy, h), slice(x0 + dx, x1 + dx))
        ok = free[a] & free[b]
        ia, ib = idx[a][ok], idx[b][ok]
        ca, cb = cost[a][ok], cost[b][ok]
        length = SQRT2 if dx and dy else 1.0
        if rule == "mean":
            fwd = bwd = length * (ca + cb) / 2.0
        else:
            fwd, bwd = length * cb, length * ca
        rows += [ia, ib]
        cols += [ib, ia]
        vals += [fwd, bwd]
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return csr_matrix((v, (r, c)), shape=(h * w, h * w))


def path_costs(path, cost, blocked) -> tuple[float, float, int]:
    """(mean-rule cost, dest-rule cost, rule breaks) of an (x, y) path, corners may be cut."""
    p = np.asarray(path, dtype=np.int64)
    d = np.abs(np.diff(p, axis=0))
    bad = int(blocked[p[:, 1], p[:, 0]].sum()) + int(np.count_nonzero(d.max(axis=1) != 1))
    length = np.where((d[:, 0] == 1) & (d[:, 1] == 1), SQRT2, 1.0)
    c = cost[p[:, 1], p[:, 0]]
    return (
        float(np.sum(length * (c[:-1] + c[1:]) / 2.0)),
        float(np.sum(length * c[1:])),
        bad,
    )


def queries(grid, n: int, seed: int = 1):
    """The paper's start/goal, then ``n`` random free pairs joined without corner cutting and
    at least an eighth of the grid's width apart."""
    pr = Problem.paper(grid)
    out = [(tuple(pr.start), tuple(pr.goal))]
    blocked = np.asarray(grid.occupied)
    p, ws = Prepared(blocked), Workspace(blocked.shape)
    free = np.argwhere(~blocked)
    rng = np.random.default_rng(seed)
    while len(out) < n + 1:
        (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)]
        if max(abs(sx - gx), abs(sy - gy)) < grid.width / 8:
            continue
        s, g = (int(sx), int(sy)), (int(gx), int(gy))
        if math.isfinite(astar(p, s, g, workspace=ws)[0]):
            out.append((s, g))
    return out


def timed(fn, repeats: int):
    """Median seconds of ``repeats`` calls (after one untimed call) and the last value."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


# --- peers: setup(blocked, cost) -> query(s, g) -> (cost under its rule, path (x, y)) ------


def uavpath_weighted(blocked, cost):
    p, ws = Prepared(blocked, cost), Workspace(blocked.shape)

    def query(s, g):
        c, path, _ = astar(p, s, g, workspace=ws, corner_cutting=True)
        return c, path

    return query


def skimage_mcp(blocked, cost):
    m = MCP_Geometric(np.where(blocked, np.inf, cost), fully_connected=True)

    def query(s, g):
        cum, _ = m.find_costs([(s[1], s[0])], [(g[1], g[0])])
        path = np.asarray(m.traceback((g[1], g[0])))[:, ::-1]
        return float(cum[g[1], g[0]]), path

    return query


def scipy_dijkstra(blocked, cost):
    graph = weighted_graph(blocked, cost)
    w = blocked.shape[1]

    def query(s, g):
        src, dst = s[1] * w + s[0], g[1] * w + g[0]
        dist, pred = dijkstra(graph, indices=src, return_predecessors=True)
        out = [dst]
        while out[-1] != src:
            out.append(int(pred[out[-1]]))
        out = np.array(out[::-1])
        return float(dist[dst]), np.column_stack([out % w, out // w])

    return query


def tcod_astar(blocked, cost):
    # the old AStar reads cost[x, y], 0 = blocked; float32 costs, diagonal multiplier sqrt 2
    c = np.ascontiguousarray(np.where(blocked, 0.0, cost).T.astype(np.float32))
    a = tcod.path.AStar(c, diagonal=SQRT2)

    def query(s, g):
        p = a.get_path(s[0], s[1], g[0], g[1])
        return math.nan, np.array([s, *p]) if p else None

    return query


#: SimpleGraph's integer costs: factor x 100, cardinal 100, diagonal 141 (sqrt 2 to 3 digits)
TCOD_SCALE = 100


def tcod_pathfinder(blocked, cost):
    c = np.where(blocked, 0, np.rint(cost * TCOD_SCALE)).astype(np.int32)
    graph = tcod.path.SimpleGraph(cost=c, cardinal=100, diagonal=141, greed=int(c[c > 0].min()))

    def query(s, g):
        pf = tcod.path.Pathfinder(graph)
        pf.add_root((s[1], s[0]))
        p = pf.path_to((g[1], g[0]))
        return math.nan, np.asarray(p)[:, ::-1]

    return query


PEERS = {
    "uavpath weighted A*, corner_cutting=True": (uavpath_weighted, "length x mean(c_a, c_b)"),
    "scikit-image MCP_Geometric": (skimage_mcp, "length x mean(c_a, c_b)"),
    "scipy csgraph.dijkstra": (scipy_dijkstra, "length x mean(c_a, c_b)"),
    "python-tcod AStar (float32)": (tcod_astar, "length x c_b (cell entered)"),
    "python-tcod Pathfinder/SimpleGraph (int)": (tcod_pathfinder, "length x c_b, integers"),
}
OURS = "uavpath weighted A*, corner_cutting=True"
SAME_RULE = ("scikit-image MCP_Geometric", "scipy csgraph.dijkstra")


def run_peers(blocked, cost, qs, repeats: int, scipy_repeats: int):
    """Per peer: setup seconds, per-query median seconds, per-query results."""
    out = {}
    for name, (setup, _) in PEERS.items():
        t0 = time.perf_counter()
        query = setup(blocked, cost)
        t_setup = time.perf_counter() - t0
        r = scipy_repeats if name == "scipy csgraph.dijkstra" else repeats
        times, results = [], []
        for s, g in qs:
            t, res = timed(lambda s=s, g=g, q=query: q(s, g), r)
            times.append(t)
            results.append(res)
        out[name] = (t_setup, times, results, r)
        print(
            f"  {name:42s} setup {t_setup * 1e3:8.1f} ms  "
            f"median/query {statistics.median(times) * 1e3:9.3f} ms"
            f"  total {sum(times) * 1e3:9.1f} ms  (repeats {r})"
        )
    return out


def check_peers(blocked, cost, qs, res):
    """Cost agreement with uavpath (MCP, scipy: 1e-6 relative, on their value and on their
    path recomputed); tcod: ratios of its path's costs to the optima of both rules."""
    ours = res[OURS][2]
    dest_graph = weighted_graph(blocked, cost, rule="dest")
    w = blocked.shape[1]
    report = {}
    for name in PEERS:
        worst, breaks, ratios, own_ratios = 0.0, 0, [], []
        for k, (s, g) in enumerate(qs):
            c0 = ours[k][0]
            c, path = res[name][2][k]
            mean_c, dest_c, bad = path_costs(path, cost, blocked)
            breaks += bad
            if name == OURS or name in SAME_RULE:
                for v in (c, mean_c):
                    worst = max(worst, abs(v - c0) / c0)
            else:
                best_dest = dijkstra(dest_graph, indices=s[1] * w + s[0])[g[1] * w + g[0]]
                ratios.append(mean_c / c0)
                own_ratios.append(dest_c / best_dest)
        if name == OURS or name in SAME_RULE:
            ok = worst <= REL and breaks == 0
            report[name] = (ok, f"max rel. diff {worst:.1e}, rule breaks {breaks}")
        else:
            report[name] = (
                breaks == 0,
                f"our-rule cost of its path / our optimum: median {statistics.median(ratios):.4f}, "
                f"max {max(ratios):.4f}; its-rule cost / its-rule optimum: median "
                f"{statistics.median(own_ratios):.4f}, max {max(own_ratios):.4f}; "
                f"rule breaks {breaks}",
            )
        print(f"  check {name:42s} {'ok ' if report[name][0] else 'BAD'} {report[name][1]}")
    return report


def plain_vs_ones(blocked, qs, repeats: int):
    """Plain unweighted A* vs weighted A* with every factor 1 (no corner cutting)."""
    plain, ones = Prepared(blocked), Prepared(blocked, np.ones(blocked.shape))
    ws = Workspace(blocked.shape)
    tp, to, worst = [], [], 0.0
    for s, g in qs:
        a, (ca, _, _) = timed(lambda s=s, g=g: astar(plain, s, g, workspace=ws), repeats)
        b, (cb, _, _) = timed(lambda s=s, g=g: astar(ones, s, g, workspace=ws), repeats)
        tp.append(a)
        to.append(b)
        worst = max(worst, abs(ca - cb) / ca)
    return sum(tp), sum(to), worst


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=20, help="random pairs besides the paper's")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per query")
    ap.add_argument("--seeds", type=int, default=5, help="ADE seeds")
    args = ap.parse_args()
    load_start = os.getloadavg()[0]
    print(f"load average (1 min) at start: {load_start:.2f} on {os.cpu_count()} cores")
    warmup()
    sections, notes, targets = [], [], []
    ade_line = None
    for label, cell, margin in GRIDS:
        grid, note = load(cell, margin)
        blocked = np.ascontiguousarray(grid.occupied)
        cost = np.ascontiguousarray(grid.cost, dtype=np.float64)
        h, w = blocked.shape
        qs = queries(grid, args.pairs)
        fine = h * w > 500_000
        repeats = 3 if fine else args.repeats
        scipy_repeats = 1 if fine else 3
        print(f"\n## {label}: {w} x {h} cells, cell {cell}, margin {margin}")
        print(f"  cost layer: {note}")
        print(
            f"  factors {cost[~blocked].min():.3g}..{cost[~blocked].max():.3g} "
            f"(mean {cost[~blocked].mean():.3g}); {len(qs)} queries, "
            f"paper's {qs[0][0]} -> {qs[0][1]}"
        )
        notes.append(f"{label}: {note}")
        res = run_peers(blocked, cost, qs, repeats, scipy_repeats)
        checks = check_peers(blocked, cost, qs, res)
        total = {n: sum(r[1]) for n, r in res.items()}
        peers = [n for n in PEERS if n != OURS]
        fastest = min(peers, key=total.get)
        fastest_same = min(SAME_RULE, key=total.get)
        speed = total[fastest] / total[OURS]
        speed_same = total[fastest_same] / total[OURS]
        line = (
            f"{label}: uavpath {total[OURS] * 1e3:.1f} ms for {len(qs)} queries; fastest peer "
            f"{fastest} {total[fastest] * 1e3:.1f} ms ({speed:.1f}x ours); fastest same-rule "
            f"peer {fastest_same} {total[fastest_same] * 1e3:.1f} ms ({speed_same:.1f}x ours)"
        )
        print("  " + line)
        rows = []
        for n, (setup_s, times, _, r) in res.items():
            rows.append(
                [
                    n,
                    PEERS[n][1],
                    f"{setup_s * 1e3:.1f}",
                    f"{statistics.median(times) * 1e3:.3f}",
                    f"{total[n] * 1e3:.1f}",
                    r,
                    f"{total[n] / total[fastest]:.2f}x",
                    f"{total[n] / total[OURS]:.2f}x",
                    ("ok: " if checks[n][0] else "FAILED: ") + checks[n][1],
                ]
            )
        # plain vs all ones
        tp, to, worst = plain_vs_ones(blocked, qs, repeats)
        ratio = to / tp
        pv = (
            f"{label}: plain unweighted A* {tp * 1e3:.1f} ms, weighted A* with all factors 1 "
            f"{to * 1e3:.1f} ms for {len(qs)} queries: ratio {ratio:.2f} (costs equal to "
            f"{worst:.1e})"
        )
        print("  " + pv)
        targets.append(
            (
                f"within 2x of plain unweighted A* with all costs 1, {label}",
                f"{ratio:.2f}x",
                "met" if ratio <= 2.0 else "missed",
            )
        )
        if fine:
            targets.insert(
                0,
                (
                    f">= 3x faster than the fastest peer on {label}",
                    f"{speed:.1f}x ({fastest}); {speed_same:.1f}x vs the fastest same-rule "
                    f"peer ({fastest_same})",
                    "met" if speed >= 3.0 else "missed",
                ),
            )
        sections.append(
            f"## {label}: {w} x {h} cells ({cell}, margin {margin} cells)\n\n"
            f"Cost layer: {note}. Factors on free cells {cost[~blocked].min():.3g} to "
            f"{cost[~blocked].max():.3g}, mean {cost[~blocked].mean():.3g}. Queries: the "
            f"paper's {qs[0][0]} -> {qs[0][1]} and {len(qs) - 1} random free pairs (seed 1). "
            f"Each query timed {repeats} times after one untimed call (scipy "
            f"{scipy_repeats}), the median kept; 'total' is the sum over the queries.\n\n"
            + md_table(
                [
                    "library",
                    "rule (step a -> b)",
                    "setup ms",
                    "median ms / query",
                    f"total ms ({len(qs)} queries)",
                    "repeats",
                    "time / fastest peer",
                    "time / uavpath",
                    "cost check",
                ],
                rows,
            )
            + f"\n\n{line}.\n\n{pv}.\n"
        )
        if not fine:
            pr = Problem.paper(grid)
            s, g = pr.start, pr.goal
            opt = res[OURS][2][0][0]
            a_opt = astar(Prepared(blocked, cost), s, g)[0]  # no corner cutting, ADE's rule
            plan(grid, s, g, "ade", rng=0, regions=4, iterations=2)  # warm
            times, costs, statuses = [], [], []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                r = plan(grid, s, g, "ade", rng=seed, regions=4)
                times.append(time.perf_counter() - t0)
                costs.append(r.cost)
                statuses.append(str(r.status))
            med = statistics.median(times)
            ade_line = (
                f"ADE D=4 (paper's defaults) on {label}, paper's query, {args.seeds} seeds: "
                f"median {med:.3f} s (min {min(times):.3f}, max {max(times):.3f}); cost median "
                f"{statistics.median(costs):.3f} vs weighted A* optimum {a_opt:.3f} "
                f"(+{100 * (statistics.median(costs) / a_opt - 1):.2f}%; corner cutting "
                f"{opt:.3f}); statuses {', '.join(sorted(set(statuses)))}"
            )
            print("  " + ade_line)
            targets.append(
                (f"ADE D=4 < 1 s on {label}", f"{med:.3f} s", "met" if med < 1.0 else "missed")
            )
    print("\nTargets:")
    for t in targets:
        print(f"  {t[0]}: {t[1]} -> {t[2]}")
    load_end = os.getloadavg()[0]
    print(f"load average (1 min) at end: {load_end:.2f}")
    synthetic = any("SYNTHETIC" in n for n in notes)
    body = (
        (
            "**The cost layer is synthetic** (1 + 9 x Gaussian-smoothed uniform noise, seed 0, "
            "sigma 4 cells on the 400 x 200 grid, resampled bilinearly to the finer grid), not "
            "the OSM `urban` risk preset the issue asks for: `load_map` did not accept "
            "`risk='urban'` when this was run. Rerun once it does; the script then uses it.\n\n"
            if synthetic
            else ""
        )
        + f"Load average (1 min) {load_start:.2f} at the start and {load_end:.2f} at the end "
        f"on {os.cpu_count()} cores: above 1, other work shared the machine and the times "
        "are noisier (each peer runs all its queries in turn, so load hits peers unevenly).\n\n"
        "One process, numba warmed up (`uavpath.planners.warmup()` and an untimed first call "
        "of every query). Rules: uavpath's weighted A* and scikit-image's `MCP_Geometric` "
        "charge a step a -> b its length (1 or sqrt 2) times (c_a + c_b) / 2, the mean factor "
        "of its two cells; scipy's Dijkstra runs on that graph (built before the timing). "
        "python-tcod charges the cost of the cell *entered*, length x c_b, with corners cut "
        f"(its old `AStar` on a float32 cost array with diagonal multiplier sqrt 2; its "
        f"`Pathfinder` on a `SimpleGraph` of integer costs round({TCOD_SCALE} c), cardinal "
        "100, diagonal 141): another optimisation problem, so for tcod the table gives ratios "
        "of its paths' costs to both optima instead of an equality. All comparisons here cut "
        "corners (the peers cannot do otherwise); uavpath's planners never do. MCP keeps one "
        "object and calls `find_costs(start, ends=[goal])` per query (it stops at the goal); "
        "tcod's Pathfinder is made per query, its graph once.\n\n"
        "## Targets\n\n"
        + md_table(["target", "measured", "verdict"], [list(t) for t in targets])
        + "\n\n"
        + (f"{ade_line}.\n\n" if ade_line else "")
        + "\n\n".join(sections)
    )
    out = write_doc(
        "costs.md",
        "Weighted A* (cost layer) against peer libraries",
        ".venv/bin/python benchmarks/bench_costs.py",
        body,
    )
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
