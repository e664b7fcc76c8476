"""Pieces the planners share: seeding, path joins and the result they build.

Endpoints and the paper's default positions live in :mod:`uavpath.planners.problem`.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..result import PlanResult
from ..search.lines import line_cells, path_cost, path_risk
from ..values import seed_of

__all__ = ["make_rng", "line_cells", "remove_loops", "finish", "opening"]


def make_rng(rng) -> tuple[np.random.Generator, int | None]:
    """``rng`` (None, int, SeedSequence or Generator) -> (Generator, reproducing seed).

    With None a fresh seed is drawn and reported, so every run can be repeated.
    """
    if isinstance(rng, np.random.Generator):
        return rng, None
    if rng is None:
        seed = seed_of(np.random.SeedSequence())
        return np.random.default_rng(seed), seed
    if isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng), None
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        if rng < 0:
            raise ParameterError(f"seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng)), int(rng)
    raise ParameterError(f"rng must be None, an int seed or a numpy Generator, got {rng!r}")


def remove_loops(path: np.ndarray) -> np.ndarray:
    """Drop repeated cells and the detour between their visits (keeps 8-connectivity).

    A joined path can pass the same cell twice (a region path that runs into a dead end
    and back); the part between the two visits is a closed loop and cutting it only
    shortens the path, with every remaining step still a step of the original path.
    ``path`` is (N, 2) cells or, over altitude levels, (N, 3) nodes (x, y, k): there a loop
    is a node visited twice (a cell passed at two levels is not one).
    """
    p = np.asarray(path)
    out: list[tuple[int, ...]] = []
    where: dict[tuple[int, ...], int] = {}
    for row in p.tolist():
        c = tuple(row)
        if c in where:
            k = where[c]
            for dropped in out[k + 1 :]:
                del where[dropped]
            del out[k + 1 :]
            continue
        where[c] = len(out)
        out.append(c)
    return np.array(out, dtype=np.int64).reshape(-1, p.shape[1] if p.ndim == 2 else 2)


def finish(
    grid,
    algorithm,
    status,
    path,
    *,
    t0,
    seed,
    params,
    evaluations=0,
    generations=0,
    history=(),
    message="",
    expanded=0,
    searches=0,
    cost=None,
    altitudes=None,
) -> PlanResult:
    import time

    path = np.zeros((0, 2), np.int64) if path is None else np.asarray(path, np.int64)
    has = len(path) > 0
    weights = getattr(grid, "cost", None)
    c = (path_cost(path, weights) if cost is None else cost) if has else float("inf")
    risk = (path_risk(path, weights) if weights is not None else 0.0) if has else float("inf")
    length = grid.georef.polyline_length_m(path) if has else float("inf")
    return PlanResult(
        status=status,
        path=path,
        cost=c,
        steps=max(len(path) - 1, 0),
        length_m=length,
        seconds=time.perf_counter() - t0,
        evaluations=evaluations,
        generations=generations,
        history=np.asarray(history, float),
        seed=seed,
        algorithm=algorithm,
        params=params,
        message=message,
        expanded=expanded,
        searches=searches,
        risk=risk,
        altitudes_m=() if altitudes is None or not has else altitudes,
    )


def check_dimensions(algorithm: str, agl) -> None:
    """Refuse an algorithm that cannot plan over altitude levels (``agl`` not None)."""
    if agl is not None and algorithm == "de":
        raise ParameterError(
            "algorithm de plans in 2D only: its path is a polyline through free cells at one "
            "altitude; with agl (a flight at varying altitudes) use astar or ade",
            param="algorithm",
        )


def opening(
    problem, algorithm: str, *, t0: float, seed: int | None, params: dict[str, Any]
) -> tuple[Callable[..., PlanResult], PlanResult | None]:
    """What every planner does first: ``done``, :func:`finish` with this run's grid,
    algorithm, start time ``t0`` (``time.perf_counter()``), seed and parameters filled in,
    and the result for an invalid start or goal (None when both are valid cells)."""
    check_dimensions(algorithm, problem.grid.options.agl)
    done = partial(finish, problem.grid, algorithm, t0=t0, seed=seed, params=params)
    bad, msg = problem.check()
    return done, None if bad is None else done(bad, None, message=msg)
