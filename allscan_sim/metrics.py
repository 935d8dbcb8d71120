"""Coverage and quality metrics of a scan: computed once into a frozen, typed :class:`Metrics`.

All inputs SI; ``Metrics.to_json()`` is the ``metrics`` block of metrics.json, with units in its
key names (mm, deg, s). Definitions:

- qualified points: those meeting the target's quality limits (``quality``), counted by the
  first limit the others fail;
- coverage: the fraction of the target's area within ``max_gap`` of a qualified point
  (``coverage``: measured on surface samples, independent of the target cells); a cell is
  covered when all of it is;
- holes: the connected unsampled regions, with area, width, centre and the waypoints nearest
  to it; the largest, and those from ``min_hole_mm2`` on, are listed;
- density: qualified points per mm² of each covered cell (median and 5th percentile);
- deviation: each point's signed distance to the nominal part (``deviation``);
- incidence, stand-off error: mean, 95th percentile and max over the accepted points;
- joint speed: per controller axis the largest speed between reachable frames and the largest
  acceleration (finite differences of the frames, as joints.csv shows them) as a fraction of its
  limit; the slowdowns of the scan passes by the limit that caused them, and where;
- scan time: scanned path length / speed plus the slowdowns; travel time: the rest;
- sphere fit (sphere parts): a least-squares sphere (free radius) of the whole cloud against the
  part's nominal sphere: the range of its radial residuals (form range) and its fitted minus
  nominal diameter (diameter error), of every point and without the 0.3 % of the points that
  deviate most (``fitting.EXCLUDED``). These are not VDI/VDE 2634 probing errors, which are
  defined on a small calibrated sphere (``allscan acceptance``); with Gaussian noise truncated
  at k sigma the full range tends to 2k sigma as the points grow in number.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import motion
from .cloud import chunks_at, field, xyz
from .coverage import COVERED, CoverageRule, Holes, Samples
from .deviation import Deviation
from .fitting import SphereFits
from .kinematics import CONFIGURATIONS
from .paths import Waypoints
from .planning import WAYPOINT_STATUSES, Skip, Trajectory, WaypointOutcome, WaypointStatus
from .quality import EXCLUSIONS, QualityLimits
from .robot import Robot
from .scanning import FrameScans
from .surfaces import Surface, TargetCells

MAX_HOLES_LISTED = 50  # holes named in metrics.json (the count says how many there are)
NEAREST_WAYPOINTS = 3  # waypoints named with each hole


def locate_cloud(target: TargetCells, cloud: np.ndarray) -> np.ndarray:
    """The target cell of every record (P,) int32, -1 outside the target (in chunks)."""
    out = np.empty(len(cloud), dtype=np.int32)
    for start, chunk in chunks_at(cloud):
        out[start : start + len(chunk)] = target.locate(xyz(chunk))
    return out


def qualified_counts(target: TargetCells, cloud: np.ndarray, point_cells: np.ndarray) -> np.ndarray:
    """Qualified records (quality 0) per target cell (M,), from each record's cell
    (``locate_cloud``; -1 outside), in chunks."""
    counts = np.zeros(len(target), dtype=np.int64)
    for start, chunk in chunks_at(cloud):
        cells = point_cells[start : start + len(chunk)]
        counts += np.bincount(cells[(chunk["quality"] == 0) & (cells >= 0)], minlength=len(target))
    return counts


@dataclass(frozen=True)
class Stats:
    """Mean, 95th percentile and max of a quantity over the accepted points (None: no points)."""

    mean: float | None
    p95: float | None
    max: float | None

    @classmethod
    def of(cls, values: np.ndarray) -> Stats:
        """The statistics of ``values`` (P,), which it reorders (the percentile partitions them in
        place: no copy of a 100 M-point field)."""
        if len(values) == 0:
            return cls(None, None, None)
        mean, top = float(values.mean(dtype=np.float64)), float(values.max())
        return cls(mean, float(np.percentile(values, 95, overwrite_input=True)), top)


@dataclass(frozen=True)
class StandoffError(Stats):
    """|depth along the scanner axis - stand-off| statistics (mm), and the signed mean."""

    mean_signed: float | None


@dataclass(frozen=True)
class Density:
    """Qualified points per mm² of the covered cells: median and 5th percentile (0 when none is
    covered)."""

    median: float
    p5: float


@dataclass(frozen=True)
class UnreachableWaypoint:
    waypoint: int
    reason: str
    label: Mapping[str, Any]  # Surface.describe: position_mm (and alpha_deg, beta_deg on a sphere)
    limits: str = ""  # for 'joint_limits': the limits that forbid it, e.g. "J2 max, J3 min"


@dataclass(frozen=True)
class WaypointCounts:
    total: int
    reached: int
    tilted: int
    unreachable: int
    collision: int
    max_tilt_deg: float | None
    unreachable_list: tuple[UnreachableWaypoint, ...]


@dataclass(frozen=True)
class CollisionPair:
    bodies: tuple[str, str]
    frames: int  # frames in which this pair is in contact
    contacts: int  # contact points over those frames
    max_depth_mm: float
    first_time_s: float


@dataclass(frozen=True)
class Collisions:
    frames: int  # frames with a penetrating contact (what max_collisions counts)
    scan_frames: int  # of which while scanning
    link_frames: int  # and during link moves between passes
    pairs: tuple[CollisionPair, ...]


@dataclass(frozen=True)
class Slowdown:
    """A stretch of consecutive scan frames slowed by the same limit."""

    run: int
    waypoints: tuple[int, int]  # first and last nearest waypoint
    frames: int
    seconds: float
    limit: str  # e.g. "J5 speed"


SLOWDOWNS_LISTED = 20  # the longest stretches listed in metrics.json (all are summed by limit)


@dataclass(frozen=True)
class JointSpeed:
    max_fraction_of_limit: tuple[float, ...]  # speed, per controller axis
    frames_over_limit: int
    max_acceleration_fraction: tuple[float, ...]
    frames_over_acceleration: int
    slowed_frames: int
    slowdown_s: float
    slowdown_by_limit_s: Mapping[str, float]
    slowdowns: tuple[Slowdown, ...]


@dataclass(frozen=True)
class ConfigurationChange:
    frame: int
    time_s: float
    from_: str  # FANUC configuration string, e.g. "N U T"
    to: str


@dataclass(frozen=True)
class SphereFitMetrics:
    """A least-squares sphere of the cloud against the part's nominal one (module docstring)."""

    points: int
    radius_mm: float
    center_error_mm: float
    form_range_mm: float  # range of the radial residuals, every point
    diameter_error_mm: float  # fitted minus nominal diameter
    residual_rms_mm: float
    points_trimmed: int  # without the 0.3 % of the points with the largest |residual|
    form_range_trimmed_mm: float
    diameter_error_trimmed_mm: float

    @classmethod
    def of(cls, fits: SphereFits) -> SphereFitMetrics:
        full, trimmed = fits.all, fits.trimmed
        return cls(
            points=full.points,
            radius_mm=full.radius * 1e3,
            center_error_mm=full.center_error * 1e3,
            form_range_mm=full.form_range * 1e3,
            diameter_error_mm=full.diameter_error * 1e3,
            residual_rms_mm=full.residual_rms * 1e3,
            points_trimmed=trimmed.points,
            form_range_trimmed_mm=trimmed.form_range * 1e3,
            diameter_error_trimmed_mm=trimmed.diameter_error * 1e3,
        )


@dataclass(frozen=True)
class Qualified:
    """The accepted points that meet the target's quality limits, and why the others do not
    (each counted under the first limit it fails, in this order)."""

    points: int
    excluded: Mapping[str, int]  # sigma, incidence, depth_of_field
    max_sigma_mm: float
    max_incidence_deg: float
    max_depth_offset: float


@dataclass(frozen=True)
class CoverageSamples:
    """How coverage was measured: the gap, the samples and the target cells' areas."""

    max_gap_mm: float
    sample_spacing_mm: float
    samples: int
    cell_area_mm2: Mapping[str, float]  # min, median, max over the target cells


@dataclass(frozen=True)
class NearbyWaypoint:
    waypoint: int
    pass_: int
    status: str
    distance_mm: float


@dataclass(frozen=True)
class HoleEntry:
    """One hole: its area, its width (the largest disc that fits in it), its centre (the point
    farthest from the sampled surface) and the waypoints nearest to it."""

    area_mm2: float
    width_mm: float
    center: Mapping[str, Any]  # Surface.describe: position_mm (and alpha_deg, beta_deg on a sphere)
    nearest_waypoints: tuple[NearbyWaypoint, ...]


@dataclass(frozen=True)
class HoleSummary:
    """The target's holes: how many, their total area, the largest, and the list of those of at
    least ``min_listed_mm2`` (largest first, at most MAX_HOLES_LISTED; ``not_listed`` more)."""

    count: int
    area_mm2: float
    largest_mm2: float  # 0 without holes
    largest: HoleEntry | None
    min_listed_mm2: float
    listed: tuple[HoleEntry, ...]
    not_listed: int


@dataclass(frozen=True)
class Metrics:
    """Every metric of a run (see the module docstring); ``to_json()`` for metrics.json."""

    coverage: float
    target_area_mm2: float
    covered_area_mm2: float
    cells: int
    cells_covered: int
    coverage_samples: CoverageSamples
    qualified: Qualified
    holes: HoleSummary
    density_per_mm2: Density
    deviation: Deviation
    points: int
    frames: int
    scan_frames: int
    unreachable_frames: int
    left_out_frames: Mapping[str, int]  # scan frames the planner left out, by why (Skip)
    rays_cast: int
    rejected: Mapping[str, int]
    incidence_deg: Stats
    standoff_error_mm: StandoffError
    waypoints: WaypointCounts
    collisions: Collisions
    joint_speed: JointSpeed
    configuration_changes: tuple[ConfigurationChange, ...]
    path_length_mm: float
    scan_time_s: float
    travel_time_s: float
    total_time_s: float
    wall_time_s: Mapping[str, float]  # simulation stages and their total
    real_time_factor: float | None
    sphere_fit: SphereFitMetrics | None = None
    environment: Mapping[str, Any] | None = None  # an environment episode's own summary

    def to_json(self) -> dict:
        """A JSON-ready dict (absent blocks left out)."""
        return _json(self)


def _json(value: Any) -> Any:
    if isinstance(value, UnreachableWaypoint):
        limits = {"limits": value.limits} if value.limits else {}
        return {"waypoint": value.waypoint, "reason": value.reason, **limits, **value.label}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name.rstrip("_"): _json(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if getattr(value, f.name) is not None or f.default is not None
        }
    if isinstance(value, Mapping):
        return {k: _json(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_json(v) for v in value]
    return value


def compute(
    *,
    target: TargetCells,
    cloud: np.ndarray,
    qualified_per_cell: np.ndarray,
    samples: Samples,
    sampled: np.ndarray,
    holes: Holes,
    quality: QualityLimits,
    exclusions: np.ndarray,
    deviation: Deviation,
    rule: CoverageRule,
    waypoints: Waypoints,
    outcome: WaypointOutcome,
    trajectory: Trajectory,
    scans: FrameScans,
    surface: Surface,
    speed: float,
    robot: Robot,
    wall_time: Mapping[str, float],
    environment: Mapping[str, Any] | None = None,
) -> Metrics:
    """The metrics of a scan: its ``cloud`` records (their quality and deviation filled in), the
    qualified points of each target cell (``qualified_per_cell`` (M,)), the coverage ``samples`` and
    which are ``sampled``, the ``holes``, the points per ``quality.Exclusion`` code
    (``exclusions``), the ``deviation``, the waypoints and what became of them, the trajectory
    and its frames' scans. ``wall_time`` holds the simulation's stage times (s) and their ``total``."""
    # The per-point fields first, one at a time, so that none is held during the form fit.
    standoff = field(cloud, "standoff_error_mm")
    mean_signed = float(standoff.mean(dtype=np.float64)) if len(cloud) else None
    standoff_stats = Stats.of(np.abs(standoff, out=standoff))
    del standoff
    incidence_stats = Stats.of(field(cloud, "incidence_deg"))
    covered = samples.cell_fraction(sampled, target.centers) >= COVERED
    density = qualified_per_cell[covered] / (target.areas[covered] * 1e6)  # qualified points per mm²
    tr = trajectory
    reach = tr.reachable

    # Axis speeds and accelerations between consecutive reachable frames (the controller's axes).
    idx = np.flatnonzero(reach)
    limits = robot.limits
    speed_ratio, accel_ratio, over, over_a = np.zeros(6), np.zeros(6), 0, 0
    if len(idx) > 1:
        rate, accel = motion.finite_differences(limits.controller(tr.q[idx]), tr.time[idx])
        ratio = np.abs(rate) / limits.speed
        speed_ratio, over = ratio.max(axis=0), int(np.sum(ratio.max(axis=1) > 1.0 + 1e-9))
        if len(accel):
            ratio = np.abs(accel) / limits.acceleration
            accel_ratio, over_a = ratio.max(axis=0), int(np.sum(ratio.max(axis=1) > 1.0 + 1e-9))
    code = robot.configuration_index(tr.q[idx]) if len(idx) else np.zeros(0, int)
    changes = tuple(
        ConfigurationChange(
            frame=int(idx[i + 1]),
            time_s=float(tr.time[idx[i + 1]]),
            from_=CONFIGURATIONS[code[i]].fanuc,
            to=CONFIGURATIONS[code[i + 1]].fanuc,
        )
        for i in np.flatnonzero(np.diff(code) != 0)
    )

    status = outcome.status
    bad = np.flatnonzero(status == WaypointStatus.UNREACHABLE)
    labels = surface.describe(waypoints.points[bad]) if len(bad) else []
    unreachable = tuple(
        UnreachableWaypoint(
            int(i),
            str(outcome.unreachable_reason[i]),
            label,
            str(outcome.limits[i]) if outcome.limits is not None else "",
        )
        for i, label in zip(bad, labels, strict=True)
    )

    scanned = tr.scanning & reach
    scan_frames = np.flatnonzero(scanned)
    runs = tr.run[scan_frames]
    step = np.linalg.norm(np.diff(tr.beam[scan_frames, :3, 3], axis=0), axis=1)
    path_length = float(step[np.diff(runs) == 0].sum()) if len(scan_frames) > 1 else 0.0
    total_time = float(tr.time[-1]) if len(tr.time) else 0.0
    scan_time = path_length / speed + float(tr.slowdown.sum())
    wall_total = wall_time["total"]
    fit = surface.form_fit(cloud)
    sampled_area = float(samples.areas[sampled].sum())
    return Metrics(
        coverage=sampled_area / samples.area if samples.area > 0 else 0.0,
        target_area_mm2=target.area * 1e6,
        covered_area_mm2=sampled_area * 1e6,
        cells=len(target),
        cells_covered=int(covered.sum()),
        coverage_samples=CoverageSamples(
            max_gap_mm=rule.max_gap * 1e3,
            sample_spacing_mm=samples.spacing * 1e3,
            samples=len(samples),
            cell_area_mm2={
                "min": float(target.areas.min() * 1e6),
                "median": float(np.median(target.areas) * 1e6),
                "max": float(target.areas.max() * 1e6),
            },
        ),
        qualified=Qualified(
            points=int(exclusions[0]),
            excluded={name: int(n) for name, n in zip(EXCLUSIONS, exclusions[1:], strict=True)},
            max_sigma_mm=quality.max_sigma * 1e3,
            max_incidence_deg=float(np.degrees(quality.max_incidence)),
            max_depth_offset=quality.max_depth_offset,
        ),
        holes=_holes(holes, rule, surface, waypoints, outcome),
        deviation=deviation,
        density_per_mm2=Density(
            median=float(np.median(density)) if len(density) else 0.0,
            p5=float(np.percentile(density, 5)) if len(density) else 0.0,
        ),
        points=len(cloud),
        frames=len(tr.q),
        scan_frames=int(tr.scanning.sum()),
        unreachable_frames=int((~reach).sum()),
        left_out_frames={s.name.lower(): int(np.sum(tr.skip == s)) for s in Skip if s != Skip.NONE},
        rays_cast=scans.rays_cast,
        rejected=scans.rejected_by_reason,
        incidence_deg=incidence_stats,
        standoff_error_mm=StandoffError(
            mean_signed=mean_signed,
            **dataclasses.asdict(standoff_stats),
        ),
        waypoints=WaypointCounts(
            total=len(status),
            **{
                name: int(np.sum(status == s))
                for name, s in zip(WAYPOINT_STATUSES, WaypointStatus, strict=True)
            },
            max_tilt_deg=float(np.degrees(np.nanmax(outcome.tilt))) if outcome.oriented.any() else None,
            unreachable_list=unreachable,
        ),
        collisions=_collisions(scans, tr),
        joint_speed=JointSpeed(
            max_fraction_of_limit=tuple(float(x) for x in speed_ratio),
            frames_over_limit=over,
            max_acceleration_fraction=tuple(float(x) for x in accel_ratio),
            frames_over_acceleration=over_a,
            slowed_frames=int(np.sum(tr.slowdown > 0)),
            slowdown_s=float(tr.slowdown.sum()),
            slowdown_by_limit_s={
                motion.LIMIT_NAMES[k]: float(tr.slowdown[tr.limit == k].sum())
                for k in np.unique(tr.limit[(tr.slowdown > 0) & (tr.limit >= 0)])
            },
            slowdowns=_slowdowns(tr),
        ),
        configuration_changes=changes,
        path_length_mm=path_length * 1e3,
        scan_time_s=scan_time,
        travel_time_s=max(0.0, total_time - scan_time),
        total_time_s=total_time,
        wall_time_s={k: float(v) for k, v in wall_time.items()},
        real_time_factor=total_time / wall_total if wall_total > 0 else None,
        sphere_fit=SphereFitMetrics.of(fit) if fit is not None else None,
        environment=environment,
    )


def _slowdowns(tr: Trajectory) -> tuple[Slowdown, ...]:
    """The longest stretches of consecutive scan frames slowed by one limit (SLOWDOWNS_LISTED)."""
    slowed = (tr.slowdown > 0) & tr.scanning
    key = np.where(slowed, tr.run * 16 + (tr.limit + 1), -1)
    edges = np.flatnonzero(np.diff(np.concatenate([[-1], key, [-1]])) != 0)
    stretches = [
        Slowdown(
            run=int(tr.run[a]),
            waypoints=(int(tr.waypoint[a]), int(tr.waypoint[b - 1])),
            frames=int(b - a),
            seconds=float(tr.slowdown[a:b].sum()),
            limit=motion.LIMIT_NAMES[tr.limit[a]] if tr.limit[a] >= 0 else "path",
        )
        for a, b in itertools.pairwise(edges)
        if key[a] >= 0
    ]
    return tuple(sorted(stretches, key=lambda x: -x.seconds)[:SLOWDOWNS_LISTED])


def _holes(
    holes: Holes, rule: CoverageRule, surface: Surface, waypoints: Waypoints, outcome: WaypointOutcome
) -> HoleSummary:
    """The largest hole and those of at least ``rule.min_hole_area``, with the nearest waypoints."""
    big = int(np.sum(holes.area >= rule.min_hole_area))
    shown = np.arange(min(max(big, 1 if len(holes) else 0), MAX_HOLES_LISTED))
    centers = holes.center[shown]
    labels = surface.describe(centers) if len(shown) else []
    k = min(NEAREST_WAYPOINTS, len(waypoints))
    if len(shown) and k:
        from scipy.spatial import cKDTree

        distance, nearest = cKDTree(waypoints.points).query(centers, k=[*range(1, k + 1)])
    else:
        distance, nearest = np.zeros((len(shown), 0)), np.zeros((len(shown), 0), dtype=int)
    statuses = np.array(WAYPOINT_STATUSES)[outcome.status]
    entries = [
        HoleEntry(
            area_mm2=float(holes.area[h] * 1e6),
            width_mm=float(holes.width[h] * 1e3),
            center=label,
            nearest_waypoints=tuple(
                NearbyWaypoint(int(w), int(waypoints.pass_index[w]), str(statuses[w]), float(d * 1e3))
                for w, d in zip(nearest[i], distance[i], strict=True)
            ),
        )
        for i, (h, label) in enumerate(zip(shown, labels, strict=True))
    ]
    return HoleSummary(
        count=len(holes),
        area_mm2=float(holes.area.sum() * 1e6),
        largest_mm2=float(holes.area[0] * 1e6) if len(holes) else 0.0,
        largest=entries[0] if entries else None,
        min_listed_mm2=rule.min_hole_area * 1e6,
        listed=tuple(entries[:big]),
        not_listed=max(0, big - MAX_HOLES_LISTED),
    )


def _collisions(scans: FrameScans, trajectory: Trajectory) -> Collisions:
    """Frames in contact (scanning, in link moves) and, per body pair, its frames, contacts,
    deepest penetration and first time."""
    pairs: dict[tuple[str, str], dict] = {}
    for frame, body1, body2, depth in scans.collisions:
        a, b = sorted((body1, body2))
        entry = pairs.setdefault(
            (a, b), {"frames": set(), "contacts": 0, "depth": 0.0, "first": float(trajectory.time[frame])}
        )
        entry["frames"].add(frame)
        entry["contacts"] += 1
        entry["depth"] = max(entry["depth"], depth * 1e3)
    hit = scans.frames[scans.collision]
    scanning = int(trajectory.scanning[hit].sum())
    return Collisions(
        frames=len(hit),
        scan_frames=scanning,
        link_frames=len(hit) - scanning,
        pairs=tuple(
            CollisionPair(key, len(p["frames"]), p["contacts"], p["depth"], p["first"])
            for key, p in pairs.items()
        ),
    )
