"""The FANUC ASCII program format: reading real controller files, refusing what cannot be
simulated with the file and line, writing it back; the parser fuzzed for a bounded time."""

from __future__ import annotations

import random
import time

import pytest

from allscan_sim import fanuc_ls
from allscan_sim.errors import ProgramError

# Written the way controllers and their offline tools write them: tabs, CRLF line ends, a
# labelled position, a comment, a line commented out, a second motion group, ".5"-style numbers.
CONTROLLER_FILE = (
    '/PROG  PICK\r\n/ATTR\r\nOWNER\t\t= MNEDITOR;\r\nCOMMENT\t\t= "";\r\nTCD:  STACK_SIZE\t= 0,\r\n'
    "      PAUSE_REQUEST\t= 0;\r\nDEFAULT_GROUP\t= 1,1,*,*,*;\r\n/MN\r\n"
    "   1:  UFRAME_NUM=0 ;\r\n   2:  UTOOL_NUM=1 ;\r\n   3:  ! approach ;\r\n   4:   ;\r\n"
    '   5:J P[1:"home"] 100% FINE    ;\r\n   6:  //L P[3] 100mm/sec FINE ;\r\n'
    "   7:L P[2] 500mm/sec CNT100 ACC80   ;\r\n   8:  DO[101]=ON ;\r\n   9:  WAIT .50(sec) ;\r\n"
    "  10:L P[3] 20cm/min FINE ;\r\n  11:J P[2] 2.5sec CNT50 ;\r\n  12:  CALL OTHER ;\r\n"
    '/POS\r\nP[1:"home"]{\r\n   GP1:\r\n\tUF : 0, UT : 1,\t\r\n'
    "\tJ1=     0.000 deg,\tJ2=    20.000 deg,\tJ3=   -30.000 deg,\r\n"
    "\tJ4=     0.000 deg,\tJ5=   -20.000 deg,\tJ6=    10.000 deg\r\n"
    "   GP2:\r\n\tUF : 0, UT : 1,\r\n\tJ1=     0.000 deg\r\n};\r\n"
    "P[2]{\r\n   GP1:\r\n\tUF : 0, UT : 1,\t\tCONFIG : 'N U T, 0, 0, 0',\r\n"
    "\tX =  1349.372  mm,\tY =     0.000  mm,\tZ =      .094  mm,\r\n"
    "\tW =   180.000 deg,\tP =   -86.371 deg,\tR =     0.000 deg\r\n};\r\n"
    "P[3]{\r\n   GP1:\r\n\tUF : 0, UT : 1,\t\tCONFIG : 'F D B, 1, 0, -1',\r\n"
    "\tX =  1000.000  mm,\tY =   -20.000  mm,\tZ =   500.000  mm,\r\n"
    "\tW =  -180.000 deg,\tP =   -14.270 deg,\tR =    24.883 deg\r\n};\r\n/END\r\n"
)


def test_a_controller_file_is_read():
    program = fanuc_ls.parse(CONTROLLER_FILE, source="PICK.LS")
    assert program.name == "PICK"
    kinds = [type(i).__name__ for i in program.instructions]
    assert kinds == [
        "SetFrame",
        "SetFrame",
        "Remark",
        "Motion",
        "Motion",
        "Output",
        "Wait",
        "Motion",
        "Motion",
        "Call",
    ]
    j, l2, l3, j2 = program.motions()
    assert (j.kind, j.target, j.speed, j.unit, j.cnt, j.line) == ("J", 1, 100.0, "%", None, 13)
    assert (l2.kind, l2.target, l2.speed, l2.unit, l2.cnt, l2.line) == ("L", 2, 500.0, "mm/sec", 100, 15)
    assert (l3.speed, l3.unit, l3.cnt) == (20.0, "cm/min", None)
    assert (j2.speed, j2.unit, j2.cnt) == (2.5, "sec", 50)
    assert program.instructions[6] == fanuc_ls.Wait(0.5, 17)
    home, cartesian, flipped = (program.positions[k] for k in (1, 2, 3))
    assert home.label == "home" and home.joints_deg == (0.0, 20.0, -30.0, 0.0, -20.0, 10.0)
    assert cartesian.pose == (1349.372, 0.0, 0.094, 180.0, -86.371, 0.0) and cartesian.config == "N U T"
    assert (flipped.config, flipped.turns) == ("F D B", (1, 0, -1))
    notes = " ".join(program.notes)
    assert "GP2 ignored" in notes and "ACC80 ignored" in notes


def test_render_then_parse_gives_the_program_back():
    program = fanuc_ls.parse(CONTROLLER_FILE, source="PICK.LS")
    again = fanuc_ls.parse(fanuc_ls.render(program), source="again.LS")
    strip = [type(i)(**{**i.__dict__, "line": 0}) for i in program.instructions]
    assert [type(i)(**{**i.__dict__, "line": 0}) for i in again.instructions] == strip
    for index, position in program.positions.items():
        assert again.positions[index].joints_deg == position.joints_deg
        assert again.positions[index].pose == position.pose
        assert (again.positions[index].config, again.positions[index].turns) == (
            position.config,
            position.turns,
        )


def _with_line(instruction: str) -> str:
    """CONTROLLER_FILE with ``instruction`` as /MN line 4 (file line 12)."""
    return CONTROLLER_FILE.replace("   4:   ;", f"   4:  {instruction} ;")


@pytest.mark.parametrize(
    ("instruction", "named"),
    [
        ("C P[2] \r\n    :  P[3] 100mm/sec FINE", "circular motion C"),
        ("A P[2] 100mm/sec CNT100", "circular arc motion A"),
        ("JMP LBL[1]", "'JMP'"),
        ("LBL[1]", "'LBL'"),
        ("IF R[1]=1,JMP LBL[2]", "'IF'"),
        ("R[1]=R[1]+1", "'R'"),
        ("L PR[1] 100mm/sec FINE", "PR\\[\\] or registers"),
        ("J P[1] 100% FINE Offset,PR[1]", "option 'Offset,PR\\[1\\]'"),
        ("J P[1] 100% FINE Tool_Offset", "option 'Tool_Offset'"),
        ("L P[2] R[5]mm/sec FINE", "unsupported speed"),
        ("L P[2] 100deg/sec FINE", "unsupported speed unit 'deg/sec'"),
        ("J P[1] 100mm/sec FINE", "a J move cannot have a speed in mm/sec"),
        ("J P[1] 100% CNT101", "termination 'CNT101'"),
        ("DO[1]=PULSE,0.5sec", "DO\\[1\\]=PULSE"),
        ("WAIT DI[1]=ON", "'WAIT'"),
        ("RUN TASK2", "'RUN'"),
        ("UTOOL_NUM=R[1]", "UTOOL_NUM=R\\[1\\]"),
    ],
)
def test_unsupported_instructions_are_named_with_their_line(instruction, named):
    with pytest.raises(ProgramError, match=rf"^PICK\.LS:12: .*{named}") as caught:
        fanuc_ls.parse(_with_line(instruction), source="PICK.LS")
    assert caught.value.line == 12


@pytest.mark.parametrize(
    ("text", "old", "line", "message"),
    [
        ("speed 0", "L P[2] 500mm/sec", 15, "speed 0mm/sec: must be above 0"),
        ("percent 0", 'J P[1:"home"] 100%', 13, "speed 0%: must be above 0"),
        ("missing /POS entry", "L P[3] 20cm/min", 18, "P\\[9\\] has no position"),
        ("uninitialised", "Z =      .094", 31, "Z is not recorded"),
        ("bad config", "'N U T, 0, 0, 0'", 31, "CONFIG 'X U T, 0, 0, 0'"),
    ],
)
def test_bad_values_name_the_line(text, old, line, message):
    new = {
        "speed 0": "L P[2] 0mm/sec",
        "percent 0": 'J P[1:"home"] 0%',
        "missing /POS entry": "L P[9] 20cm/min",
        "uninitialised": "Z = ********  ",
        "bad config": "'X U T, 0, 0, 0'",
    }[text]
    with pytest.raises(ProgramError, match=rf"^PICK\.LS:{line}: .*{message}"):
        fanuc_ls.parse(CONTROLLER_FILE.replace(old, new, 1), source="PICK.LS")


def test_a_program_without_pos_says_so():
    text = "/PROG  A\n/MN\n   1:J P[1] 100% FINE ;\n/END\n"
    with pytest.raises(
        ProgramError, match=r"^A\.LS:3: P\[1\] has no position \(the program has no /POS section\)"
    ):
        fanuc_ls.parse(text, source="A.LS")


def test_not_a_program():
    with pytest.raises(ProgramError, match=r"^x\.LS:1: not a FANUC ASCII program"):
        fanuc_ls.parse("hello\n", source="x.LS")


ALPHABET = list("PJLC[]{}:;=,.'\"!/ -+0123456789eE%\t\r\nXYZWPRUFTGDOCNTFINEmmdegsc*")


def _mutate(text: str, rng: random.Random) -> str:
    chars = list(text)
    for _ in range(rng.randint(1, 8)):
        op = rng.random()
        if op < 0.35 and chars:
            del chars[rng.randrange(len(chars))]
        elif op < 0.7:
            chars.insert(rng.randrange(len(chars) + 1), rng.choice(ALPHABET))
        elif op < 0.85:
            lines = "".join(chars).split("\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
            chars = list("\n".join(lines))
        else:
            lines = "".join(chars).split("\n")
            i = rng.randrange(len(lines))
            lines.insert(i, lines[rng.randrange(len(lines))])
            chars = list("\n".join(lines))
    return "".join(chars)


def test_fuzzed_programs_raise_only_the_parsers_error_with_a_line():
    """Seeded random edits of a controller file for a bounded time (3 s): each parses or raises
    ProgramError "file:line: ..." with the line inside the file; nothing else escapes."""
    rng = random.Random(16)
    deadline, tried, refused = time.perf_counter() + 3.0, 0, 0
    while time.perf_counter() < deadline:
        text = _mutate(CONTROLLER_FILE, rng)
        tried += 1
        try:
            fanuc_ls.parse(text, source="F.LS")
        except ProgramError as exc:
            refused += 1
            lines = len(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"))
            assert 1 <= exc.line <= lines, (exc, text)
            assert str(exc).startswith(f"F.LS:{exc.line}: "), exc
            assert "\n" not in str(exc)
    assert tried > 1000 and 0 < refused < tried
