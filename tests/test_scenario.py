"""Scenario files: defaults, conversion to SI, and one clear error per kind of bad input."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from helpers import BAD, MESH, SCENARIOS

from allscan_sim import config
from allscan_sim.errors import ScenarioError
from allscan_sim.scenario import Scenario


def test_embedded_default_is_the_shipped_default_file():
    assert config.default_text() == (SCENARIOS / "default.toml").read_text()
    data = Scenario.load().data
    assert data["component"] == {"type": "sphere", "radius_mm": 635.8, "center_mm": [1800.0, 0.0, 0.0]}
    assert data["target"]["beta_max_deg"] >= 45.0


def test_every_shipped_scenario_loads():
    names = sorted(p.name for p in SCENARIOS.glob("*.toml"))
    planned = ["mesh_blade.toml", "mesh_bracket.toml", "mesh_panel.toml", "mesh_pebble.toml"]
    assert names == sorted(["default.toml", "mesh_hub.toml", "mesh_pan.toml", "thesis_sphere.toml", *planned])
    for path in SCENARIOS.glob("*.toml"):
        scenario = Scenario.load(path)
        if path.name in planned:  # the pass planner's scenarios: planned quickly (test_passplan plans them)
            scenario = scenario.with_values(
                {"scanner.model": "coarse", "path.speed_mm_s": 400.0, "path.headings": 1}
            )
        job = scenario.build()
        assert job.name == path.stem
        assert len(job.target) > 0 and len(job.waypoints) > 0


def test_defaults_document_is_valid_toml_with_every_key():
    text = config.defaults_toml()
    resolved = config.validate(tomllib.loads(text))
    assert resolved == config.validate({})
    for table, keys in config.SCHEMA.items():
        assert f"[{table}]" in text
        for key in keys:
            if not key.startswith("_"):
                assert f"{key} = " in text


def test_conversion_to_si():
    job = Scenario.load().build()
    spec = job.scanner
    assert spec.standoff == pytest.approx(0.4)
    assert spec.depth_of_field == pytest.approx((0.275, 0.525))
    assert spec.max_incidence == pytest.approx(np.radians(60))
    assert job.speed == pytest.approx(0.1)
    assert job.max_tilt == pytest.approx(np.radians(30))
    assert job.waypoint_spacing == pytest.approx(0.02)
    assert job.coverage.max_gap == pytest.approx(0.005)  # default.toml (the schema's default: 3 mm)
    assert job.quality.max_incidence == pytest.approx(np.radians(50))
    assert job.tolerance == pytest.approx(1e-4)
    sphere = job.surface
    np.testing.assert_allclose(sphere.center, [1.8, 0, 0])
    assert sphere.radius == pytest.approx(0.6358)


def test_depth_of_field_as_a_width_and_camera_positions():
    data = config.parse(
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


def test_with_values_sets_dotted_keys_and_validates():
    base = Scenario.load()
    changed = base.with_values({"scanner.points_per_line": 600, "component.center_mm": [1700.0, 0.0, 0.0]})
    assert changed.scanner().points_per_line == 600
    np.testing.assert_allclose(changed.surface().center, [1.7, 0.0, 0.0])
    assert base.scanner().points_per_line == 1001  # a new scenario; the original is unchanged
    with pytest.raises(ScenarioError, match=r"scanner.points_per_line: must be >= 2 and <= 100000, got 0"):
        base.with_values({"scanner.points_per_line": 0})
    with pytest.raises(ScenarioError, match=r"scanner.zoom: unknown key"):
        base.with_values({"scanner.zoom": 2})
    with pytest.raises(ScenarioError, match=r"scanr.seed: 'scanr' is not a table of the scenario"):
        base.with_values({"scanr.seed": 3})


def test_mesh_pose_wpr():
    text = MESH + "[component.pose]\nposition_mm = [1000, 0, 0]\nwpr_deg = [0, 0, 90]\n"
    transform = Scenario(config.parse(text), SCENARIOS, "t").world_from_part()
    np.testing.assert_allclose(transform[:3, 3], [1.0, 0, 0])
    np.testing.assert_allclose(transform[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # R = 90 deg about z


@pytest.mark.parametrize(("text", "message"), BAD, ids=[f"bad{i:02d}" for i in range(len(BAD))])
def test_bad_input_names_the_key(text, message, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message.replace("scenario: TOML", "bad.toml: TOML")) as info:
        Scenario.load(path)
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
        Scenario(config.parse(text), SCENARIOS, "t").surface()
