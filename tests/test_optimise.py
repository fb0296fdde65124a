"""The tuner's optimisers (fcu.lab.optimise) on functions whose minimum is known: ACO_R and
differential evolution find it, a seed repeats a run, the box and its log coordinates are
kept, and bad input is refused with what is wrong named."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fcu.lab.optimise import METHODS, AcoR, Box, aco_r, differential_evolution


def sphere(points: np.ndarray) -> np.ndarray:
    return np.sum((points - 0.3) ** 2, axis=1)


def rosenbrock(points: np.ndarray) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    return (1 - x) ** 2 + 100 * (y - x * x) ** 2


BOX5 = Box((-2.0,) * 5, (2.0,) * 5)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_each_optimiser_finds_the_minimum_of_a_sphere_and_of_rosenbrock(method):
    found = METHODS[method](sphere, BOX5, budget=4000, seed=1)
    assert found.cost < 1e-6 and np.allclose(found.x, 0.3, atol=2e-3), (found.cost, found.x)
    assert found.evaluations <= 4000
    valley = METHODS[method](rosenbrock, Box((-2.0, -1.0), (2.0, 3.0)), budget=6000, seed=2)
    assert valley.cost < 1e-3 and np.allclose(valley.x, 1.0, atol=0.05), (valley.cost, valley.x)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_a_seed_repeats_a_run_and_the_history_only_improves(method):
    a = METHODS[method](sphere, BOX5, budget=600, seed=7)
    b = METHODS[method](sphere, BOX5, budget=600, seed=7)
    c = METHODS[method](sphere, BOX5, budget=600, seed=8)
    assert a.cost == b.cost and np.array_equal(a.x, b.x) and a.history == b.history
    assert c.cost != a.cost
    best = [cost for _, cost in a.history]
    assert all(later <= earlier for earlier, later in itertools.pairwise(best))
    assert a.history[-1][0] == a.evaluations


def test_aco_r_keeps_its_archive_ranked_and_x0_in_it_and_samples_inside_the_box():
    box = Box((0.1, -1.0), (100.0, 1.0), log=(True, False))
    colony = AcoR(box, k=8, m=4, seed=3, x0=(10.0, 0.5))
    first = colony.ask()
    assert first.shape == (8, 2) and np.allclose(first[0], (10.0, 0.5))
    colony.tell(np.arange(8, 0, -1, dtype=float))  # x0 the worst
    assert list(colony.archive_cost) == sorted(colony.archive_cost)
    for _ in range(50):
        points = colony.ask()
        assert points.shape == (4, 2)
        assert np.all(points >= box.lower) and np.all(points <= box.upper)
        colony.tell(np.abs(np.log10(points[:, 0])) + np.abs(points[:, 1]))
    x, cost = colony.best
    assert cost < 0.05 and x[0] == pytest.approx(1.0, rel=0.15)  # found in log space: 0.1 .. 100 searched evenly


def test_a_cost_that_is_not_a_number_counts_as_worst():
    def partly_nan(points):
        costs = sphere(points)
        costs[points[:, 0] > 0.5] = math.nan
        return costs

    found = aco_r(partly_nan, BOX5, budget=1500, seed=4)
    assert math.isfinite(found.cost) and found.x[0] <= 0.5


def test_bad_input_is_refused_with_what_is_wrong():
    with pytest.raises(ValueError, match=r"coordinate 1: the bounds 2.0 \.\. 1.0"):
        Box((0.0, 2.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="as many upper bounds"):
        Box((0.0, 0.0), (1.0,))
    with pytest.raises(ValueError, match="logarithmic coordinate needs a positive lower bound"):
        Box((0.0,), (1.0,), log=(True,))
    with pytest.raises(ValueError, match="is not a point of the box"):
        AcoR(BOX5, x0=(5.0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match="does not fill the archive"):
        aco_r(sphere, BOX5, budget=10)
    with pytest.raises(ValueError, match="gave 1 costs for"):
        differential_evolution(lambda p: np.zeros(1), BOX5, budget=200)
