"""The README's least-risk figures: the shortest and the least-risk path over the bundled city
with the ``urban`` preset, and length against risk over a sweep of risk weights.

    .venv/bin/python benchmarks/fig_risk.py [--weights 0,1,2,4,8,16,32]

Writes docs/benchmarks/risk-paths.png, docs/benchmarks/risk-pareto.png and prints the Pareto
table (A* at the paper's relative start and goal, 5 m cells).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from _common import DOCS

from uavpath import load_map
from uavpath.pipeline import pareto_rows, pareto_table, sweep_weights
from uavpath.planners import Problem, warmup
from uavpath.viz import save_paths_png, save_risk_pareto_png


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default="0,1,2,4,8,16,32")
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    warmup()
    t0 = time.perf_counter()
    grid = load_map(cell="5m", risk="urban")
    dt = time.perf_counter() - t0
    print(f"grid with the urban preset: {grid.width} x {grid.height}, {dt:.2f} s")
    t0 = time.perf_counter()
    base = load_map(cell="5m")
    print(f"grid without it: {time.perf_counter() - t0:.2f} s")
    problem = Problem.paper(grid)
    runs, chosen = sweep_weights(problem, {"astar": {}}, weights, seed=0)
    rows = pareto_rows(runs, chosen)
    print("\n".join(pareto_table(rows)))
    DOCS.mkdir(parents=True, exist_ok=True)
    save_risk_pareto_png(
        rows, DOCS / "risk-pareto.png", title="A*, urban preset: length against risk"
    )
    # both labelled with their risk under the preset's own layer (weight 1)
    shortest = dataclasses.replace(
        runs[0].results[0], algorithm=f"shortest (w={weights[0]:g})", risk=runs[0].risk[0]
    )
    least = dataclasses.replace(
        runs[chosen].results[0],
        algorithm=f"least risk (w={weights[chosen]:g}, the knee)",
        risk=runs[chosen].risk[0],
    )
    del base
    save_paths_png(
        grid,
        [shortest, least],
        DOCS / "risk-paths.png",
        start=problem.start,
        goal=problem.goal,
        title="urban preset (illustrative): shortest and least-risk paths",
    )
    print(f"wrote {DOCS / 'risk-paths.png'} and {DOCS / 'risk-pareto.png'}")


if __name__ == "__main__":
    main()
