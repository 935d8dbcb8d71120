"""The pipeline: a :class:`ScanJob` in, a finished :class:`Run` out.

``run(job)`` builds the workcell, plans the path (orientations, frames, IK, timing: ``plan``),
checks what the scan will cost against its budget, scans every frame (in this process or in
worker processes), then computes the metrics and the checks.
``evaluate`` is the last stage on its own, for scans made another way (an environment episode).
"""

from __future__ import annotations

import functools
import importlib.metadata
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import deviation
from .checks import CheckResult
from .cloud import open_cloud
from .coverage import Holes, Sampler, find_holes
from .estimate import MAX_POINTS, Estimate, check_points
from .job import ScanJob
from .metrics import Metrics, compute, locate_cloud, qualified_counts
from .paths import Waypoints
from .planning import (
    Orientations,
    Skip,
    Trajectory,
    WaypointOutcome,
    WaypointPlan,
    frames_along,
    plan_waypoints,
    solve_frames,
)
from .program import waypoint_plan as waypoint_plan_of
from .scanning import FrameScans, scan_trajectory
from .workcell import Workcell

HIT_STRIDE = 8  # keep every 8th ray's hit per line and frame for drawing the laser lines
LASER_LINE_POINTS = 128  # ... and at most about this many a line (a 6351-point line would fill a recording)
CLOUD_FILE = "cloud.bin"


@dataclass(frozen=True)
class Run:
    """A finished run: the job, the cell it ran in, what it did, what it measured, the verdict.

    ``cloud`` holds the accepted points as records (``cloud.RECORD``, their quality and
    deviation filled in), memory-mapped from ``cloud_path`` in frame order; ``point_cells`` (P,)
    is each point's target cell (-1 outside), ``qualified_per_cell`` (M,) the qualified points of
    each target cell; ``sampled_at`` (S,) the frame at which each of the
    job's coverage samples was first sampled (-1: never), ``holes`` the unsampled regions."""

    job: ScanJob
    workcell: Workcell
    waypoints: Waypoints
    outcome: WaypointOutcome
    trajectory: Trajectory
    scans: FrameScans
    cloud: np.ndarray
    cloud_path: Path
    point_cells: np.ndarray
    qualified_per_cell: np.ndarray
    sampled_at: np.ndarray
    holes: Holes
    metrics: Metrics
    checks: tuple[CheckResult, ...]
    metrics_seconds: float  # wall time of computing the metrics
    workdir: Any = field(default=None, repr=False, compare=False)  # keeps a temporary directory alive

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if not c.passed]

    @property
    def sampled(self) -> np.ndarray:
        """(S,) bool: which coverage samples the qualified points sampled."""
        return self.sampled_at >= 0

    @functools.cached_property
    def cell_fraction(self) -> np.ndarray:
        """(M,) the sampled area fraction of each target cell."""
        return self.job.samples.cell_fraction(self.sampled, self.job.target.centers)

    @property
    def collision_frames(self) -> np.ndarray:
        """(F,) bool over the trajectory."""
        return self.scans.per_frame(self.scans.collision, len(self.trajectory.q))

    @property
    def points_per_frame(self) -> np.ndarray:
        """(F,) accepted points per trajectory frame."""
        return self.scans.per_frame(self.scans.accepted, len(self.trajectory.q))

    @property
    def frame_rejected(self) -> np.ndarray:
        """(F, len(RejectReason)) rejected rays per trajectory frame."""
        return self.scans.per_frame(self.scans.rejected, len(self.trajectory.q))

    def document(self, *, writing_seconds: float | None = None) -> dict:
        """The content of metrics.json (``writing_seconds``: the time the outputs took so far)."""
        metrics = self.metrics.to_json()
        wall = {**metrics["wall_time_s"], "metrics": self.metrics_seconds}
        if writing_seconds is not None:
            wall["writing"] = writing_seconds
        return {
            "allscan_sim": importlib.metadata.version("allscan-sim"),
            "scenario": dict(self.job.document),
            "metrics": {**metrics, "wall_time_s": wall},
            "checks": [c.to_json() for c in self.checks],
            "passed": self.passed,
        }


@dataclass(frozen=True)
class Plan:
    """A planned run: the workcell, the waypoints' orientations, the timed trajectory and what
    scanning it will cost; ``seconds`` holds the wall time of building the cell and planning."""

    job: ScanJob
    workcell: Workcell
    waypoint_plan: WaypointPlan
    trajectory: Trajectory
    estimate: Estimate
    seconds: Mapping[str, float]


def plan(job: ScanJob, *, max_points: int = MAX_POINTS, cell: Workcell | None = None) -> Plan:
    """Build the workcell of ``job`` (or reuse ``cell``, built earlier for the same robot, part
    and scanner) and plan its path (orientations, frames, IK with a collision-free configuration
    per pass, timing).
    Raises ``estimate.BudgetError`` as soon as the frames are known (before the IK) if the scan
    could measure more than ``max_points`` points."""
    start = time.perf_counter()
    cell = cell or Workcell.build(job.surface, job.scanner, job.robot)
    setup = time.perf_counter() - start
    scanner, robot = job.scanner, job.robot
    if job.program is not None:  # an existing program: its motion as it is
        trajectory = job.program.trajectory
        check_points(int(trajectory.scanning.sum()), scanner.rays_per_frame, max_points)
        estimate = Estimate.of(int(trajectory.scanning.sum()), len(trajectory.q), scanner)
        ik = time.perf_counter() - start - setup
        return Plan(
            job,
            cell,
            waypoint_plan_of(job.waypoints, job.surface),
            trajectory,
            estimate,
            {"setup": setup, "ik": ik},
        )
    waypoint_plan = plan_waypoints(
        job.waypoints, Orientations.search(job.max_tilt), standoff=scanner.standoff, robot=robot
    )
    frames = frames_along(job.waypoints, waypoint_plan, job.surface, spacing=job.speed / scanner.frame_rate)
    check_points(len(frames.poses), scanner.rays_per_frame, max_points)  # before the IK: the same bound
    trajectory = solve_frames(
        frames,
        robot=robot,
        standoff=scanner.standoff,
        speed=job.speed,
        frame_rate=scanner.frame_rate,
        clearance=job.clearance,
        collides=cell.collides,
    )
    ik = time.perf_counter() - start - setup
    estimate = Estimate.of(len(frames.poses), len(trajectory.q), scanner)
    return Plan(job, cell, waypoint_plan, trajectory, estimate, {"setup": setup, "ik": ik})


def run(
    job: ScanJob | Plan,
    *,
    workdir: Path | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    keep_hits: bool = False,
    max_points: int = MAX_POINTS,
    cell: Workcell | None = None,
) -> Run:
    """Simulate ``job`` (or a plan of one, from ``plan``): workcell, plan, scan, metrics, checks.

    The cloud streams to ``workdir/cloud.bin`` (a temporary directory owned by the Run if None).
    ``workers`` > 1 scans in that many processes. ``progress(done, total)`` reports frames;
    ``keep_hits`` keeps a sample of laser hits for drawing the laser lines in the recording.
    Raises ``estimate.BudgetError`` before the first frame if the scan could measure more than
    ``max_points`` points or its cloud could not fit on the disk of ``workdir``.
    ``cell`` reuses a workcell built earlier for the same part and scanner (a study's workers do).
    """
    start = time.perf_counter()
    owner = None
    if workdir is None:
        owner = tempfile.TemporaryDirectory(prefix="allscan-")
        workdir = Path(owner.name)
    planned = job if isinstance(job, Plan) else plan(job, max_points=max_points, cell=cell)
    job = planned.job
    planned.estimate.check(max_points=max_points, workdir=Path(workdir))
    cell, trajectory = planned.workcell, planned.trajectory
    total, done = len(trajectory.q), [0]

    def advance(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    cloud_path = Path(workdir) / CLOUD_FILE
    t_scan = time.perf_counter()
    scans = scan_trajectory(
        cell,
        job.scanner,
        trajectory,
        cloud_path,
        workers=workers,
        hit_stride=max(HIT_STRIDE, job.scanner.points_per_line // LASER_LINE_POINTS) if keep_hits else 0,
        progress=advance,
    )
    wall = {**planned.seconds, **scans.seconds}
    if workers > 1:
        wall["scan_elapsed"] = time.perf_counter() - t_scan  # the stage times above are summed over workers
    outcome = planned.waypoint_plan.outcome().with_unscanned(
        trajectory.waypoint[_unscanned(trajectory, Skip.COLLISION)], "collision"
    )
    outcome = outcome.with_collisions(trajectory.waypoint[scans.frames[scans.collision]])
    wall["total"] = time.perf_counter() - start
    return evaluate(
        job, cell, job.waypoints, outcome, trajectory, scans, cloud_path, wall=wall, workdir=owner
    )


def _unscanned(trajectory: Trajectory, reason: Skip) -> np.ndarray:
    """Frames left out for ``reason`` whose waypoint had no scanned frame at all."""
    scanned = np.unique(trajectory.waypoint[trajectory.scanning & trajectory.reachable])
    left = np.flatnonzero(trajectory.skip == reason)
    return left[~np.isin(trajectory.waypoint[left], scanned)]


def evaluate(
    job: ScanJob,
    cell: Workcell,
    waypoints: Waypoints,
    outcome: WaypointOutcome,
    trajectory: Trajectory,
    scans: FrameScans,
    cloud_path: Path,
    *,
    wall: Mapping[str, float],
    workdir: Any = None,
    environment: Mapping[str, Any] | None = None,
) -> Run:
    """The metrics and checks of a scan whose cloud streamed to ``cloud_path``, as a Run.

    ``wall`` holds the stage times (s) and their ``total``; ``workdir`` (if any) is the temporary
    directory holding the cloud, kept alive by the Run; ``environment`` an episode's summary."""
    t0 = time.perf_counter()
    writable = open_cloud(cloud_path, writable=True)
    exclusions = job.quality.annotate(writable, job.scanner)
    deviations = deviation.annotate(writable, job.surface, tolerance=job.tolerance)
    if isinstance(writable, np.memmap):
        writable.flush()
    del writable
    cloud = open_cloud(cloud_path)
    point_cells = locate_cloud(job.target, cloud)
    qualified_per_cell = qualified_counts(job.target, cloud, point_cells)
    sampler = Sampler(job.samples, job.coverage.max_gap)
    sampler.mark_cloud(cloud)
    holes = find_holes(job.samples, sampler.sampled)
    metrics = compute(
        target=job.target, cloud=cloud, qualified_per_cell=qualified_per_cell, samples=job.samples,
        sampled=sampler.sampled, holes=holes, quality=job.quality, exclusions=exclusions,
        deviation=deviations, rule=job.coverage, waypoints=waypoints, outcome=outcome,
        trajectory=trajectory, scans=scans, surface=job.surface, speed=job.speed,
        robot=job.robot, wall_time=wall, environment=environment,
    )  # fmt: skip
    checks = job.checks.evaluate(metrics)
    return Run(
        job=job, workcell=cell, waypoints=waypoints, outcome=outcome, trajectory=trajectory,
        scans=scans, cloud=cloud, cloud_path=cloud_path, point_cells=point_cells,
        qualified_per_cell=qualified_per_cell,
        sampled_at=sampler.sampled_at, holes=holes, metrics=metrics, checks=checks,
        metrics_seconds=time.perf_counter() - t0, workdir=workdir,
    )  # fmt: skip
