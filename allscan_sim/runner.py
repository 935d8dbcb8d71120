"""Headless scenario runner: Scenario -> cell, path, simulation, metrics, checks -> output files.

A run plans the whole trajectory in one process (cheap), then scans its frames either in that
process or, with ``workers`` > 1, spread in contiguous parts over worker processes
(``mj_multiRay`` holds the GIL, so parallelism means processes). Every frame's noise is keyed
by its index and the parts are joined in frame order, so the result does not depend on the
number of workers.
"""

from __future__ import annotations

import importlib.metadata
import multiprocessing
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import coverage, outputs
from .cell import Cell
from .cloud import CloudWriter, open_cloud, write_ply
from .scanner import LaserLineScanner
from .scenario import Scenario
from .simulate import FrameScans, ScanResult, Trajectory, assemble, merge_scans, plan_trajectory, scan_frames
from .surfaces import MeshSurface, Sphere, TargetCells

HIT_STRIDE = 8  # keep every 8th ray's hit per line and frame for drawing the laser lines
PARTS_PER_WORKER = 4  # frame parts per worker process: load balance and progress granularity
CLOUD_FILE = "cloud.bin"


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
    cloud_path: Path
    point_cells: np.ndarray  # (P,) target cell of each cloud point, -1 outside the target
    _workdir: object = field(default=None, repr=False)  # keeps a temporary directory alive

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


def build_cell(scenario: Scenario) -> tuple[Sphere | MeshSurface, LaserLineScanner, Cell]:
    """The part, the scanner and the cell (robot, scanner sites, part) of ``scenario``."""
    surface = scenario.surface()
    scanner = scenario.scanner()
    cell = Cell.with_part(surface, standoff=scanner.standoff, camera_offsets=scanner.camera_offsets())
    return surface, scanner, cell


def _scan_part(
    scenario: Scenario, trajectory: Trajectory, frames: np.ndarray, path: Path, hit_stride: int
) -> FrameScans:
    """Worker: build the cell of ``scenario`` and scan ``frames`` into the cloud file ``path``."""
    _, scanner, cell = build_cell(scenario)
    writer = CloudWriter(path)
    try:
        return scan_frames(cell, trajectory, scanner, frames, writer=writer, hit_stride=hit_stride)
    finally:
        writer.close()


def run_scenario(
    scenario: Scenario,
    *,
    workdir: Path | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    keep_hits: bool = False,
) -> Run:
    """Build the cell and path of ``scenario``, simulate the scan, compute metrics and checks.

    The cloud streams to ``workdir/cloud.bin`` (a temporary directory owned by the Run if None).
    ``workers`` > 1 scans in that many processes. ``progress(done, total)`` reports frames;
    ``keep_hits`` keeps a sample of laser hits for drawing the laser lines in the recording.
    """
    start = time.perf_counter()
    owner = None
    if workdir is None:
        owner = tempfile.TemporaryDirectory(prefix="allscan-")
        workdir = Path(owner.name)
    surface, scanner, cell = build_cell(scenario)
    target = scenario.target(surface)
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

    cloud_path = Path(workdir) / CLOUD_FILE
    stride = HIT_STRIDE if keep_hits else 0
    t_scan = time.perf_counter()
    if workers <= 1 or total < 2 * workers:
        writer = CloudWriter(cloud_path)
        try:
            scans = scan_frames(
                cell, trajectory, scanner, range(total), writer=writer, hit_stride=stride, progress=advance
            )
        finally:
            writer.close()
    else:
        scans = _scan_parallel(
            scenario, trajectory, cloud_path, workers=workers, hit_stride=stride, progress=advance
        )
    wall = {"setup": setup, "ik": ik, **scans.seconds}
    if workers > 1:
        wall["scan_elapsed"] = time.perf_counter() - t_scan  # the stage times above are summed over workers
    result = assemble(waypoints, plan, trajectory, scans, open_cloud(cloud_path), wall)
    return evaluate(
        scenario,
        surface,
        scanner,
        target,
        cell,
        result,
        cloud_path,
        owner,
        wall_time=time.perf_counter() - start,
    )


def evaluate(
    scenario: Scenario,
    surface: Sphere | MeshSurface,
    scanner: LaserLineScanner,
    target: TargetCells,
    cell: Cell,
    result: ScanResult,
    cloud_path: Path,
    owner: tempfile.TemporaryDirectory | None = None,
    *,
    wall_time: float,
) -> Run:
    """The metrics and checks of ``result`` (its cloud streamed to ``cloud_path``; ``owner``, if
    any, the temporary directory holding it) as a Run; ``wall_time`` (s) is what simulating took."""
    t0 = time.perf_counter()
    point_cells = coverage.locate_cloud(target, result.cloud)
    metrics = coverage.metrics(
        result, target, point_cells, surface=surface, min_points_per_cell=scenario.min_points_per_cell,
        speed=scenario.speed, noise=scanner.noise, wall_time=wall_time,
        point_label=scenario.describe_points(surface),
    )  # fmt: skip
    metrics["wall_time_s"]["metrics"] = time.perf_counter() - t0
    checks = scenario.checks().evaluate(metrics)
    return Run(scenario, surface, target, cell, result, metrics, checks, cloud_path, point_cells, owner)


def _scan_parallel(
    scenario: Scenario, trajectory: Trajectory, cloud_path: Path, *, workers: int, hit_stride: int, progress
) -> FrameScans:
    """Scan the frames in contiguous parts on ``workers`` processes; join them in frame order."""
    parts = np.array_split(np.arange(len(trajectory.q)), workers * PARTS_PER_WORKER)
    parts = [p for p in parts if len(p)]
    paths = [cloud_path.with_name(f"{cloud_path.stem}.part{k}") for k in range(len(parts))]
    context = multiprocessing.get_context("spawn")  # no forked copies of threads or open files
    results = []
    with context.Pool(workers) as pool:  # leaving the block (also on an interrupt) terminates it
        pending = [
            pool.apply_async(_scan_part, (scenario, trajectory, frames, path, hit_stride))
            for frames, path in zip(parts, paths, strict=True)
        ]
        for frames, job in zip(parts, pending, strict=True):
            results.append(job.get())
            progress(len(frames))
    writer = CloudWriter(cloud_path)
    try:
        for path in paths:
            writer.append_file(path)
            path.unlink()
    finally:
        writer.close()
    return merge_scans(results)


def write_run(run: Run, out_dir: Path, *, staging: Path, recording: bool = True) -> list[Path]:
    """Write cloud.ply, joints.csv, waypoints.csv, metrics.json (and scan.rrd, else remove an old
    one) into ``out_dir`` via ``staging`` (see ``outputs.write_outputs``)."""
    t0 = time.perf_counter()
    writers = {
        outputs.CLOUD: lambda p: write_ply(p, run.cloud_path, len(run.result.cloud)),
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
    written = outputs.write_outputs(out_dir, writers, staging=staging)
    if not recording:  # a scan.rrd left from an earlier run would not match these outputs
        (Path(out_dir) / outputs.RECORDING).unlink(missing_ok=True)
    return written
