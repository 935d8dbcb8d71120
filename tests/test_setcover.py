"""The weighted partial set cover (allscan_sim.setcover) against brute force on small instances."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import sparse

from allscan_sim import setcover


def brute_force(cover: np.ndarray, areas: np.ndarray, costs: np.ndarray, goal: float) -> float:
    """The cheapest cost of a subset of the columns covering ``goal`` of the area (inf: none)."""
    best = np.inf
    n = cover.shape[1]
    for k in range(n + 1):
        for subset in itertools.combinations(range(n), k):
            hit = cover[:, list(subset)].any(axis=1) if subset else np.zeros(len(areas), bool)
            if areas[hit].sum() >= goal * (1 - 1e-9):
                best = min(best, costs[list(subset)].sum())
    return best


@pytest.mark.parametrize("seed", range(6))
def test_milp_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    m, n = 40, 9
    cover = rng.random((m, n)) < 0.25
    cover[np.flatnonzero(~cover.any(axis=1)), rng.integers(n)] = True  # every element coverable
    areas, costs = rng.uniform(0.1, 1.0, m), rng.uniform(1.0, 10.0, n)
    goal = 0.9 * areas.sum()
    result = setcover.solve(sparse.csr_matrix(cover), areas, costs, goal, time_limit=30)
    assert result.method == "milp"
    np.testing.assert_allclose(result.cost, brute_force(cover, areas, costs, goal), rtol=1e-9)
    assert result.area >= goal * (1 - 1e-9)
    assert result.gap <= setcover.MIP_GAP + 1e-9
    np.testing.assert_allclose(result.cost, costs[result.chosen].sum())


def test_greedy_fallback_reaches_the_goal_and_is_no_better_than_the_optimum():
    rng = np.random.default_rng(7)
    m, n = 60, 10
    cover = rng.random((m, n)) < 0.3
    cover[:, 0] = True  # one candidate covers everything
    areas, costs = rng.uniform(0.1, 1.0, m), rng.uniform(1.0, 10.0, n)
    goal = 0.95 * areas.sum()
    result = setcover.solve(sparse.csr_matrix(cover), areas, costs, goal, time_limit=10, use_milp=False)
    assert result.method == "greedy" and np.isnan(result.gap)
    assert result.area >= goal * (1 - 1e-9)
    assert result.cost >= brute_force(cover, areas, costs, goal) - 1e-9


def test_an_unreachable_goal_is_lowered_to_what_the_candidates_cover():
    cover = sparse.csr_matrix(np.array([[1, 0], [0, 1], [0, 0]], dtype=float))
    areas, costs = np.array([1.0, 2.0, 5.0]), np.array([1.0, 1.0])
    result = setcover.solve(cover, areas, costs, 8.0, time_limit=10)
    np.testing.assert_array_equal(result.chosen, [0, 1])
    assert result.area == pytest.approx(3.0)
