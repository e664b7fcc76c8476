"""The DE engine shared by the DE and ADE planners: differential evolution run the way the
paper's Fig. 1 runs it, generation for generation the run that
``scipy.optimize.differential_evolution`` makes with the settings below.

* exactly ``pop`` individuals: the initial population is drawn uniformly from ``rng`` (scipy's
  ``popsize`` is a multiplier, so it would get it as an ``init`` array);
* deferred updating: a whole generation of trial vectors is made from the old population,
  evaluated as one batch, then each replaces its parent when it is no worse, as in the
  pseudocode's second loop;
* exactly ``iterations`` generations: no polishing and no convergence stop (scipy's ``tol=-1``,
  ``atol=0``), unless ``patience`` is set: then the run stops after that many generations
  without a better best fitness;
* binomial crossover with a guaranteed mutant coordinate (the pseudocode's ``j_rand``).

Why not scipy's own loop: it draws each trial's donors by shuffling the whole population
index, one shuffle per trial, and checks each trial's acceptance, both from Python. With the
paper's defaults (NP 80, D = 4, 100 generations) and a fitness that costs nothing, its loop
took 54 ms a run against this engine's 15 ms (median of 7, alternating, in
``benchmarks/bench_de_engine.py``); on the sample city's 5 m grid one Dijkstra takes about
20 ms and a whole ADE run about 90 ms. This engine makes the same random draws from the same
``Generator`` in the same order (the shuffles too, so that every result stays the one scipy
gives): a generation's trials in one numba kernel (:func:`_trials`), the rest in whole-array
operations. ``tests/planners/test_evolution.py`` checks that it returns scipy's ``x``, best
fitness, history and generation count, bit for bit, for every strategy, against the scipy
installed: pyproject.toml pins scipy >= 1.17, the first release whose loop draws in this
order (older ones drew a trial's crossover point before its donors). The engine's runs
themselves do not depend on the scipy installed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, types

from ..options import MIN_POP, STRATEGIES, resolve_strategy

try:  # numpy's bounded draw, as numba's own Generator.shuffle calls it (not public API)
    from numba.np.random.random_methods import random_interval as _interval
except ImportError:  # pragma: no cover - another numba: the shuffles stay numpy's
    _interval = None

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
        the trial is rejected either way, and only accepted trials' energies are kept. A
        test checks that runs with and without cutoffs are identical.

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
    nfev = 0

    def evaluate(X, parent):
        nonlocal nfev
        nfev += len(X)
        f = fitness(X, parent) if cutoffs else fitness(X)
        return np.asarray(f, dtype=float).reshape(len(X))

    F = params.F if params.F < 2 else math.nextafter(2.0, 0.0)  # scipy's range is [0, 2)
    x, fun, history, nit = _evolve(evaluate, init, lower, upper, params, F, rng, progress)
    return DEResult(x, fun, history, nfev, nit)


def _evolve(evaluate, init, lower, upper, params, F, rng, progress):
    """The generations of scipy's deferred, vectorised solver for the settings in the module
    docstring. The population lives in the unit box as scipy keeps it, and is scaled to the
    bounds, by scipy's formulas, for each evaluation."""
    mid = 0.5 * (lower + upper)
    span = np.fabs(lower - upper)
    with np.errstate(divide="ignore"):
        inv = 1.0 / span
    inv[~np.isfinite(inv)] = 0.0

    def scaled(unit):
        return mid + (unit - 0.5) * span

    pop = np.clip((init - mid) * inv + 0.5, 0.0, 1.0)
    n, dim = pop.shape
    energies = np.full(n, np.inf)
    order = np.arange(n)  # shuffled in place, one shuffle per trial, and never reset
    strategy = params.strategy

    def promote():  # the best member goes to index 0 (swapped), as scipy keeps it
        k = int(np.argmin(energies))
        energies[[0, k]] = energies[[k, 0]]
        pop[[0, k], :] = pop[[k, 0], :]

    energies[:] = evaluate(scaled(pop), energies)
    promote()
    history = [float(energies[0])]
    patience = getattr(params, "patience", None)
    stale = 0
    nit = 0
    for nit in range(1, params.iterations + 1):
        if np.all(np.isinf(energies)):  # scipy evaluates such a population again
            energies[:] = evaluate(scaled(pop), energies)
            promote()
        trial = _trials(rng, pop, order, strategy, F, params.CR)
        e = evaluate(scaled(trial), energies.copy())
        better = e <= energies
        pop = np.where(better[:, None], trial, pop)
        energies = np.where(better, e, energies)
        promote()
        fun = float(energies[0])
        stale = stale + 1 if fun >= history[-1] else 0
        history.append(fun)
        done = patience is not None and stale >= patience
        if progress is not None:
            progress(params.iterations if done else nit, params.iterations)
        if done or _converged(energies):
            break
    return scaled(pop[0]).astype(float), float(energies[0]), tuple(history), nit


def _trials(rng, pop, order, strategy, F, CR):
    """One generation's trial vectors, in the unit box: scipy's draws in scipy's order
    (one shuffle of ``order`` per trial for its donors, then each trial's guaranteed
    coordinate, then the crossover draws, then fresh uniform values for the coordinates
    that left the box), and its arithmetic."""
    if _interval is not None:
        return _trials_kernel(rng, pop, order, _CODES[strategy], F, CR)
    n, dim = pop.shape  # pragma: no cover - the same, with numpy's shuffle from Python
    first = np.empty((n, min(6, n)), dtype=np.int64)
    for i in range(n):
        rng.shuffle(order)
        first[i] = order[:6]
    # each trial's donors: the first of its shuffle other than itself, in shuffle order
    keep = first != np.arange(n)[:, None]
    r = np.take_along_axis(first, np.argsort(~keep, axis=1, kind="stable"), axis=1)
    trial = _mutants(strategy, pop, r[:, : min(5, n - 1)], F)
    fill = rng.integers(dim, size=n, dtype=np.int64)
    cross = rng.uniform(size=(n, dim)) < CR
    cross[np.arange(n), fill] = True
    trial = np.where(cross, trial, pop)
    out = (trial > 1) | (trial < 0)
    if k := np.count_nonzero(out):
        trial[out] = rng.uniform(size=k)
    return trial


#: Strategy numbers of the kernel.
_CODES = {"rand1bin": 0, "best1bin": 1, "currenttobest1bin": 2, "best2bin": 3, "rand2bin": 4}

if _interval is not None:

    @njit(cache=True, nogil=True)
    def _trials_kernel(rng, pop, order, code, F, CR):
        """:func:`_trials` in one pass. numpy's Generator.shuffle is a Fisher-Yates shuffle
        from the last entry down, each swap partner a masked draw (``random_interval``);
        this makes the same draws from the same bit generator (0.7 us a shuffle of 80,
        against 1.7 us for numpy's called from Python and 3.9 us for numba's own
        Generator.shuffle). The test against scipy checks every draw and rounding."""
        bits = rng.bit_generator
        n, dim = pop.shape
        donors = np.empty((n, 5), dtype=np.int64)
        for c in range(n):
            for i in range(order.shape[0] - 1, 0, -1):
                j = types.intp(_interval(bits, i))
                t = order[i]
                order[i] = order[j]
                order[j] = t
            m = 0
            for q in range(min(6, n)):  # the first of the shuffle other than c itself
                if order[q] != c and m < 5:
                    donors[c, m] = order[q]
                    m += 1
        fill = rng.integers(0, dim, n)
        cross = rng.uniform(0.0, 1.0, (n, dim))
        trial = np.empty((n, dim))
        for c in range(n):
            r = donors[c]
            for d in range(dim):
                if cross[c, d] < CR or d == fill[c]:
                    a, b = pop[r[0], d], pop[r[1], d]
                    if code == 0:  # rand/1
                        v = a + F * (b - pop[r[2], d])
                    elif code == 1:  # best/1
                        v = pop[0, d] + F * (a - b)
                    elif code == 2:  # current-to-best/1 (the paper's rand-to-best/1)
                        v = pop[c, d] + F * (pop[0, d] - pop[c, d] + a - b)
                    elif code == 3:  # best/2
                        v = pop[0, d] + F * (a + b - pop[r[2], d] - pop[r[3], d])
                    else:  # rand/2
                        v = a + F * (b + pop[r[2], d] - pop[r[3], d] - pop[r[4], d])
                    trial[c, d] = v
                else:
                    trial[c, d] = pop[c, d]
        for c in range(n):  # row-major, as numpy assigns a masked array
            for d in range(dim):
                if trial[c, d] > 1.0 or trial[c, d] < 0.0:
                    trial[c, d] = rng.uniform(0.0, 1.0)
        return trial


def _mutants(strategy: str, p: np.ndarray, r: np.ndarray, F: float) -> np.ndarray:
    """The mutant vectors of the paper's five strategies (scipy's names), from donors ``r``
    (n, >= 2..5), with scipy's order of operations so that every rounding is the same."""
    if strategy == "rand1bin":
        return p[r[:, 0]] + F * (p[r[:, 1]] - p[r[:, 2]])
    if strategy == "best1bin":
        return p[0] + F * (p[r[:, 0]] - p[r[:, 1]])
    if strategy == "currenttobest1bin":
        return p + F * (p[0] - p + p[r[:, 0]] - p[r[:, 1]])
    if strategy == "best2bin":
        return p[0] + F * (p[r[:, 0]] + p[r[:, 1]] - p[r[:, 2]] - p[r[:, 3]])
    if strategy == "rand2bin":
        return p[r[:, 0]] + F * (p[r[:, 1]] + p[r[:, 2]] - p[r[:, 3]] - p[r[:, 4]])
    raise ValueError(f"unknown strategy {strategy!r}")


def _converged(energies: np.ndarray) -> bool:
    """scipy's convergence test with ``tol=-1``, ``atol=0``: ``std(E) <= -|mean(E)|``, with
    infinite energies failing it.

    A standard deviation is never negative, so the test holds only where both round to 0,
    which needs every ``|E - mean|`` squared to underflow, so every ``|E|`` below about
    1.5e-162 (the root of the smallest double). Any larger energy (or a NaN) fails at once,
    in one pass instead of scipy's mean and variance (60 us a generation); tiny ones get
    scipy's formula."""
    if not np.abs(energies).max() < 1e-150:
        return False
    return bool(np.std(energies) <= -1.0 * np.abs(np.mean(energies)))
