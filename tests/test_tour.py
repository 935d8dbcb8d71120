"""The order and directions of the passes (allscan_sim.tour): exact directions, brute force on
small tours, never worse than the naive order, and both directions used where they pay."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from allscan_sim import tour


def instance(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Passes as segments in the plane: moving costs the distance from an end to a start."""
    a, b = rng.random((n, 2)), rng.random((n, 2))
    starts, ends = np.stack([a, b], axis=1), np.stack([b, a], axis=1)  # (n, 2 directions, 2)
    cost = np.linalg.norm(ends[:, :, None, None, :] - starts[None, None, :, :, :], axis=-1)
    return cost, np.linalg.norm(starts - [0.5, -1.0], axis=-1)


def brute_force(cost: np.ndarray, start: np.ndarray) -> float:
    n = len(start)
    best = np.inf
    for order in itertools.permutations(range(n)):
        for d in itertools.product((0, 1), repeat=n):
            c = start[order[0], d[0]] + sum(cost[order[k - 1], d[k - 1], order[k], d[k]] for k in range(1, n))
            best = min(best, c)
    return best


@pytest.mark.parametrize("seed", range(5))
def test_tour_matches_brute_force_on_small_instances(seed):
    cost, start = instance(np.random.default_rng(seed), 6)
    found = tour.solve(cost, start)
    assert found.cost == pytest.approx(brute_force(cost, start), rel=1e-9)
    assert sorted(found.order) == list(range(6))


def test_directions_are_exact_for_a_given_order():
    cost, start = instance(np.random.default_rng(11), 7)
    order = np.arange(7)
    d, total = tour.directions(order, cost, start)
    best = min(
        start[0, e[0]] + sum(cost[k - 1, e[k - 1], k, e[k]] for k in range(1, 7))
        for e in itertools.product((0, 1), repeat=7)
    )
    assert total == pytest.approx(best)
    assert total == pytest.approx(start[0, d[0]] + sum(cost[k - 1, d[k - 1], k, d[k]] for k in range(1, 7)))


@pytest.mark.parametrize("seed", range(3))
def test_tour_is_not_worse_than_the_naive_order(seed):
    cost, start = instance(np.random.default_rng(100 + seed), 30)
    found = tour.solve(cost, start)
    naive = start[0, 0] + sum(cost[k - 1, 0, k, 0] for k in range(1, 30))  # in index order, forwards
    assert found.cost <= naive
    assert found.cost <= tour.tour_costs(np.arange(30)[None], cost, start)[0] + 1e-9
    assert sorted(found.order) == list(range(30))


def test_both_directions_are_used_on_parallel_lanes():
    """Parallel lanes side by side: a boustrophedon (alternating directions) is the best tour."""
    n = 6
    y = np.arange(n, dtype=float)
    a, b = np.c_[np.zeros(n), y], np.c_[np.full(n, 10.0), y]
    starts, ends = np.stack([a, b], axis=1), np.stack([b, a], axis=1)
    cost = np.linalg.norm(ends[:, :, None, None, :] - starts[None, None, :, :, :], axis=-1)
    start = np.linalg.norm(starts - [0.0, -1.0], axis=-1)
    found = tour.solve(cost, start)
    assert set(found.direction) == {0, 1}
    assert found.cost == pytest.approx(1.0 + (n - 1) * 1.0)
