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
4. ``scan_frames``: collisions (MuJoCo contacts) and the scanner's rays at every frame; the
   points stream to a cloud file. ``runner`` spreads frames over processes when asked.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import kinematics
from .cell import Cell
from .cloud import CloudWriter, records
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
    """Choose each waypoint's tool orientation: smallest feasible tilt, then continuity.

    The untilted candidates are tried for every waypoint first; only waypoints none of them
    reaches go through the whole tilt search."""
    n, k = len(waypoints), len(orientations)
    exists = np.zeros((n, k), dtype=bool)
    feasible = np.zeros((n, k), dtype=bool)

    def evaluate(rows: np.ndarray, columns: np.ndarray) -> None:
        chunk = max(1, 20000 // len(columns))
        for start in range(0, len(rows), chunk):
            r = rows[start : start + chunk]
            poses = tool_poses(
                waypoints.points[r, None],
                waypoints.normals[r, None],
                waypoints.travel[r, None],
                orientations.tilt[columns],
                orientations.tilt_direction[columns],
                orientations.roll[columns],
            )
            found, fits = _feasible(kinematics.ik(poses, "beam", standoff=standoff), limits)
            exists[np.ix_(r, columns)], feasible[np.ix_(r, columns)] = found, fits

    untilted = np.flatnonzero(orientations.tilt == 0)
    evaluate(np.arange(n), untilted)
    hard = np.flatnonzero(~feasible[:, untilted].any(axis=1))
    tilted = np.flatnonzero(orientations.tilt > 0)  # none if max_tilt < tilt_step
    if len(hard) and len(tilted):
        evaluate(hard, tilted)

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

    @classmethod
    def join(cls, pieces: list[tuple]) -> Trajectory:
        """The pieces (each the seven columns, in field order) one after another; none: empty."""
        if not pieces:
            i, f = np.zeros(0, int), np.zeros(0)
            return cls(np.zeros((0, 6)), f, f, np.zeros(0, bool), i, i, np.zeros((0, 4, 4)))
        return cls(*(np.concatenate(column) for column in zip(*pieces, strict=True)))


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
        # kinematics.nearest_candidate, unrolled for speed: joint-time distance to the last solution.
        scaled = np.where(valid[..., None], candidates, 0.0) / limits.speed  # NaN-free: argmin skips no NaN
        penalty = np.where(valid, 0.0, np.inf)
        reachable = valid.any(axis=1)
        for i in range(len(candidates)):  # continuity: each frame follows the previous solution
            if not reachable[i]:
                continue
            delta = scaled[i] - q_prev / limits.speed
            best = int(np.argmin(np.einsum("ij,ij->i", delta, delta) + penalty[i]))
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
    return Trajectory.join(pieces)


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
class FrameScans:
    """What scanning a set of frames produced, per simulated frame (K,); the points themselves
    went to a cloud file (``cloud.CloudWriter``). Scans of disjoint frame sets merge
    (``merge_scans``) into exactly what one pass over all of them gives."""

    frames: np.ndarray  # (K,) trajectory frame indices that were simulated (reachable)
    collision: np.ndarray  # (K,) bool: a penetrating contact at that frame
    collisions: list[tuple[int, str, str, float]]  # (frame, body, body, penetration m)
    accepted: np.ndarray  # (K,) points accepted per frame
    rejected: np.ndarray  # (K, len(REJECT_REASONS)) rejected rays per frame and reason
    rays_cast: int
    hits: dict[int, np.ndarray]  # frame -> (lines, k, 3) float32 true hits, every hit_stride-th ray
    seconds: dict[str, float]  # wall time by stage


def scan_frames(
    cell: Cell,
    trajectory: Trajectory,
    scanner: LaserLineScanner,
    frames,
    *,
    writer: CloudWriter | list,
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
    frames = np.asarray(frames, dtype=int)
    frames = frames[trajectory.reachable[frames]]
    collision = np.zeros(len(frames), dtype=bool)
    accepted = np.zeros(len(frames), dtype=np.int64)
    rejected = np.zeros((len(frames), len(REJECT_REASONS)), dtype=np.int64)
    collisions: list[tuple[int, str, str, float]] = []
    hits = {}
    t_kin = t_ray = 0.0
    end = len(frames)
    for k, f in enumerate(frames):
        t1 = time.perf_counter()
        cell.set_joints(trajectory.q[f])
        found = contacts(cell)
        t2 = time.perf_counter()
        t_kin += t2 - t1
        index = first_frame + int(f)
        if found:
            collision[k] = True
            collisions.extend((index, *c) for c in found)
            if stop_at_collision:
                end = k + 1
                break
        elif trajectory.scanning[f]:
            frame = caster.scan(index)
            writer.append(records(frame.points, frame.normals, frame.incidence, frame.standoff_error, index))
            accepted[k] = len(frame.points)
            rejected[k] = [frame.rejected[r] for r in REJECT_REASONS]
            if hit_stride:
                per_line = frame.hits.reshape(scanner.lines, scanner.points_per_line, 3)
                hits[index] = per_line[:, ::hit_stride].astype(np.float32)
        t_ray += time.perf_counter() - t2
        if progress is not None:
            progress(1)
    seconds = {"kinematics_collision": t_kin, "rays": t_ray}
    return FrameScans(
        frames[:end],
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


@dataclass
class ScanResult:
    """Everything a run produced; metrics are derived from it in ``coverage.metrics``.

    ``cloud`` holds the accepted points as records (``cloud.RECORD``: m, deg, mm), memory-mapped
    from the run's cloud file, in frame order."""

    waypoints: Waypoints
    plan: WaypointPlan
    trajectory: Trajectory
    scans: FrameScans
    cloud: np.ndarray
    waypoint_status: np.ndarray  # (N,) index into WAYPOINT_STATUSES
    wall_time: dict[str, float] = field(default_factory=dict)  # stage -> s

    @property
    def rays_cast(self) -> int:
        return self.scans.rays_cast

    @property
    def collisions(self) -> list[tuple[int, str, str, float]]:
        return self.scans.collisions

    def _per_frame(self, values: np.ndarray) -> np.ndarray:
        out = np.zeros((len(self.trajectory.q), *values.shape[1:]), dtype=values.dtype)
        out[self.scans.frames] = values
        return out

    @property
    def collision_frames(self) -> np.ndarray:
        """(F,) bool over the trajectory."""
        return self._per_frame(self.scans.collision)

    @property
    def points_per_frame(self) -> np.ndarray:
        """(F,) accepted points per trajectory frame."""
        return self._per_frame(self.scans.accepted)

    @property
    def frame_rejected(self) -> np.ndarray:
        """(F, len(REJECT_REASONS)) rejected rays per trajectory frame."""
        return self._per_frame(self.scans.rejected)

    @property
    def rejected(self) -> dict[str, int]:
        return dict(zip(REJECT_REASONS, self.scans.rejected.sum(axis=0).tolist(), strict=True))

    @property
    def scan_time(self) -> float:
        """Seconds of trajectory (scan runs and link moves)."""
        return float(self.trajectory.time[-1]) if len(self.trajectory.time) else 0.0


def contacts(cell: Cell) -> list[tuple[str, str, float]]:
    """Penetrating contacts at the cell's current kinematics: (body, body, depth m)."""
    m, d = cell.model, cell.data
    mujoco.mj_collision(m, d)
    if d.ncon == 0:  # the usual case; reading d.contact costs more than the collision check
        return []
    out = []
    for c in d.contact[: d.ncon]:
        if c.dist < 0:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            out.append((m.body(b1).name or "world", m.body(b2).name or "world", float(-c.dist)))
    return out


def plan_trajectory(
    surface: Sphere | MeshSurface,
    waypoints: Waypoints,
    scanner: LaserLineScanner,
    *,
    speed: float,
    max_tilt: float,
) -> tuple[WaypointPlan, Trajectory]:
    """Waypoint orientations and the timed joint trajectory through them."""
    plan = plan_waypoints(waypoints, Orientations.search(max_tilt), standoff=scanner.standoff)
    frames = frames_along(waypoints, plan, surface, spacing=speed / scanner.frame_rate)
    trajectory = solve_frames(frames, standoff=scanner.standoff, speed=speed, frame_rate=scanner.frame_rate)
    return plan, trajectory


def assemble(
    waypoints: Waypoints,
    plan: WaypointPlan,
    trajectory: Trajectory,
    scans: FrameScans,
    cloud: np.ndarray,
    wall: dict[str, float],
) -> ScanResult:
    """The ScanResult of a plan and its frames' scans; waypoints with a colliding frame get
    status 'collision'."""
    status = plan.status.copy()
    hit_wp = trajectory.waypoint[scans.frames[scans.collision]]
    status[np.unique(hit_wp[hit_wp >= 0])] = WAYPOINT_STATUSES.index("collision")
    return ScanResult(waypoints, plan, trajectory, scans, cloud, status, wall)
