"""Golden results: A*, DE and ADE on the paper grid and on the bundled city, bit for bit.

The values were recorded from main (77dae90) before the architecture pass of issue 20; a
refactoring that changes any path cell, any bit of a cost or length, a step count, a seed
or a status fails here. The path is compared by a SHA-256 of its int64 cells (x, y), in
order, plus its two ends and its number of cells; floats by ``float.hex``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from uavpath import load_map
from uavpath.experiments.runner import resolve_scenarios
from uavpath.experiments.spec import load_spec, run_seeds
from uavpath.pipeline import run_planners
from uavpath.planners import Problem, plan
from uavpath.result import PlanResult

# The paper's Table 2 parameters (experiments/paper.toml)
PAPER = dict(pop=80, F=1.0, CR=0.2, strategy="DE/rand/1", iterations=100)

GOLDEN = {
    "paper/astar": {
        "status": "exact",
        "cost": "0x1.5429563409640p+8",
        "risk": "0x0.0p+0",
        "steps": 283,
        "seed": None,
        "length_m": "0x1.45c88bc211559p+11",
        "evaluations": 1,
        "path_sha256": "5187cf46e9894ee200f0fa5bf4b7c08780acdd224bba292bfeb809cf3e7c4ada",
        "cells": 284,
        "ends": [[73, 28], [335, 177]],
    },
    "paper/de": {
        "status": "approximate",
        "cost": "0x1.d7b7c31a80dcep+8",
        "risk": "0x0.0p+0",
        "steps": 410,
        "seed": 909069733781159705,
        "length_m": "0x1.9a7d4aa606d63p+11",
        "evaluations": 8080,
        "path_sha256": "93c69a536605cf6f34718c10b9b8088b219a69fc3b16f54713d4d94ce0f54a2c",
        "cells": 411,
        "ends": [[73, 28], [335, 177]],
    },
    "paper/ade1": {
        "status": "exact",
        "cost": "0x1.5429563409640p+8",
        "risk": "0x0.0p+0",
        "steps": 283,
        "seed": 909069733781159705,
        "length_m": "0x1.45c88bc211559p+11",
        "evaluations": 1,
        "path_sha256": "5187cf46e9894ee200f0fa5bf4b7c08780acdd224bba292bfeb809cf3e7c4ada",
        "cells": 284,
        "ends": [[73, 28], [335, 177]],
    },
    "paper/ade4": {
        "status": "exact",
        "cost": "0x1.542956340963cp+8",
        "risk": "0x0.0p+0",
        "steps": 283,
        "seed": 909069733781159705,
        "length_m": "0x1.45c8f64641367p+11",
        "evaluations": 8080,
        "path_sha256": "48270496892813e5604d4eaadac3290e2551d504d41bcff2e9b509e1eb07bf42",
        "cells": 284,
        "ends": [[73, 28], [335, 177]],
    },
    "city/astar": {
        "status": "exact",
        "cost": "0x1.d6d67101a3114p+8",
        "risk": "0x0.0p+0",
        "steps": 359,
        "seed": None,
        "length_m": "0x1.264606a105eacp+11",
        "evaluations": 1,
        "path_sha256": "bb611cd46f25a48b1a75c89591ef287576afe1b6c3507990dc3047f662512ea6",
        "cells": 360,
        "ends": [[80, 62], [371, 392]],
    },
    "city/de": {
        "status": "approximate",
        "cost": "0x1.6144a0741507dp+9",
        "risk": "0x0.0p+0",
        "steps": 586,
        "seed": 7,
        "length_m": "0x1.b995c8911a49cp+11",
        "evaluations": 8080,
        "path_sha256": "7fc67ea4ef2d452c919ce69ebf58a502c748f579709dd53909fb717d0f824759",
        "cells": 587,
        "ends": [[80, 62], [371, 392]],
    },
    "city/ade": {
        "status": "exact",
        "cost": "0x1.d6d67101a3112p+8",
        "risk": "0x0.0p+0",
        "steps": 359,
        "seed": 7,
        "length_m": "0x1.264606a105eacp+11",
        "evaluations": 8080,
        "path_sha256": "e310afdb3cca51acdb55939f702ed0e9e53df37f2fb0b3d5b4988137a5d4ac75",
        "cells": 360,
        "ends": [[80, 62], [371, 392]],
    },
    "risk/astar": {
        "status": "exact",
        "cost": "0x1.62517a4103fa1p+9",
        "risk": "0x1.9dd2ba9aa7aa4p+7",
        "steps": 399,
        "seed": None,
        "length_m": "0x1.3993fe80f0935p+11",
        "evaluations": 1,
        "path_sha256": "ceeb41062889ebcadc24123d6cf8af0da1a9cf9c8580c23082dedc1053e6e4ad",
        "cells": 400,
        "ends": [[80, 62], [371, 392]],
    },
    "risk/ade": {
        "status": "exact",
        "cost": "0x1.62517a4103fa2p+9",
        "risk": "0x1.9dd2ba9aa7aa6p+7",
        "steps": 399,
        "seed": 11,
        "length_m": "0x1.3993fe80f0936p+11",
        "evaluations": 2480,
        "path_sha256": "6ddc91e6841abe49127a1de1b5497dfe03d1b09df21e47f4e0b18b2b331adec6",
        "cells": 400,
        "ends": [[80, 62], [371, 392]],
    },
}


def digest(r: PlanResult) -> dict:
    path = np.ascontiguousarray(r.path, dtype=np.int64)
    return {
        "status": r.status.value,
        "cost": float(r.cost).hex(),
        "risk": float(r.risk).hex(),
        "steps": r.steps,
        "seed": r.seed,
        "length_m": float(r.length_m).hex(),
        "evaluations": r.evaluations,
        "path_sha256": hashlib.sha256(path.tobytes()).hexdigest(),
        "cells": len(path),
        "ends": [path[0].tolist(), path[-1].tolist()] if len(path) else None,
    }


@pytest.fixture(scope="module")
def paper():
    """The paper experiment's grid, scenario and first run's seed, as the runner makes them."""
    spec = load_spec(Path(__file__).parents[1] / "experiments" / "paper.toml")
    with pytest.warns(UserWarning, match="cover no cell centre"):
        grid = load_map(**spec.map_options())
    start, goal = resolve_scenarios(spec, grid)["paper"]
    return Problem(grid, start, goal), run_seeds(spec.seed, spec.runs)[0]


def test_paper_grid_results_are_unchanged(paper):
    problem, seed = paper
    assert (problem.grid.width, problem.grid.height) == (400, 200)
    got = {"paper/astar": digest(plan(problem, "astar"))}
    got["paper/de"] = digest(plan(problem, "de", rng=seed, waypoints=4, **PAPER))
    for d in (1, 4):
        r = plan(problem, "ade", rng=seed, regions=d, workers=1, **PAPER)
        got[f"paper/ade{d}"] = digest(r)
    assert got == {k: v for k, v in GOLDEN.items() if k.startswith("paper/")}


def test_bundled_city_defaults_are_unchanged(city):
    """``uavpath plan --algorithm all --seed 7``'s problem and parameters: the sample city at
    the default grid options, the paper's relative start and goal, every default."""
    problem = Problem.make(city)
    results = run_planners(problem, {"astar": {}, "de": {}, "ade": {}}, seed=7)
    got = {f"city/{r.algorithm}": digest(r) for r in results}
    assert got == {k: v for k, v in GOLDEN.items() if k.startswith("city/")}


def test_bundled_city_with_a_cost_layer_is_unchanged(city):
    """The same city with a fixed cost layer (factors 1 to 3 in a pattern of stripes), so
    that the weighted kernels are pinned too."""
    y, x = np.indices(city.shape)
    layer = 1.0 + ((3 * x + 5 * y) % 9) / 4.0
    problem = Problem.make(city.with_cost(layer))
    params = {"astar": {}, "ade": {"regions": 3, "iterations": 30}}
    results = run_planners(problem, params, seed=11)
    got = {f"risk/{r.algorithm}": digest(r) for r in results}
    assert got == {k: v for k, v in GOLDEN.items() if k.startswith("risk/")}
