"""Headless scenario runner: Scenario -> cell, path, simulation, metrics, checks -> output files."""

from __future__ import annotations

import importlib.metadata
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import coverage, outputs
from .cell import Cell
from .scenario import Scenario
from .simulate import ScanResult, assemble, plan_trajectory, scan_frames
from .surfaces import MeshSurface, Sphere, TargetCells


@dataclass
class Run:
    """A finished run: the scenario, what it built, what it measured, and the verdict."""

    scenario: Scenario
    surface: Sphere | MeshSurface
    target: TargetCells
    cell: Cell
    result: ScanResult
    metrics: dict
    checks: list[dict]

    @property
    def passed(self) -> bool:
        return all(c["passed"] for c in self.checks)

    def document(self) -> dict:
        """The content of metrics.json."""
        return {
            "allscan_sim": importlib.metadata.version("allscan-sim"),
            "scenario": {"name": self.scenario.name, **self.scenario.data},
            "metrics": self.metrics,
            "checks": self.checks,
            "passed": self.passed,
        }


HIT_STRIDE = 8  # keep every 8th ray's hit per frame for drawing the laser lines in the recording


def run_scenario(
    scenario: Scenario, *, progress: Callable[[int, int], None] | None = None, keep_hits: bool = False
) -> Run:
    """Build the cell and path of ``scenario``, simulate the scan, compute metrics and checks.
    ``progress(done, total)`` is called per frame; ``keep_hits`` keeps laser hits for drawing."""
    start = time.perf_counter()
    surface = scenario.surface()
    scanner = scenario.scanner()
    target = scenario.target(surface)
    cell = Cell.with_part(surface, standoff=scanner.standoff, camera_offsets=scanner.camera_offsets())
    waypoints = scenario.waypoints(surface, scanner, target)
    setup = time.perf_counter() - start
    plan, trajectory = plan_trajectory(
        surface, waypoints, scanner, speed=scenario.speed, max_tilt=scenario.max_tilt
    )
    ik = time.perf_counter() - start - setup
    total, done = len(trajectory.q), [0]

    def advance(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    scans = scan_frames(
        cell, trajectory, scanner, range(total), hit_stride=HIT_STRIDE if keep_hits else 0, progress=advance
    )
    result = assemble(waypoints, plan, trajectory, scans, {"setup": setup, "ik": ik, **scans.seconds})
    t0 = time.perf_counter()
    metrics = coverage.metrics(
        result,
        target,
        surface=surface,
        min_points_per_cell=scenario.min_points_per_cell,
        speed=scenario.speed,
        noise=scanner.noise,
        wall_time=time.perf_counter() - start,
        point_label=scenario.describe_points(surface),
    )
    metrics["wall_time_s"]["metrics"] = time.perf_counter() - t0
    return Run(scenario, surface, target, cell, result, metrics, scenario.checks().evaluate(metrics))


def write_run(run: Run, out_dir: Path, *, recording: bool = True) -> list[Path]:
    """Write cloud.ply, joints.csv, waypoints.csv, metrics.json (and scan.rrd) into ``out_dir``."""
    t0 = time.perf_counter()
    writers = {
        outputs.CLOUD: lambda p: outputs.write_cloud_ply(p, run.result),
        outputs.JOINTS: lambda p: outputs.write_joints_csv(p, run.result),
        outputs.WAYPOINTS: lambda p: outputs.write_waypoints_csv(p, run.result),
    }
    if recording:
        from .record import write_recording  # rerun is imported only when a recording is made

        writers[outputs.RECORDING] = lambda p: write_recording(p, run)
    document = run.document()

    def write_metrics(path: Path) -> None:
        document["metrics"]["wall_time_s"]["writing"] = time.perf_counter() - t0
        outputs.write_metrics_json(path, document)

    writers[outputs.METRICS] = write_metrics
    return outputs.write_outputs(out_dir, writers)
