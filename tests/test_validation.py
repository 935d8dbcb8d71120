"""Bad input to `allscan`: exit code 2, one line naming the key or file and what is allowed, no
traceback, and no output files. One case each, run through the CLI's entry point in process."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import trimesh
from helpers import BAD, MESH, SCENARIOS

from allscan_sim import robot
from allscan_sim.cli import main


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.err


def assert_clean_failure(code: int, err: str, out_dir: Path, expected: str) -> None:
    """Exit 2, one line ``allscan: error: ...`` matching the regex ``expected``, no traceback,
    no output files."""
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("allscan: error: ")
    assert "Traceback" not in err
    assert re.search(expected, lines[0]), lines[0]
    assert not out_dir.exists() or not any(out_dir.iterdir())


@pytest.mark.parametrize(("text", "message"), BAD, ids=[f"toml{i:02d}" for i in range(len(BAD))])
def test_bad_scenario_values(text, message, tmp_path, capsys):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(text)
    out = tmp_path / "out"
    code, err = run_cli(["run", str(scenario), "--out", str(out)], capsys)
    assert_clean_failure(code, err, out, message.replace("scenario: TOML", "bad.toml: TOML"))


def mesh_scenario(tmp_path: Path, mesh_name: str, unit: str = "mm") -> Path:
    scenario = tmp_path / "mesh.toml"
    scenario.write_text(MESH.replace('path = "parts/hub.stl"', f'path = "{mesh_name}"\nunit = "{unit}"'))
    return scenario


def write_open_mesh(path: Path) -> None:
    box = trimesh.creation.box(extents=(200.0, 200.0, 100.0))
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(path)


def write(path: Path, content: bytes | str) -> Path:
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def case_mesh_missing(d: Path) -> list[str]:
    return ["run", str(mesh_scenario(d, "missing.stl"))]


def case_mesh_empty(d: Path) -> list[str]:
    write(d / "empty.stl", b"")
    return ["run", str(mesh_scenario(d, "empty.stl"))]


def case_not_a_mesh(d: Path) -> list[str]:
    write(d / "notes.stl", "solid nothing here\n")
    return ["run", str(mesh_scenario(d, "notes.stl"))]


def case_not_watertight(d: Path) -> list[str]:
    write_open_mesh(d / "open.stl")
    return ["run", str(mesh_scenario(d, "open.stl"))]


def case_absurd_size(d: Path) -> list[str]:
    return ["run", str(mesh_scenario(d, str(SCENARIOS / "parts" / "hub.stl"), unit="m"))]


def robot_scenario(d: Path, **changes: str | None) -> Path:
    """A scenario on a copy of the S-430iW's robot file with ``changes`` (key: value, None: the
    line removed)."""
    text = (robot.robots_dir() / "s430iw.toml").read_text()
    for key, value in changes.items():
        text = re.sub(rf"(?m)^{key} = .*$\n?", "" if value is None else f"{key} = {value}\n", text)
    write(d / "arm.toml", text)
    return write(d / "cell.toml", "[robot]\nfile = 'arm.toml'\n")


FILE_CASES = {  # name: (arguments for the case's files in a folder, expected message)
    "OPW upper arm of negative length": (
        lambda d: ["run", str(robot_scenario(d, c2_mm="-1075.0"))],
        "robot.file: ",  # the path, then: opw.c2_mm: not a valid arm: ...
    ),
    "OPW forearm of zero length": (
        lambda d: ["run", str(robot_scenario(d, c3_mm="0.0"))],
        "opw.c3_mm: not a valid arm: must be a positive length (an arm link), got 0.0",
    ),
    "OPW sign that is not +-1": (
        lambda d: ["run", str(robot_scenario(d, signs="[1, 1, -1, -1, 2, -1]"))],
        "opw.signs: not a valid arm: expected 6 values of +1 or -1",
    ),
    "OPW parameter missing": (
        lambda d: ["run", str(robot_scenario(d, b_mm=None))],
        "opw: missing key 'b_mm'",
    ),
    "scenario file missing": (lambda d: ["run", str(d / "nope.toml")], "scenario file not found: "),
    "mesh file missing": (case_mesh_missing, "component.path: mesh file not found"),
    "mesh file empty": (case_mesh_empty, "component.path"),
    "not a mesh": (case_not_a_mesh, "component.path"),
    "not watertight": (case_not_watertight, "is not watertight"),
    "absurd size in the unit": (case_absurd_size, "component.unit: the mesh spans 881.8 m read as 'm'"),
    "TOML syntax error": (
        lambda d: ["run", str(write(d / "s.toml", "[path]\nspeed_mm_s 100\n"))],
        "(at line 2, column 12)",
    ),
    "binary scenario file": (lambda d: ["run", str(write(d / "b.toml", b"\xff\xfe\x00"))], "b.toml"),
    "--workers 0": (lambda d: ["run", "--workers", "0"], "--workers: must be at least 1, got 0"),
    "negative --seed": (
        lambda d: ["run", "--seed", "-3"],
        f"--seed: must be >= 0 and <= {2**63 - 1}, got -3",
    ),
    "unknown option": (lambda d: ["run", "--speed", "3"], "unrecognized arguments: --speed"),
    "--junit a directory": (lambda d: ["run", "--junit", str(d)], "--junit: {d} is a directory"),
    "--junit under a file": (
        lambda d: ["run", "--junit", str(write(d / "plain", "x") / "junit.xml")],
        "--junit: cannot write {d}/plain/junit.xml: {d}/plain exists and is not a directory",
    ),
    "--junit not creatable": (
        lambda d: ["run", "--junit", "/proc/allscan-test/junit.xml"],
        "--junit: cannot write /proc/allscan-test/junit.xml: cannot create /proc/allscan-test",
    ),
    "--junit over the scenario": (
        lambda d: ["run", str(write(d / "s.toml", "")), "--junit", str(d / "s.toml")],
        "--junit: {d}/s.toml would overwrite the input",
    ),
    "unknown command": (lambda d: ["scan"], "invalid choice: 'scan'"),
}


@pytest.mark.parametrize("case", list(FILE_CASES))
def test_bad_files_and_options(case, tmp_path, capsys):
    make_args, expected = FILE_CASES[case]
    out = tmp_path / "out"
    args = make_args(tmp_path)
    if args[0] == "run":
        args = [*args, "--out", str(out)]
    try:
        code, err = run_cli(args, capsys)
    except SystemExit as stop:  # argparse's own errors exit from inside parse_args
        code, err = stop.code, capsys.readouterr().err
    assert_clean_failure(code, err, out, re.escape(expected.replace("{d}", str(tmp_path))))
    assert not list(tmp_path.rglob("junit.xml"))


def test_output_directory_that_is_a_file(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("keep me")
    code, err = run_cli(["run", "--out", str(target)], capsys)
    assert_clean_failure(
        code, err, tmp_path / "nothing", re.escape(f"--out: {target} exists and is not a directory")
    )
    assert target.read_text() == "keep me"


def test_output_directory_that_cannot_be_created(tmp_path, capsys):
    out = Path("/proc/allscan-test/out")  # not creatable, even for root
    code, err = run_cli(["run", "--out", str(out)], capsys)
    assert_clean_failure(code, err, out, re.escape(f"--out: cannot create {out}"))


def test_case_count():
    """The bad-input suite keeps at least 30 cases (issue 6's floor), whatever is edited above."""
    assert len(BAD) + len(FILE_CASES) + 2 >= 30
