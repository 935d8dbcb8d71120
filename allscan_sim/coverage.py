"""Coverage and quality metrics of a scan, and the checks users gate their CI on.

All inputs SI; the metrics dict is JSON-ready with units in its key names (mm, deg, s).
Definitions:
- coverage: area fraction of the target cells holding at least ``min_points_per_cell`` points;
- density: points per mm² of each covered cell (median and 5th percentile over covered cells);
- sphere fit (sphere parts): least-squares sphere of the cloud; probing errors in the style of
  VDI/VDE 2634-2: form error P_F = range of radial residuals, size error P_S = fitted minus
  nominal diameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kinematics
from .cloud import CHUNK, chunks, xyz
from .simulate import WAYPOINT_STATUSES, ScanResult
from .surfaces import Sphere, TargetCells


def locate_cloud(target: TargetCells, cloud: np.ndarray) -> np.ndarray:
    """The target cell of every record (P,) int32, -1 outside the target (in chunks)."""
    out = np.empty(len(cloud), dtype=np.int32)
    for start in range(0, len(cloud), CHUNK):
        out[start : start + CHUNK] = target.locate(xyz(cloud[start : start + CHUNK]))
    return out


def cell_counts(target: TargetCells, point_cells: np.ndarray) -> np.ndarray:
    """Accepted points per target cell (M,), from each point's cell (-1: outside)."""
    return np.bincount(point_cells[point_cells >= 0], minlength=len(target))


def coverage_fraction(target: TargetCells, counts: np.ndarray, min_points: int) -> float:
    return float(target.areas[counts >= min_points].sum() / target.area)


def fit_sphere(cloud: np.ndarray, iterations: int = 10) -> tuple[np.ndarray, float]:
    """Least-squares (geometric) sphere through cloud records: (centre (3,), radius), m.

    Algebraic fit for the start (|p|² = 2 c.p + r² - |c|²), then Gauss-Newton on the radial
    residuals |p - c| - r; both accumulate their 4x4 normal equations chunk by chunk, so memory
    stays flat in the cloud's size.
    """
    lhs, rhs = np.zeros((4, 4)), np.zeros(4)
    for part in chunks(cloud):
        p = np.ascontiguousarray(xyz(part))  # BLAS wants contiguous rows, the records are strided
        squared = np.einsum("ij,ij->i", p, p)
        lhs[:3, :3] += 4.0 * p.T @ p
        lhs[:3, 3] += 2.0 * p.sum(axis=0)
        lhs[3, 3] += len(p)
        rhs[:3] += 2.0 * p.T @ squared
        rhs[3] += squared.sum()
    lhs[3, :3] = lhs[:3, 3]
    x = np.linalg.solve(lhs, rhs)
    center, radius = x[:3], float(np.sqrt(x[3] + x[:3] @ x[:3]))
    for _ in range(iterations):
        # J = [-u, -1] with u the unit offsets, residual d - r: solve J^T J step = -J^T residual.
        lhs, rhs = np.zeros((4, 4)), np.zeros(4)
        for part in chunks(cloud):
            offset = xyz(part) - center  # a new, contiguous array
            distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
            u = offset / distance[:, None]
            residual = distance - radius
            lhs[:3, :3] += u.T @ u
            lhs[:3, 3] += u.sum(axis=0)
            lhs[3, 3] += len(u)
            rhs[:3] += u.T @ residual
            rhs[3] += residual.sum()
        lhs[3, :3] = lhs[:3, 3]
        step = np.linalg.solve(lhs, rhs)
        center, radius = center + step[:3], radius + float(step[3])
        if np.max(np.abs(step)) < 1e-10:  # 0.1 nm: converged (rounding noise of the sums is ~1e-13)
            break
    return center, radius


def radial_residuals(cloud: np.ndarray, center: np.ndarray, radius: float) -> tuple[float, float, float]:
    """(min, max, rms) of |p - c| - r over cloud records, in chunks."""
    low, high, squares = np.inf, -np.inf, 0.0
    for part in chunks(cloud):
        offset = xyz(part) - center
        residual = np.sqrt(np.einsum("ij,ij->i", offset, offset)) - radius
        low, high = min(low, residual.min()), max(high, residual.max())
        squares += float(residual @ residual)
    return low, high, float(np.sqrt(squares / len(cloud)))


@dataclass(frozen=True)
class Checks:
    """Pass/fail thresholds (SI / fractions). A check fails when its value is on the wrong side."""

    min_coverage: float = 0.95
    max_unreachable: int = 0
    max_collisions: int = 0
    min_density_per_mm2: float = 0.05

    def evaluate(self, metrics: dict) -> list[dict]:
        """[{name, value, threshold, passed}] for each check, from a metrics dict."""
        values = {
            "min_coverage": (metrics["coverage"], self.min_coverage, ">="),
            "max_unreachable": (metrics["waypoints"]["unreachable"], self.max_unreachable, "<="),
            "max_collisions": (metrics["collisions"]["frames"], self.max_collisions, "<="),
            "min_density_per_mm2": (metrics["density_per_mm2"]["p5"], self.min_density_per_mm2, ">="),
        }
        results = []
        for name, (value, threshold, op) in values.items():
            passed = value >= threshold if op == ">=" else value <= threshold
            results.append(
                {"name": name, "value": value, "threshold": threshold, "op": op, "passed": bool(passed)}
            )
        return results


def _stats(values: np.ndarray) -> dict:
    if len(values) == 0:
        return {"mean": None, "p95": None, "max": None}
    return {
        "mean": float(values.mean(dtype=np.float64)),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


def metrics(
    result: ScanResult,
    target: TargetCells,
    point_cells: np.ndarray,
    *,
    surface,
    min_points_per_cell: int,
    speed: float,
    noise: float,
    wall_time: float,
    point_label=None,
) -> dict:
    """The metrics dict of a run (see module docstring for definitions); ``point_cells`` (P,)
    is each cloud point's target cell (``locate_cloud``).

    ``point_label(points (K, 3)) -> list[dict]`` describes waypoint locations (e.g. alpha/beta).
    """
    cloud = result.cloud
    counts = cell_counts(target, point_cells)
    covered = counts >= min_points_per_cell
    density = counts[covered] / (target.areas[covered] * 1e6)  # points per mm²
    tr = result.trajectory
    reach = tr.reachable

    # Joint speeds between consecutive reachable frames.
    idx = np.flatnonzero(reach)
    if len(idx) > 1:
        rate = np.abs(np.diff(tr.q[idx], axis=0)) / np.diff(tr.time[idx])[:, None]
        ratio = rate / kinematics.LIMITS.speed
        speed_ratio = ratio.max(axis=0)
        over = int(np.sum(ratio.max(axis=1) > 1.0 + 1e-9))
    else:
        speed_ratio, over = np.zeros(6), 0
    front, up, flip = kinematics.configuration_of(tr.q[idx]) if len(idx) else (np.zeros(0, bool),) * 3
    code = 4 * ~front + 2 * ~up + flip
    changes = np.flatnonzero(np.diff(code) != 0)
    configuration_changes = [
        {
            "frame": int(idx[i + 1]),
            "time_s": float(tr.time[idx[i + 1]]),
            "from": kinematics.CONFIGURATIONS[code[i]].fanuc,
            "to": kinematics.CONFIGURATIONS[code[i + 1]].fanuc,
        }
        for i in changes
    ]

    status = result.waypoint_status
    bad = np.flatnonzero(status == WAYPOINT_STATUSES.index("unreachable"))
    labels = point_label(result.waypoints.points[bad]) if point_label and len(bad) else [{} for _ in bad]
    unreachable = [
        {"waypoint": int(i), "reason": str(result.plan.unreachable_reason[i]), **label}
        for i, label in zip(bad, labels, strict=True)
    ]
    pairs: dict[tuple[str, str], dict] = {}
    for frame, body1, body2, depth in result.collisions:
        key = tuple(sorted((body1, body2)))
        entry = pairs.setdefault(
            key,
            {"bodies": list(key), "frames": 0, "max_depth_mm": 0.0, "first_time_s": float(tr.time[frame])},
        )
        entry["frames"] += 1
        entry["max_depth_mm"] = max(entry["max_depth_mm"], depth * 1e3)

    scanned = tr.scanning & reach
    scan_frames = np.flatnonzero(scanned)
    runs = tr.run[scan_frames]
    step = np.linalg.norm(np.diff(tr.beam[scan_frames, :3, 3], axis=0), axis=1)
    path_length = float(step[np.diff(runs) == 0].sum()) if len(scan_frames) > 1 else 0.0
    total_time = result.scan_time
    scan_time = path_length / speed + float(tr.slowdown.sum())
    out = {
        "coverage": coverage_fraction(target, counts, min_points_per_cell),
        "target_area_mm2": target.area * 1e6,
        "covered_area_mm2": float(target.areas[covered].sum() * 1e6),
        "cells": len(target),
        "cells_covered": int(covered.sum()),
        "min_points_per_cell": min_points_per_cell,
        "density_per_mm2": {
            "median": float(np.median(density)) if len(density) else 0.0,
            "p5": float(np.percentile(density, 5)) if len(density) else 0.0,
        },
        "points": len(cloud),
        "frames": len(tr.q),
        "scan_frames": int(tr.scanning.sum()),
        "unreachable_frames": int((~reach).sum()),
        "rays_cast": result.rays_cast,
        "rejected": dict(result.rejected),
        "incidence_deg": _stats(np.asarray(cloud["incidence_deg"])),
        "standoff_error_mm": {
            **_stats(np.abs(np.asarray(cloud["standoff_error_mm"]))),
            "mean_signed": float(cloud["standoff_error_mm"].mean(dtype=np.float64)) if len(cloud) else None,
        },
        "waypoints": {
            "total": len(status),
            **{name: int(np.sum(status == i)) for i, name in enumerate(WAYPOINT_STATUSES)},
            "max_tilt_deg": float(np.degrees(np.nanmax(result.plan.tilt)))
            if np.isfinite(result.plan.tilt).any()
            else None,
            "unreachable_list": unreachable,
        },
        "collisions": {"frames": int(result.collision_frames.sum()), "pairs": list(pairs.values())},
        "joint_speed": {
            "max_fraction_of_limit": [float(x) for x in speed_ratio],
            "frames_over_limit": over,
            "slowed_frames": int(np.sum(tr.slowdown > 0)),
            "slowdown_s": float(tr.slowdown.sum()),
        },
        "configuration_changes": configuration_changes,
        "path_length_mm": path_length * 1e3,
        "scan_time_s": scan_time,
        "travel_time_s": max(0.0, total_time - scan_time),
        "total_time_s": total_time,
        "wall_time_s": {**{k: float(v) for k, v in result.wall_time.items()}, "total": wall_time},
        "real_time_factor": total_time / wall_time if wall_time > 0 else None,
    }
    if isinstance(surface, Sphere) and len(cloud) >= 4:
        center, radius = fit_sphere(cloud)
        low, high, rms = radial_residuals(cloud, center, radius)
        out["sphere_fit"] = {
            "radius_mm": radius * 1e3,
            "radius_error_mm": (radius - surface.radius) * 1e3,
            "center_error_mm": float(np.linalg.norm(center - surface.center) * 1e3),
            "form_error_mm": float(high - low) * 1e3,
            "size_error_mm": 2.0 * (radius - surface.radius) * 1e3,
            "residual_rms_mm": rms * 1e3,
            "noise_mm": noise * 1e3,
        }
    return out
