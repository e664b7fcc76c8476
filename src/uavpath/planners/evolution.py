"""The DE engine shared by the DE and ADE planners: scipy's differential evolution run the
way the paper's Fig. 1 runs it.

* exactly ``pop`` individuals: the initial population is drawn uniformly from ``rng`` and
  passed to scipy as an ``init`` array (scipy's ``popsize`` is a multiplier);
* deferred updating: a whole generation of trial vectors is made from the old population,
  evaluated as one batch (``vectorized=True``), then each replaces its parent when it is no
  worse, as in the pseudocode's second loop;
* exactly ``iterations`` generations: no polishing and no convergence stop (``tol=-1``
  can never be met, since a standard deviation is never negative);
* binomial crossover with a guaranteed mutant coordinate (the pseudocode's ``j_rand``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution

from ..errors import ParameterError

__all__ = ["STRATEGIES", "resolve_strategy", "DEParams", "run_de"]

#: The paper's five strategies, numbered as in its Table 2 / irace setup, -> scipy names.
STRATEGIES: dict[int, tuple[str, str]] = {
    1: ("DE/rand/1", "rand1bin"),
    2: ("DE/best/1", "best1bin"),
    3: ("DE/rand-to-best/1", "currenttobest1bin"),  # x_i + F(best - x_i) + F(r1 - r2)
    4: ("DE/best/2", "best2bin"),
    5: ("DE/rand/2", "rand2bin"),
}
_BY_NAME = {}
for _num, (_paper, _scipy) in STRATEGIES.items():
    for _alias in (
        str(_num),
        _paper.lower(),
        _scipy,
        _scipy.removesuffix("bin"),
        _paper.lower().removeprefix("de/").replace("/", ""),
    ):
        _BY_NAME[_alias] = _scipy
# scipy needs this many individuals: 5 for any init array, and r1..r5 distinct from i for rand/2.
_MIN_POP = {"rand1bin": 5, "best1bin": 5, "currenttobest1bin": 5, "best2bin": 5, "rand2bin": 6}


def resolve_strategy(strategy) -> str:
    """A paper name (``DE/rand/1``), a number 1..5 or a scipy name -> the scipy name."""
    key = str(strategy).strip().lower()
    if key not in _BY_NAME:
        good = ", ".join(f"{n} = {p} ({s})" for n, (p, s) in STRATEGIES.items())
        raise ParameterError(f"unknown DE strategy {strategy!r}; use one of: {good}")
    return _BY_NAME[key]


@dataclass(frozen=True)
class DEParams:
    """DE control parameters. Defaults: the paper's irace result (Table 2 and section 4.2).

    pop : int
        Population size NP (>= 5; >= 6 for DE/rand/2).
    F : float
        Scale factor, 0 < F <= 2. scipy accepts F < 2 only, so F = 2 runs as the largest
        double below 2.
    CR : float
        Crossover rate, 0 <= CR <= 1.
    strategy : str
        scipy name (see :data:`STRATEGIES`).
    iterations : int
        Generations, >= 0.
    """

    pop: int = 80
    F: float = 1.0
    CR: float = 0.2
    strategy: str = "rand1bin"
    iterations: int = 100

    @classmethod
    def make(cls, pop=80, F=1.0, CR=0.2, strategy="DE/rand/1", iterations=100) -> DEParams:
        strat = resolve_strategy(strategy)
        if isinstance(pop, bool) or not isinstance(pop, int | np.integer) or pop < _MIN_POP[strat]:
            raise ParameterError(
                f"population size (NP) must be an integer >= {_MIN_POP[strat]} for "
                f"{strat}, got {pop!r}"
            )
        if not (isinstance(F, int | float) and math.isfinite(F) and 0 < F <= 2):
            raise ParameterError(f"F must be in (0, 2], got {F!r}")
        if not (isinstance(CR, int | float) and math.isfinite(CR) and 0 <= CR <= 1):
            raise ParameterError(f"CR must be in [0, 1], got {CR!r}")
        if (
            isinstance(iterations, bool)
            or not isinstance(iterations, int | np.integer)
            or iterations < 0
        ):
            raise ParameterError(f"iterations must be an integer >= 0, got {iterations!r}")
        return cls(int(pop), float(F), float(CR), strat, int(iterations))

    def as_dict(self) -> dict:
        return {
            "pop": self.pop,
            "F": self.F,
            "CR": self.CR,
            "strategy": self.strategy,
            "iterations": self.iterations,
        }


def run_de(
    fitness,
    n_vars: int,
    lower,
    upper,
    params: DEParams,
    rng: np.random.Generator,
    progress=None,
    *,
    cutoffs: bool = False,
):
    """Minimise ``fitness`` over the box [lower, upper]^n_vars.

    Parameters
    ----------
    fitness : callable
        ``fitness(X) -> (S,)`` for a batch ``X`` of shape (S, n_vars), one row per candidate;
        with ``cutoffs``, ``fitness(X, cutoff)``, see below.
    progress : callable, optional
        ``progress(generation, total)`` after each generation.
    cutoffs : bool
        Pass ``cutoff[i]``, the energy of trial ``i``'s parent (inf for the initial
        population). With deferred updating a trial replaces its parent only when its energy
        is <= the parent's, so where the true energy is above ``cutoff[i]`` the function may
        return any value above ``cutoff[i]`` (a lower bound, say) without changing the run:
        the trial is rejected either way, and only accepted trials' energies are kept. The
        parent energies are mirrored here from scipy's documented rule (accept when
        ``trial <= parent``, then swap the best member to index 0); a test checks that runs
        with and without cutoffs are identical.

    Returns
    -------
    x : (n_vars,) best vector
    fun : float, its fitness
    history : list of float, the best fitness after the initial population and after each
        generation
    nfev : int
    nit : int
    """
    lower = np.broadcast_to(np.asarray(lower, float), (n_vars,))
    upper = np.broadcast_to(np.asarray(upper, float), (n_vars,))
    init = lower + rng.random((params.pop, n_vars)) * (upper - lower)
    history: list[float] = []
    counter = {"gen": 0, "nfev": 0}
    mirror = {"energies": None}

    def promote(e):
        k = int(np.argmin(e))
        e[[0, k]] = e[[k, 0]]

    def batch(xt):  # scipy passes (n_vars, S) when vectorized
        X = np.ascontiguousarray(np.atleast_2d(xt).T)
        counter["nfev"] += len(X)  # scipy's own nfev counts vectorized calls, not candidates
        if not cutoffs:
            return np.asarray(fitness(X), dtype=float)
        parent = mirror["energies"]
        cut = np.full(len(X), np.inf) if parent is None else parent
        f = np.asarray(fitness(X, cut), dtype=float)
        if parent is None:
            e = f.copy()
        else:
            e = np.where(f <= parent, f, parent)
        promote(e)
        mirror["energies"] = e
        return f

    def callback(intermediate_result):  # this name makes scipy pass an OptimizeResult
        counter["gen"] += 1
        history.append(float(intermediate_result.fun))
        if progress is not None:
            progress(counter["gen"], params.iterations)

    if params.iterations == 0:
        f0 = batch(init.T)
        k = int(np.argmin(f0))
        return init[k].copy(), float(f0[k]), [float(f0[k])], counter["nfev"], 0

    def fn(xt):
        f = batch(xt)
        if not history:  # scipy's first call is the initial population
            history.append(float(np.min(f)))
        return f

    F = params.F if params.F < 2 else math.nextafter(2.0, 0.0)
    res = differential_evolution(
        fn,
        list(zip(lower, upper, strict=True)),
        strategy=params.strategy,
        maxiter=params.iterations,
        init=init,
        mutation=F,
        recombination=params.CR,
        rng=rng,
        polish=False,
        tol=-1.0,
        atol=0.0,
        updating="deferred",
        vectorized=True,
        callback=callback,
    )
    return np.asarray(res.x, float), float(res.fun), history, counter["nfev"], int(res.nit)
