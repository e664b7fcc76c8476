"""The DE engine shared by the DE and ADE planners: scipy's differential evolution run the
way the paper's Fig. 1 runs it.

* exactly ``pop`` individuals: the initial population is drawn uniformly from ``rng`` and
  passed to scipy as an ``init`` array (scipy's ``popsize`` is a multiplier);
* deferred updating: a whole generation of trial vectors is made from the old population,
  evaluated as one batch (``vectorized=True``), then each replaces its parent when it is no
  worse, as in the pseudocode's second loop;
* exactly ``iterations`` generations: no polishing and no convergence stop (``tol=-1``
  can never be met, since a standard deviation is never negative), unless ``patience``
  is set: then the run stops after that many generations without a better best fitness;
* binomial crossover with a guaranteed mutant coordinate (the pseudocode's ``j_rand``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution

from ..options import MIN_POP, STRATEGIES, resolve_strategy

__all__ = ["STRATEGIES", "MIN_POP", "resolve_strategy", "DEResult", "run_de"]


@dataclass(frozen=True)
class DEResult:
    """The outcome of :func:`run_de`.

    Attributes
    ----------
    x : (n_vars,) float array, the best vector
    fun : float, its fitness
    history : tuple of float, the best fitness after the initial population and after each
        generation
    nfev : int, candidates evaluated
    nit : int, generations run
    """

    x: np.ndarray
    fun: float
    history: tuple[float, ...]
    nfev: int
    nit: int


def run_de(
    fitness,
    n_vars: int,
    lower,
    upper,
    params,
    rng: np.random.Generator,
    progress=None,
    *,
    cutoffs: bool = False,
) -> DEResult:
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

    params : EvolutionOptions
        ``pop``, ``F``, ``CR``, ``strategy`` (scipy's name), ``iterations``; see
        :class:`~uavpath.options.EvolutionOptions`, which validates them.

    Returns
    -------
    DEResult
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

    patience = getattr(params, "patience", None)
    stale = {"gens": 0}

    def callback(intermediate_result):  # this name makes scipy pass an OptimizeResult
        counter["gen"] += 1
        fun = float(intermediate_result.fun)
        stale["gens"] = stale["gens"] + 1 if fun >= history[-1] else 0
        history.append(fun)
        done = patience is not None and stale["gens"] >= patience
        if progress is not None:
            progress(params.iterations if done else counter["gen"], params.iterations)
        return done  # True halts scipy's loop after this generation (no polishing here)

    if params.iterations == 0:
        f0 = batch(init.T)
        k = int(np.argmin(f0))
        return DEResult(init[k].copy(), float(f0[k]), (float(f0[k]),), counter["nfev"], 0)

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
    return DEResult(
        np.asarray(res.x, float), float(res.fun), tuple(history), counter["nfev"], int(res.nit)
    )
