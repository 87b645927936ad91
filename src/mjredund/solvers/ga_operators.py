"""Pure, vectorised GA operators on ``(pop, n)`` arrays: ranking, selection, crossover, mutation, bounds.

Every function is numpy in, numpy out; randomness comes only from the ``rng`` argument. The names follow
pymoo (``mut_gauss``, ``bounce_back``) where one exists.
"""

from __future__ import annotations

import numpy as np


def constraint_violation(g: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Total normalised violation of constraints ``g ≤ 0``: ``Σ max(0, g_j) / scale_j``, ``(pop,)``.

    ``g`` is ``(pop, c)``; ``scale`` ``(c,)`` makes metres, radians and clearances commensurable.
    """
    return np.sum(np.maximum(g, 0.0) / scale, axis=-1)


def deb_rank(fitness: np.ndarray, violation: np.ndarray) -> np.ndarray:
    """Deb's feasibility rules as a rank, ``(pop,)`` ints, 0 = best.

    Feasible (violation 0) before infeasible; feasible ones by fitness, infeasible ones by violation;
    ties keep index order (a stable sort), so the ranking is deterministic.
    """
    feasible = violation <= 0.0
    key = np.where(feasible, fitness, violation)
    order = np.lexsort((key, ~feasible))
    rank = np.empty(len(order), dtype=np.intp)
    rank[order] = np.arange(len(order))
    return rank


def tournament(rank: np.ndarray, count: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` winners of tournaments of ``size`` drawn with replacement, ``(count,)``."""
    entrants = rng.integers(0, len(rank), size=(count, size))
    return entrants[np.arange(count), np.argmin(rank[entrants], axis=1)]


def crossover_single_point(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One child per row pair: genes ``< cut`` from ``a``, the rest from ``b``, cut in 1 … n−1, ``(pop, n)``.

    For n = 1 there is no cut point and the child is ``a``.
    """
    pop, n = a.shape
    if n < 2:
        return a.copy()
    cut = rng.integers(1, n, size=(pop, 1))
    return np.where(np.arange(n) < cut, a, b)


def bounce_back(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Reflect out-of-bound genes back into ``[lower, upper]`` (repeatedly, for any overshoot), ``(pop, n)``."""
    width = upper - lower
    # A triangle wave of period 2·width maps every real number into [0, width].
    t = np.mod(x - lower, 2.0 * width)
    # The clip only removes rounding (lower + width may miss upper by an ulp).
    return np.clip(lower + np.where(t > width, 2.0 * width - t, t), lower, upper)


def mut_gauss(x: np.ndarray, sigma: np.ndarray, prob: float, lower: np.ndarray, upper: np.ndarray,
              rng: np.random.Generator) -> np.ndarray:
    """Gaussian mutation: each gene with probability ``prob`` moves by N(0, sigma²), then is bounced back.

    ``sigma`` is ``(n,)`` (or broadcastable) [same unit as x]. At least one gene per row mutates, so a
    mutation child is never a plain copy. The result stays inside ``[lower, upper]``.
    """
    pop, n = x.shape
    mask = rng.random((pop, n)) < prob
    mask[np.arange(pop), rng.integers(0, n, size=pop)] = True
    step = rng.standard_normal((pop, n)) * sigma
    return bounce_back(np.where(mask, x + step, x), lower, upper)


def uniform_population(lower: np.ndarray, upper: np.ndarray, pop: int, rng: np.random.Generator) -> np.ndarray:
    """``pop`` individuals drawn uniformly inside the box, ``(pop, n)``."""
    return lower + rng.random((pop, len(lower))) * (upper - lower)
