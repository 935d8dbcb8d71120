"""Scanning: drive the workcell through a trajectory's frames, check contacts, cast the rays, and
stream the points into a sink; spread over worker processes when asked.

``mj_multiRay`` holds the GIL, so parallelism means processes: the frames are split into
contiguous parts, each worker builds its own workcell and scans its parts into files of its own,
and the parts are joined in frame order. Every frame's noise is keyed by its index, so the
result does not depend on the number of workers.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.pool
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from .cloud import CloudWriter, records
from .planning import Trajectory
from .raycast import RayCaster, RejectReason
from .robot import Robot
from .scanner import LaserLineScanner
from .surfaces import Part
from .workcell import Workcell

PARTS_PER_WORKER = 4  # frame parts per worker process: load balance and progress granularity
WORKER_BYTES = 250e6  # memory a worker process takes: the package, MuJoCo, its workcell (measured ~85 MB)


class CloudSink(Protocol):
    """Where a scan puts each frame's point records (a ``CloudWriter``, or a list)."""

    def append(self, records: np.ndarray, /) -> None: ...


@dataclass(frozen=True)
class FrameScans:
    """What scanning a set of frames produced, per simulated frame (K,); the points themselves
    went to a cloud file (``cloud.CloudWriter``). Scans of disjoint frame sets merge
    (``merge_scans``) into exactly what one pass over all of them gives."""

    frames: np.ndarray  # (K,) trajectory frame indices that were simulated (reachable)
    collision: np.ndarray  # (K,) bool: a penetrating contact at that frame
    collisions: list[tuple[int, str, str, float]]  # (frame, body, body, penetration m)
    accepted: np.ndarray  # (K,) points accepted per frame
    rejected: np.ndarray  # (K, len(RejectReason)) rejected rays per frame and reason
    rays_cast: int
    hits: dict[int, np.ndarray]  # frame -> (lines, k, 3) float32 true hits, every hit_stride-th ray
    seconds: dict[str, float]  # wall time by stage

    def per_frame(self, values: np.ndarray, count: int) -> np.ndarray:
        """``values`` (K, ...) of the simulated frames spread over all ``count`` frames (0 elsewhere)."""
        out = np.zeros((count, *values.shape[1:]), dtype=values.dtype)
        out[self.frames] = values
        return out

    @property
    def rejected_by_reason(self) -> dict[str, int]:
        return {r.name.lower(): int(n) for r, n in zip(RejectReason, self.rejected.sum(axis=0), strict=True)}


def scan_frames(
    cell: Workcell,
    trajectory: Trajectory,
    scanner: LaserLineScanner,
    frames: Iterable[int],
    *,
    writer: CloudSink,
    hit_stride: int = 0,
    progress: Callable[[int], None] | None = None,
    caster: RayCaster | None = None,
    first_frame: int = 0,
    stop_at_collision: bool = False,
) -> FrameScans:
    """Collision check every reachable frame of ``frames`` (ascending) and scan those that scan
    (and do not collide), appending their points' records to ``writer``. ``hit_stride`` > 0 keeps
    every hit_stride-th ray hit per line for drawing the laser lines; ``progress(1)`` per frame.

    Frame f is scanned as episode frame ``first_frame + f`` (its noise, its records, its hits'
    key); ``caster`` reuses a RayCaster of ``cell``; ``stop_at_collision`` ends the scan at the
    first colliding frame (the last of the returned frames)."""
    caster = caster or RayCaster(cell, scanner)
    rays_before = caster.rays_cast
    index = np.fromiter(frames, dtype=int)
    index = index[trajectory.reachable[index]]
    collision = np.zeros(len(index), dtype=np.bool_)
    accepted = np.zeros(len(index), dtype=np.int64)
    rejected = np.zeros((len(index), len(RejectReason)), dtype=np.int64)
    collisions: list[tuple[int, str, str, float]] = []
    hits: dict[int, np.ndarray] = {}
    t_kin = t_ray = 0.0
    end = len(index)
    for k, f in enumerate(index):
        t1 = time.perf_counter()
        cell.set_joints(trajectory.q[f])
        found = cell.contacts()
        t2 = time.perf_counter()
        t_kin += t2 - t1
        number = first_frame + int(f)
        if found:
            collision[k] = True
            collisions.extend((number, *c) for c in found)
            if stop_at_collision:
                end = k + 1
                break
        elif trajectory.scanning[f]:
            frame = caster.scan(number)
            writer.append(
                records(
                    frame.points, frame.normals, frame.incidence, frame.standoff_error, number, frame.faces
                )
            )
            accepted[k] = len(frame.points)
            rejected[k] = frame.rejected
            if hit_stride:
                per_line = frame.hits.reshape(scanner.line_count, scanner.points_per_line, 3)
                hits[number] = per_line[:, ::hit_stride].astype(np.float32)
        t_ray += time.perf_counter() - t2
        if progress is not None:
            progress(1)
    seconds = {"kinematics_collision": t_kin, "rays": t_ray}
    return FrameScans(
        index[:end],
        collision[:end],
        collisions,
        accepted[:end],
        rejected[:end],
        caster.rays_cast - rays_before,
        hits,
        seconds,
    )


def merge_scans(parts: list[FrameScans]) -> FrameScans:
    """Concatenate scans of disjoint, ascending frame ranges given in frame order."""

    def cat(attr: str) -> np.ndarray:
        return np.concatenate([getattr(p, attr) for p in parts])

    return FrameScans(
        frames=cat("frames"),
        collision=cat("collision"),
        collisions=[c for p in parts for c in p.collisions],
        accepted=cat("accepted"),
        rejected=cat("rejected"),
        rays_cast=sum(p.rays_cast for p in parts),
        hits={f: h for p in parts for f, h in p.hits.items()},
        seconds={k: sum(p.seconds[k] for p in parts) for k in parts[0].seconds},
    )


def scan_trajectory(
    cell: Workcell,
    scanner: LaserLineScanner,
    trajectory: Trajectory,
    cloud_path: Path,
    *,
    workers: int = 1,
    hit_stride: int = 0,
    progress: Callable[[int], None] | None = None,
) -> FrameScans:
    """Scan every frame of ``trajectory`` into the raw cloud file ``cloud_path``, in this process
    or, with ``workers`` > 1, in that many processes (``progress(n)`` after every n frames)."""
    total = len(trajectory.q)
    if workers <= 1 or total < 2 * workers:
        with CloudWriter(cloud_path) as writer:
            return scan_frames(
                cell,
                trajectory,
                scanner,
                range(total),
                writer=writer,
                hit_stride=hit_stride,
                progress=progress,
            )
    parts = [p for p in np.array_split(np.arange(total), workers * PARTS_PER_WORKER) if len(p)]
    paths = [cloud_path.with_name(f"{cloud_path.stem}.part{k}") for k in range(len(parts))]
    results = []
    with worker_pool(workers) as pool:
        pending = [
            pool.apply_async(
                _scan_part, (cell.part, scanner, cell.robot, trajectory, frames, path, hit_stride)
            )
            for frames, path in zip(parts, paths, strict=True)
        ]
        for frames, job in zip(parts, pending, strict=True):
            results.append(job.get())
            if progress is not None:
                progress(len(frames))
    with CloudWriter(cloud_path) as writer:
        for path in paths:
            writer.append_file(path)
            path.unlink()
    return merge_scans(results)


def usable_workers(requested: int) -> tuple[int, str]:
    """The worker processes to start for ``requested``: at most the CPUs this process may use and
    what the available memory holds; and a note saying why, if fewer."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    memory = max(1, int(min(_available_memory(), 1e18) // WORKER_BYTES))
    workers = max(1, min(requested, cpus, memory))
    if workers == requested:
        return workers, ""
    why = f"{cpus} usable CPUs" if workers == cpus else f"memory for {memory} worker processes"
    return workers, f"--workers {requested}: using {workers} ({why})"


def _available_memory() -> float:
    """Bytes of memory available to new processes (MemAvailable), or infinity where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("inf")


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[multiprocessing.pool.Pool]:
    """A pool of spawned worker processes (no forked copies of threads or open files) that ignore
    SIGINT: an interrupt reaches the main process only, which stops them all on leaving the block
    (terminate, then join), before it removes their staging folder."""
    # The children are started ignoring SIGINT (an ignored signal stays ignored across exec), so
    # that a Ctrl-C while one is still importing cannot print its traceback; the parent holds a
    # Ctrl-C back meanwhile and receives it once its own handler is back.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_ignore_interrupts)
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    with pool:
        yield pool


def _ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _scan_part(
    part: Part,
    scanner: LaserLineScanner,
    robot: Robot,
    trajectory: Trajectory,
    frames: np.ndarray,
    path: Path,
    hit_stride: int,
) -> FrameScans:
    """Worker: build the workcell of ``part`` and scan ``frames`` into the cloud file ``path``."""
    with CloudWriter(path) as writer:
        return scan_frames(
            Workcell.build(part, scanner, robot),
            trajectory,
            scanner,
            frames,
            writer=writer,
            hit_stride=hit_stride,
        )
