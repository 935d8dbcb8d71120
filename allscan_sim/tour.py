"""The order and direction of scan passes: an open travelling-salesman tour with a choice per pass.

Each pass p can be scanned forwards (d = 0) or backwards (d = 1). ``cost[p, d, q, e]`` (s) is the
link move from the end of p scanned in direction d to the start of q scanned in e, and
``start[q, e]`` the move from the robot's start to that start; the tour visits every pass
once and ends at the last one. For a fixed order the best directions follow exactly from a
dynamic programme over the sequence (two states per pass, ``directions``); the order is
improved by best-improvement local search: 2-opt (reverse a stretch) and Or-opt (move a stretch
of 1-3 passes), every neighbour judged with its directions re-optimised (vectorised), from a
nearest-neighbour tour and from a few seeded random ones. Written in numpy rather than on LKH
(elkai) or OR-Tools: the tours have tens of passes, the direction choice is exact here, and the
project gains no compiled dependency; ``tests/test_tour.py`` compares it with brute force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RESTARTS = 4  # random starting tours besides the nearest-neighbour one
MAX_SEGMENT = 3  # Or-opt moves stretches of up to this many passes


@dataclass(frozen=True)
class Tour:
    """Passes (K,) in visiting order, the direction of each (K,) (0 forwards, 1 backwards) and the
    total link time (s) from the start."""

    order: np.ndarray
    direction: np.ndarray
    cost: float


def directions(order: np.ndarray, cost: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
    """The best direction (K,) of each pass of ``order`` (K,) and the tour's cost (exact)."""
    if not len(order):
        return np.zeros(0, dtype=int), 0.0
    value = start[order[0]].astype(float).copy()  # (2,)
    back = np.zeros((len(order), 2), dtype=int)
    for k in range(1, len(order)):
        step = value[:, None] + cost[order[k - 1], :, order[k], :]  # (2 from, 2 to)
        back[k] = np.argmin(step, axis=0)
        value = step[back[k], [0, 1]]
    d = np.empty(len(order), dtype=int)
    d[-1] = int(np.argmin(value))
    for k in range(len(order) - 1, 0, -1):
        d[k - 1] = back[k, d[k]]
    return d, float(value[d[-1]])


def tour_costs(orders: np.ndarray, cost: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The cost (T,) of each tour of ``orders`` (T, K) with its best directions (vectorised DP)."""
    value = start[orders[:, 0]]  # (T, 2)
    for k in range(1, orders.shape[1]):
        step = value[:, :, None] + cost[orders[:, k - 1], :, orders[:, k], :]  # (T, 2, 2)
        value = step.min(axis=1)
    return value.min(axis=1)


def _nearest(cost: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Nearest-neighbour tour: always on to the cheapest start of a pass not yet visited."""
    n = len(start)
    left = np.ones(n, dtype=bool)
    reach = start  # (n, 2): from here to each pass's two starts
    order = []
    for _ in range(n):
        options = np.where(left[:, None], reach, np.inf)
        p, d = np.unravel_index(int(np.argmin(options)), options.shape)
        order.append(int(p))
        left[p] = False
        reach = cost[p, d]  # from p's end, scanned in direction d
    return np.array(order, dtype=int)


def _neighbours(order: np.ndarray) -> np.ndarray:
    """Every 2-opt (reverse a stretch) and Or-opt (move a stretch of 1..MAX_SEGMENT) tour (T, K)."""
    n = len(order)
    out = []
    for i in range(n - 1):
        for j in range(i + 1, n):
            out.append(np.concatenate([order[:i], order[i : j + 1][::-1], order[j + 1 :]]))
    for length in range(1, min(MAX_SEGMENT, n - 1) + 1):
        for i in range(n - length + 1):
            piece, rest = order[i : i + length], np.concatenate([order[:i], order[i + length :]])
            for k in range(len(rest) + 1):
                if k != i:
                    out.append(np.concatenate([rest[:k], piece, rest[k:]]))
    return np.array(out, dtype=int).reshape(-1, n)


def _improve(order: np.ndarray, cost: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
    """Best-improvement local search over ``_neighbours`` until none is cheaper."""
    best = float(tour_costs(order[None], cost, start)[0])
    while len(order) > 1:
        trials = _neighbours(order)
        costs = tour_costs(trials, cost, start)
        k = int(np.argmin(costs))
        if costs[k] >= best - 1e-9:
            break
        order, best = trials[k], float(costs[k])
    return order, best


def solve(cost: np.ndarray, start: np.ndarray, *, seed: int = 0) -> Tour:
    """The best tour found (see the module docstring): ``cost`` (K, 2, K, 2) s, ``start`` (K, 2) s."""
    cost, start = np.asarray(cost, dtype=float), np.asarray(start, dtype=float)
    n = len(start)
    if n == 0:
        return Tour(np.zeros(0, dtype=int), np.zeros(0, dtype=int), 0.0)
    rng = np.random.default_rng(seed)
    tours = [_nearest(cost, start)] + [rng.permutation(n) for _ in range(RESTARTS if n > 3 else 0)]
    results = [_improve(t, cost, start) for t in tours]
    order, _ = min(results, key=lambda r: r[1])
    d, total = directions(order, cost, start)
    return Tour(order, d, total)
