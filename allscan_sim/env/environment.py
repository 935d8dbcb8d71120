"""A ``dm_env`` environment for scan planning: a planner or a learning agent drives the scanner
view by view (or pass by pass) and is told what each move bought.

One step (``ScanEnv.step``):

1. **Move** — from the current joints to the requested view: the beam point on the part's surface
   given in the surface's own coordinates, the nominal pose there (approach = -normal) tilted and
   rolled by the action, planned as a fixed path's passes are (``planning.solve_frames``): one
   collision-free configuration within the limits for the step, a jerk-limited link move with the
   laser off (retract, travel, approach; none where the step goes on from the last frame), every
   frame checked for contacts. Every step starts and ends at rest.
2. **Scan** — mode ``"view"``: one frame at the view. Mode ``"pass"``: a sweep of ``length`` m
   along the surface in the action's ``direction`` at the scenario's scan speed, one frame every
   ``speed / frame_rate`` (a pass of length 0 is a single view). The stripe lies across the travel
   direction (before the roll). Every frame is ray cast (``scanner.RayCaster``) and checked for
   contacts.
3. **Verdict** — if any frame of the move or the sweep has no IK solution within the joint
   limits (or, on a mesh, misses the part) or is in contact, the whole step is refused: the robot
   stays where it was, no time passes, and the reward is ``-penalty``.

Surface coordinates and directions:

- sphere: ``(u, v) = (alpha, beta)`` of the thesis's parametrisation (Eq. 60-61). Directions
  are angles in the tangent plane from ``e_alpha`` (increasing alpha, east) towards ``e_beta``
  (increasing beta, away from the pole): 0 follows a ring eastwards, pi/2 runs down a meridian.
  A pass is the great-circle arc (the surface's straight line, a geodesic) from the view.
- mesh: ``(u, v) = (x, y)`` in the world (robot base) frame, the beam point being the part's
  topmost surface point there (a vertical projection, as the raster path's). A direction is a
  heading in the world xy plane from +x, and a pass is the vertical projection of that straight
  xy line onto the part, ``length`` measured along the surface.

The tilt rotates the nominal pose by ``tilt`` about the tangent axis at ``tilt_direction`` from
the stripe axis, about the beam point (``paths.tool_poses``), the roll turns it about the
approach. Actions outside the bounds of ``action_spec()`` are clipped to them.

Reward: newly covered target area (m², the target's area that came within ``target.max_gap_mm``
of a qualified point during the step: the coverage of ``coverage``, as a run measures it) minus
``time_cost`` (m² per second) times the step's seconds (move and scan);
a refused step gives ``-penalty`` (m²). Episodes end (``LAST``) when the coverage reaches
``coverage_goal`` (a termination: discount 0), or when the time budget or the step limit is used
up (a truncation: discount 1). Stepping after ``LAST`` starts a new episode (dm_env's contract).

Determinism: the noise of a frame is keyed by (scanner seed, frame index) and the environment
numbers the frames it executes from 0 at every reset, so the same actions from a reset give the
same observations and rewards; refused steps execute no frames. ``preview(action)`` simulates a
step without committing it and gives exactly the reward ``step(action)`` would.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import dm_env
import numpy as np
from dm_env import specs

from .. import transforms
from ..cloud import CloudWriter, xyz
from ..coverage import Sampler
from ..errors import AllscanError
from ..job import ScanJob
from ..paths import Waypoints
from ..pipeline import CLOUD_FILE, HIT_STRIDE, Run, evaluate
from ..planning import (
    FramePoses,
    Skip,
    Trajectory,
    WaypointOutcome,
    WaypointStatus,
    solve_frames,
    tool_poses,
)
from ..raycast import REJECT_REASONS, RayCaster
from ..scanning import FrameScans, scan_frames
from ..scenario import Scenario
from ..workcell import Workcell

MODES = ("view", "pass")
VIEW_ACTION = ("u", "v", "tilt", "tilt_direction", "roll")
PASS_ACTION = (*VIEW_ACTION, "direction", "length")
# Status of the last step (observation "move_status").
MOVE_STATUSES = ("ok", "unreachable", "collision")
TIME_COST = 1e-4  # m² per second of robot time: 1 cm² of coverage is worth one second
PENALTY = 1e-3  # m², a refused (unreachable or colliding) move: 10 s of time cost
TIME_BUDGET = 300.0  # s of simulated time per episode (the default scenario's rings take 56.7 s)
MAX_STEPS = 1000
MAX_PASS_LENGTH = 1.0  # m
MAX_PASS_LENGTH_LIMIT = 10.0  # m: the longest pass an action may ask for


class EnvArgumentError(AllscanError, ValueError):
    """An argument of the environment (or an action) is invalid; the message names it."""


def _argument(
    name: str, value: object, low: float, high: float, *, open_low: bool = False, integer: bool = False
) -> float:
    """``value`` as a float within [low, high] (low excluded if ``open_low``); a one-line error if not."""
    kind = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(float(value)):
        what = "an integer" if integer else "a finite number"
        raise EnvArgumentError(f"{name}: expected {what}, got {value!r}")
    number = float(value)
    if not ((number > low if open_low else number >= low) and number <= high):
        raise EnvArgumentError(
            f"{name}: must be {'>' if open_low else '>='} {low:g} and <= {high:g}, got {value!r}"
        )
    return number


# -- results of a step -------------------------------------------------------------------------
@dataclass(frozen=True)
class StepPreview:
    """What a step did (``ScanEnv.last``) or would do (``ScanEnv.preview``).

    ``status`` is one of MOVE_STATUSES; ``reason`` says why a move was refused ('workspace' or
    'joint_limits' for IK, 'off_part' for a mesh view off the part, 'body/body' for a contact)."""

    reward: float
    status: str
    reason: str
    new_area: float  # m² newly covered
    coverage: float  # coverage fraction after the step
    seconds: float  # simulated time of the step (move + scan); 0 if refused
    move_seconds: float  # of which the link move
    frames: int  # frames executed (link + scan)
    scan_frames: int
    points: int  # accepted points of the step


@dataclass
class _Executed:
    """The frames a step executed: its trajectory, the coverage samples it newly sampled and the
    frame of each, its cloud records per scanned frame and its frames' scans."""

    trajectory: Trajectory
    reached: tuple[np.ndarray, np.ndarray]
    cloud: list[np.ndarray]
    scans: FrameScans


@dataclass
class _Simulated:
    """A simulated step with everything needed to commit it; ``executed`` is None if refused."""

    preview: StepPreview
    action: np.ndarray
    path: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # points, normals, travel of the scan frames
    executed: _Executed | None = None
    start_time: float = 0.0  # episode time at which the step began (set on commit)


# -- the environment ---------------------------------------------------------------------------
class ScanEnv(dm_env.Environment):
    """The scan cell of a scenario as a ``dm_env.Environment`` (see the module docstring).

    Args:
        scenario: a :class:`ScanJob`, a :class:`Scenario`, a scenario file, or None for the
            embedded default.
        mode: ``"view"`` (action: ``VIEW_ACTION``) or ``"pass"`` (``PASS_ACTION``).
        seed: overrides ``scanner.seed`` (the noise seed).
        coverage_goal: the episode terminates at this coverage (None: the scenario's
            ``checks.min_coverage``; 1.0: only at full coverage).
        time_budget: simulated seconds per episode; max_steps: steps per episode.
        time_cost: m² per second subtracted from the reward; penalty: m², a refused move.
        max_pass_length: m, the upper bound of a pass's length.
        log: keep the episode's frames and points, for ``episode_run`` (recording, outputs).
        keep_hits: also keep every 8th laser hit per line and frame (the recording's laser lines).
    """

    def __init__(
        self,
        scenario: ScanJob | Scenario | str | Path | None = None,
        *,
        mode: str = "pass",
        seed: int | None = None,
        coverage_goal: float | None = None,
        time_budget: float = TIME_BUDGET,
        max_steps: int = MAX_STEPS,
        time_cost: float = TIME_COST,
        penalty: float = PENALTY,
        max_pass_length: float = MAX_PASS_LENGTH,
        log: bool = True,
        keep_hits: bool = False,
    ):
        if mode not in MODES:
            raise EnvArgumentError(f"mode: {mode!r} is not one of {', '.join(MODES)}")
        time_budget = _argument("time_budget", time_budget, 0.0, 1e6, open_low=True)
        max_steps = int(_argument("max_steps", max_steps, 1, 10_000_000, integer=True))
        time_cost = _argument("time_cost", time_cost, 0.0, 1.0)
        penalty = _argument("penalty", penalty, 0.0, 1.0)
        max_pass_length = _argument(
            "max_pass_length", max_pass_length, 0.0, MAX_PASS_LENGTH_LIMIT, open_low=True
        )
        if coverage_goal is not None:
            coverage_goal = _argument("coverage_goal", coverage_goal, 0.0, 1.0, open_low=True)
        if not isinstance(scenario, ScanJob | Scenario):
            scenario = Scenario.load(scenario)
        if seed is not None:
            if isinstance(scenario, ScanJob):
                raise EnvArgumentError("seed: give the seed to the scenario the job is built from")
            scenario = scenario.with_seed(seed, key="seed")
        job = scenario if isinstance(scenario, ScanJob) else scenario.build()
        self.job, self.mode = job, mode
        self.surface, self.scanner, self.target = job.surface, job.scanner, job.target
        self.robot = job.robot
        self.cell = Workcell.build(job.surface, job.scanner, job.robot)
        self.caster = RayCaster(self.cell, self.scanner)
        self.speed = job.speed
        self.frame_spacing = self.speed / self.scanner.frame_rate  # m between scan frames of a pass
        self.coverage_goal = job.checks.min_coverage if coverage_goal is None else coverage_goal
        self.time_budget, self.max_steps = time_budget, max_steps
        self.time_cost, self.penalty = time_cost, penalty
        self.log, self.keep_hits = log, keep_hits
        self.chart = job.surface.chart(self.frame_spacing)
        self.samples = job.samples
        self.cell_coordinates = self.chart.coordinates(self.target.centers)  # (M, 2) in (u, v)
        self._action_spec = self._make_action_spec(max_pass_length)
        self._lower, self._upper = self._action_spec.minimum, self._action_spec.maximum
        self._observation_spec = self._make_observation_spec()
        self._reset_state()
        self._fresh = True  # the next step() is a reset()

    @property
    def cell_areas(self) -> np.ndarray:
        """(M,) m², the area of each target cell (the coverage map's entries)."""
        return self.target.areas

    # -- specs -----------------------------------------------------------------------------
    def _make_action_spec(self, max_pass_length: float) -> specs.BoundedArray:
        lo_uv, hi_uv = self.chart.bounds(self.target, 0.5 * self.scanner.swath_width)
        lo = [*lo_uv, 0.0, -np.pi, -np.pi]
        hi = [*hi_uv, self.job.max_tilt, np.pi, np.pi]
        names: tuple[str, ...] = VIEW_ACTION
        if self.mode == "pass":
            lo, hi, names = [*lo, -np.pi, 0.0], [*hi, np.pi, max_pass_length], PASS_ACTION
        return specs.BoundedArray(
            (len(names),), np.float64, np.array(lo), np.array(hi), name="action: " + ", ".join(names)
        )

    def _make_observation_spec(self) -> dict[str, specs.Array]:
        m, r = len(self.target), len(REJECT_REASONS)
        return {
            "joints": specs.Array((6,), np.float64, "joints"),
            "scanner_pose": specs.Array((7,), np.float64, "scanner_pose"),
            "coverage_map": specs.BoundedArray((m,), np.float32, 0.0, 1.0, "coverage_map"),
            "coverage": specs.BoundedArray((), np.float64, 0.0, 1.0, "coverage"),
            "frame_points": specs.Array((), np.int64, "frame_points"),
            "frame_rejected": specs.Array((r,), np.int64, "frame_rejected"),
            "step_points": specs.Array((), np.int64, "step_points"),
            "step_rejected": specs.Array((r,), np.int64, "step_rejected"),
            "time": specs.Array((), np.float64, "time"),
            "move_status": specs.BoundedArray((), np.int32, 0, len(MOVE_STATUSES) - 1, "move_status"),
        }

    def action_spec(self) -> specs.BoundedArray:
        """(5,) in mode "view": u, v, tilt, tilt_direction, roll; (7,) in mode "pass": the same
        plus direction and length. Radians and metres; (u, v) as in the module docstring
        (sphere: alpha in [0, 2 pi], beta over the target's polar range widened by half a swath;
        mesh: x, y over the target's extent widened by half a swath); tilt in [0, max_tilt]
        (the scenario's ``path.max_tilt_deg``); angles in [-pi, pi]; length in [0, max_pass_length]."""
        return self._action_spec

    def observation_spec(self) -> dict[str, specs.Array]:
        """joints (6,) rad, DH convention; scanner_pose (7,) world_from_scanner as position (m)
        and unit quaternion (w, x, y, z); coverage_map (M,) float32 per target cell its sampled
        area fraction (1: covered; cells as ``cell_coordinates``); coverage () the coverage
        (sampled area fraction of the target); frame_points () and frame_rejected (8,) the accepted
        points and rejected rays (by ``raycast.REJECT_REASONS``) of the last frame the last step
        scanned; step_points, step_rejected the same summed over the last step's frames;
        time () simulated seconds since the reset; move_status () index into MOVE_STATUSES."""
        return self._observation_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, "reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, "discount")

    # -- state -----------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self.q = self.robot.start.copy()
        self.qd = np.zeros(6)  # the controller's axis velocities at the end of the last step
        self.sampler = Sampler(self.samples, self.job.coverage.max_gap)
        self.time = 0.0
        self.frame = 0  # index of the next frame executed (keys its noise)
        self.steps = self.points = 0
        self.unreachable_moves = self.collision_moves = 0
        self.travel_time = 0.0
        self.last: StepPreview | None = None
        self._frame_points, self._frame_rejected = 0, np.zeros(len(REJECT_REASONS), np.int64)
        self._step_points, self._step_rejected = 0, np.zeros(len(REJECT_REASONS), np.int64)
        self._status = 0
        self._episode: list[_Simulated] = []
        self._wall = 0.0

    @property
    def coverage(self) -> float:
        return self.sampler.fraction

    def _observation(self) -> dict[str, np.ndarray | np.generic]:
        pose = self.robot.fk(self.q, "scanner")
        quat = transforms.quat_wxyz_from_matrix(pose[:3, :3])
        return {
            "joints": self.q.astype(np.float64),
            "scanner_pose": np.concatenate([pose[:3, 3], quat]),
            "coverage_map": self.sampler.cell_fraction(self.target.centers).astype(np.float32),
            "coverage": np.float64(min(self.coverage, 1.0)),
            "frame_points": np.int64(self._frame_points),
            "frame_rejected": self._frame_rejected.copy(),
            "step_points": np.int64(self._step_points),
            "step_rejected": self._step_rejected.copy(),
            "time": np.float64(self.time),
            "move_status": np.int32(self._status),
        }

    def reset(self) -> dm_env.TimeStep:
        self._reset_state()
        self._fresh = False
        return dm_env.restart(self._observation())

    def step(self, action) -> dm_env.TimeStep:
        if self._fresh:
            return self.reset()
        t0 = time.perf_counter()
        simulated = self._simulate(action)
        self._commit(simulated)
        self._wall += time.perf_counter() - t0
        reward, obs = np.float64(simulated.preview.reward), self._observation()
        if self.coverage >= self.coverage_goal:
            self._fresh = True
            return dm_env.termination(reward, obs)
        if self.time >= self.time_budget or self.steps >= self.max_steps:
            self._fresh = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def preview(self, action) -> StepPreview:
        """What ``step(action)`` would do from the current state, without doing it (the same
        frames, noise and reward); the environment's state is left as it was."""
        return self._simulate(action, keep=False).preview

    def reachable(self, action) -> bool:
        """Whether every frame of ``action`` (its view and, for a pass, its sweep) has an IK
        solution within the joint limits (on a mesh: lies on the part). Independent of the state:
        no link move, no contacts, no scan; ``preview`` tells the rest."""
        poses = self._poses(self._action(action))[1]
        if poses is None:
            return False
        solutions = self.robot.ik(poses, "beam", standoff=self.scanner.standoff)
        return bool(self.robot.limits.fits(solutions).any(axis=-1).all())

    def close(self) -> None:
        self._episode = []

    # -- simulation ------------------------------------------------------------------------
    def _action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise EnvArgumentError(
                f"action: expected {self._action_spec.shape[0]} numbers, got {action!r}"
            ) from exc
        if a.shape != self._action_spec.shape:
            raise EnvArgumentError(
                f"action: shape {a.shape}, expected {self._action_spec.shape} ({self.mode} mode)"
            )
        if not np.all(np.isfinite(a)):
            raise EnvArgumentError(f"action: {a} is not finite")
        return np.clip(a, self._lower, self._upper)

    def _refused(self, a, status: str, reason: str, path) -> _Simulated:
        preview = StepPreview(-self.penalty, status, reason, 0.0, self.coverage, 0.0, 0.0, 0, 0, 0)
        return _Simulated(preview, a, path)

    def _poses(self, a: np.ndarray):
        """(distances (F,), world_from_beam (F, 4, 4) or None off a mesh part, path) of an action."""
        u, v, tilt, tilt_direction, roll = a[:5]
        direction, length = (a[5], a[6]) if self.mode == "pass" else (0.0, 0.0)
        distances = np.arange(0.0, length + 1e-9, self.frame_spacing)
        path = self.chart.sweep(u, v, direction, distances)
        if path is None:
            return distances, None, None
        return distances, tool_poses(*path, tilt, tilt_direction, roll), path

    def _simulate(self, action, *, keep: bool = True) -> _Simulated:
        a = self._action(action)
        distances, poses, path = self._poses(a)
        if poses is None:
            return self._refused(a, "unreachable", "off_part", None)
        standoff = self.scanner.standoff
        frames = FramePoses(poses, np.zeros(len(poses), int), np.zeros(len(poses), int), distances)
        tr = solve_frames(
            frames,
            robot=self.robot,
            standoff=standoff,
            speed=self.speed,
            frame_rate=self.scanner.frame_rate,
            clearance=self.job.clearance,
            collides=self.cell.collides,
            q_start=self.q,
            qd_start=self.qd,
            retract_start=not np.array_equal(self.q, self.robot.start),
            stop=False,
        )
        scan_idx = np.flatnonzero(tr.scanning)
        if np.any(tr.skip == Skip.COLLISION):
            return self._refused(a, "collision", "every configuration in contact", path)
        if len(scan_idx) < len(poses) or not tr.reachable.all():
            exists = np.isfinite(self.robot.ik(poses, "beam", standoff=standoff)[..., 0]).any(axis=-1)
            return self._refused(a, "unreachable", "joint_limits" if exists.all() else "workspace", path)
        n = len(tr.q)
        cloud: list[np.ndarray] = []
        scans = scan_frames(
            self.cell, tr, self.scanner, range(n), writer=cloud, caster=self.caster, first_frame=self.frame,
            hit_stride=HIT_STRIDE if keep and self.log and self.keep_hits else 0, stop_at_collision=True,
        )  # fmt: skip
        if scans.collisions:
            _, body, other, _ = scans.collisions[0]
            return self._refused(a, "collision", f"{body}/{other}", path)
        records = np.concatenate(cloud)
        good = self.job.quality.classify(records, self.scanner)[1] == 0
        reached = self.sampler.reached(xyz(records)[good], np.asarray(records["frame"])[good])
        new_area = float(self.samples.areas[reached[0]].sum())
        seconds = float(tr.time[-1])
        # The link move and the frame into the pass; without a link the step continues the last
        # scanned run (see episode_run), its first frame too: times as coverage.metrics counts them.
        move_seconds = 0.0 if tr.scanning[0] else float(tr.time[scan_idx[0]])
        preview = StepPreview(
            reward=new_area - self.time_cost * seconds,
            status="ok",
            reason="",
            new_area=new_area,
            coverage=self.coverage + new_area / self.samples.area if self.samples.area > 0 else 0.0,
            seconds=seconds,
            move_seconds=move_seconds,
            frames=n,
            scan_frames=len(scan_idx),
            points=int(scans.accepted.sum()),
        )
        return _Simulated(preview, a, path, _Executed(tr, reached, cloud, scans))

    def _commit(self, s: _Simulated) -> None:
        self.steps += 1
        self.last = s.preview
        self._status = MOVE_STATUSES.index(s.preview.status)
        s.start_time = self.time
        if s.executed is None:
            self.unreachable_moves += s.preview.status == "unreachable"
            self.collision_moves += s.preview.status == "collision"
            self._frame_points = self._step_points = 0
            self._frame_rejected = np.zeros(len(REJECT_REASONS), np.int64)
            self._step_rejected = self._frame_rejected.copy()
        else:
            tr, scans = s.executed.trajectory, s.executed.scans
            last = np.flatnonzero(tr.scanning)[-1]
            self._frame_points, self._frame_rejected = int(scans.accepted[last]), scans.rejected[last].copy()
            self._step_points, self._step_rejected = int(scans.accepted.sum()), scans.rejected.sum(axis=0)
            self.q, self.qd = tr.q[-1].copy(), tr.qd[-1].copy()
            self.sampler.commit(*s.executed.reached)
            self.time += s.preview.seconds
            self.travel_time += s.preview.move_seconds
            self.frame += len(tr.q)
            self.points += s.preview.points
        if self.log:
            self._episode.append(s)

    # -- the episode -----------------------------------------------------------------------
    def summary(self) -> dict:
        """The episode so far: coverage, times (s), steps and refused moves."""
        return {
            "coverage": self.coverage,
            "covered_area_m2": self.sampler.sampled_area,
            "time_s": self.time,
            "scan_time_s": self.time - self.travel_time,
            "travel_time_s": self.travel_time,
            "steps": self.steps,
            "unreachable_moves": self.unreachable_moves,
            "collision_moves": self.collision_moves,
            "frames": self.frame,
            "points": self.points,
        }

    def episode_run(self, workdir: Path | None = None) -> Run:
        """The episode so far as a :class:`pipeline.Run` (needs ``log=True``), so that the run's
        outputs and recording apply to it unchanged: ``outputs.write_run`` (cloud.ply, joints.csv,
        waypoints.csv, metrics.json) and ``record.write_recording`` (scan.rrd).

        Waypoints are each step's path: its view and, for a pass, points every
        ``path.waypoint_spacing_mm`` along the sweep, with the step's tilt and roll; their
        ``pass`` is the step number and their status reached/tilted, or unreachable/collision
        for a refused step (which executed no frames). A step that starts without a link move
        continues the previous step's scanned run (the metrics' path length and scan time).
        The cloud streams to ``workdir/cloud.bin`` (a temporary directory owned by the Run if
        None)."""
        if not self.log:
            raise ValueError("episode_run: the environment was made with log=False")
        owner = None
        if workdir is None:
            owner = tempfile.TemporaryDirectory(prefix="allscan-env-")
            workdir = Path(owner.name)
        every = max(1, round(self.job.waypoint_spacing / self.frame_spacing))
        wp_parts, orient, status, reason, pieces = [], [], [], [], []
        first_wp, run = 0, -1
        accepted, rejected, hits, rays = [], [], {}, 0
        cloud_path = Path(workdir) / CLOUD_FILE
        with CloudWriter(cloud_path) as writer:
            for step, s in enumerate(self._episode):
                a = s.action
                if s.path is None:  # a mesh view off the part
                    points = self.chart.place(a[0], a[1])[None]
                    path = (points, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
                else:
                    path = s.path
                count = len(path[0])
                keep = np.unique(np.r_[np.arange(0, count, every), count - 1])
                wp_parts.append((path[0][keep], path[1][keep], path[2][keep], np.full(len(keep), step)))
                orient.append(np.tile(a[2:5], (len(keep), 1)))
                code = (
                    (WaypointStatus.TILTED if a[2] > 0 else WaypointStatus.REACHED)
                    if s.preview.status == "ok"
                    else WaypointStatus[s.preview.status.upper()]
                )
                status.append(np.full(len(keep), code))
                reason.append(
                    np.full(
                        len(keep),
                        s.preview.reason if code == WaypointStatus.UNREACHABLE else "",
                        dtype=object,
                    )
                )
                if s.executed is not None:
                    tr = s.executed.trajectory
                    scanning = tr.scanning
                    run += 1 if run < 0 or not scanning[0] else 0  # a step without a move continues the run
                    nearest = np.searchsorted(keep, np.arange(len(tr.q)) - (len(tr.q) - count), side="left")
                    waypoint = np.where(scanning, first_wp + np.minimum(nearest, len(keep) - 1), -1)
                    pieces.append(
                        (
                            tr.q,
                            tr.qd,
                            s.start_time + tr.time,
                            tr.slowdown,
                            tr.limit,
                            scanning,
                            np.where(scanning, run, -1),
                            waypoint,
                            tr.beam,
                            tr.skip,
                        )
                    )
                    accepted.append(s.executed.scans.accepted)
                    rejected.append(s.executed.scans.rejected)
                    hits.update(s.executed.scans.hits)
                    rays += s.executed.scans.rays_cast
                    for part in s.executed.cloud:
                        writer.append(part)
                first_wp += len(keep)
        parts = list(zip(*wp_parts, strict=True))
        waypoints = Waypoints(*(np.concatenate(x) for x in parts))
        codes = np.concatenate(status)
        o = np.where((codes == WaypointStatus.UNREACHABLE)[:, None], np.nan, np.concatenate(orient))
        outcome = WaypointOutcome(codes, o[:, 0], o[:, 1], o[:, 2], np.concatenate(reason).astype(str))
        trajectory = Trajectory.join(pieces)
        frames = len(trajectory.q)
        scans = FrameScans(
            np.arange(frames),
            np.zeros(frames, bool),
            [],
            np.concatenate([np.zeros(0, np.int64), *accepted]),
            np.concatenate([np.zeros((0, len(REJECT_REASONS)), np.int64), *rejected]),
            rays,
            hits,
            {"env_steps": self._wall},
        )
        return evaluate(
            self.job, self.cell, waypoints, outcome, trajectory, scans, cloud_path,
            wall={"env_steps": self._wall, "total": self._wall}, workdir=owner, environment=self.summary(),
        )  # fmt: skip
