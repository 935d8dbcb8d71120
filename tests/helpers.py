"""Helpers shared by the test modules (imported as ``from helpers import ...``; pytest puts
tests/ on sys.path). Fixtures live in conftest.py."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from allscan_sim import kinematics, workcell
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


def random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    """n joint vectors (n, 6) uniform within the joint limits."""
    return rng.uniform(kinematics.LIMITS.lower, kinematics.LIMITS.upper, size=(n, 6))


def workcell_of(model, part) -> Workcell:
    """A :class:`Workcell` of a compiled ``model`` holding ``part`` (a Surface): for cells made
    another way than ``Workcell.build`` (models/scene.xml, a spec with extra geoms)."""
    return Workcell(
        model,
        mujoco.MjData(model),
        part,
        np.array([model.joint(n).qposadr[0] for n in workcell.JOINT_NAMES]),
        model.body(workcell.SCANNER_BODY).id,
    )


def workcell_with_boxes(part, scanner, boxes) -> Workcell:
    """``Workcell.build(part, scanner)`` with static boxes ((pos, half sizes) each, m) added in
    the floor's geom group (obstacles the laser and camera rays see)."""
    spec = workcell.cell_spec(part, scanner)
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
    ("[scanner]\nzoom = 2\n", r"scanner.zoom: unknown key; valid keys: standoff_mm"),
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
        r"scanner.depth_of_field_mm: expected \[low, high\] with low < high",
    ),
    (
        "[scanner]\ndepth_of_field_mm = 1000\n",
        r"scanner.depth_of_field_mm: the band starts behind the scanner",
    ),
    ("[scanner]\ndepth_of_field_mm = -5\n", r"scanner.depth_of_field_mm: must be > 0, got -5"),
    (
        "[scanner]\ncamera_positions_mm = [[0, 1, 2]]\n",
        r"scanner.camera_positions_mm: expected two \[x, y, z\] camera",
    ),
    ("[scanner]\npoints_per_line = 0\n", r"scanner.points_per_line: must be >= 2 and <= 100000, got 0"),
    ("[scanner]\nlines = 0\n", r"scanner.lines: must be >= 1 and <= 64, got 0"),
    ("[scanner]\ncameras = 'three'\n", r"scanner.cameras: 'three' is not one of both, one"),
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
    ("[target]\nbeta_min_deg = 50\n", r"target.beta_min_deg: must be below target.beta_max_deg"),
    ("[checks]\nmin_coverage = 1.5\n", r"checks.min_coverage: must be >= 0 and <= 1, got 1.5"),
    ("[checks]\nmax_unreachable = -1\n", r"checks.max_unreachable: must be >= 0 and <= 1000000000, got -1"),
    ("path = 3\n", r"path: expected a table, got 3 \(integer\)"),  # a top-level key, not a table
    ("[path]\nstrategy = 'raster'\ndirection = [0, 0, 1]\n", r"path.direction: must have a horizontal"),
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
