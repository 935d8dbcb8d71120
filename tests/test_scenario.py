"""Scenario files: defaults, conversion to SI, and one clear error per kind of bad input."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from allscan_sim import scenario
from allscan_sim.errors import ScenarioError
from allscan_sim.scenario import Scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_embedded_default_is_the_shipped_default_file():
    assert scenario.default_text() == (SCENARIOS / "default.toml").read_text()
    data = Scenario.load().data
    assert data["component"] == {"type": "sphere", "radius_mm": 635.8, "center_mm": [1800.0, 0.0, 0.0]}
    assert data["target"]["beta_max_deg"] >= 45.0


def test_every_shipped_scenario_loads():
    names = sorted(p.name for p in SCENARIOS.glob("*.toml"))
    assert names == ["default.toml", "mesh_hub.toml", "thesis_sphere.toml"]
    for path in SCENARIOS.glob("*.toml"):
        s = Scenario.load(path)
        assert s.surface() is not None


def test_defaults_document_is_valid_toml_with_every_key():
    text = scenario.defaults_toml()
    resolved = scenario.validate(tomllib.loads(text))
    assert resolved == scenario.validate({})
    for table, keys in scenario.SCHEMA.items():
        assert f"[{table}]" in text
        for key in keys:
            if not key.startswith("_"):
                assert f"{key} = " in text


def test_conversion_to_si():
    s = Scenario.load()
    spec = s.scanner()
    assert spec.standoff == pytest.approx(0.4)
    assert spec.depth_of_field == pytest.approx((0.275, 0.525))
    assert spec.max_incidence == pytest.approx(np.radians(60))
    assert s.speed == pytest.approx(0.1)
    assert s.max_tilt == pytest.approx(np.radians(30))
    sphere = s.surface()
    np.testing.assert_allclose(sphere.center, [1.8, 0, 0])
    assert sphere.radius == pytest.approx(0.6358)


def test_depth_of_field_as_a_width_and_camera_positions():
    data = scenario.parse(
        "[scanner]\ndepth_of_field_mm = 200\ncamera_positions_mm = [[0, 100, 10], [0, -120, 0]]\n"
    )
    assert data["scanner"]["depth_of_field_mm"] == [300.0, 500.0]
    spec = Scenario(data, SCENARIOS, "t").scanner()
    np.testing.assert_allclose(spec.camera_offsets(), [[0, 0.1, 0.01], [0, -0.12, 0]])


def test_seed_override():
    assert Scenario.load(seed=7).data["scanner"]["seed"] == 7
    with pytest.raises(ScenarioError, match="--seed: must be >= 0"):
        Scenario.load(seed=-1)
    # numpy's generator takes seeds < 2**128: one bound for the file, --seed and the environment
    with pytest.raises(ScenarioError, match=f"--seed: must be >= 0 and <= {2**63 - 1}, got {2**64}"):
        Scenario.load(seed=2**64)


def test_mesh_pose_wpr():
    text = MESH + "[component.pose]\nposition_mm = [1000, 0, 0]\nwpr_deg = [0, 0, 90]\n"
    transform = Scenario(scenario.parse(text), SCENARIOS, "t").world_from_part()
    np.testing.assert_allclose(transform[:3, 3], [1.0, 0, 0])
    np.testing.assert_allclose(transform[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # R = 90 deg about z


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
    ("[component]\nradius_mm = -5\n", r"component.radius_mm: must be > 0, got -5"),
    ("[component]\nradius_mm = 0\n", r"component.radius_mm: must be > 0, got 0"),
    ("[path]\nspeed_mm_s = 0\n", r"path.speed_mm_s: must be > 0 and <= 2000, got 0"),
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
    ("[path]\noverlap = 1.0\n", r"path.overlap: must be >= 0 and < 1, got 1.0"),
    ("[path]\noverlap = -0.1\n", r"path.overlap: must be >= 0 and < 1, got -0.1"),
    (
        "[scanner]\nstandoff_mm = 600\n",
        r"scanner.standoff_mm: 600 lies outside scanner.depth_of_field_mm \[275, 525\]",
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
    ("[checks]\nmax_unreachable = -1\n", r"checks.max_unreachable: must be >= 0, got -1"),
    ("path = 3\n", r"path: expected a table, got 3 \(integer\)"),  # a top-level key, not a table
    ("[path]\nstrategy = 'raster'\ndirection = [0, 0, 1]\n", r"path.direction: must have a horizontal"),
    ("[path\nstrategy = 'rings'\n", r"scenario: TOML syntax error: .*\(at line 1, column 6\)"),
    ("[path]\nspeed_mm_s = = 3\n", r"TOML syntax error: .*\(at line 2, column 14\)"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[f"bad{i:02d}" for i in range(len(BAD))])
def test_bad_input_names_the_key(text, message):
    with pytest.raises(ScenarioError, match=message) as info:
        scenario.parse(text)
    assert "\n" not in str(info.value)


def test_missing_and_unreadable_scenario_files(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found: .*nope.toml"):
        Scenario.load(tmp_path / "nope.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="binary.toml"):
        Scenario.load(binary)


@pytest.mark.parametrize(
    ("unit", "message"),
    [
        (
            "m",
            r"component.unit: the mesh spans 881.8 m read as 'm'; is the unit right\? \(choices: mm, cm",
        ),
        ("in", r"spans 22.4 m read as 'in'"),
    ],
)
def test_absurd_mesh_size_in_the_declared_unit(unit, message):
    text = MESH.replace('path = "parts/hub.stl"', f'path = "parts/hub.stl"\nunit = "{unit}"')
    with pytest.raises(ScenarioError, match=message):
        Scenario(scenario.parse(text), SCENARIOS, "t").surface()
