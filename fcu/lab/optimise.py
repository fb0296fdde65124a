"""Optimisers for the tuner: ant colony optimisation for continuous domains (ACO_R, the
paper's method) and differential evolution (scipy's) as the second. Both minimise a cost
over a box, evaluating a whole generation at once through ``cost_batch`` (rows of candidate
points in, one cost per row out), so that the evaluations can run in parallel wherever the
caller sends them. Seeded: the same seed gives the same run.

ACO_R as Socha and Dorigo give it (K. Socha, M. Dorigo, "Ant colony optimization for
continuous domains", European Journal of Operational Research 185 (2008) 1155-1173): an
archive of the ``k`` best solutions found, ranked; solution ``l`` (rank 1 the best) is
chosen with probability proportional to its weight

    w_l = exp(-(l - 1)^2 / (2 q^2 k^2)) / (q k sqrt(2 pi))                       (eq 2.1)

and each of ``m`` ants samples each coordinate ``i`` from a Gaussian about the chosen
solution's ``s_l^i`` with the spread

    sigma_l^i = xi * sum_e |s_e^i - s_l^i| / (k - 1)                             (eq 2.2)

(the mean distance to the other solutions, times ``xi``: the pheromone's evaporation). The
``m`` new solutions join the archive and the worst ``m`` leave. Choices the paper leaves to
the user: a sample outside the box is drawn again (up to 20 times, then clipped); a
coordinate may be declared logarithmic (gains that span decades), and is then searched as
its logarithm; the archive starts as ``k`` uniform points, the given ``x0`` among them; a
cost that is not a finite number counts as infinitely bad.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

#: rows of points (n, d) in, one cost each (n,) out
CostBatch = Callable[[np.ndarray], np.ndarray]

RESAMPLES = 20


@dataclasses.dataclass(frozen=True)
class Box:
    """The search box: each coordinate's bounds, and whether it is searched as its logarithm."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    log: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.lower)
        if n == 0 or len(self.upper) != n or (self.log and len(self.log) != n):
            raise ValueError(f"a box needs as many upper bounds (and log flags) as lower bounds: {n} lower, "
                             f"{len(self.upper)} upper, {len(self.log)} log")
        for i, (lo, hi) in enumerate(zip(self.lower, self.upper)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"coordinate {i}: the bounds {lo!r} .. {hi!r} are not finite with lower < upper")
            if self.logarithmic[i] and lo <= 0:
                raise ValueError(f"coordinate {i}: a logarithmic coordinate needs a positive lower bound, got {lo!r}")

    @property
    def logarithmic(self) -> tuple[bool, ...]:
        return self.log or (False,) * len(self.lower)

    @property
    def dim(self) -> int:
        return len(self.lower)

    def to_search(self, x: np.ndarray) -> np.ndarray:
        """Points into the searched space (the logarithm of the log coordinates)."""
        out = np.array(x, dtype=np.float64, copy=True)
        for i, is_log in enumerate(self.logarithmic):
            if is_log:
                out[..., i] = np.log(out[..., i])
        return out

    def from_search(self, u: np.ndarray) -> np.ndarray:
        out = np.array(u, dtype=np.float64, copy=True)
        for i, is_log in enumerate(self.logarithmic):
            if is_log:
                out[..., i] = np.exp(out[..., i])
        return np.clip(out, self.lower, self.upper)

    def search_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.array(self.lower, dtype=np.float64), np.array(self.upper, dtype=np.float64)
        return self.to_search(lo), self.to_search(hi)


@dataclasses.dataclass
class Result:
    """What a run found: the best point and its cost, and the best cost after each generation
    (with the evaluations spent so far), for the convergence plot."""

    x: np.ndarray
    cost: float
    history: list[tuple[int, float]]  # (evaluations, best cost so far)
    evaluations: int


def _costs(cost_batch: CostBatch, points: np.ndarray) -> np.ndarray:
    costs = np.asarray(cost_batch(points), dtype=np.float64).reshape(-1)
    if costs.shape[0] != points.shape[0]:
        raise ValueError(f"the cost function gave {costs.shape[0]} costs for {points.shape[0]} points")
    return np.where(np.isfinite(costs), costs, np.inf)


class AcoR:
    """ACO_R, ask and tell: :meth:`ask` gives the next ``m`` points, :meth:`tell` their costs."""

    def __init__(self, box: Box, k: int = 30, m: int = 10, q: float = 0.2, xi: float = 0.85, seed: int = 0,
                 x0: Sequence[float] | None = None, start_spread: float | None = None) -> None:
        if k < 2 or m < 1:
            raise ValueError(f"ACO_R needs an archive of at least 2 (k = {k}) and at least 1 ant (m = {m})")
        if not (q > 0 and xi > 0):
            raise ValueError(f"ACO_R's q and xi must be positive, got q = {q!r}, xi = {xi!r}")
        self.box, self.k, self.m, self.q, self.xi = box, k, m, q, xi
        self.rng = np.random.default_rng(seed)
        lo, hi = box.search_bounds()
        self._lo, self._hi = lo, hi
        start = self.rng.uniform(lo, hi, size=(k, box.dim))
        if x0 is not None:
            point = np.asarray(x0, dtype=np.float64)
            if point.shape != (box.dim,) or np.any(point < box.lower) or np.any(point > box.upper):
                raise ValueError(f"x0 {list(point)} is not a point of the box")
            start[0] = box.to_search(point)
            if start_spread is not None:  # a local start: the archive about x0
                start[1:] = np.clip(self.rng.normal(start[0], start_spread * (hi - lo), size=(k - 1, box.dim)), lo, hi)
        self._pending: np.ndarray | None = start  # the first archive, to be evaluated
        self.archive = np.empty((0, box.dim))
        self.archive_cost = np.empty(0)
        ranks = np.arange(k)
        w = np.exp(-(ranks ** 2) / (2.0 * q * q * k * k)) / (q * k * math.sqrt(2.0 * math.pi))
        self._p = w / w.sum()

    def ask(self) -> np.ndarray:
        """The points to evaluate next (the initial archive first)."""
        if self._pending is not None:
            return self.box.from_search(self._pending)
        chosen = self.rng.choice(self.k, size=self.m, p=self._p)
        spread = self.xi * np.abs(self.archive[None, :, :] - self.archive[:, None, :]).sum(axis=1) / (self.k - 1)
        means, sigmas = self.archive[chosen], spread[chosen]
        u = self.rng.normal(means, sigmas)
        for _ in range(RESAMPLES):  # outside the box: drawn again
            out = (u < self._lo) | (u > self._hi)
            if not out.any():
                break
            u = np.where(out, self.rng.normal(means, sigmas), u)
        self._asked = np.clip(u, self._lo, self._hi)
        return self.box.from_search(self._asked)

    def tell(self, costs: np.ndarray) -> None:
        costs = np.where(np.isfinite(costs), costs, np.inf)
        if self._pending is not None:
            points, self._pending = self._pending, None
        else:
            points = self._asked
        pool = np.vstack([self.archive, points])
        pool_cost = np.concatenate([self.archive_cost, costs])
        order = np.argsort(pool_cost, kind="stable")[: self.k]
        self.archive, self.archive_cost = pool[order], pool_cost[order]

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self.box.from_search(self.archive[0]), float(self.archive_cost[0])


def aco_r(cost_batch: CostBatch, box: Box, budget: int, seed: int = 0, x0: Sequence[float] | None = None,
          k: int = 30, m: int = 10, q: float = 0.2, xi: float = 0.85, start_spread: float | None = None) -> Result:
    """Minimise with ACO_R in at most ``budget`` evaluations: the first ``k`` build the archive,
    then whole generations of ``m`` while they fit. ``start_spread`` (with ``x0``) draws the
    first archive about ``x0``, that fraction of the box's width its standard deviation."""
    if budget < k:
        raise ValueError(f"a budget of {budget} evaluations does not fill the archive of {k}")
    colony = AcoR(box, k, m, q, xi, seed, x0, start_spread)
    spent, history = 0, []
    while spent == 0 or spent + m <= budget:
        points = colony.ask()
        colony.tell(_costs(cost_batch, points))
        spent += len(points)
        history.append((spent, colony.best[1]))
    x, cost = colony.best
    return Result(x, cost, history, spent)


def differential_evolution(cost_batch: CostBatch, box: Box, budget: int, seed: int = 0,
                           x0: Sequence[float] | None = None, population: int = 15) -> Result:
    """Minimise with scipy's differential evolution (best1bin, its defaults), a generation
    evaluated at once; within about ``budget`` evaluations (scipy counts whole generations)."""
    from scipy.optimize import differential_evolution as scipy_de

    lo, hi = box.search_bounds()
    size = population * box.dim
    generations = max(1, budget // size - 1)
    history: list[tuple[int, float]] = []
    spent = 0
    best = math.inf

    def batch(u: np.ndarray) -> np.ndarray:  # scipy's vectorised form: points as columns
        nonlocal spent, best
        costs = _costs(cost_batch, box.from_search(u.T))
        spent += len(costs)
        best = min(best, float(costs.min()))
        history.append((spent, best))
        return costs

    start = None if x0 is None else box.to_search(np.asarray(x0, dtype=np.float64))
    try:
        found = scipy_de(batch, list(zip(lo, hi)), maxiter=generations, popsize=population, seed=seed, x0=start,
                         vectorized=True, updating="deferred", polish=False, tol=0.0)
    except RuntimeError as exc:  # scipy wraps what the cost function raised: give the caller the cause
        if isinstance(exc.__cause__ or exc.__context__, ValueError):
            raise (exc.__cause__ or exc.__context__) from None
        raise
    return Result(box.from_search(found.x), float(found.fun), history, spent)


METHODS = {"aco-r": aco_r, "de": differential_evolution}

__all__ = ["METHODS", "AcoR", "Box", "Result", "aco_r", "differential_evolution"]
