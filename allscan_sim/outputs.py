"""Run outputs: cloud.ply, joints.csv, metrics.json (and scan.rrd), written atomically.

Every file is written to a temporary directory next to its destination and moved into place
with ``os.replace`` only after all of them are complete, so an interrupted or failed run leaves
the previous outputs (or none), never a truncated file.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import kinematics
from .errors import AllscanError
from .simulate import WAYPOINT_STATUSES, ScanResult

CLOUD, JOINTS, WAYPOINTS, METRICS, RECORDING = (
    "cloud.ply",
    "joints.csv",
    "waypoints.csv",
    "metrics.json",
    "scan.rrd",
)


def prepare_output_dir(path: Path) -> Path:
    """Create ``path`` if needed; a clear error if it is a file or not writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise AllscanError(f"--out: {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AllscanError(f"--out: cannot create {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise AllscanError(f"--out: {path} is not writable")
    return path


def write_joints_csv(path: Path, result: ScanResult) -> None:
    """One row per frame: time, DH joint angles and the FANUC controller's J3, in degrees."""
    tr = result.trajectory
    q_deg = np.degrees(tr.q)
    j3_fanuc = np.degrees(kinematics.to_fanuc_joints(tr.q)[:, 2])
    status = np.array([WAYPOINT_STATUSES[s] for s in result.waypoint_status] + [""])
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "frame",
                "time_s",
                "scanning",
                *(f"q{i}_deg" for i in range(1, 7)),
                "fanuc_j3_deg",
                "waypoint",
                "waypoint_status",
                "reachable",
                "collision",
            ]
        )
        for f in range(len(tr.q)):
            angles = [f"{v:.6f}" for v in q_deg[f]] if tr.reachable[f] else [""] * 6
            writer.writerow(
                [
                    f,
                    f"{tr.time[f]:.6f}",
                    int(tr.scanning[f]),
                    *angles,
                    f"{j3_fanuc[f]:.6f}" if tr.reachable[f] else "",
                    tr.waypoint[f] if tr.waypoint[f] >= 0 else "",
                    status[tr.waypoint[f]],
                    int(tr.reachable[f]),
                    int(result.collision_frames[f]),
                ]
            )


def write_waypoints_csv(path: Path, result: ScanResult) -> None:
    """One row per waypoint: pass, position and normal, status and the tilt/roll that reached it."""
    wp, plan = result.waypoints, result.plan
    chosen = plan.choice >= 0
    tilt = np.degrees(plan.tilt)
    direction = np.degrees(np.where(chosen, plan.orientations.tilt_direction[plan.choice], np.nan))
    roll = np.degrees(plan.roll)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "waypoint",
                "pass",
                "x_mm",
                "y_mm",
                "z_mm",
                "nx",
                "ny",
                "nz",
                "status",
                "tilt_deg",
                "tilt_direction_deg",
                "roll_deg",
                "unreachable_reason",
            ]
        )
        for i in range(len(wp)):
            angles = (
                [f"{tilt[i]:.3f}", f"{direction[i]:.3f}", f"{roll[i]:.3f}"] if chosen[i] else ["", "", ""]
            )
            writer.writerow(
                [
                    i,
                    wp.pass_index[i],
                    *(f"{v * 1e3:.4f}" for v in wp.points[i]),
                    *(f"{v:.6f}" for v in wp.normals[i]),
                    WAYPOINT_STATUSES[result.waypoint_status[i]],
                    *angles,
                    plan.unreachable_reason[i],
                ]
            )


def write_metrics_json(path: Path, document: dict) -> None:
    with open(path, "w") as handle:
        json.dump(document, handle, indent=2, allow_nan=False)
        handle.write("\n")


def write_outputs(out_dir: Path, writers: dict[str, Callable[[Path], None]], *, staging: Path) -> list[Path]:
    """Run ``writers`` (file name -> function writing that file) into ``staging`` (a directory on
    the same file system as ``out_dir``), then move every file into place. Returns the paths."""
    for name, write in writers.items():
        write(staging / name)
    final = []
    for name in writers:
        os.replace(staging / name, out_dir / name)
        final.append(out_dir / name)
    return final


@contextmanager
def staging_dir(out_dir: Path) -> Iterator[Path]:
    """A temporary directory inside ``out_dir``, removed on exit whatever happens."""
    path = Path(tempfile.mkdtemp(prefix=".allscan-", dir=out_dir))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)
