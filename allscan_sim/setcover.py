"""Weighted partial set cover: the cheapest candidates whose union covers a target share of the area.

Given candidates j (n,) of cost c_j (s) and elements e (m,) of area a_e (m²), each covered by the
candidates of ``cover`` (m x n, sparse, 0/1), choose x_j in {0, 1} minimising sum c_j x_j such
that sum a_e y_e >= goal, with 0 <= y_e <= 1 and y_e <= sum_j cover_ej x_j (an element counts
once some chosen candidate covers it). ``solve`` hands this integer programme to HiGHS
(``scipy.optimize.milp``) with a time limit and reports the optimality gap; where HiGHS finds
no solution in time or a dearer one, or is not asked, the greedy cover (best new area per
second, then a local search replacing one or two chosen candidates by a cheaper one) is the
answer, with HiGHS's bound where there is one (gap NaN without).
SciPy is imported on first use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOLERANCE = 1e-9  # relative slack of the coverage constraint (floating point)
MIP_GAP = 0.005  # HiGHS stops once its solution is proved within 0.5 % of the optimum


@dataclass(frozen=True)
class Cover:
    """A chosen cover: candidate indices (K,), its cost (s), the covered area (m²), HiGHS's lower
    bound on the optimum (s; -inf: none) and the relative optimality gap (cost - bound) / cost
    (NaN: no bound); ``method`` is 'milp' (HiGHS) or 'greedy'; ``status`` says how it ended."""

    chosen: np.ndarray
    cost: float
    area: float
    bound: float
    gap: float
    method: str
    status: str


def _covered_area(cover, areas: np.ndarray, chosen: np.ndarray) -> float:
    hit = np.asarray(cover[:, chosen].sum(axis=1)).ravel() > 0 if len(chosen) else np.zeros(len(areas), bool)
    return float(areas[hit].sum())


def greedy(cover, areas: np.ndarray, costs: np.ndarray, goal: float) -> np.ndarray:
    """Candidates (K,) chosen greedily by new area per cost until ``goal`` (m²) is covered (or
    nothing adds area), then those whose removal keeps the goal dropped, dearest first."""
    csc = cover.tocsc()
    n = csc.shape[1]
    open_area = areas.astype(float).copy()
    gain = np.asarray(csc.T @ open_area).ravel()
    chosen: list[int] = []
    total = 0.0
    taken = np.zeros(n, dtype=bool)
    while total < goal * (1 - TOLERANCE):
        ratio = np.where(taken | (gain <= 0), -np.inf, gain / np.maximum(costs, 1e-12))
        best = int(np.argmax(ratio))
        if not np.isfinite(ratio[best]):
            break
        taken[best] = True
        chosen.append(best)
        rows = csc.indices[csc.indptr[best] : csc.indptr[best + 1]]
        rows = rows[open_area[rows] > 0]
        total += float(open_area[rows].sum())
        # The candidates sharing the newly covered elements lose that area.
        gain -= np.asarray(cover[rows].T @ open_area[rows]).ravel()
        open_area[rows] = 0.0
    picked = np.array(chosen, dtype=int)
    for j in sorted(chosen, key=lambda j: -costs[j]):  # drop the redundant, dearest first
        rest = picked[picked != j]
        if _covered_area(cover, areas, rest) >= goal * (1 - TOLERANCE):
            picked = rest
    return np.sort(picked)


def improve(cover, areas: np.ndarray, costs: np.ndarray, goal: float, chosen: np.ndarray) -> np.ndarray:
    """Local search from the cover ``chosen`` (K,): replace one or two chosen candidates by one
    cheaper unchosen candidate while the goal stays covered, the best such move first, until
    none is left. ``cover`` (m, n) CSR."""
    csc = cover.tocsc()
    chosen = np.array(sorted(int(j) for j in chosen), dtype=int)
    while len(chosen):
        count = np.asarray(csc[:, chosen].sum(axis=1)).ravel()
        covered = float(areas[count > 0].sum())
        best: tuple[float, tuple[int, ...] | None, int | None] = (0.0, None, None)  # saving, removed, added
        removals = [(j,) for j in chosen] + [(a, b) for i, a in enumerate(chosen) for b in chosen[i + 1 :]]
        for removed in removals:
            drop = np.asarray(csc[:, list(removed)].sum(axis=1)).ravel()
            lost = (count > 0) & (count - drop == 0)
            remaining = covered - float(areas[lost].sum())
            gain = np.asarray(csc.T @ np.where(lost | (count == 0), areas, 0.0)).ravel()
            ok = remaining + gain >= goal * (1 - TOLERANCE)
            ok[chosen] = False
            if remaining >= goal * (1 - TOLERANCE):  # the removed ones were redundant
                saving, added = float(costs[list(removed)].sum()), None
            elif ok.any():
                k = int(np.flatnonzero(ok)[np.argmin(costs[ok])])
                saving, added = float(costs[list(removed)].sum() - costs[k]), k
            else:
                continue
            if saving > best[0] + 1e-9:
                best = (saving, removed, added)
        if best[1] is None:
            break
        keep = chosen[~np.isin(chosen, best[1])]
        chosen = np.sort(np.append(keep, [] if best[2] is None else [best[2]]).astype(int))
    return chosen


def solve(
    cover, areas: np.ndarray, costs: np.ndarray, goal: float, *, time_limit: float, use_milp: bool = True
) -> Cover:
    """The cheapest cover of ``goal`` m² (see the module docstring): ``cover`` (m, n) sparse 0/1,
    ``areas`` (m,) m², ``costs`` (n,) s; HiGHS for at most ``time_limit`` s, else greedy. A goal
    above what all candidates cover is lowered to that."""
    from scipy import sparse
    from scipy.optimize import Bounds, LinearConstraint, milp

    cover = sparse.csr_matrix(cover, dtype=float)
    m, n = cover.shape
    areas, costs = np.asarray(areas, dtype=float), np.asarray(costs, dtype=float)
    goal = min(goal, _covered_area(cover, areas, np.arange(n)))
    fallback = improve(cover, areas, costs, goal, greedy(cover, areas, costs, goal))
    fallback_cost = float(costs[fallback].sum())
    # Variables: x (n, binary) then y (m, continuous in [0, 1]).
    objective = np.concatenate([costs, np.zeros(m)])
    link = sparse.hstack([-cover, sparse.identity(m, format="csr")], format="csr")  # y - A x <= 0
    reach = sparse.csr_matrix(np.concatenate([np.zeros(n), areas])[None])  # sum a y >= goal
    constraints = [
        LinearConstraint(link, -np.inf, 0.0),
        LinearConstraint(reach, goal * (1 - TOLERANCE), np.inf),
    ]
    integrality = np.concatenate([np.ones(n), np.zeros(m)])
    bounds = Bounds(np.zeros(n + m), np.ones(n + m))
    bound, status = -np.inf, "greedy cover"
    if use_milp:
        result = milp(
            objective,
            constraints=constraints,
            integrality=integrality,
            bounds=bounds,
            options={"time_limit": float(time_limit), "disp": False, "mip_rel_gap": MIP_GAP},
        )
        dual = getattr(result, "mip_dual_bound", None)
        bound = float(dual) if dual is not None and np.isfinite(dual) else -np.inf
        status = str(result.message)
        if result.x is not None:
            chosen = np.flatnonzero(result.x[:n] > 0.5)
            if result.status != 0:  # not proved optimal: polish it
                chosen = improve(cover, areas, costs, goal, chosen)
            cost = float(costs[chosen].sum())
            if cost <= fallback_cost + 1e-9 and _covered_area(cover, areas, chosen) >= goal * (1 - 1e-6):
                return Cover(
                    chosen,
                    cost,
                    _covered_area(cover, areas, chosen),
                    bound,
                    _gap(cost, bound),
                    "milp",
                    status,
                )
        status = f"greedy cover (HiGHS: {status})"
    area = _covered_area(cover, areas, fallback)
    return Cover(fallback, fallback_cost, area, bound, _gap(fallback_cost, bound), "greedy", status)


def _gap(cost: float, bound: float) -> float:
    """The relative gap (cost - bound) / cost; NaN without a bound (none, or HiGHS's trivial 0)."""
    if not np.isfinite(bound) or bound <= 0:
        return float("nan")
    return max(0.0, (cost - bound) / cost) if cost > 0 else 0.0
