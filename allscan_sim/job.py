"""A scan job: everything one run needs, as domain objects in SI units, built from a scenario by
``Scenario.build()`` (or by hand). The pipeline reads the job, never the scenario's keys."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .checks import Checks
from .coverage import CoverageRule, Samples
from .paths import Waypoints
from .program import Drive
from .quality import QualityLimits
from .robot import Robot
from .scanner import LaserLineScanner
from .surfaces import Surface, TargetCells


@dataclass(frozen=True)
class ScanJob:
    """The part, its target cells and their coverage samples, the scanner, the path's waypoints,
    the robot and how to drive it, the quality limits of a point, the coverage rule, the deviation
    tolerance and the checks. ``document`` is the resolved scenario it was built from (file
    units), carried into metrics.json as the run's provenance."""

    name: str
    surface: Surface
    target: TargetCells
    scanner: LaserLineScanner
    waypoints: Waypoints
    robot: Robot
    clearance: float  # m, link moves retract this far along the scanner axis first
    speed: float  # m/s along the path
    max_tilt: float  # rad, largest tilt from the normal the planner searches
    waypoint_spacing: float  # m between waypoints of a path (the environment's episodes use it too)
    quality: QualityLimits
    coverage: CoverageRule
    samples: Samples  # the target's surface samples, coverage.rule.sample_spacing apart
    tolerance: float  # m, deviation from the part: the share of points within +-tolerance
    checks: Checks
    document: Mapping[str, Any] = field(default_factory=dict, repr=False)
    program: Drive | None = field(default=None, repr=False)  # strategy = "program": the motion to drive
