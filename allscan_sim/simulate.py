"""Drive the robot along a path and scan: waypoint orientations, frames, IK, collisions, rays.

Pipeline (all arrays, SI):
1. ``plan_waypoints``: every waypoint tries the nominal pose, then tilts up to ``max_tilt`` (and a
   half-turn roll); it keeps the smallest feasible tilt (ties: the orientation nearest the
   previous waypoint's). Status: reached / tilted / unreachable (workspace or joint limits).
2. ``frames_along``: consecutive reached waypoints of a pass with the same roll form a scanned
   segment; frames are spaced ``speed / frame_rate`` along it with the pose interpolated
   (point and normal on the surface, tilt as a rotation vector in the local frame).
3. ``solve_frames``: batched IK of all frames, then nearest-solution continuity from the start
   pose; link moves between runs are joint-interpolated at the joint speed limits.
4. ``simulate``: collisions (MuJoCo contacts) and the scanner's rays at every frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import kinematics
from .cell import Cell
from .kinematics import LIMITS, JointLimits
from .paths import Orientations, Waypoints, tool_poses
from .scanner import REJECT_REASONS, LaserLineScanner, RayCaster
from .surfaces import MeshSurface, Sphere

WAYPOINT_STATUSES: tuple[str, ...] = ("reached", "tilted", "unreachable", "collision")
# The start pose: the thesis's Figure 21 pose, beam pointing straight down (q5 = -90 deg).
START_JOINTS = np.array([0.0, 0.0, 0.0, 0.0, -np.pi / 2, 0.0])


def _feasible(solutions: np.ndarray, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """For IK solutions (..., 8, 6): (any branch exists (...), some branch fits the limits (...)),
    allowing +-2 pi per joint, without expanding every turn combination."""
    lo, hi = limits.lower, limits.upper
    two_pi = 2.0 * np.pi
    ok = ((solutions >= lo) & (solutions <= hi)) | (solutions + two_pi <= hi) | (solutions - two_pi >= lo)
    exists = np.isfinite(solutions[..., 0])
    return exists.any(axis=-1), (ok.all(axis=-1) & exists).any(axis=-1)


@dataclass(frozen=True)
class WaypointPlan:
    """Per waypoint (N,): status code (index into WAYPOINT_STATUSES), chosen orientation index
    into ``orientations`` (-1 if unreachable) and, if unreachable, why ('workspace' or
    'joint_limits')."""

    orientations: Orientations
    choice: np.ndarray
    status: np.ndarray
    unreachable_reason: np.ndarray

    @property
    def tilt(self) -> np.ndarray:
        return np.where(self.choice >= 0, self.orientations.tilt[self.choice], np.nan)

    @property
    def roll(self) -> np.ndarray:
        return np.where(self.choice >= 0, self.orientations.roll[self.choice], np.nan)


def plan_waypoints(
    waypoints: Waypoints, orientations: Orientations, *, standoff: float, limits: JointLimits = LIMITS
) -> WaypointPlan:
    """Choose each waypoint's tool orientation: smallest feasible tilt, then continuity."""
    n, k = len(waypoints), len(orientations)
    exists = np.zeros((n, k), dtype=bool)
    feasible = np.zeros((n, k), dtype=bool)
    chunk = max(1, 20000 // k)
    for start in range(0, n, chunk):
        sl = slice(start, start + chunk)
        poses = tool_poses(
            waypoints.points[sl, None],
            waypoints.normals[sl, None],
            waypoints.travel[sl, None],
            orientations.tilt,
            orientations.tilt_direction,
            orientations.roll,
        )
        exists[sl], feasible[sl] = _feasible(kinematics.ik(poses, "beam", standoff=standoff), limits)

    tilt = np.where(feasible, orientations.tilt, np.inf)
    best_tilt = tilt.min(axis=1)
    reached = np.isfinite(best_tilt)
    # Unit approach and stripe axes of every candidate, in the local frame, for continuity.
    local = tool_poses(
        np.zeros((1, 3)),
        np.array([[0.0, 0.0, 1.0]]),
        np.array([[0.0, 1.0, 0.0]]),
        orientations.tilt,
        orientations.tilt_direction,
        orientations.roll,
    )[:, :3, :3]
    axes = local[:, :, [0, 2]].reshape(k, 6)
    choice = np.full(n, -1)
    previous = None
    for i in np.flatnonzero(reached):  # sequential by nature: each choice follows the last
        options = np.flatnonzero(tilt[i] <= best_tilt[i] + 1e-12)
        if previous is None or len(options) == 1:
            pick = options[0]
        else:
            pick = options[np.argmin(np.sum((axes[options] - axes[previous]) ** 2, axis=1))]
        choice[i] = previous = pick
    status = np.where(reached, np.where(best_tilt > 0, 1, 0), 2)
    reason = np.where(reached, "", np.where(exists.any(axis=1), "joint_limits", "workspace"))
    return WaypointPlan(orientations, choice, status, reason)


@dataclass(frozen=True)
class FramePoses:
    """Scanning frames (F,): beam poses, the pass-run each belongs to, nearest waypoint, and the
    path length (m) before each frame within its run."""

    poses: np.ndarray  # (F, 4, 4) world_from_beam
    run: np.ndarray  # (F,) index of the continuous scanned run
    waypoint: np.ndarray  # (F,) nearest waypoint
    distance: np.ndarray  # (F,) m along the run


def frames_along(
    waypoints: Waypoints, plan: WaypointPlan, surface: Sphere | MeshSurface, *, spacing: float
) -> FramePoses:
    """Frames every ``spacing`` (m) along the scanned segments (see module docstring)."""
    reached = plan.choice >= 0
    roll = plan.roll
    segment_ok = (
        reached[:-1] & reached[1:] & (np.diff(waypoints.pass_index) == 0) & (np.abs(np.diff(roll)) < 1e-9)
    )
    lengths = np.where(segment_ok, waypoints.segment_lengths(), 0.0)
    # Runs: maximal chains of consecutive scanned segments.
    run_of_segment = np.cumsum(segment_ok & ~np.concatenate([[False], segment_ok[:-1]])) - 1
    frames_seg, frames_t, frames_run, frames_s = [], [], [], []
    for run in np.unique(run_of_segment[segment_ok]):
        segments = np.flatnonzero(segment_ok & (run_of_segment == run))
        cumulative = np.concatenate([[0.0], np.cumsum(lengths[segments])])
        s = np.arange(0.0, cumulative[-1] + 1e-12, spacing)
        j = np.clip(np.searchsorted(cumulative, s, side="right") - 1, 0, len(segments) - 1)
        frames_seg.append(segments[j])
        frames_t.append((s - cumulative[j]) / lengths[segments[j]])
        frames_run.append(np.full(len(s), len(frames_run)))
        frames_s.append(s)
    if not frames_seg:
        empty = np.zeros(0, dtype=int)
        return FramePoses(np.zeros((0, 4, 4)), empty, empty, np.zeros(0))
    seg, t = np.concatenate(frames_seg), np.concatenate(frames_t)[:, None]
    a, b = seg, seg + 1
    point = (1 - t) * waypoints.points[a] + t * waypoints.points[b]
    normal = (1 - t) * waypoints.normals[a] + t * waypoints.normals[b]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    if isinstance(surface, Sphere):
        point, normal = surface.project(point)
    travel = (1 - t) * waypoints.travel[a] + t * waypoints.travel[b]
    travel -= np.sum(travel * normal, axis=1, keepdims=True) * normal
    travel /= np.linalg.norm(travel, axis=1, keepdims=True)
    # Tilt as a rotation vector in the local (stripe, travel) plane, interpolated linearly.
    o = plan.orientations
    vec = o.tilt[:, None] * np.stack([np.cos(o.tilt_direction), np.sin(o.tilt_direction)], axis=1)
    v = (1 - t) * vec[plan.choice[a]] + t * vec[plan.choice[b]]
    poses = tool_poses(
        point, normal, travel, np.linalg.norm(v, axis=1), np.arctan2(v[:, 1], v[:, 0]), roll[a]
    )
    nearest = np.where(t[:, 0] < 0.5, a, b)
    return FramePoses(poses, np.concatenate(frames_run), nearest, np.concatenate(frames_s))


@dataclass(frozen=True)
class Trajectory:
    """Every frame the robot passes (F,): joints (rad), time (s), whether it scans, its run
    (-1 on link moves) and nearest waypoint (-1 on links). Unreachable scan frames have NaN q.
    Where the path at ``speed`` would need a joint faster than its limit, the robot slows down
    (as a controller does): the frame's time step grows to what the fastest joint needs."""

    q: np.ndarray  # (F, 6)
    time: np.ndarray  # (F,)
    slowdown: np.ndarray  # (F,) s added before this frame to respect the joint speed limits
    scanning: np.ndarray  # (F,) bool
    run: np.ndarray  # (F,)
    waypoint: np.ndarray  # (F,)
    beam: np.ndarray  # (F, 4, 4) commanded beam pose (scan frames) or FK (links)

    @property
    def reachable(self) -> np.ndarray:
        return np.isfinite(self.q[:, 0])


def solve_frames(
    frames: FramePoses,
    *,
    standoff: float,
    speed: float,
    frame_rate: float,
    q_start: np.ndarray = START_JOINTS,
    limits: JointLimits = LIMITS,
) -> Trajectory:
    """IK along the frames with continuity, plus joint-interpolated links at the speed limits."""
    count = len(frames.poses)
    chosen = np.full((count, 6), np.nan)
    q_prev = np.asarray(q_start, dtype=float)
    chunk = 2048
    for start in range(0, count, chunk):
        sl = slice(start, start + chunk)
        candidates, valid = kinematics.solutions_within_limits(
            kinematics.ik(frames.poses[sl], "beam", standoff=standoff), limits
        )
        for i in range(len(candidates)):  # continuity: each frame follows the previous solution
            best = kinematics.nearest_candidate(candidates[i], valid[i], q_prev, limits)
            if best >= 0:
                q_prev = kinematics.hold_wrist_at_singularity(candidates[i, best], q_prev, limits)
                chosen[start + i] = q_prev

    # Assemble: links (joint-interpolated, laser off) before each run's first reachable frame.
    pieces: list[tuple] = []  # (q, time, slowdown, scanning, run, waypoint, beam)
    clock, q_last = 0.0, np.asarray(q_start, dtype=float)
    dt = 1.0 / frame_rate
    for run in range(int(frames.run.max()) + 1 if count else 0):
        idx = np.flatnonzero(frames.run == run)
        ok = np.isfinite(chosen[idx, 0])
        if not ok.any():
            continue
        link = _link(q_last, chosen[idx[ok][0]], frame_rate, limits)
        if len(link):
            times = clock + dt * np.arange(1, len(link) + 1)
            pieces.append(
                (
                    link,
                    times,
                    np.zeros(len(link)),
                    np.zeros(len(link), bool),
                    np.full(len(link), -1),
                    np.full(len(link), -1),
                    kinematics.fk(link, "beam", standoff=standoff),
                )
            )
            clock = times[-1]
        elapsed, slowdown = _timing(chosen[idx], frames.distance[idx], speed, limits)
        times = clock + dt + elapsed
        pieces.append(
            (
                chosen[idx],
                times,
                slowdown,
                np.ones(len(idx), bool),
                np.full(len(idx), run),
                frames.waypoint[idx],
                frames.poses[idx],
            )
        )
        clock, q_last = times[-1], chosen[idx[ok][-1]]
    if not pieces:
        empty = np.zeros(0)
        return Trajectory(
            np.zeros((0, 6)),
            empty,
            empty,
            empty.astype(bool),
            empty.astype(int),
            empty.astype(int),
            np.zeros((0, 4, 4)),
        )
    return Trajectory(*(np.concatenate(column) for column in zip(*pieces, strict=True)))


def _timing(
    q: np.ndarray, distance: np.ndarray, speed: float, limits: JointLimits
) -> tuple[np.ndarray, np.ndarray]:
    """Time (s, from the run's first frame) of each frame of a run, and the slowdown added before
    it: each step takes the longer of distance / speed and what the fastest joint needs.
    Unreachable frames (NaN q) keep the nominal timing of their distance."""
    nominal = np.diff(distance, prepend=distance[0]) / speed
    ok = np.flatnonzero(np.isfinite(q[:, 0]))
    need = np.zeros(len(q))
    need[ok[1:]] = np.max(np.abs(np.diff(q[ok], axis=0)) / limits.speed, axis=1)
    # A step between reachable frames spans the nominal time of the frames between them.
    span = np.zeros(len(q))
    span[ok[1:]] = np.diff(distance[ok]) / speed
    slowdown = np.maximum(need - span, 0.0)
    return np.cumsum(nominal + slowdown), slowdown


def _link(q_from: np.ndarray, q_to: np.ndarray, frame_rate: float, limits: JointLimits) -> np.ndarray:
    """Joint-interpolated frames (n, 6) from q_from (excluded) to q_to (excluded) at the speed
    limits; empty when the move fits in one frame."""
    duration = float(np.max(np.abs(q_to - q_from) / limits.speed))
    steps = int(np.ceil(duration * frame_rate))
    if steps <= 1:
        return np.zeros((0, 6))
    t = np.arange(1, steps)[:, None] / steps
    return q_from + t * (q_to - q_from)


@dataclass
class ScanResult:
    """Everything a run produced; metrics are derived from it in ``coverage.metrics``."""

    waypoints: Waypoints
    plan: WaypointPlan
    trajectory: Trajectory
    points: np.ndarray  # (P, 3) accepted points, world, m
    normals: np.ndarray  # (P, 3)
    incidence: np.ndarray  # (P,) rad
    standoff_error: np.ndarray  # (P,) m
    point_frame: np.ndarray  # (P,) frame index into trajectory
    rejected: dict[str, int]
    rays_cast: int
    collision_frames: np.ndarray  # (F,) bool
    collisions: list[tuple[int, str, str, float]]  # (frame, body, body, penetration m)
    waypoint_status: np.ndarray  # (N,) index into WAYPOINT_STATUSES
    wall_time: dict[str, float] = field(default_factory=dict)  # stage -> s
    frame_hits: list[np.ndarray] = field(default_factory=list)  # per scan frame (R, 3) true hits

    @property
    def scan_time(self) -> float:
        """Seconds of trajectory (scan runs and link moves)."""
        return float(self.trajectory.time[-1]) if len(self.trajectory.time) else 0.0


def contacts(cell: Cell) -> list[tuple[str, str, float]]:
    """Penetrating contacts at the cell's current kinematics: (body, body, depth m)."""
    m, d = cell.model, cell.data
    mujoco.mj_collision(m, d)
    out = []
    for c in d.contact[: d.ncon]:
        if c.dist < 0:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            out.append((m.body(b1).name or "world", m.body(b2).name or "world", float(-c.dist)))
    return out


def simulate(
    cell: Cell,
    surface: Sphere | MeshSurface,
    waypoints: Waypoints,
    scanner: LaserLineScanner,
    *,
    speed: float,
    max_tilt: float,
    keep_hits: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ScanResult:
    """Plan, drive and scan the whole path in ``cell``. ``progress(done, total)`` per frame."""
    wall = {}
    t0 = time.perf_counter()
    plan = plan_waypoints(waypoints, Orientations.search(max_tilt), standoff=scanner.standoff)
    frames = frames_along(waypoints, plan, surface, spacing=speed / scanner.frame_rate)
    trajectory = solve_frames(frames, standoff=scanner.standoff, speed=speed, frame_rate=scanner.frame_rate)
    wall["ik"] = time.perf_counter() - t0

    caster = RayCaster(cell, scanner)
    count = len(trajectory.q)
    collision = np.zeros(count, dtype=bool)
    collisions: list[tuple[int, str, str, float]] = []
    clouds, rejected = [], dict.fromkeys(REJECT_REASONS, 0)
    hits_per_frame = []
    t_kin = t_ray = 0.0
    for f in range(count):
        if not trajectory.reachable[f]:
            continue
        t1 = time.perf_counter()
        cell.set_joints(trajectory.q[f])
        found = contacts(cell)
        t2 = time.perf_counter()
        t_kin += t2 - t1
        if found:
            collision[f] = True
            collisions.extend((f, *c) for c in found)
        if trajectory.scanning[f] and not collision[f]:
            frame = caster.scan(f)
            clouds.append((frame, f))
            for reason, n in frame.rejected.items():
                rejected[reason] += n
            if keep_hits:
                hits_per_frame.append(frame.hits)
        t_ray += time.perf_counter() - t2
        if progress is not None:
            progress(f + 1, count)
    wall["kinematics_collision"] = t_kin
    wall["rays"] = t_ray

    def gather(attr: str, width: int) -> np.ndarray:
        parts = [getattr(fr, attr) for fr, _ in clouds]
        return np.concatenate(parts) if parts else np.zeros((0, width) if width else 0)

    point_frame = (
        np.concatenate([np.full(len(fr.points), f) for fr, f in clouds]) if clouds else np.zeros(0, int)
    )
    status = plan.status.copy()
    hit_wp = trajectory.waypoint[collision & (trajectory.waypoint >= 0)]
    status[np.unique(hit_wp)] = WAYPOINT_STATUSES.index("collision")
    return ScanResult(
        waypoints=waypoints,
        plan=plan,
        trajectory=trajectory,
        points=gather("points", 3),
        normals=gather("normals", 3),
        incidence=gather("incidence", 0),
        standoff_error=gather("standoff_error", 0),
        point_frame=point_frame,
        rejected=rejected,
        rays_cast=caster.rays_cast,
        collision_frames=collision,
        collisions=collisions,
        waypoint_status=status,
        wall_time=wall,
        frame_hits=hits_per_frame,
    )
