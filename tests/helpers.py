"""Helpers shared by the test modules (imported as ``from helpers import ...``; pytest puts
tests/ on sys.path). Fixtures live in conftest.py."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from allscan_sim import kinematics, robot, workcell
from allscan_sim.workcell import Workcell

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

# Thesis Table 2, row 8 (d_beam): scanner reference to the laser-line crossing, m. The package
# has no default stand-off (it is a property of the scanner spec); tests that check the
# thesis's numbers pass this one.
THESIS_STANDOFF = 0.400


def rotation_angle(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Angle (rad) of r1^T r2 for (..., 3, 3) rotations, robust near 0 (atan2, not arccos)."""
    delta = np.swapaxes(r1, -1, -2) @ r2
    axis = np.stack(
        [
            delta[..., 2, 1] - delta[..., 1, 2],
            delta[..., 0, 2] - delta[..., 2, 0],
            delta[..., 1, 0] - delta[..., 0, 1],
        ],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(axis, axis=-1)
    cos = 0.5 * (np.trace(delta, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin, cos)


ROBOT = robot.default_robot()  # the thesis's cell: the S-430iW at the origin, the 393.6 mm mount
LIMITS = ROBOT.limits


def random_joints(rng: np.random.Generator, n: int, limits=LIMITS) -> np.ndarray:
    """n joint vectors (n, 6) uniform within the joint limits (the box of the joint angles,
    kept where the coupled J3 and the interference band allow them too)."""
    out = np.zeros((0, 6))
    while len(out) < n:
        q = rng.uniform(limits.joint_lower, limits.joint_upper, size=(2 * n, 6))
        out = np.concatenate([out, q[limits.contains(q)]])
    return out[:n]


def workcell_of(model, part) -> Workcell:
    """A :class:`Workcell` of a compiled ``model`` holding ``part`` (a Surface): for cells made
    another way than ``Workcell.build`` (models/scene.xml, a spec with extra geoms)."""
    return Workcell(
        model,
        mujoco.MjData(model),
        part,
        np.array([model.joint(n).qposadr[0] for n in workcell.JOINT_NAMES]),
        model.body(workcell.SCANNER_BODY).id,
        ROBOT,
    )


def workcell_with_boxes(part, scanner, boxes) -> Workcell:
    """``Workcell.build(part, scanner)`` with static boxes ((pos, half sizes) each, m) added in
    the floor's geom group (obstacles the laser and camera rays see)."""
    spec = workcell.cell_spec(part, scanner, ROBOT)
    for pos, size in boxes:
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, group=workcell.GROUP_FLOOR
        )
    return workcell_of(workcell.compile_spec(spec), part)


# Scenario documents for the tests of bad input (test_scenario: the loader; test_validation: the CLI).
MESH = '[component]\ntype = "mesh"\npath = "parts/hub.stl"\n[path]\nstrategy = "raster"\n'

# (TOML text, expected message fragment): one bad input each.
BAD = [
    (
        "[paht]\nstrategy = 'rings'\n",
        r"\[paht\]: unknown table; did you mean 'path'\? valid tables: component, path",
    ),
    ("[path]\nsped_mm_s = 10\n", r"path.sped_mm_s: unknown key; did you mean 'speed_mm_s'\?"),
    ("[scanner]\nzoom = 2\n", r"scanner.zoom: unknown key; valid keys: model, standoff_mm"),
    ("[path]\nspeed_mm_s = 'fast'\n", r"path.speed_mm_s: expected a number, got 'fast' \(string\)"),
    ("[scanner]\npoints_per_line = 10.5\n", r"scanner.points_per_line: expected an integer, got 10.5"),
    (
        "[scanner]\npoints_per_line = true\n",
        r"scanner.points_per_line: expected an integer, got True \(boolean\)",
    ),
    ("[path]\nspeed_mm_s = nan\n", r"path.speed_mm_s: must be a finite number, got nan"),
    ("[scanner]\nstandoff_mm = inf\n", r"scanner.standoff_mm: must be a finite number, got inf"),
    ("[component]\nradius_mm = -5\n", r"component.radius_mm: must be >= 2.5 and <= 5000, got -5"),
    ("[component]\nradius_mm = 0\n", r"component.radius_mm: must be >= 2.5 and <= 5000, got 0"),
    ("[path]\nspeed_mm_s = 0\n", r"path.speed_mm_s: must be >= 1 and <= 2000, got 0"),
    ("[target]\ncell_mm = 0\n", r"target.cell_mm: must be >= 1 and <= 1000, got 0"),
    ("[path]\nbeta_max_deg = 200\n", r"path.beta_max_deg: must be > 0 and <= 180, got 200"),
    (
        "[path]\nstrategy = 'waypoints'\nwaypoints_deg = [[0, -10]]\n",
        r"path.waypoints_deg\[0\]: beta must be within \[0, 180\]",
    ),
    (
        "[path]\nstrategy = 'waypoints'\nwaypoints_deg = [[0, 190]]\n",
        r"path.waypoints_deg\[0\]: beta must be within",
    ),
    ("[path]\noverlap = 1.0\n", r"path.overlap: must be >= 0 and <= 0.9, got 1.0"),
    ("[path]\noverlap = -0.1\n", r"path.overlap: must be >= 0 and <= 0.9, got -0.1"),
    (
        "[scanner]\nstandoff_mm = 600\n",
        r"scanner.standoff_mm: 600 mm lies outside the depth of field \[275, 525\] mm",
    ),
    (
        "[scanner]\ndepth_of_field_mm = [500, 300]\n",
        r"scanner.depth_of_field_mm: expected \[low, high\] with high at least 0.1 above low",
    ),
    (
        "[scanner]\ndepth_of_field_mm = 1000\n",
        r"scanner.depth_of_field_mm: the band starts behind the scanner",
    ),
    ("[scanner]\ndepth_of_field_mm = -5\n", r"scanner.depth_of_field_mm: must be > 0 and <= 5000, got -5"),
    (
        "[scanner]\ncamera_positions_mm = [[0, 1, 2]]\n",
        r"scanner.camera_positions_mm: expected two \[x, y, z\] camera",
    ),
    ("[scanner]\npoints_per_line = 0\n", r"scanner.points_per_line: must be >= 2 and <= 100000, got 0"),
    ("[scanner]\nlines = 0\n", r"scanner.lines: must be >= 1 and <= 64, got 0"),
    ("[scanner]\ncameras = 'three'\n", r"scanner.cameras: 'three' is not one of both, one"),
    (
        "[scanner]\nmodel = 'metrascan_9000'\n",
        r"scanner.model: 'metrascan_9000' is not one of coarse, metrascan_750, metrascan_r",
    ),
    (
        "[scanner]\ndropout_incidence_deg = 80.0\n",
        r"scanner.dropout_incidence_deg: 80° lies beyond the incidence limit 60°",
    ),
    (
        "[path]\nstrategy = 'spiral'\n",
        r"path.strategy: 'spiral' is not one of rings, meridians, waypoints, raster",
    ),
    (
        "[path]\nstrategy = 'waypoints'\n",
        r"path.waypoints_deg: strategy = 'waypoints' needs a non-empty list",
    ),
    (
        "[path]\nstrategy = 'waypoints'\nwaypoints_deg = []\n",
        r"path.waypoints_deg: strategy = 'waypoints' needs a non-empty",
    ),
    ("[path]\nwaypoints_deg = [[1, 2, 3]]\n", r"path.waypoints_deg\[0\]: expected an array of 2 numbers"),
    (
        "[component]\ncenter_mm = [1, 2]\n",
        r"component.center_mm: expected an array of 3 numbers, got \[1, 2\]",
    ),
    ("[component]\ntype = 'cube'\n", r"component.type: 'cube' is not one of sphere, mesh"),
    ("[component]\ntype = 5\nradius_mm = 600.0\n", r"component.type: expected a string, got 5 \(integer\)"),
    ("[scanner]\nseed = 9223372036854775808\n", r"scanner.seed: must be >= 0 and <= 9223372036854775807"),
    ("[component]\npath = 'x.stl'\n", r"component.path: does not apply to component.type = 'sphere'"),
    (
        '[component]\ntype = "mesh"\n[path]\nstrategy = "raster"\n',
        r"component.path: required for component.type = 'mesh'",
    ),
    (
        '[component]\ntype = "mesh"\npath = "parts/hub.stl"\n',
        r"path.strategy: 'rings' needs a sphere part; for a mesh use 'raster'",
    ),
    (
        MESH + "[component.pose]\nposition_mm = [0, 0]\n",
        r"component.pose.position_mm: expected an array of 3 numbers",
    ),
    (
        MESH + "[target]\nbeta_max_deg = 30\n",
        r"target.beta_max_deg: does not apply to component.type = 'mesh'",
    ),
    (
        MESH + "[target]\nbox_mm = [[0, 0, 0], [1, 1]]\n",
        r"target.box_mm\[1\]: expected an array of 3 numbers",
    ),
    (
        MESH + "[target]\nbox_mm = [[0, 0, 0], [1, -1, 1]]\n",
        r"target.box_mm: every min must be below its max",
    ),
    ("[component]\nunit = 'mm'\n", r"component.unit: does not apply to component.type = 'sphere'"),
    ("[target]\nbeta_min_deg = 50\n", r"target.beta_min_deg: must be at least 0.1 below target.beta_max_deg"),
    ("[checks]\nmin_coverage = 1.5\n", r"checks.min_coverage: must be >= 0 and <= 1, got 1.5"),
    ("[checks]\nmax_unreachable = -1\n", r"checks.max_unreachable: must be >= 0 and <= 1000000000, got -1"),
    ("path = 3\n", r"path: expected a table, got 3 \(integer\)"),  # a top-level key, not a table
    ("[path]\nstrategy = 'raster'\ndirection = [0, 0, 1]\n", r"path.direction: must have a horizontal"),
    # The robot: an unknown preset, limits that exclude the start pose, a mount that puts the beam
    # behind the flange, malformed overrides.
    (
        "[robot]\npreset = 'irb6700'\n",
        r"robot.preset: 'irb6700' is not one of kr6_r700_sixx, r2000ic_165f, s430iw",
    ),
    (
        "[robot]\nrange_deg = { j5 = [0.0, 90.0] }\n",
        r"robot.range_deg: the limits exclude the robot's start pose \(J5 min; start J1..J6 = ",
    ),
    (
        "[robot]\nrange_deg = { j2 = [20.0, 60.0] }\n",
        r"robot.range_deg: the limits exclude the robot's start pose \(J2 min",
    ),
    (
        "[robot]\nrange_deg = { j2 = [60.0, 20.0] }\n",
        r"robot.range_deg.j2: expected \[low, high\] with high at least 0.1 above low",
    ),
    ("[robot]\nrange_deg = { j7 = [0.0, 1.0] }\n", r"robot.range_deg.j7: unknown axis; valid axes: j1, j2"),
    ("[robot]\nspeed_deg_s = { j1 = 0.0 }\n", r"robot.speed_deg_s.j1: must be > 0 and <= 1000, got 0.0"),
    (
        "[robot]\nlimits = 'paint-cell'\n",
        r"robot.limits: unknown limits preset 'paint-cell' for s430iw; valid: default, thesis-cell",
    ),
    (
        "[robot]\nmount_position_mm = [0.0, 0.0, -900.0]\n",
        r"robot.mount_position_mm: the mount puts the beam point 500.0 mm behind the flange",
    ),
    (
        "[robot]\nmount_wpr_deg = [0.0, 180.0, 0.0]\n",
        r"robot.mount_wpr_deg: the mount puts the beam point 6.4 mm behind the flange",
    ),
    (
        "[robot]\ninterference_deg = [140.0, -75.0]\n",
        r"robot.interference_deg: expected \[low, high\] with high at least 0.1 above low",
    ),
    (
        "[robot]\ninterference_deg = [10.0, 140.0]\n",
        r"robot.range_deg: the limits exclude the robot's start pose \(J2/J3 interference",
    ),
    ("[robot]\nfile = 'nowhere.toml'\n", r"robot.file: robot file not found: .*nowhere.toml"),
    ("[path]\nclearance_mm = -1\n", r"path.clearance_mm: must be >= 0 and <= 2000, got -1"),
    # Quality limits outside their physical ranges, a tolerance <= 0, the coverage rule:
    (
        "[target]\nmax_incidence_deg = 90\n",
        r"target.max_incidence_deg: must be > 0 and < 90, got 90",
    ),
    ("[target]\nmax_incidence_deg = 0\n", r"target.max_incidence_deg: must be > 0 and < 90, got 0"),
    ("[target]\nmax_sigma_mm = 0\n", r"target.max_sigma_mm: must be > 0 and <= 10, got 0"),
    ("[target]\nmax_sigma_mm = -0.01\n", r"target.max_sigma_mm: must be > 0 and <= 10, got -0.01"),
    ("[target]\nmax_depth_offset = 1.5\n", r"target.max_depth_offset: must be > 0 and <= 1, got 1.5"),
    ("[target]\ntolerance_mm = 0\n", r"target.tolerance_mm: must be > 0 and <= 100, got 0"),
    ("[target]\ntolerance_mm = -0.1\n", r"target.tolerance_mm: must be > 0 and <= 100, got -0.1"),
    ("[target]\nmax_gap_mm = 0.1\n", r"target.max_gap_mm: must be >= 0.2 and <= 100, got 0.1"),
    ("[target]\nmin_hole_mm2 = -1\n", r"target.min_hole_mm2: must be >= 0"),
    ("[checks]\nmax_hole_mm2 = -1\n", r"checks.max_hole_mm2: must be >= 0"),
    (
        "[target]\nmin_points_per_cell = 10\n",
        r"target.min_points_per_cell: no longer a key: coverage now counts the area within target.max_gap_mm",
    ),
    ("[path\nstrategy = 'rings'\n", r"scenario: TOML syntax error: .*\(at line 1, column 6\)"),
    ("[path]\nspeed_mm_s = = 3\n", r"TOML syntax error: .*\(at line 2, column 14\)"),
]


def undo_pose_error(points: np.ndarray, frames: np.ndarray, q: np.ndarray, spec) -> np.ndarray:
    """``points`` (N, 3) of a scan with ``spec`` (a LaserLineScanner), measured at ``frames``
    (N,) in ascending order (a cloud's), whose joints are ``q`` (F, 6) (rad, by frame index),
    with each frame's rigid pose error (errormodel.PoseField, as the ray caster applies it)
    taken out again."""
    from allscan_sim.errormodel import FrameStreams, PoseField, rotation_matrix

    field = PoseField(spec.errors.pose, FrameStreams(spec.seed), spec.standoff)
    out = np.array(points, dtype=float)
    origins = kinematics.fk(q, "scanner")[:, :3, 3]
    numbers, first = np.unique(frames, return_index=True)
    for frame, start, stop in zip(numbers, first, [*first[1:], len(frames)], strict=True):
        origin = origins[frame]
        rotation_vector, translation = field.at(int(frame), origin)
        rows = slice(start, stop)
        out[rows] = origin + (out[rows] - origin - translation) @ rotation_matrix(rotation_vector)
    return out


# -- Shared by test_cad_parts, test_extremes and test_hostile (issue 11) ----------------------
def cli_in_process(args: list[str], capsys) -> tuple[int, str, str]:
    """``allscan_sim.cli.main(args)`` in this process: (exit code, stdout, stderr); argparse's
    own errors (SystemExit) give their code too."""
    from allscan_sim import cli

    try:
        code = cli.main(args)
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    return int(code or 0), captured.out, captured.err


def assert_refused(code: int, err: str, out_dir: Path | None, pattern: str) -> None:
    """Exit 2 with exactly one stderr line ``allscan: error: ...`` matching the regex ``pattern``,
    no traceback, and no file nor hidden (staging) folder in ``out_dir`` (if given; empty folders
    made for the outputs may stay)."""
    import re

    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("allscan: error: "), lines[0]
    assert "Traceback" not in err
    assert re.search(pattern, lines[0]), lines[0]
    if out_dir is not None:
        left = [p for p in out_dir.rglob("*") if p.is_file() or p.name.startswith(".")]
        assert not left, left


def box_mesh(extents, center=(0.0, 0.0, 0.0)):
    """A trimesh box of ``extents`` centred at ``center`` (the file's units)."""
    import trimesh

    box = trimesh.creation.box(extents=extents)
    box.apply_translation(center)
    return box


# A mesh part (file in mm) at x = 1700 mm where the robot reaches its top: a coarse raster that
# scans quickly, its target the faces looking up. ``{path}`` is the part file, relative.
MESH_PART = """
[component]
type = "mesh"
path = "{path}"
unit = "mm"
[component.pose]
position_mm = [1700.0, 0.0, 0.0]
[path]
strategy = "raster"
speed_mm_s = 400.0
waypoint_spacing_mm = 50.0
[scanner]
model = "coarse"
points_per_line = 50
[target]
cell_mm = 40.0
facing = [0.0, 0.0, 1.0]
facing_max_deg = 5.0
max_gap_mm = 10.0
[checks]
min_density_per_mm2 = 0.0
max_hole_mm2 = 1e6  # a quick, sparse scan: its holes are not what these tests check
"""

# The default sphere, a small cap scanned coarsely: a run of about a second.
QUICK_SPHERE = """
[path]
beta_max_deg = 20.0
[scanner]
model = "coarse"
points_per_line = 30
[target]
beta_max_deg = 20.0
max_gap_mm = 10.0
[checks]
min_density_per_mm2 = 0.0
max_hole_mm2 = 1e6  # a quick, sparse scan: its holes are not what these tests check
"""
