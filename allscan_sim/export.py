"""Programs out of a simulated run: the FANUC ASCII program (``.LS``, long ones split into
sub-programs CALLed from a main one), and the plain joints as CSV and JSON.

The input is what the robot did (:class:`Motion`: every frame's joints, time and laser, from a
``Trajectory`` or a run's ``joints.csv``). Every scanned frame becomes a ``P[]`` of an ``L`` move
at the path speed (``CNTn``; ``FINE`` at the end of a pass), the laser switched by a digital
output before and after each pass; a link between passes becomes ``J P[] xx% FINE`` moves
to its stops (where the simulated link rests: retract, travel, approach) and ``J P[] xx% CNTn``
through as many more of its frames as keep the joint-interpolated path within
``link_tolerance`` of it.
Positions are joint ``P[]`` in the controller's convention (a FANUC J3 coupled), in degrees.
What differs between controller generations (the ``/ATTR`` fields, name lengths, program size)
is a controller file ``models/controllers/<name>.toml``.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.resources
import io
import json
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from . import fanuc_ls
from .errors import AllscanError
from .planning import Trajectory
from .robot import Robot

DEFAULT_CONTROLLER = "r30ib"
STOP_GAP = 1e-3  # a frame less than (1 - STOP_GAP) frame periods after the last is a stop
CONTROLLER_KEYS: dict[str, tuple[type, float, float]] = {  # key: (type, low, high)
    "max_name_length": (int, 1, 36),
    "max_lines": (int, 10, 100_000),
    "decimals": (int, 3, 9),
    "joint_speed_percent": (float, 1, 100),
    "cnt": (int, 0, 100),
    "uframe": (int, 0, 61),
    "utool": (int, 0, 29),
    "laser_output": (int, 1, 100_000),
    "link_tolerance_deg": (float, 0.001, 10),
}


class ExportError(AllscanError):
    """An export cannot be made as asked (a bad name, controller file or option)."""


def controllers_dir() -> Path:
    return Path(str(importlib.resources.files("allscan_sim.models"))) / "controllers"


def controller_presets() -> tuple[str, ...]:
    """The shipped controller generations (``models/controllers/*.toml``)."""
    return tuple(sorted(p.stem for p in controllers_dir().glob("*.toml")))


@dataclass(frozen=True)
class Controller:
    """A controller generation's program conventions: the ``/ATTR`` lines (``{comment}``,
    ``{line_count}``, ``{date}``, ``{time}`` filled in), the longest program name, instructions per
    program before splitting, decimals of the joint values, the J speed (%), the CNT of L moves,
    UFRAME/UTOOL numbers, the laser's digital output, the link tolerance (deg)."""

    name: str
    label: str
    attributes: tuple[str, ...]
    max_name_length: int = 36
    max_lines: int = 2000
    decimals: int = 6
    joint_speed_percent: float = 100.0
    cnt: int = 100
    uframe: int = 0
    utool: int = 1
    laser_output: int = 1
    link_tolerance_deg: float = 0.5


def load_controller(name: str = DEFAULT_CONTROLLER, overrides: Mapping[str, Any] | None = None) -> Controller:
    """The controller of a shipped preset ``name`` or of a controller file (a path ending in
    .toml), with ``overrides`` (keys of :data:`CONTROLLER_KEYS`; None values are ignored)."""
    path = Path(name) if name.endswith(".toml") else controllers_dir() / f"{name}.toml"
    if not name.endswith(".toml") and name not in controller_presets():
        raise ExportError(
            f"--controller: unknown controller {name!r}; valid: {', '.join(controller_presets())} "
            "or a .toml file"
        )
    try:
        document = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ExportError(f"--controller: controller file not found: {path}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ExportError(f"--controller: cannot read {path}: {exc}") from exc
    values = {**document, **{k: v for k, v in (overrides or {}).items() if v is not None}}
    attributes = values.pop("attributes", None)
    if not isinstance(attributes, list) or not all(isinstance(a, str) for a in attributes):
        raise ExportError(f"{path}: attributes: expected a list of /ATTR lines (strings)")
    label = values.pop("label", path.stem)
    for key, value in values.items():
        if key not in CONTROLLER_KEYS:
            raise ExportError(
                f"{path}: unknown key {key!r}; valid: attributes, label, {', '.join(CONTROLLER_KEYS)}"
            )
        kind, low, high = CONTROLLER_KEYS[key]
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not number or (kind is int and not float(value).is_integer()) or not low <= value <= high:
            raise ExportError(f"{key}: expected {kind.__name__} in [{low:g}, {high:g}], got {value!r}")
        values[key] = kind(value)
    try:
        for line in attributes:
            line.format(comment="", line_count=0, date="", time="")
    except (KeyError, IndexError, ValueError) as exc:
        raise ExportError(
            f"{path}: attributes: unknown placeholder {exc} "
            "(use {comment}, {line_count}, {date}, {time})"
        ) from None
    return Controller(name=path.stem, label=str(label), attributes=tuple(attributes), **values)


@dataclass(frozen=True)
class Motion:
    """What the robot did, frame by frame (F,): joints (F, 6) rad, time (s), laser on; the pose
    it started from (6,), the path speed (m/s) and the frame period (s)."""

    q: np.ndarray
    time: np.ndarray
    scanning: np.ndarray
    start: np.ndarray
    speed: float
    period: float

    @classmethod
    def of(cls, trajectory: Trajectory, robot: Robot, *, speed: float, frame_rate: float) -> Motion:
        """The frames of a planned trajectory (left-out frames dropped)."""
        keep = trajectory.reachable
        return cls(
            trajectory.q[keep],
            trajectory.time[keep],
            trajectory.scanning[keep],
            robot.start,
            speed,
            1 / frame_rate,
        )


def read_joints_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joints (F, 6) rad, time (F,) s, scanning (F,)) of a run's ``joints.csv`` (frames with
    joints only)."""
    try:
        rows = list(csv.DictReader(io.StringIO(Path(path).read_text())))
    except FileNotFoundError:
        raise ExportError(f"{path}: not found (is the folder an `allscan run --out` folder?)") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ExportError(f"{path}: cannot read it: {exc}") from exc
    names = ["time_s", "scanning", *(f"q{i}_deg" for i in range(1, 7))]
    if rows and not all(n in rows[0] for n in names):
        raise ExportError(f"{path}: expected the columns {', '.join(names)}")
    q, t, scanning = [], [], []
    for number, row in enumerate(rows, start=2):
        if not row["q1_deg"]:
            continue  # a frame left out
        try:
            q.append([float(row[f"q{i}_deg"]) for i in range(1, 7)])
            t.append(float(row["time_s"]))
            scanning.append(row["scanning"] == "1")
        except (TypeError, ValueError):
            raise ExportError(f"{path}:{number}: not a number") from None
    if not q:
        raise ExportError(f"{path}: no frames with joints")
    return np.radians(np.array(q)), np.array(t), np.array(scanning)


# -- the program's points ---------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    """A point of the program: a frame's joints (6,) rad, reached by ``kind`` J or L, ``fine``
    (stopping there: a J move to a stop of the link, an L move at a pass end), in pass
    ``pass_index`` (-1: a link); ``laser_on``: the laser is switched on here (a pass starts),
    ``laser_off``: off after it."""

    q: np.ndarray
    kind: str
    fine: bool
    pass_index: int
    laser_on: bool = False
    laser_off: bool = False


def _simplified(j: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the rows of ``j`` (n, 6) to keep (first and last included) so that the straight
    lines between kept rows pass within ``tolerance`` (rad, Euclidean) of every row (Douglas-Peucker)."""
    keep = np.zeros(len(j), bool)
    keep[[0, -1]] = True
    stack = [(0, len(j) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        d = j[b] - j[a]
        rows = j[a + 1 : b] - j[a]
        t = np.clip(rows @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        far = np.linalg.norm(rows - t[:, None] * d, axis=1)
        k = int(np.argmax(far))
        if far[k] > tolerance:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return np.flatnonzero(keep)


def points(motion: Motion, robot: Robot, *, link_tolerance: float) -> list[Point]:
    """The program's points (see the module docstring); the first is the start pose."""
    q, t, scanning = motion.q, motion.time, motion.scanning
    j = robot.limits.controller(q)
    out = [Point(motion.start, "J", True, -1)]
    starts = np.flatnonzero(scanning & ~np.concatenate([[False], scanning[:-1]]))
    ends = np.flatnonzero(scanning & ~np.concatenate([scanning[1:], [False]]))
    previous = -1  # the last frame in the program (-1: the start pose)
    gaps = np.diff(t, prepend=-np.inf)
    stop = gaps < motion.period * (1 - STOP_GAP)
    bounds = [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)] + [(len(q), len(q))]
    for k, (a, b) in enumerate(bounds):
        link = np.arange(previous + 1, min(a + 1, len(q)))  # link frames and the pass start
        if len(link):
            path = np.vstack(
                [robot.limits.controller(motion.start)[None] if previous < 0 else j[previous][None], j[link]]
            )
            stops = set(np.flatnonzero(stop[link]).tolist()) | {len(link) - 1}
            kept = set((_simplified(path, link_tolerance)[1:] - 1).tolist()) | stops
            out += [Point(q[link[i]], "J", i in stops, -1) for i in sorted(kept)]
        if a >= len(q):
            break
        out[-1] = dataclasses.replace(out[-1], laser_on=True, pass_index=k)
        out += [Point(q[i], "L", bool(i == b), k) for i in range(a + 1, b + 1)]
        out[-1] = dataclasses.replace(out[-1], laser_off=True, fine=True)
        previous = b
    return out


# -- FANUC programs ---------------------------------------------------------------------------
def _check_name(name: str, controller: Controller, *, suffix: str = "") -> str:
    full = name.upper() + suffix
    if not fanuc_ls.NAME.match(full):
        raise ExportError(f"--name: {name!r} cannot name a FANUC program (a letter, then letters, digits, _)")
    if len(full) > controller.max_name_length:
        raise ExportError(
            f"--name: {full!r} is longer than the {controller.max_name_length} characters of a "
            f"{controller.label} program name"
        )
    return full


def fanuc_programs(
    pts: list[Point],
    robot: Robot,
    controller: Controller,
    *,
    name: str,
    speed: float,
    comment: str = "",
    when: datetime | None = None,
    tool_comment: str = "",
) -> dict[str, str]:
    """The ``.LS`` files (file name -> text) of the program's points: one program ``name``, or a
    main one CALLing ``name_01``, ``name_02`` ... of at most ``max_lines`` instructions each."""
    when = when or datetime(2000, 1, 1)
    main = _check_name(name, controller)
    speed_mm_s = round(speed * 1e3, 3)
    header: list[fanuc_ls.Instruction] = [fanuc_ls.Remark(f"allscan_sim {comment}"[:32].rstrip())]
    if tool_comment:
        header.append(fanuc_ls.Remark(tool_comment[:32]))
    header += [fanuc_ls.SetFrame("uframe", controller.uframe), fanuc_ls.SetFrame("utool", controller.utool)]
    laser = controller.laser_output
    units: list[list[tuple[fanuc_ls.Instruction, np.ndarray | None]]] = []
    unit: list[tuple[fanuc_ls.Instruction, np.ndarray | None]] = []
    passes = max((p.pass_index for p in pts), default=-1) + 1
    for point in pts:
        if point.kind == "J" and unit and any(isinstance(i, fanuc_ls.Output) and not i.on for i, _ in unit):
            units.append(unit)
            unit = []
        if point.kind == "J":
            cnt = None if point.fine else controller.cnt
            unit.append((fanuc_ls.Motion("J", 0, controller.joint_speed_percent, "%", cnt), point.q))
        else:
            cnt = None if point.fine else controller.cnt
            unit.append((fanuc_ls.Motion("L", 0, speed_mm_s, "mm/sec", cnt), point.q))
        if point.laser_on:
            unit.append((fanuc_ls.Remark(f"pass {point.pass_index + 1} of {passes}"), None))
            unit.append((fanuc_ls.Output(laser, True), None))
        if point.laser_off:
            unit.append((fanuc_ls.Output(laser, False), None))
    if unit:
        units.append(unit)
    capacity = controller.max_lines - len(header)
    bodies: list[list[tuple[fanuc_ls.Instruction, np.ndarray | None]]] = [[]]
    for unit in units:
        if bodies[-1] and len(bodies[-1]) + len(unit) > capacity:
            bodies.append([])
        while len(unit) > capacity:  # a pass longer than a program: split inside it
            room = capacity - len(bodies[-1])
            bodies[-1] += unit[:room]
            unit = unit[room:]
            bodies.append([])
        bodies[-1] += unit
    files: dict[str, str] = {}
    if len(bodies) == 1:
        files[f"{main}.LS"] = _program(main, header, bodies[0], robot, controller, comment, when)
        return files
    calls: list[fanuc_ls.Instruction] = []
    for k, body in enumerate(bodies, start=1):
        sub = _check_name(name, controller, suffix=f"_{k:02d}")
        files[f"{sub}.LS"] = _program(
            sub, header, body, robot, controller, f"{comment} {k}/{len(bodies)}", when
        )
        calls.append(fanuc_ls.Call(sub))
    files = {f"{main}.LS": _program(main, header, calls, robot, controller, comment, when), **files}
    return files


def _program(
    name: str,
    header: list[fanuc_ls.Instruction],
    body: list,
    robot: Robot,
    controller: Controller,
    comment: str,
    when: datetime,
) -> str:
    instructions = list(header)
    positions: dict[int, fanuc_ls.Position] = {}
    for item in body:
        instruction, q = item if isinstance(item, tuple) else (item, None)
        if q is not None:
            index = len(positions) + 1
            joints = tuple(float(v) for v in np.degrees(robot.limits.controller(q)))
            positions[index] = fanuc_ls.Position(
                index, controller.uframe, controller.utool, joints_deg=joints
            )
            instruction = dataclasses.replace(instruction, target=index)
        instructions.append(instruction)
    attributes = tuple(
        a.format(
            comment=comment[:16].replace('"', "'"), line_count=len(instructions),
            date=when.strftime("%y-%m-%d"), time=when.strftime("%H:%M:%S"),
        )
        for a in controller.attributes
    )  # fmt: skip
    program = fanuc_ls.Program(name, tuple(instructions), positions, attributes)
    return fanuc_ls.render(program, decimals=controller.decimals)


# -- plain joints -----------------------------------------------------------------------------
def joints_csv(motion: Motion, robot: Robot) -> str:
    """One row per frame: time_s, j1_deg .. j6_deg (the controller's convention), laser 0/1."""
    j = np.degrees(robot.limits.controller(motion.q))
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["time_s", *(f"j{i}_deg" for i in range(1, 7)), "laser"])
    for t, row, on in zip(motion.time, j, motion.scanning, strict=True):
        writer.writerow([f"{t:.6f}", *(f"{v:.6f}" for v in row), int(on)])
    return buffer.getvalue()


def joints_json(motion: Motion, robot: Robot, pts: list[Point], *, name: str) -> str:
    """The frames and the program's points as JSON (degrees, controller convention)."""
    convention = "controller joint angles" + (
        " (J3 coupled: J3 = q3 + coupling * q2)" if robot.limits.coupling else ""
    )

    def deg(q: np.ndarray) -> list[float]:
        return [round(float(v), 6) for v in np.degrees(robot.limits.controller(q))]

    document = {
        "format": "allscan_sim joints",
        "name": name,
        "robot": robot.name,
        "convention": convention,
        "coupling": robot.limits.coupling,
        "units": {"time": "s", "joints": "deg", "speed": "mm/s"},
        "speed_mm_s": round(motion.speed * 1e3, 6),
        "frame_period_s": motion.period,
        "start_deg": deg(motion.start),
        "frames": {
            "time_s": [round(float(t), 6) for t in motion.time],
            "joints_deg": [deg(q) for q in motion.q],
            "laser": [bool(s) for s in motion.scanning],
        },
        "points": [
            {
                "motion": p.kind,
                "fine": bool(p.fine),
                "pass": int(p.pass_index),
                "laser_on": bool(p.laser_on),
                "laser_off": bool(p.laser_off),
                "joints_deg": deg(p.q),
            }
            for p in pts
        ],
    }
    return json.dumps(document, indent=1, allow_nan=False) + "\n"


def check_name(name: str) -> str:
    """``name`` if it can name the export's files (letters, digits, '_', starting with a letter)."""
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise ExportError(f"--name: {name!r} cannot name a program (a letter, then letters, digits, _)")
    return name


def tool_comment(robot: Robot, standoff: float) -> str:
    """A remark giving the scanner's beam frame on the flange: 'UT beam X.. Y.. Z..' in mm."""
    flange_from_beam = robot.mount @ np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, standoff], [0, 0, 0, 1.0]]
    )
    x, y, z = (flange_from_beam[:3, 3] * 1e3).round(1)
    return f"UT beam X{x:g} Y{y:g} Z{z:g}mm"


FORMATS = ("fanuc", "csv", "json")


def program_files(
    motion: Motion,
    robot: Robot,
    controller: Controller,
    *,
    name: str,
    formats: tuple[str, ...] = FORMATS,
    comment: str = "",
    standoff: float,
    when: datetime | None = None,
) -> dict[str, str]:
    """Every file of an export (file name -> text): ``name``.LS (and its sub-programs) for
    "fanuc", ``name``.csv for "csv", ``name``.json for "json"."""
    check_name(name)
    pts = points(motion, robot, link_tolerance=np.radians(controller.link_tolerance_deg))
    files: dict[str, str] = {}
    if "fanuc" in formats:
        files |= fanuc_programs(
            pts, robot, controller, name=name, speed=motion.speed, comment=comment, when=when,
            tool_comment=tool_comment(robot, standoff),
        )  # fmt: skip
    if "csv" in formats:
        files[f"{name}.csv"] = joints_csv(motion, robot)
    if "json" in formats:
        files[f"{name}.json"] = joints_json(motion, robot, pts, name=name)
    return files


def default_name(scenario: str) -> str:
    """A program name from a scenario's name: capitals, '_' for other characters, 'P' first if
    it does not start with a letter (``mesh-hub`` -> ``MESH_HUB``)."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", scenario).upper() or "SCAN"
    return name if name[0].isalpha() else f"P{name}"
