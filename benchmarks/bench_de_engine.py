"""uavpath's DE engine against scipy's own solver, on a fitness that costs nothing.

Both make the same run (the same random draws, the same result: checked here and in
tests/planners/test_evolution.py); the difference is the loop's own cost. The paper's
defaults (NP 80, F 1, CR 0.2, DE/rand/1, 100 generations), ADE's D = 4 and 9 cut points and
the DE planner's 8 coordinates (K = 4 waypoints), 7 runs each, alternating engine and scipy,
in one process. Printed and written to docs/benchmarks/de-engine.md.

    .venv/bin/python benchmarks/bench_de_engine.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from _common import md_table, write_doc
from scipy.optimize import differential_evolution

from uavpath.options import EvolutionOptions
from uavpath.planners.evolution import run_de


def sphere(X):
    return ((X - 0.3) ** 2).sum(axis=1)


def scipy_run(n_vars: int, p: EvolutionOptions, seed: int):
    rng = np.random.default_rng(seed)
    init = rng.random((p.pop, n_vars))
    res = differential_evolution(
        lambda xt: sphere(np.ascontiguousarray(xt.T)), [(0.0, 1.0)] * n_vars,
        strategy=p.strategy, maxiter=p.iterations, init=init, mutation=p.F,
        recombination=p.CR, rng=rng, polish=False, tol=-1.0, atol=0.0, updating="deferred",
        vectorized=True,
    )  # fmt: skip
    return res.x


def main() -> None:
    p = EvolutionOptions()  # the paper's defaults
    rows = []
    for what, n_vars in (("ADE, D = 4", 4), ("ADE, D = 9", 9), ("DE, K = 4 waypoints", 8)):
        ours, theirs = [], []
        for seed in range(9):
            t0 = time.perf_counter()
            a = run_de(sphere, n_vars, 0.0, 1.0, p, np.random.default_rng(seed)).x
            t1 = time.perf_counter()
            b = scipy_run(n_vars, p, seed)
            t2 = time.perf_counter()
            assert np.array_equal(a, b), "the engine's run is not scipy's"
            if seed >= 2:  # two warm-up rounds
                ours.append(t1 - t0)
                theirs.append(t2 - t1)
        mo, ms = statistics.median(ours), statistics.median(theirs)
        print(f"{what}: engine {mo * 1e3:.1f} ms, scipy {ms * 1e3:.1f} ms ({ms / mo:.1f}x)")
        rows.append([what, n_vars, f"{mo * 1e3:.1f}", f"{ms * 1e3:.1f}", f"{ms / mo:.1f}"])
    body = (
        "One run with the paper's defaults (NP 80, F 1, CR 0.2, DE/rand/1, 100 generations) on "
        "a fitness that costs nothing, median of 7 after 2 warm-up runs, engine and scipy "
        "alternating in one process; both runs give the same vector, bit for bit.\n\n"
        + md_table(["run", "variables", "engine ms", "scipy ms", "scipy / engine"], rows)
    )
    cmd = "make bench, or .venv/bin/python benchmarks/bench_de_engine.py"
    print(f"wrote {write_doc('de-engine.md', 'DE engine against scipy', cmd, body)}")


if __name__ == "__main__":
    main()
