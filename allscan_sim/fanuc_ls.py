"""FANUC ASCII teach-pendant programs (``.LS``): the text, read and written.

A program has sections ``/PROG name``, ``/ATTR`` (header fields), optionally ``/APPL``, ``/MN``
(numbered instructions ``   6:J P[1] 100% FINE ;``), ``/POS`` (one entry per position
``P[n]`` or ``P[n:"label"]``, group ``GP1`` with ``UF``/``UT`` and either joint angles
``J1= ... deg`` in the controller's convention or a Cartesian pose ``X/Y/Z`` mm, ``W/P/R`` deg
with a ``CONFIG`` string) and ``/END``.

:func:`parse` reads what real controller files hold (tabs, CRLF, labelled positions, comment
lines ``!``, blank and ``//`` lines, extra motion groups such as ``GP2``, which it ignores with a
note) and refuses everything it cannot simulate with a :class:`ProgramError` naming the file,
the line and the instruction. :func:`render` writes a :class:`Program` back as text. Units stay
those of the file here (mm, deg, the written speed unit); ``program`` converts them to SI.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Literal

from .errors import ProgramError

SPEED_UNITS = ("%", "mm/sec", "cm/min", "sec")
Kind = Literal["J", "L"]
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


# -- the program as data ----------------------------------------------------------------------
@dataclass(frozen=True)
class Position:
    """A /POS entry of group 1: ``joints_deg`` (J1..J6, controller convention) or ``pose``
    (X, Y, Z mm, W, P, R deg) with ``config`` (e.g. "N U T") and ``turns`` (J1, J4, J6); the
    user frame and tool it was recorded with; ``line``: where its entry starts in the file."""

    index: int
    uframe: int
    utool: int
    joints_deg: tuple[float, ...] | None = None
    pose: tuple[float, ...] | None = None
    config: str = ""
    turns: tuple[int, int, int] = (0, 0, 0)
    label: str = ""
    line: int = 0


@dataclass(frozen=True)
class Motion:
    """``J``/``L P[target] speed unit CNTn|FINE``: ``cnt`` None is FINE."""

    kind: Kind
    target: int
    speed: float
    unit: str
    cnt: int | None
    line: int = 0


@dataclass(frozen=True)
class SetFrame:
    """``UFRAME_NUM=n`` (``which`` = "uframe") or ``UTOOL_NUM=n`` ("utool")."""

    which: Literal["uframe", "utool"]
    number: int
    line: int = 0


@dataclass(frozen=True)
class Output:
    """``DO[port]=ON|OFF``."""

    port: int
    on: bool
    line: int = 0


@dataclass(frozen=True)
class Call:
    """``CALL name``: a sub-program (``name``.LS next to the caller)."""

    name: str
    line: int = 0


@dataclass(frozen=True)
class Wait:
    """``WAIT x(sec)``: a dwell."""

    seconds: float
    line: int = 0


@dataclass(frozen=True)
class Override:
    """``OVERRIDE=n%``: every later speed scaled by n / 100."""

    percent: float
    line: int = 0


@dataclass(frozen=True)
class Remark:
    """``! text``: a comment line (kept when writing)."""

    text: str
    line: int = 0


Instruction = Motion | SetFrame | Output | Call | Wait | Override | Remark


@dataclass(frozen=True)
class Program:
    """A parsed or generated program: its name, the header fields of /ATTR (raw text lines),
    the instructions of /MN and the /POS entries by index; ``notes``: what was ignored."""

    name: str
    instructions: tuple[Instruction, ...]
    positions: dict[int, Position]
    attributes: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    source: str = ""

    def motions(self) -> list[Motion]:
        return [i for i in self.instructions if isinstance(i, Motion)]


# -- reading ----------------------------------------------------------------------------------
@dataclass
class _State:
    source: str
    notes: list[str] = field(default_factory=list)

    def error(self, line: int, message: str) -> ProgramError:
        return ProgramError(self.source, line, message)


def _number(text: str, state: _State, line: int, what: str) -> float:
    if not re.fullmatch(NUMBER, text) or not math.isfinite(float(text)):
        raise state.error(line, f"{what}: not a finite number: {text!r}")
    return float(text)


def parse(text: str, *, source: str = "program") -> Program:
    """The program of ``.LS`` ``text`` (``source`` names the file in errors).

    Raises :class:`ProgramError` ("file:line: message") on anything it cannot read or would
    simulate wrongly."""
    state = _State(source)
    lines = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").split("\n")
    sections: dict[str, tuple[int, list[tuple[int, str]]]] = {}
    name, current = "", ""
    for number, raw in enumerate(lines, start=1):
        stripped = raw.strip()
        if stripped.startswith("/") and not stripped.startswith("//"):
            head, _, rest = stripped[1:].partition(" ")
            head = head.upper()
            if head not in ("PROG", "ATTR", "APPL", "MN", "POS", "END"):
                raise state.error(
                    number, f"unknown section /{head} (expected /PROG, /ATTR, /APPL, /MN, /POS, /END)"
                )
            if head in sections:
                raise state.error(number, f"section /{head} appears twice")
            if not sections and head != "PROG":
                raise state.error(number, "not a FANUC ASCII program: the first section must be /PROG name")
            sections[head] = (number, [])
            current = head
            if head == "PROG":
                parts = rest.split()
                if not parts:
                    raise state.error(number, "/PROG needs a program name")
                name = parts[0]
                if not NAME.match(name):
                    raise state.error(
                        number, f"invalid program name {name!r} (a letter, then letters, digits, _)"
                    )
            if head == "END":
                break
            continue
        if not current:
            if stripped:
                raise state.error(number, "not a FANUC ASCII program: the first section must be /PROG name")
            continue
        sections[current][1].append((number, raw))
    if "PROG" not in sections:
        raise state.error(max(1, len(lines)), "not a FANUC ASCII program: no /PROG line")
    if "MN" not in sections:
        raise state.error(len(lines), "no /MN section (the program's instructions)")
    if "END" not in sections:
        state.notes.append(f"{source}: no /END line")
    attributes = tuple(raw.rstrip() for _, raw in sections.get("ATTR", (0, []))[1])
    positions = _positions(sections["POS"][1] if "POS" in sections else [], state)
    instructions = _instructions(sections["MN"][1], state)
    for motion in (i for i in instructions if isinstance(i, Motion)):
        if motion.target not in positions:
            where = "the program has no /POS section" if "POS" not in sections else "missing from /POS"
            raise state.error(motion.line, f"P[{motion.target}] has no position ({where})")
    return Program(name, tuple(instructions), positions, attributes, tuple(state.notes), source)


def _statements(body: list[tuple[int, str]], state: _State) -> list[tuple[int, str]]:
    """(line, text) of each /MN statement: ``n:`` lines joined with their ``:`` continuations
    up to the ``;``, the line number stripped."""
    out: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    for number, raw in body:
        stripped = raw.strip()
        if not stripped or stripped.startswith("//"):
            continue
        match = re.match(r"(\d*)\s*:(.*)\Z", stripped)
        if match is None:
            raise state.error(number, f"expected a numbered instruction 'n: ... ;', got {stripped[:40]!r}")
        label, rest = match.groups()
        if label == "":
            if pending is None:
                raise state.error(number, "a continuation line ':' without an instruction before it")
            pending = (pending[0], pending[1] + " " + rest)
        else:
            if pending is not None:
                raise state.error(pending[0], "instruction without its closing ';'")
            pending = (number, rest)
        if pending[1].rstrip().endswith(";"):
            out.append((pending[0], pending[1].rstrip()[:-1].strip()))
            pending = None
    if pending is not None:
        raise state.error(pending[0], "instruction without its closing ';'")
    return out


MOTION = re.compile(
    rf"(?P<kind>[A-Z]+)\s+(?P<target>\S+?)\s+(?P<speed>{NUMBER}|\S+?)\s*(?P<unit>%|mm/sec|cm/min|sec|\S*)"
    rf"\s+(?P<term>FINE|CNT\s*\S*|\S+)(?P<rest>.*)\Z",
    re.IGNORECASE,
)
TARGET = re.compile(r"P\[\s*(\d+)\s*(?::[^\]]*)?\]\Z", re.IGNORECASE)
IGNORED_OPTIONS = re.compile(r"ACC\s*\d+\Z", re.IGNORECASE)


def _instructions(body: list[tuple[int, str]], state: _State) -> list[Instruction]:
    out: list[Instruction] = []
    for line, text in _statements(body, state):
        if not text or text.startswith("//"):
            continue  # a blank line, or a line commented out on the pendant
        if text.startswith("!"):
            out.append(Remark(text[1:].strip(), line))
            continue
        upper = text.upper()
        if re.match(r"[JLC]\s", text) or re.match(r"[A-Z]\s+P(R)?\[", upper):
            out.append(_motion(text, line, state))
            continue
        if m := re.fullmatch(r"(UFRAME_NUM|UTOOL_NUM)\s*=\s*(\S+)", upper):
            if not m.group(2).isdigit():
                raise state.error(
                    line, f"unsupported instruction {m.group(1)}={m.group(2)} (a number is needed)"
                )
            which: Literal["uframe", "utool"] = "uframe" if m.group(1) == "UFRAME_NUM" else "utool"
            out.append(SetFrame(which, int(m.group(2)), line))
            continue
        if m := re.fullmatch(r"DO\[\s*(\d+)\s*(?::[^\]]*)?\]\s*=\s*(\S+)", upper):
            if m.group(2) not in ("ON", "OFF"):
                raise state.error(
                    line, f"unsupported instruction DO[{m.group(1)}]={m.group(2)} (only ON, OFF)"
                )
            out.append(Output(int(m.group(1)), m.group(2) == "ON", line))
            continue
        if m := re.fullmatch(r"CALL\s+([A-Za-z][A-Za-z0-9_]*)", text, re.IGNORECASE):
            out.append(Call(m.group(1).upper(), line))
            continue
        if m := re.fullmatch(rf"WAIT\s*({NUMBER})\s*\(\s*SEC\s*\)", upper):
            out.append(Wait(_number(m.group(1), state, line, "WAIT"), line))
            continue
        if m := re.fullmatch(rf"OVERRIDE\s*=\s*({NUMBER})\s*%", upper):
            percent = _number(m.group(1), state, line, "OVERRIDE")
            if not 0 < percent <= 100:
                raise state.error(line, f"OVERRIDE={m.group(1)}%: must be above 0 and at most 100")
            out.append(Override(percent, line))
            continue
        if re.fullmatch(r"PAYLOAD\[[^\]]*\]", upper):
            state.notes.append(
                f"{state.source}:{line}: {text} ignored (the payload does not change the path)"
            )
            continue
        if upper == "END":
            break
        keyword = re.match(r"[A-Za-z_$]+", text)
        raise state.error(
            line,
            f"unsupported instruction {keyword.group(0) if keyword else text[:20]!r} ({text[:60]}); "
            "supported: J/L P[n] moves, UFRAME_NUM, UTOOL_NUM, DO[n]=ON/OFF, CALL, WAIT t(sec), "
            "OVERRIDE, !comments",
        )
    return out


def _motion(text: str, line: int, state: _State) -> Motion:
    kind = text.split()[0].upper()
    if kind not in ("J", "L"):
        names = {"C": "circular motion C", "A": "circular arc motion A"}
        raise state.error(line, f"unsupported instruction {names.get(kind, kind)!r} (only J and L moves)")
    m = MOTION.fullmatch(text)
    if m is None:
        raise state.error(
            line, f"cannot read the motion {text[:60]!r} (expected '{kind} P[n] speed FINE|CNTn')"
        )
    target = TARGET.fullmatch(m.group("target"))
    if target is None:
        raise state.error(
            line, f"unsupported motion target {m.group('target')!r} (only P[n]; not PR[] or registers)"
        )
    speed_text, unit = m.group("speed"), m.group("unit").lower()
    if not re.fullmatch(NUMBER, speed_text):
        raise state.error(
            line, f"unsupported speed {speed_text + unit!r} (a number with %, mm/sec, cm/min or sec)"
        )
    if unit not in SPEED_UNITS:
        raise state.error(line, f"unsupported speed unit {unit!r}; supported: {', '.join(SPEED_UNITS)}")
    if (kind == "J") != (unit == "%") and unit != "sec":
        raise state.error(
            line,
            f"a {kind} move cannot have a speed in {unit} "
            f"({'%' if kind == 'J' else 'mm/sec, cm/min'} or sec)",
        )
    speed = float(speed_text)
    if not math.isfinite(speed):
        raise state.error(line, f"speed {speed_text}{unit}: not a finite number")
    if not speed > 0:
        raise state.error(line, f"speed {speed_text}{unit}: must be above 0")
    if unit == "%" and speed > 100:
        raise state.error(line, f"speed {speed_text}%: at most 100%")
    term = m.group("term").upper().replace(" ", "")
    if term == "FINE":
        cnt = None
    elif re.fullmatch(r"CNT\d+", term) and int(term[3:]) <= 100:
        cnt = int(term[3:])
    else:
        raise state.error(line, f"unsupported termination {m.group('term')!r} (FINE or CNT0..CNT100)")
    for option in m.group("rest").split():
        if IGNORED_OPTIONS.fullmatch(option):
            state.notes.append(f"{state.source}:{line}: {option} ignored (acceleration override)")
        else:
            raise state.error(line, f"unsupported motion option {option!r}")
    return Motion(kind, int(target.group(1)), speed, unit, cnt, line)  # type: ignore[arg-type]


POS_HEAD = re.compile(r"P\[\s*(\d+)\s*(?::\s*(\"[^\"]*\"|[^\]]*))?\]\s*\{\s*(.*)\Z", re.IGNORECASE)
GROUP = re.compile(r"GP(\d+)\s*:", re.IGNORECASE)
FRAME_FIELD = re.compile(r"\b(UF|UT)\s*:\s*(\S+?)\s*(?:,|$)", re.IGNORECASE)
CONFIG = re.compile(r"CONFIG\s*:\s*'([^']*)'", re.IGNORECASE)
VALUE = re.compile(r"\b([XYZWPR]|J\d+|E\d+)\s*=\s*(\S+)\s*(mm|deg)?", re.IGNORECASE)


def _positions(body: list[tuple[int, str]], state: _State) -> dict[int, Position]:
    out: dict[int, Position] = {}
    entry: list[tuple[int, str]] | None = None
    for number, raw in body:
        stripped = raw.strip()
        if entry is None:
            if not stripped or stripped.startswith("//"):
                continue
            if not POS_HEAD.match(stripped):
                raise state.error(number, f"expected a position 'P[n]{{', got {stripped[:40]!r}")
            entry = []
        entry.append((number, stripped))
        if stripped.endswith("};") or stripped == "}":
            position = _position(entry, state)
            if position.index in out:
                raise state.error(entry[0][0], f"P[{position.index}] is defined twice")
            out[position.index] = position
            entry = None
    if entry is not None:
        raise state.error(entry[0][0], "position without its closing '};'")
    return out


def _position(entry: list[tuple[int, str]], state: _State) -> Position:
    line = entry[0][0]
    head = POS_HEAD.match(entry[0][1])
    assert head is not None
    index, label = int(head.group(1)), (head.group(2) or "").strip().strip('"')
    text = " ".join([head.group(3), *(t for _, t in entry[1:])]).rsplit("}", 1)[0]
    groups = list(GROUP.finditer(text))
    if not groups:
        raise state.error(line, f"P[{index}]: no group GP1")
    bodies = {
        int(g.group(1)): text[g.end() : groups[k + 1].start() if k + 1 < len(groups) else len(text)]
        for k, g in enumerate(groups)
    }
    if 1 not in bodies:
        raise state.error(line, f"P[{index}]: no group GP1")
    for extra in sorted(set(bodies) - {1}):
        state.notes.append(
            f"{state.source}:{line}: P[{index}] group GP{extra} ignored (only the robot, GP1, is simulated)"
        )
    body = bodies[1]
    frames = {k.upper(): v for k, v in FRAME_FIELD.findall(body)}
    for key in ("UF", "UT"):
        if key not in frames:
            raise state.error(line, f"P[{index}]: GP1 has no {key}")
        if not frames[key].isdigit():
            raise state.error(line, f"P[{index}]: {key} : {frames[key]} is not a frame number")
    values: dict[str, tuple[float, str]] = {}
    for key, value, unit in VALUE.findall(body):
        key = key.upper()
        if key in values:
            raise state.error(line, f"P[{index}]: {key} given twice")
        if "*" in value:
            raise state.error(line, f"P[{index}]: {key} is not recorded ({value}); teach the position first")
        values[key] = (_number(value.rstrip(","), state, line, f"P[{index}] {key}"), unit.lower())
    extended = sorted(k for k in values if k.startswith("E"))
    if extended:
        raise state.error(line, f"P[{index}]: extended axes ({', '.join(extended)}) are not simulated")
    joints = [f"J{i}" for i in range(1, 7)]
    cartesian = ["X", "Y", "Z", "W", "P", "R"]
    common = {"uframe": int(frames["UF"]), "utool": int(frames["UT"]), "label": label, "line": line}
    if any(k in values for k in joints):
        missing = [k for k in joints if k not in values]
        if missing or set(values) - set(joints):
            raise state.error(
                line, f"P[{index}]: a joint position needs J1..J6 only (missing: {', '.join(missing) or '-'})"
            )
        if any(values[k][1] not in ("deg", "") for k in joints):
            raise state.error(line, f"P[{index}]: joint values must be in deg")
        return Position(index, joints_deg=tuple(values[k][0] for k in joints), **common)  # type: ignore[arg-type]
    missing = [k for k in cartesian if k not in values]
    if missing:
        raise state.error(
            line, f"P[{index}]: missing {', '.join(missing)} (a Cartesian position needs X Y Z W P R)"
        )
    for key in cartesian:
        expected = "mm" if key in "XYZ" else "deg"
        if values[key][1] not in (expected, ""):
            raise state.error(line, f"P[{index}]: {key} must be in {expected}")
    config = CONFIG.search(body)
    if config is None:
        raise state.error(line, f"P[{index}]: a Cartesian position needs CONFIG : 'N U T, 0, 0, 0'")
    flags, turns = _config(config.group(1), state, line, index)
    return Position(index, pose=tuple(values[k][0] for k in cartesian), config=flags, turns=turns, **common)  # type: ignore[arg-type]


def _config(text: str, state: _State, line: int, index: int) -> tuple[str, tuple[int, int, int]]:
    """("N U T", (t1, t4, t6)) of a CONFIG string like 'N U T, 0, 0, 0' or 'FUT, -1, 0, 1'."""
    parts = [p.strip() for p in text.split(",")]
    letters = parts[0].replace(" ", "").upper()
    if len(letters) != 3 or letters[0] not in "NF" or letters[1] not in "UD" or letters[2] not in "TB":
        raise state.error(line, f"P[{index}]: CONFIG {text!r}: expected flip N|F, elbow U|D, front T|B")
    turns = parts[1:]
    if len(turns) != 3 or not all(re.fullmatch(r"[-+]?\d{1,3}", t) for t in turns):
        raise state.error(line, f"P[{index}]: CONFIG {text!r}: expected three turn numbers (J1, J4, J6)")
    t1, t4, t6 = (int(t) for t in turns)
    return " ".join(letters), (t1, t4, t6)


# -- writing ----------------------------------------------------------------------------------
def render_instruction(instruction: Instruction) -> str:
    """The /MN text of one instruction, after the line number and without the ';'."""
    if isinstance(instruction, Motion):
        speed = f"{instruction.speed:g}{instruction.unit}"
        term = "FINE" if instruction.cnt is None else f"CNT{instruction.cnt}"
        return f"{instruction.kind} P[{instruction.target}] {speed} {term}"
    if isinstance(instruction, SetFrame):
        return f"  {'UFRAME_NUM' if instruction.which == 'uframe' else 'UTOOL_NUM'}={instruction.number}"
    if isinstance(instruction, Output):
        return f"  DO[{instruction.port}]={'ON' if instruction.on else 'OFF'}"
    if isinstance(instruction, Call):
        return f"  CALL {instruction.name}"
    if isinstance(instruction, Wait):
        return f"  WAIT {instruction.seconds:.2f}(sec)"
    if isinstance(instruction, Override):
        return f"  OVERRIDE={instruction.percent:g}%"
    return f"  !{instruction.text}"


def render_position(position: Position, *, decimals: int = 6) -> list[str]:
    """The /POS entry of ``position`` (lines), values with ``decimals`` digits."""
    label = f':"{position.label}"' if position.label else ""
    lines = [f"P[{position.index}{label}]{{", "   GP1:"]
    width = decimals + 6

    def values(names: str | list[str], numbers: tuple[float, ...], unit: str) -> str:
        return ",\t".join(
            f"{n:<2}= {v:{width}.{decimals}f} {unit}" for n, v in zip(names, numbers, strict=True)
        )

    if position.joints_deg is not None:
        lines.append(f"\tUF : {position.uframe}, UT : {position.utool},\t")
        j = position.joints_deg
        lines.append("\t" + values(["J1", "J2", "J3"], j[:3], "deg") + ",")
        lines.append("\t" + values(["J4", "J5", "J6"], j[3:], "deg"))
    else:
        assert position.pose is not None
        t1, t4, t6 = position.turns
        lines.append(
            f"\tUF : {position.uframe}, UT : {position.utool},\t\t"
            f"CONFIG : '{position.config}, {t1}, {t4}, {t6}',"
        )
        lines.append("\t" + values("XYZ", position.pose[:3], " mm") + ",")
        lines.append("\t" + values("WPR", position.pose[3:], "deg"))
    lines.append("};")
    return lines


def render(program: Program, *, decimals: int = 6) -> str:
    """The ``.LS`` text of ``program`` (``attributes``: the /ATTR lines as they are written)."""
    lines = [f"/PROG  {program.name}", "/ATTR", *program.attributes, "/MN"]
    lines += [f"{k:4d}:{render_instruction(i)} ;" for k, i in enumerate(program.instructions, start=1)]
    lines.append("/POS")
    for index in sorted(program.positions):
        lines += render_position(program.positions[index], decimals=decimals)
    lines.append("/END")
    return "\n".join(lines) + "\n"
