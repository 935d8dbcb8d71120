"""Pass/fail checks on a run's :class:`~allscan_sim.metrics.Metrics`: what users gate their CI on.

The thresholds come from the scenario's ``[checks]`` table (defaults in ``config.SCHEMA``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from .metrics import Metrics


@dataclass(frozen=True)
class CheckResult:
    """One check: its value, the threshold, the comparison (``>=`` or ``<=``) and the verdict."""

    name: str
    value: float
    threshold: float
    op: Literal[">=", "<="]
    passed: bool

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Checks:
    """Pass/fail thresholds (SI / fractions). A check fails when its value is on the wrong side.
    Results are in the units of their names (``max_hole_mm2``: mm²)."""

    min_coverage: float
    max_unreachable: int
    max_collisions: int
    min_density_per_mm2: float
    min_points: int
    max_hole_area: float  # m², the largest hole (unsampled region) allowed

    def evaluate(self, metrics: Metrics) -> tuple[CheckResult, ...]:
        """Every check against ``metrics``, in the order of the fields."""
        values: dict[str, tuple[float, float, Literal[">=", "<="]]] = {
            "min_coverage": (metrics.coverage, self.min_coverage, ">="),
            "max_unreachable": (metrics.waypoints.unreachable, self.max_unreachable, "<="),
            "max_collisions": (metrics.collisions.frames, self.max_collisions, "<="),
            "min_density_per_mm2": (metrics.density_per_mm2.p5, self.min_density_per_mm2, ">="),
            "min_points": (metrics.points, self.min_points, ">="),
            "max_hole_mm2": (metrics.holes.largest_mm2, self.max_hole_area * 1e6, "<="),
        }
        return tuple(
            CheckResult(
                name, value, threshold, op, bool(value >= threshold if op == ">=" else value <= threshold)
            )
            for name, (value, threshold, op) in values.items()
        )
