"""Robot programs out and in: `allscan export` (FANUC .LS with sub-programs, joints CSV/JSON)
and `[path] strategy = "program"` (an existing .LS or joints CSV driven and scanned).

- golden .LS text of a fixed motion (tests/golden/fanuc/; `python tests/test_export.py
  --update` records it again);
- export -> parse -> drive round trip: every P[] reproduces the simulated flange pose within
  1e-6 m / 1e-6 rad through FK; re-simulating the exported program reproduces the run's coverage
  within 0.5 %;
- Cartesian P[] solved by the IK branch their CONFIG names;
- bad programs: exit 2, one line naming the file and the line.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from helpers import QUICK_SPHERE, ROBOT, assert_refused, cli_in_process, random_joints, rotation_angle

from allscan_sim import export, fanuc_ls, kinematics, pipeline, program, transforms
from allscan_sim.errors import ProgramError
from allscan_sim.scenario import Scenario

GOLDEN = Path(__file__).with_name("golden") / "fanuc"
WHEN = datetime(2026, 12, 16, 9, 30, 0)
STANDOFF = 0.4


def fixed_motion() -> export.Motion:
    """A small motion by formula: a link of 13 frames (a stop in it), a pass of 6 frames, a
    link, a pass of 4, a final retract: what the golden files hold."""
    period = 0.1
    start = ROBOT.start
    a = start + np.radians([10.0, 5.0, 2.0, 0.0, 10.0, 0.0])
    b = a + np.radians([0.0, 10.0, -5.0, 0.0, 0.0, 30.0])
    pass1 = a + np.outer(np.linspace(0, 1, 6), np.radians([8.0, 1.0, 0.5, 0.0, -1.0, 4.0]))
    pass2 = b + np.outer(np.linspace(0, 1, 4), np.radians([-6.0, 0.5, 0.0, 0.0, 1.0, -2.0]))
    link1 = np.vstack(
        [
            start + np.outer(np.linspace(0.1, 1, 6), a - np.radians([0, 0, 0, 0, 5, 0]) - start),
            a - np.outer(np.linspace(1, 0.2, 6), np.radians([0, 0, 0, 0, 5, 0])),
        ]
    )
    link2 = pass1[-1] + np.outer(np.linspace(0.2, 0.8, 4), b - pass1[-1])
    retract = pass2[-1] + np.outer(np.linspace(0.25, 1, 4), np.radians([0.0, -3.0, 0.0, 0.0, 0.0, 0.0]))
    q = np.vstack([link1, pass1, link2, pass2, retract])
    scanning = np.concatenate([np.zeros(12), np.ones(6), np.zeros(4), np.ones(4), np.zeros(4)]).astype(bool)
    time = np.arange(len(q)) * period
    time[5:] -= 0.05  # the 6th frame of the first link is a stop: it comes less than a period after the 5th
    return export.Motion(q, time, scanning, start, 0.1, period)


def golden_files(controller: str, max_lines: int | None = None) -> dict[str, str]:
    c = export.load_controller(controller, {"max_lines": max_lines})
    return export.program_files(
        fixed_motion(),
        ROBOT,
        c,
        name="SCAN001",
        formats=("fanuc",),
        comment="golden",
        standoff=STANDOFF,
        when=WHEN,
    )


CASES = {"r30ib": ("r30ib", None), "r30ia_split": ("r30ia", 20)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_ls_text_is_the_golden_text(case):
    files = golden_files(*CASES[case])
    expected = sorted(p.name for p in (GOLDEN / case).glob("*.LS"))
    assert sorted(files) == expected
    for name, text in files.items():
        assert text == (GOLDEN / case / name).read_text(), f"{case}/{name} differs from the golden file"


def test_the_split_program_calls_its_parts_and_drives_the_same_motion(tmp_path):
    whole, split = golden_files("r30ib"), golden_files("r30ia", 20)
    assert len(split) > 2 and "CALL SCAN001_01" in split["SCAN001.LS"]
    cell = program.Cell(1, {0: program.controller_world(ROBOT)}, 1, STANDOFF, 10.0)
    moves = []
    for folder, files in (("whole", whole), ("split", split)):
        (tmp_path / folder).mkdir()
        for name, text in files.items():
            (tmp_path / folder / name).write_text(text)
        moves.append(program.load_program(tmp_path / folder / "SCAN001.LS", robot=ROBOT, cell=cell).moves)
    assert [m.kind for m in moves[0]] == [m.kind for m in moves[1]]
    np.testing.assert_array_equal([m.q for m in moves[0]], [m.q for m in moves[1]])
    assert [m.laser for m in moves[0]] == [m.laser for m in moves[1]]


def test_points_keep_the_link_stops_and_every_pass_frame():
    motion = fixed_motion()
    pts = export.points(motion, ROBOT, link_tolerance=np.radians(0.5))
    kinds = "".join(p.kind for p in pts)
    assert kinds.count("L") == 5 + 3  # every pass frame after the first
    np.testing.assert_array_equal(pts[0].q, ROBOT.start)
    assert any(np.array_equal(p.q, motion.q[5]) for p in pts)  # the stop
    assert [p.pass_index for p in pts if p.laser_on] == [0, 1]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """QUICK_SPHERE run in a folder, its outputs written (about 2 s)."""
    from allscan_sim import outputs

    folder = tmp_path_factory.mktemp("run")
    (folder / "quick.toml").write_text(QUICK_SPHERE)
    job = Scenario.load(folder / "quick.toml").build()
    out = folder / "out"
    out.mkdir()
    run = pipeline.run(job)
    with outputs.staging_dir(out) as staging:
        outputs.write_run(run, out, staging=staging)
    return folder, run


def _program_scenario(folder: Path, program_file: str) -> Path:
    text = QUICK_SPHERE.replace("[path]\n", f'[path]\nstrategy = "program"\nprogram = "{program_file}"\n')
    path = folder / f"replay_{Path(program_file).suffix[1:]}.toml"
    path.write_text(text)
    return path


def test_export_parse_drive_round_trip_and_coverage(quick_run, capsys):
    folder, run = quick_run
    code, _, err = cli_in_process(
        ["export", str(folder / "out"), "--name", "quick", "--max-lines", "60"], capsys
    )
    assert code == 0, err
    files = {p.name for p in (folder / "out").iterdir()}
    assert {"QUICK.LS", "QUICK_01.LS", "QUICK_02.LS", "quick.csv", "quick.json"} <= files
    # every P[] is a simulated frame: through FK the same flange pose within 1e-6 m / 1e-6 rad
    job = run.job
    cell = program.Cell(
        1, {0: program.controller_world(job.robot)}, 1, job.scanner.standoff, job.scanner.frame_rate
    )
    loaded = program.load_program(folder / "out" / "QUICK.LS", robot=job.robot, cell=cell)
    q_program = np.array([m.q for m in loaded.moves])
    tr = run.trajectory
    q_run = np.vstack([job.robot.start, tr.q[tr.reachable]])
    nearest = np.argmin(np.abs(q_program[:, None] - q_run[None]).sum(axis=2), axis=1)
    a, b = job.robot.fk(q_program), job.robot.fk(q_run[nearest])
    assert np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)) < 1e-6
    assert np.max(rotation_angle(a[:, :3, :3], b[:, :3, :3])) < 1e-6
    scanned = tr.q[tr.scanning & tr.reachable]
    assert all(np.any(np.all(np.abs(scanned[i] - q_program) < 1e-7, axis=1)) for i in range(len(scanned)))
    # re-simulated: the same coverage within 0.5 % (the .LS and the CSV)
    document = json.loads((folder / "out" / "metrics.json").read_text())
    for name in ("out/QUICK.LS", "out/quick.csv"):
        replay = Scenario.load(_program_scenario(folder, name)).build()
        again = pipeline.run(replay)
        assert abs(again.metrics.coverage - document["metrics"]["coverage"]) <= 0.005, name
        assert again.trajectory.scanning.sum() == run.trajectory.scanning.sum()


def test_cartesian_positions_take_the_configuration_their_config_names(rng):
    q = random_joints(rng, 200)
    world = program.controller_world(ROBOT)
    cell = program.Cell(1, {0: world}, 1, STANDOFF, 10.0)
    poses = np.linalg.inv(world) @ ROBOT.fk(q, "beam", standoff=STANDOFF)
    branches = ROBOT.configuration_index(q)
    text = ["/PROG  CART", "/MN"] + [f"{i + 1:4d}:J P[{i + 1}] 50% FINE ;" for i in range(len(q))] + ["/POS"]
    for i in range(len(q)):
        j = ROBOT.limits.controller(q[i])
        turns = tuple(int(np.floor((np.degrees(j[k]) + 180) / 360)) for k in (0, 3, 5))
        w, p, r = _wpr(poses[i, :3, :3])
        position = fanuc_ls.Position(
            i + 1, 0, 1, pose=(*(poses[i, :3, 3] * 1e3), w, p, r),
            config=kinematics.CONFIGURATIONS[branches[i]].fanuc, turns=turns,
        )  # fmt: skip
        text += fanuc_ls.render_position(position, decimals=9)
    path = Path(pytest.importorskip("tempfile").mkdtemp()) / "CART.LS"
    path.write_text("\n".join([*text, "/END", ""]))
    solved = np.array([m.q for m in program.load_program(path, robot=ROBOT, cell=cell).moves])
    np.testing.assert_allclose(solved, q, atol=1e-7)


def _wpr(rotation: np.ndarray) -> tuple[float, float, float]:
    """FANUC W, P, R (deg) of a rotation (3, 3) = Rz(R) Ry(P) Rx(W)."""
    p = np.arcsin(-rotation[2, 0])
    w = np.arctan2(rotation[2, 1], rotation[2, 2])
    r = np.arctan2(rotation[1, 0], rotation[0, 0])
    back = transforms.rotation_from_wpr(w, p, r)
    assert np.allclose(back, rotation, atol=1e-9)
    return float(np.degrees(w)), float(np.degrees(p)), float(np.degrees(r))


BAD_PROGRAMS = {
    # name: (what to change in the exported program, the line and message expected)
    "outside the limits": (
        lambda t: t.replace("J5=   -90.000000 deg", "J5=   170.000000 deg", 1),
        r"BAD\.LS:\d+: P\[1\] is outside the joint limits \(J5 max",
    ),
    "missing /POS entry": (
        lambda t: t.replace("J P[1] 100% FINE", "J P[999] 100% FINE", 1),
        r"BAD\.LS:\d+: P\[999\] has no position",
    ),
    "speed 0": (
        lambda t: t.replace("100mm/sec", "0mm/sec", 1),
        r"BAD\.LS:\d+: speed 0mm/sec: must be above 0",
    ),
    "unknown UTOOL": (lambda t: t.replace("UTOOL_NUM=1", "UTOOL_NUM=7", 1), r"BAD\.LS:\d+: unknown UTOOL 7"),
    "unknown UT of a P[]": (lambda t: t.replace("UT : 1", "UT : 4", 1), r"BAD\.LS:\d+: unknown UTOOL 4"),
}


@pytest.mark.parametrize("case", sorted(BAD_PROGRAMS))
def test_a_bad_program_is_refused_naming_the_file_and_line(case, tmp_path, capsys):
    change, pattern = BAD_PROGRAMS[case]
    text = golden_files("r30ib")["SCAN001.LS"]
    bad = change(text)
    assert bad != text
    (tmp_path / "BAD.LS").write_text(bad)
    scenario = _program_scenario(tmp_path, "BAD.LS")
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(tmp_path / "out"), "--no-rrd"], capsys)
    assert_refused(code, err, tmp_path / "out", pattern)
    line = int(err.split("BAD.LS:")[1].split(":")[0])
    assert 1 <= line <= len(bad.splitlines())


def test_a_bad_joints_csv_is_refused_naming_its_line(tmp_path, capsys):
    header = "time_s,j1_deg,j2_deg,j3_deg,j4_deg,j5_deg,j6_deg,laser\n"
    (tmp_path / "BAD.csv").write_text(header + "0,0,0,0,0,-90,0,0\n0.1,0,0,0,0,170,0,1\n")
    code, _, err = cli_in_process(
        ["run", str(_program_scenario(tmp_path, "BAD.csv")), "--out", str(tmp_path / "o")], capsys
    )
    assert_refused(code, err, tmp_path / "o", r"BAD\.csv:3: outside the joint limits \(J5 max")


@pytest.mark.parametrize(
    ("path", "pattern"),
    [
        ('strategy = "program"\n', r"path\.program: strategy = 'program' needs a program file"),
        ('strategy = "program"\nprogram = "none.LS"\n', r"path\.program: program file not found: .*none\.LS"),
        ('strategy = "program"\nprogram = "quick.toml"\n', r"quick\.toml:1: unknown program format"),
        ('strategy = "program"\nprogram = "p.LS"\nutool = 0\n', r"path\.utool"),
        ('strategy = "program"\nprogram = "p.LS"\nlaser_output = 0\n', r"path\.laser_output"),
    ],
)
def test_program_keys_are_checked(path, pattern, quick_run, capsys):
    folder, _ = quick_run
    scenario = folder / "keys.toml"
    scenario.write_text(QUICK_SPHERE.replace("[path]\n", f"[path]\n{path}"))
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(folder / "keys_out")], capsys)
    assert_refused(code, err, None, pattern)


def test_a_user_frame_and_the_flange_tool(tmp_path):
    """A Cartesian P[] in a user frame with UTOOL 0 (the flange) reaches the pose it names."""
    q = ROBOT.start + np.radians([5.0, 10.0, 5.0, 10.0, 20.0, 30.0])
    uf = [100.0, -50.0, 20.0, 0.0, 0.0, 30.0]
    world_from_uf = program.user_frame(ROBOT, uf)
    local = np.linalg.inv(world_from_uf) @ ROBOT.fk(q, "flange")
    w, p, r = _wpr(local[:3, :3])
    j = ROBOT.limits.controller(q)
    turns = tuple(int(np.floor((np.degrees(j[k]) + 180) / 360)) for k in (0, 3, 5))
    position = fanuc_ls.Position(
        1, 3, 0, pose=(*(local[:3, 3] * 1e3), w, p, r),
        config=kinematics.CONFIGURATIONS[ROBOT.configuration_index(q)].fanuc, turns=turns,
    )  # fmt: skip
    lines = [
        "/PROG  UF",
        "/MN",
        "   1:  UFRAME_NUM=3 ;",
        "   2:  UTOOL_NUM=0 ;",
        "   3:J P[1] 10% FINE ;",
        "/POS",
    ]
    (tmp_path / "UF.LS").write_text(
        "\n".join([*lines, *fanuc_ls.render_position(position, decimals=9), "/END", ""])
    )
    cell = program.Cell(1, {0: program.controller_world(ROBOT), 3: world_from_uf}, 1, STANDOFF, 10.0)
    (move,) = program.load_program(tmp_path / "UF.LS", robot=ROBOT, cell=cell).moves
    np.testing.assert_allclose(move.q, q, atol=1e-7)
    with pytest.raises(ProgramError, match=r"UF\.LS:3: unknown UFRAME 3"):
        program.load_program(
            tmp_path / "UF.LS", robot=ROBOT, cell=dataclasses.replace(cell, uframes={0: np.eye(4)})
        )


def test_export_refuses_bad_names_and_sources(quick_run, tmp_path, capsys):
    folder, _ = quick_run
    for args, pattern in (
        (["--name", "9lives"], r"--name: '9lives' cannot name"),
        (["--name", "A" * 40], r"longer than the 36 characters"),
        (["--name", "joints", "--csv"], r"would overwrite the run's joints\.csv"),
        (["--controller", "r99"], r"unknown controller 'r99'"),
        (["--cnt", "200"], r"cnt: expected int in \[0, 100\]"),
    ):
        code, _, err = cli_in_process(["export", str(folder / "out"), *args], capsys)
        assert_refused(code, err, None, pattern)
    code, _, err = cli_in_process(["export", str(tmp_path)], capsys)
    assert_refused(code, err, None, r"metrics\.json: not found")
    code, _, err = cli_in_process(["export", str(folder / "quick.toml")], capsys)
    assert_refused(code, err, None, r"--out: needed")


def test_export_of_a_scenario_plans_it(quick_run, tmp_path, capsys):
    folder, run = quick_run
    code, _, err = cli_in_process(
        ["export", str(folder / "quick.toml"), "--out", str(tmp_path), "--json"], capsys
    )
    assert code == 0, err
    document = json.loads((tmp_path / "QUICK.json").read_text())
    assert len(document["frames"]["time_s"]) == int(run.trajectory.reachable.sum())
    assert document["convention"].startswith("controller joint angles")


def test_a_program_error_is_one_line_and_survives_pickling():
    import pickle

    error = ProgramError("a.LS", 3, "bad")
    assert str(error) == "a.LS:3: bad" and error.line == 3
    again = pickle.loads(pickle.dumps(error))
    assert (str(again), again.path, again.line, again.message) == ("a.LS:3: bad", "a.LS", 3, "bad")


if __name__ == "__main__" and "--update" in sys.argv:
    for case, args in CASES.items():
        folder = GOLDEN / case
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("*.LS"):
            old.unlink()
        for name, text in golden_files(*args).items():
            (folder / name).write_text(text)
        print(f"recorded {folder}")


def test_a_curved_link_passes_its_extra_points_without_stopping(tmp_path):
    """Frames a bent link needs beyond its stops become J ... CNT moves; driven, the robot goes
    through them without stopping, and faster than stopping at each."""
    motion = fixed_motion()
    bend = np.radians([0.0, 0.0, 0.0, 0.0, 0.0, 25.0]) * np.sin(np.linspace(0, np.pi, 6))[1:-1, None]
    q = motion.q.copy()
    q[18:22] += bend  # the second link bows out in J6
    motion = dataclasses.replace(motion, q=q)
    pts = export.points(motion, ROBOT, link_tolerance=np.radians(0.5))
    link = [p for p in pts if p.kind == "J"][3:-1]
    assert any(not p.fine for p in link) and link[-1].fine
    files = export.program_files(
        motion, ROBOT, export.load_controller(), name="BENT", formats=("fanuc",), standoff=STANDOFF, when=WHEN
    )
    assert "100% CNT100" in files["BENT.LS"]
    (tmp_path / "BENT.LS").write_text(files["BENT.LS"])
    fine = files["BENT.LS"].replace("100% CNT100", "100% FINE")
    (tmp_path / "FINE.LS").write_text(fine)
    cell = program.Cell(1, {0: program.controller_world(ROBOT)}, 1, STANDOFF, 10.0)
    durations = []
    for name in ("BENT", "FINE"):
        drive = program.drive(
            program.load_program(tmp_path / f"{name}.LS", robot=ROBOT, cell=cell), robot=ROBOT, cell=cell
        )
        tr = drive.trajectory
        assert ROBOT.limits.contains(tr.q).all()
        driven = tr.q[tr.scanning]
        assert all(np.abs(driven - row).max(axis=1).min() < 1e-7 for row in motion.q[motion.scanning])
        durations.append(tr.time[-1])
    assert durations[0] < durations[1]


def test_override_and_wait_change_the_timing(tmp_path):
    text = golden_files("r30ib")["SCAN001.LS"]
    cell = program.Cell(1, {0: program.controller_world(ROBOT)}, 1, STANDOFF, 10.0)
    times = {}
    for name, changed in (
        ("PLAIN", text),
        ("HALF", text.replace("   3:  UFRAME_NUM=0 ;", "   3:  OVERRIDE=50% ;\n   3:  UFRAME_NUM=0 ;")),
        ("WAIT", text.replace("   9:  DO[1]=ON ;", "   9:  DO[1]=ON ;\n   9:  WAIT 2.00(sec) ;")),
    ):
        (tmp_path / f"{name}.LS").write_text(changed)
        tr = program.drive(
            program.load_program(tmp_path / f"{name}.LS", robot=ROBOT, cell=cell), robot=ROBOT, cell=cell
        ).trajectory
        times[name] = (tr.time[-1], np.ptp(tr.time[tr.scanning & (tr.run == 0)]))
    # half the speed: about twice the time (less: starting and stopping take less of it)
    assert 1.6 * times["PLAIN"][1] < times["HALF"][1] <= 2 * times["PLAIN"][1] + 1e-9
    assert times["WAIT"][0] == pytest.approx(times["PLAIN"][0] + 2.0, abs=1e-6)


def test_export_help_is_printed(capsys):
    code, out, _ = cli_in_process(["export", "--help"], capsys)
    assert code == 0 and "--joint-speed" in out and "% of the axis speeds" in out and "NAME.LS" in out
