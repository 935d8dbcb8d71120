"""Robot programs to evaluate: a FANUC ``.LS`` program (``fanuc_ls``) or a joints CSV, resolved
for a robot, and the motion the robot makes running it (a ``planning.Trajectory`` the scan
simulates like any planned path). SI inside (m, rad, s); the files' units at the boundary.

- ``.LS``: ``J`` moves interpolate the joints at ``xx%`` of the axis speed limits (a ``sec`` speed
  scales the limits to take about that long): a ``FINE`` one jerk-limited from rest to rest
  (ruckig), consecutive ``CNT`` ones through their points without stopping (the corner is not
  rounded; timed within the speed and acceleration limits); ``L`` moves drive the tool's centre point on the
  straight line (orientation by slerp) at the programmed speed (``mm/sec``, ``cm/min``, or
  ``sec`` for the move), slowed where a joint limit binds (``motion.time_path``), sampled at the
  scanner's frames (one per ``speed / frame_rate`` of path, and at every ``P[]``); consecutive
  ``L ... CNTn`` moves flow through their points without stopping (the corner is not rounded),
  ``FINE`` stops. The laser is on while ``DO[laser]`` is ON; a program that never sets it scans
  during every ``L`` move. ``CALL NAME`` runs ``NAME.LS`` from the caller's folder.
  Frames: ``UTOOL 0`` is the flange, ``utool`` the scanner's beam point (z along the scanner's
  axis; active when the program starts); ``UFRAME 0`` the controller's world frame (FANUC: the
  robot base raised to the J2 axis, ``c1``, as ROS-Industrial's ``base`` frame), ``uframe`` a
  user frame given in it. A Cartesian
  ``P[]`` is solved by the IK branch its CONFIG names, its turn numbers placing J1, J4, J6.
- joints CSV: one row per frame, ``time_s``, ``j1_deg`` .. ``j6_deg`` (controller convention, a
  FANUC J3 coupled; or ``q1_deg`` .. ``q6_deg``, the package's joints, as ``joints.csv`` writes
  them) and ``laser`` (or ``scanning``) 0/1: the robot is at those joints at those times.

Everything a program asks that the robot cannot do is a :class:`ProgramError` naming the file
and line: a point outside the joint limits, a ``P[]`` without a ``/POS`` entry, a speed of 0, an
unknown ``UTOOL``/``UFRAME``, an ``L`` move that leaves the limits or changes configuration.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from . import fanuc_ls, kinematics, motion, transforms
from .errors import ProgramError
from .kinematics import CONFIGURATIONS
from .paths import Waypoints
from .planning import Orientations, Trajectory, WaypointPlan, WaypointStatus
from .robot import Robot
from .surfaces import Surface

MAX_CALL_DEPTH = 16  # nested CALLs before a program is refused as recursive
END_TOLERANCE = 1e-6  # rad: an L move's straight line must end at its P[] within this
ROTATION_LEVER = 0.4  # m: an L move that only turns the tool is sampled as this lever's arc
Tool = Literal["flange", "beam"]


@dataclass(frozen=True)
class Cell:
    """How a program's numbers map onto the simulated cell: the tool number of the scanner's beam
    frame (``utool``; 0 is always the flange), the user frames (number -> ``world_from_uframe``
    (4, 4), SI; 0 is always the controller's world frame), the digital output that switches the
    laser, the scanner's stand-off (m) and frame rate (Hz)."""

    utool: int
    uframes: dict[int, np.ndarray]
    laser: int
    standoff: float
    frame_rate: float


def controller_world(robot: Robot) -> np.ndarray:
    """``world_from_controller_world`` (4, 4): the robot base raised by ``c1`` (FANUC's world frame)."""
    return robot.world_from_base @ kinematics.translation_z(robot.arm.c1)


def user_frame(robot: Robot, xyzwpr_mm_deg) -> np.ndarray:
    """``world_from_uframe`` of a FANUC user frame (X, Y, Z mm, W, P, R deg in the world frame)."""
    x = np.asarray(xyzwpr_mm_deg, dtype=float)
    local = transforms.pose(transforms.rotation_from_wpr(*np.radians(x[3:])), x[:3] * 1e-3)
    return controller_world(robot) @ local


@dataclass(frozen=True)
class Move:
    """One resolved motion: ``kind`` J or L, target joints ``q`` (6,) rad, ``speed`` (J: fraction
    of the axis speed limits; L: m/s; None with ``seconds``), ``seconds`` (a ``sec`` speed),
    ``fine`` (stops at the target), the laser during the move, the tool it moves (L), where it
    was written (file and line) and the dwell after it (s, ``WAIT``)."""

    kind: Literal["J", "L"]
    q: np.ndarray
    speed: float | None
    seconds: float | None
    fine: bool
    laser: bool
    tool: Tool
    source: str
    line: int
    dwell: float = 0.0  # s the robot waits after it


@dataclass(frozen=True)
class RobotProgram:
    """A program resolved for a robot: its moves (``.LS``) or its frames (CSV: ``times`` (F,) s,
    ``joints`` (F, 6) rad, ``laser`` (F,) bool), where it comes from and what was ignored."""

    source: str
    moves: tuple[Move, ...] = ()
    times: np.ndarray | None = None
    joints: np.ndarray | None = None
    laser: np.ndarray | None = None
    notes: tuple[str, ...] = ()

    @property
    def timed(self) -> bool:
        return self.times is not None


# -- loading ----------------------------------------------------------------------------------
def load_program(path: Path, *, robot: Robot, cell: Cell) -> RobotProgram:
    """The program in ``path`` (``.ls``: FANUC ASCII; ``.csv``: joints) resolved for ``robot``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".ls", ".csv"):
        raise ProgramError(
            str(path), 1, "unknown program format (expected a FANUC .LS file or a joints .csv)"
        )
    if suffix == ".csv":
        return _load_csv(path, robot)
    return _Interpreter(robot, cell).run(path)


def _read(path: Path, caller: str = "", line: int = 1) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except FileNotFoundError:
        where = (caller, line) if caller else (str(path), 1)
        raise ProgramError(where[0], where[1], f"program file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProgramError(str(path), 1, f"cannot read the program file: {exc}") from exc


@dataclass
class _Interpreter:
    robot: Robot
    cell: Cell
    moves: list[Move] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    uframe: int = 0
    utool: int = -1  # before any UTOOL_NUM: the scanner's (set in run)
    laser: bool | None = None  # None: the program never set the laser output
    override: float = 1.0
    q: np.ndarray | None = None

    def run(self, path: Path) -> RobotProgram:
        self.utool = self.cell.utool  # the tool active when the program starts: the scanner's
        self._program(path, depth=0, caller="", line=1)
        moves = self.moves
        if not any(m.laser for m in moves) and self.laser is None:  # never switched: scan on L moves
            moves = [dataclasses.replace(m, laser=m.kind == "L") for m in moves]
            self.notes.append(f"{path}: DO[{self.cell.laser}] never set: the laser is on during every L move")
        if not moves:
            raise ProgramError(str(path), 1, "the program has no motion")
        return RobotProgram(str(path), tuple(moves), notes=tuple(self.notes))

    def _program(self, path: Path, *, depth: int, caller: str, line: int) -> None:
        if depth > MAX_CALL_DEPTH:
            raise ProgramError(
                caller, line, f"CALLs nested deeper than {MAX_CALL_DEPTH} (a recursive program?)"
            )
        program = fanuc_ls.parse(_read(path, caller, line), source=str(path))
        self.notes += program.notes
        for instruction in program.instructions:
            where = f"{path}:{instruction.line}"
            if isinstance(instruction, fanuc_ls.Motion):
                self._motion(program, instruction, str(path))
            elif isinstance(instruction, fanuc_ls.SetFrame):
                self._check_frame(instruction.which, instruction.number, str(path), instruction.line)
                setattr(self, instruction.which, instruction.number)
            elif isinstance(instruction, fanuc_ls.Output):
                if instruction.port == self.cell.laser:
                    self.laser = instruction.on
                else:
                    self.notes.append(
                        f"{where}: DO[{instruction.port}] is not the laser (DO[{self.cell.laser}]): ignored"
                    )
            elif isinstance(instruction, fanuc_ls.Call):
                self._program(
                    self._sub(path, instruction.name),
                    depth=depth + 1,
                    caller=str(path),
                    line=instruction.line,
                )
            elif isinstance(instruction, fanuc_ls.Wait):
                if self.moves:
                    last = self.moves[-1]
                    self.moves[-1] = dataclasses.replace(last, dwell=last.dwell + instruction.seconds)
            elif isinstance(instruction, fanuc_ls.Override):
                self.override = instruction.percent / 100.0

    @staticmethod
    def _sub(path: Path, name: str) -> Path:
        for candidate in (path.parent / f"{name}.LS", path.parent / f"{name}.ls"):
            if candidate.is_file():
                return candidate
        for candidate in path.parent.glob("*"):
            if candidate.stem.upper() == name and candidate.suffix.lower() == ".ls":
                return candidate
        return path.parent / f"{name}.LS"

    def _check_frame(self, which: str, number: int, source: str, line: int) -> None:
        if which == "utool" and number not in (0, self.cell.utool):
            raise ProgramError(
                source, line,
                f"unknown UTOOL {number}: the cell knows UTOOL 0 (the flange) and {self.cell.utool} "
                "(the scanner's beam point; path.utool)",
            )  # fmt: skip
        if which == "uframe" and number not in self.cell.uframes:
            known = ", ".join(str(k) for k in sorted(self.cell.uframes))
            raise ProgramError(
                source, line, f"unknown UFRAME {number}: the cell knows UFRAME {known} (path.uframe)"
            )

    def _motion(self, program: fanuc_ls.Program, motion_: fanuc_ls.Motion, source: str) -> None:
        line = motion_.line
        position = program.positions[motion_.target]
        self._check_frame("utool", position.utool, source, position.line)
        self._check_frame("uframe", position.uframe, source, position.line)
        name = f"P[{motion_.target}]"
        if position.joints_deg is not None:
            q = self.robot.limits.joints(np.radians(position.joints_deg))
        else:
            if position.utool != self.utool or position.uframe != self.uframe:
                raise ProgramError(
                    source, line,
                    f"{name} was recorded in UF {position.uframe}, UT {position.utool} but "
                    f"UFRAME_NUM={self.uframe}, UTOOL_NUM={self.utool} are active",
                )  # fmt: skip
            q = self._solve(position, source, line, name)
        broken = self.robot.limits.violations(q)
        if broken.any():
            j = np.degrees(self.robot.limits.controller(q))
            raise ProgramError(
                source, line,
                f"{name} is outside the joint limits ({', '.join(self.robot.limits.describe(broken))}; "
                f"J1..J6 = {np.round(j, 3).tolist()} deg)",
            )  # fmt: skip
        speed: float | None
        seconds = None
        if motion_.unit == "sec":
            speed, seconds = None, motion_.speed / self.override
        elif motion_.unit == "%":
            speed = motion_.speed / 100.0 * self.override
        else:
            speed = motion_.speed * (1e-3 if motion_.unit == "mm/sec" else 1e-2 / 60.0) * self.override
        self.moves.append(
            Move(
                motion_.kind, q, speed, seconds, motion_.cnt is None, bool(self.laser),
                "beam" if self.utool == self.cell.utool else "flange", source, line,
            )
        )  # fmt: skip

    def _solve(self, position: fanuc_ls.Position, source: str, line: int, name: str) -> np.ndarray:
        """Joints of a Cartesian position: the IK branch of its CONFIG, J1/J4/J6 by its turns."""
        assert position.pose is not None
        x = np.asarray(position.pose, dtype=float)
        local = transforms.pose(transforms.rotation_from_wpr(*np.radians(x[3:])), x[:3] * 1e-3)
        world_from_tool = self.cell.uframes[position.uframe] @ local
        tool: Tool = "beam" if position.utool == self.cell.utool else "flange"
        solutions = self.robot.ik(world_from_tool, tool, standoff=self.cell.standoff)
        branch = [c.fanuc for c in CONFIGURATIONS].index(position.config)
        q = solutions[branch].copy()
        if not np.all(np.isfinite(q)):
            raise ProgramError(
                source, line, f"{name} is out of the robot's reach in configuration '{position.config}'"
            )
        for axis, turn in zip((0, 3, 5), position.turns, strict=True):
            q[axis] = kinematics.wrap_angle(q[axis]) + 2.0 * np.pi * turn
        return q


def _load_csv(path: Path, robot: Robot) -> RobotProgram:
    text = _read(path)
    rows = list(csv.reader(io.StringIO(text)))
    source = str(path)
    if not rows:
        raise ProgramError(
            source, 1, "empty joints file (expected a header: time_s, j1_deg .. j6_deg, laser)"
        )
    header = [h.strip() for h in rows[0]]
    controller = all(f"j{i}_deg" in header for i in range(1, 7))
    names = [f"{'j' if controller else 'q'}{i}_deg" for i in range(1, 7)]
    missing = [n for n in ("time_s", *names) if n not in header]
    if missing and not controller:
        raise ProgramError(
            source,
            1,
            f"missing columns {', '.join(missing)} (time_s and j1_deg .. j6_deg or q1_deg .. q6_deg)",
        )
    laser_column = next((c for c in ("laser", "scanning") if c in header), None)
    columns = [header.index(n) for n in ("time_s", *names)]
    times, joints, laser, lines = [], [], [], []
    for number, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ProgramError(source, number, f"expected {len(header)} columns, got {len(row)}")
        cells = [row[c].strip() for c in columns]
        if any(c == "" for c in cells[1:]):  # a frame left out (joints.csv: not reachable)
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise ProgramError(source, number, f"not a number in {', '.join(cells)}") from None
        if not all(math.isfinite(v) for v in values):
            raise ProgramError(source, number, "values must be finite")
        flag = row[header.index(laser_column)].strip() if laser_column else "1"
        if flag not in ("0", "1"):
            raise ProgramError(source, number, f"{laser_column}: expected 0 or 1, got {flag!r}")
        times.append(values[0])
        joints.append(values[1:])
        laser.append(flag == "1")
        lines.append(number)
    if not times:
        raise ProgramError(source, 2, "no frames")
    t = np.array(times)
    q_deg = np.radians(np.array(joints))
    q = robot.limits.joints(q_deg) if controller else q_deg
    late = np.flatnonzero(np.diff(t) <= 0)
    if len(late):
        raise ProgramError(
            source, lines[late[0] + 1], f"time_s must increase (got {t[late[0] + 1]:g} after {t[late[0]]:g})"
        )
    broken = robot.limits.violations(q)
    bad = np.flatnonzero(broken.any(axis=1))
    if len(bad):
        i = int(bad[0])
        j = np.degrees(robot.limits.controller(q[i]))
        raise ProgramError(
            source, lines[i],
            f"outside the joint limits ({', '.join(robot.limits.describe(broken[i]))}; "
            f"J1..J6 = {np.round(j, 3).tolist()} deg)",
        )  # fmt: skip
    notes = () if laser_column else (f"{source}: no laser column: every frame scans",)
    return RobotProgram(source, times=t - t[0], joints=q, laser=np.array(laser), notes=notes)


# -- driving ----------------------------------------------------------------------------------
def _slerp_rotations(r0: np.ndarray, r1: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Rotations (k, 3, 3) from ``r0`` to ``r1`` (3, 3) at fractions ``f`` (k,)."""
    a, b = transforms.quat_wxyz(r0), transforms.quat_wxyz(r1)
    if a @ b < 0:
        b = -b
    angle = math.acos(min(1.0, float(a @ b)))
    if angle < 1e-12:
        q = np.broadcast_to(a, (len(f), 4))
    else:
        q = (np.sin((1 - f) * angle)[:, None] * a + np.sin(f * angle)[:, None] * b) / math.sin(angle)
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def _line(
    q0: np.ndarray, move: Move, robot: Robot, cell: Cell, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Joints (k, 6) and path lengths (k,) m of the samples of an L move after ``q0`` (its end
    included): the tool's centre on the straight line, in ``q0``'s configuration."""
    t0 = robot.fk(q0, move.tool, standoff=cell.standoff)
    t1 = robot.fk(move.q, move.tool, standoff=cell.standoff)
    length = float(np.linalg.norm(t1[:3, 3] - t0[:3, 3]))
    turn = float(np.arccos(np.clip((np.trace(t0[:3, :3].T @ t1[:3, :3]) - 1) / 2, -1.0, 1.0)))
    reach = length if length > 1e-6 else turn * ROTATION_LEVER  # a pure turn: the lever's arc
    count = max(1, math.ceil(reach / spacing - 0.05))  # a chord up to 5 % over a frame spacing: one step
    f = np.arange(1, count + 1) / count
    poses = np.zeros((count, 4, 4))
    poses[:, :3, :3] = _slerp_rotations(t0[:3, :3], t1[:3, :3], f)
    poses[:, :3, 3] = t0[:3, 3] + f[:, None] * (t1[:3, 3] - t0[:3, 3])
    poses[:, 3, 3] = 1.0
    branch = int(robot.configuration_index(q0))
    if int(robot.configuration_index(move.q)) != branch:
        names = [c.fanuc for c in CONFIGURATIONS]
        raise ProgramError(
            move.source, move.line,
            f"the L move changes the arm's configuration ({names[branch]} -> "
            f"{names[int(robot.configuration_index(move.q))]}); use a J move",
        )  # fmt: skip
    solutions = robot.ik(poses, move.tool, standoff=cell.standoff)[:, branch]  # (k, 6)
    limits = robot.limits
    candidates = solutions[:, None, :] + kinematics.turn_offsets(limits)  # (k, M, 6)
    valid = limits.contains(candidates)
    guide = q0 + f[:, None] * (move.q - q0)  # the joint-space line: picks the turns
    best = kinematics.nearest_candidate(candidates, valid, guide, limits)
    if np.any(best < 0):
        k = int(np.flatnonzero(best < 0)[0])
        reason = (
            "leaves the robot's reach" if not np.all(np.isfinite(solutions[k])) else "leaves the joint limits"
        )
        raise ProgramError(
            move.source, move.line, f"the straight line of the L move {reason} at {f[k]:.0%} of the way"
        )
    q = np.take_along_axis(candidates, best[:, None, None], axis=1)[:, 0]
    if float(np.max(np.abs(q[-1] - move.q))) > END_TOLERANCE:
        raise ProgramError(
            move.source,
            move.line,
            "the L move does not end at its P[] in the same configuration; use a J move",
        )
    q[-1] = move.q
    return q, f * max(length, 1e-9)


@dataclass
class _Frames:
    """The Trajectory's columns, appended move by move."""

    q: list[np.ndarray] = field(default_factory=list)
    qd: list[np.ndarray] = field(default_factory=list)
    time: list[np.ndarray] = field(default_factory=list)
    slowdown: list[np.ndarray] = field(default_factory=list)
    limit: list[np.ndarray] = field(default_factory=list)
    scanning: list[np.ndarray] = field(default_factory=list)
    run: list[np.ndarray] = field(default_factory=list)
    waypoint: list[np.ndarray] = field(default_factory=list)

    def add(self, q, qd, time, *, scanning: bool, run: int, waypoint=None, slowdown=None, limit=None) -> None:
        n = len(q)
        self.q.append(np.asarray(q, dtype=float).reshape(n, 6))
        self.qd.append(np.asarray(qd, dtype=float).reshape(n, 6))
        self.time.append(np.asarray(time, dtype=float))
        self.slowdown.append(np.zeros(n) if slowdown is None else slowdown)
        self.limit.append(np.full(n, -1) if limit is None else limit)
        self.scanning.append(np.full(n, scanning))
        self.run.append(np.full(n, run if scanning else -1))
        self.waypoint.append(np.full(n, -1) if waypoint is None else waypoint)

    def columns(self) -> list[list[np.ndarray]]:
        return [getattr(self, f.name) for f in dataclasses.fields(self)]

    def pop_last(self) -> None:
        """Drop the last frame (a chain starts there again)."""
        for column in self.columns():
            column[-1] = column[-1][:-1]


@dataclass(frozen=True)
class Drive:
    """What driving a program gives: the trajectory, its waypoints (the scanned ``P[]`` and
    chain starts: beam points, approach reversed as normals, the scanner's y as travel, the
    scanned run as pass) and each waypoint's joints (N, 6)."""

    trajectory: Trajectory
    waypoints: Waypoints
    joints: np.ndarray


def drive(program: RobotProgram, *, robot: Robot, cell: Cell) -> Drive:
    """The motion of ``program`` from the robot's start pose (see the module docstring)."""
    if program.timed:
        return _drive_frames(program, robot=robot, cell=cell)
    limits, dt = robot.limits, 1.0 / cell.frame_rate
    out = _Frames()
    q, clock, run = robot.start.copy(), 0.0, -1
    waypoint_q: list[np.ndarray] = []
    waypoint_run: list[int] = []
    chain: list[Move] = []

    def flush_chain() -> None:
        nonlocal q, clock, run
        if not chain:
            return
        first = chain[0]
        scanning = first.laser
        if scanning:
            run += 1
        qs, ss = [q[None]], [np.zeros(1)]
        ws = [np.array([len(waypoint_q)])]
        if scanning:
            waypoint_q.append(q.copy())
            waypoint_run.append(run)
        s0 = 0.0
        for move in chain:
            spacing = (move.speed or 0.1) / cell.frame_rate
            if move.seconds is not None:  # a time for the move: its speed from its length
                length = float(
                    np.linalg.norm(
                        robot.fk(move.q, move.tool, standoff=cell.standoff)[:3, 3]
                        - robot.fk(qs[-1][-1], move.tool, standoff=cell.standoff)[:3, 3]
                    )
                )
                spacing = max(length / move.seconds, 1e-6) / cell.frame_rate
            samples, s = _line(qs[-1][-1], move, robot, cell, spacing)
            qs.append(samples)
            ss.append(s0 + s)
            s0 += float(s[-1])
            index = len(waypoint_q) if scanning else -1
            ws.append(np.full(len(samples), index))
            if scanning:
                waypoint_q.append(move.q.copy())
                waypoint_run.append(run)
        q_path, s_path = np.vstack(qs), np.concatenate(ss)
        if first.speed is not None:
            speed = first.speed
        else:  # a time for the move: its length over that time
            speed = s0 / max(sum(m.seconds or 0.0 for m in chain), 1e-9)
        timing = motion.time_path(limits.controller(q_path), s_path, speed=speed, limits=limits, min_step=dt)
        wp = np.concatenate(ws)
        out.pop_last()  # the chain's first frame is where the robot stands: scanned now if the laser is on
        out.add(
            q_path, timing.velocity, clock + timing.time, scanning=scanning, run=run,
            waypoint=wp if scanning else None, slowdown=timing.slowdown, limit=timing.limit,
        )  # fmt: skip
        clock = float(clock + timing.time[-1]) + chain[-1].dwell
        q = q_path[-1]
        chain.clear()

    out.add(q[None], np.zeros((1, 6)), np.zeros(1), scanning=False, run=-1)  # the start pose
    joint_chain: list[Move] = []

    def flush_joints() -> None:
        """J moves: one alone jerk-limited from rest to rest (ruckig); a chain of CNT moves
        through its points without stopping (timed within the speed and acceleration limits)."""
        nonlocal q, clock, run
        if not joint_chain:
            return
        first, last = joint_chain[0], joint_chain[-1]
        if first.seconds is not None:
            full = motion.point_to_point(limits.controller(q), limits.controller(last.q), limits, dt)
            fraction = min(1.0, full.duration / max(first.seconds, 1e-9))
        else:
            fraction = float(first.speed or 1.0)
        scaled = dataclasses.replace(limits, speed=limits.speed * fraction)
        if first.laser:
            run += 1
        if len(joint_chain) == 1:
            j0, j1 = limits.controller(q), limits.controller(last.q)
            if not np.allclose(j0, j1, atol=1e-12):
                p2p = motion.point_to_point(j0, j1, scaled, dt)
                joints = np.vstack([limits.joints(p2p.samples), last.q[None]])
                velocity = np.vstack([p2p.velocities, np.zeros((1, 6))])
                out.add(
                    joints, velocity, clock + np.append(p2p.times, p2p.duration), scanning=last.laser, run=run
                )
                clock += p2p.duration
        else:  # the joint-space polyline, sampled about a frame period apart at full speed
            corners = limits.controller(np.vstack([q, *(m.q for m in joint_chain)]))
            pieces = [corners[:1]]
            for a, b in itertools.pairwise(corners):
                steps = max(1, math.ceil(float(np.max(np.abs(b - a) / scaled.speed)) / dt))
                pieces.append(a + np.outer(np.arange(1, steps + 1) / steps, b - a))
            path = np.vstack(pieces)
            s = np.concatenate(
                [[0.0], np.cumsum(np.max(np.abs(np.diff(path, axis=0)) / scaled.speed, axis=1))]
            )
            timing = motion.time_path(path, s, speed=1.0, limits=scaled, min_step=dt)
            joints = limits.joints(path[1:])
            joints[-1] = last.q
            out.add(joints, timing.velocity[1:], clock + timing.time[1:], scanning=last.laser, run=run)
            clock += float(timing.time[-1])
        clock += last.dwell
        q = last.q
        joint_chain.clear()

    for move in program.moves:
        if move.kind == "L":
            flush_joints()
            if chain and (
                chain[-1].fine or chain[-1].laser != move.laser or chain[-1].tool != move.tool
                or chain[-1].speed != move.speed or chain[-1].seconds is not None or move.seconds is not None
                or chain[-1].dwell > 0
            ):  # fmt: skip
                flush_chain()
            chain.append(move)
            continue
        flush_chain()
        if joint_chain and (
            joint_chain[-1].fine or joint_chain[-1].laser != move.laser or joint_chain[-1].speed != move.speed
            or joint_chain[-1].seconds is not None or move.seconds is not None or joint_chain[-1].dwell > 0
        ):  # fmt: skip
            flush_joints()
        joint_chain.append(move)
    flush_joints()
    flush_chain()
    columns = [np.concatenate(c) for c in out.columns()]
    q_all = columns[0]
    beam = robot.fk(q_all, "beam", standoff=cell.standoff)
    trajectory = Trajectory(
        q_all, columns[1], columns[2], columns[3], columns[4].astype(int), columns[5].astype(bool),
        columns[6].astype(int), columns[7].astype(int), beam, np.zeros(len(q_all), np.int8),
    )  # fmt: skip
    joints = np.array(waypoint_q).reshape(-1, 6)
    return Drive(trajectory, _waypoints(joints, np.array(waypoint_run, dtype=int), robot, cell), joints)


def _drive_frames(program: RobotProgram, *, robot: Robot, cell: Cell) -> Drive:
    assert program.times is not None and program.joints is not None and program.laser is not None
    q, t, laser = program.joints, program.times, program.laser
    j = robot.limits.controller(q)
    qd = np.gradient(j, t, axis=0) if len(t) > 1 else np.zeros_like(j)
    run = np.where(laser, np.cumsum(laser & ~np.concatenate([[False], laser[:-1]])) - 1, -1)
    waypoint = np.where(laser, np.cumsum(laser) - 1, -1)
    beam = robot.fk(q, "beam", standoff=cell.standoff)
    n = len(t)
    trajectory = Trajectory(
        q, qd, t, np.zeros(n), np.full(n, -1), laser, run, waypoint, beam, np.zeros(n, np.int8)
    )
    return Drive(trajectory, _waypoints(q[laser], run[laser], robot, cell), q[laser])


def _waypoints(joints: np.ndarray, run: np.ndarray, robot: Robot, cell: Cell) -> Waypoints:
    beam = robot.fk(joints, "beam", standoff=cell.standoff).reshape(-1, 4, 4)
    return Waypoints(beam[:, :3, 3], -beam[:, :3, 2], beam[:, :3, 1], run)


def waypoint_plan(waypoints: Waypoints, surface: Surface) -> WaypointPlan:
    """The program's waypoints as a plan: each reached with the tilt between the scanner's axis
    and the part's normal at the nearest surface point (TILTED beyond 0.5 degrees)."""
    n = len(waypoints)
    if n:
        _, normals = surface.on_surface(waypoints.points, waypoints.normals)
        tilt = np.arccos(np.clip(np.sum(normals * waypoints.normals, axis=1), -1.0, 1.0))
    else:
        tilt = np.zeros(0)
    orientations = Orientations(tilt=tilt, tilt_direction=np.zeros(n), roll=np.zeros(n))
    status = np.where(tilt > np.radians(0.5), WaypointStatus.TILTED, WaypointStatus.REACHED)
    empty = np.full(n, "", dtype=object).astype(str)
    return WaypointPlan(orientations, np.arange(n), status, empty, empty)
