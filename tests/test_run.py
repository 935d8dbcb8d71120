"""End to end: `allscan run` on the shipped scenarios, its outputs, metrics and exit codes."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import SCENARIOS, undo_pose_error
from plyfile import PlyData

from allscan_sim import config, fitting, pipeline
from allscan_sim.cloud import records
from allscan_sim.errormodel import NOISE_TRUNCATION
from allscan_sim.scenario import Scenario

VOLATILE = {"wall_time_s", "real_time_factor"}  # measured, not simulated


def allscan(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "allscan_sim", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        check=False,
    )


def stable(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in VOLATILE}


@pytest.fixture(scope="session")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("default")
    result = allscan("run", "--out", str(out), "--no-rrd")
    return result, out, json.loads((out / "metrics.json").read_text())


def test_default_scenario_passes_its_checks(default_run):
    result, out, doc = default_run
    assert result.returncode == 0, result.stderr
    m = doc["metrics"]
    assert doc["passed"] is True
    assert m["coverage"] >= 0.95
    assert m["collisions"]["frames"] == 0
    assert m["waypoints"]["unreachable"] == 0
    assert m["unreachable_frames"] == 0 and m["configuration_changes"] == []  # one smooth branch
    # Every ray of every frame hits the sphere's cap within the hard limits; only dropouts lose some.
    rays = m["scan_frames"] * Scenario.load().scanner().rays_per_frame
    lost = m["rejected"]
    assert m["points"] + sum(lost.values()) == rays
    assert lost["dropout_incidence"] > 0 and m["points"] > 0.99 * rays
    assert {k: v for k, v in lost.items() if not k.startswith("dropout")} == dict.fromkeys(
        ("no_hit", "not_part", "depth_of_field", "incidence", "camera_occluded"), 0
    )
    assert max(m["joint_speed"]["max_fraction_of_limit"]) <= 1.0 + 1e-9
    assert doc["scenario"]["target"]["beta_max_deg"] >= 45.0
    assert {c["name"] for c in doc["checks"]} == {
        "min_coverage",
        "max_unreachable",
        "max_collisions",
        "min_density_per_mm2",
        "min_points",
        "max_hole_mm2",
    }
    assert f"coverage {m['coverage']:.1%} of " in result.stdout and m["coverage"] >= 0.95
    assert sorted(p.name for p in out.iterdir()) == [
        "cells.csv",
        "cloud.ply",
        "coverage.png",
        "joints.csv",
        "metrics.json",
        "report.md",
        "waypoints.csv",
    ]


def read_cloud(path: Path) -> np.ndarray:
    return PlyData.read(str(path))["vertex"].data


def read_joints(path: Path) -> np.ndarray:
    """q (F, 6) rad of joints.csv (NaN where unreachable)."""
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return np.radians([[float(r[f"q{i}_deg"] or "nan") for i in range(1, 7)] for r in rows])


def test_every_point_lies_on_the_sphere_within_the_error_model(default_run):
    _, out, doc = default_run
    cloud = read_cloud(out / "cloud.ply")
    scenario = Scenario.load()
    sphere, spec = scenario.surface(), scenario.scanner()
    points = np.c_[cloud["x"], cloud["y"], cloud["z"]]
    assert len(points) == doc["metrics"]["points"] > 100_000
    # Each frame's rigid pose error taken out again (as the ray caster applied it), a point's
    # range noise is cut at 4 sigma_n(incidence, depth) along the normal (+ < 0.1 um of curvature).
    exact = undo_pose_error(points, cloud["frame"], read_joints(out / "joints.csv"), spec)
    deviation = np.abs(np.linalg.norm(exact - sphere.center, axis=1) - sphere.radius)
    bound = NOISE_TRUNCATION * spec.sigma(
        np.radians(cloud["incidence_deg"]), spec.standoff + cloud["standoff_error_mm"] * 1e-3
    )
    assert np.all(deviation <= bound + 1e-7)
    assert np.max(deviation / bound) > 0.9  # the cut is reached
    # The pose error is there: without undoing it the points lie farther off.
    raw = np.abs(np.linalg.norm(points - sphere.center, axis=1) - sphere.radius)
    assert np.sqrt(np.mean(raw**2)) > 3 * np.sqrt(np.mean(deviation**2))


def test_sphere_fit_recovers_radius_and_centre(default_run):
    _, out, doc = default_run
    fit = doc["metrics"]["sphere_fit"]
    scenario = Scenario.load()
    sphere, spec = scenario.surface(), scenario.scanner()
    # The tracker's error (rms 0.058 mm, smooth over the cell) bends the measured sphere: the
    # fit's diameter and centre are off by about that much; the trimmed fit leaves out 0.3 %.
    drift_mm = spec.errors.pose.drift * 1e3
    assert abs(fit["diameter_error_mm"]) < 4 * drift_mm and fit["center_error_mm"] < 4 * drift_mm
    assert fit["points_trimmed"] == fit["points"] - int(0.003 * fit["points"])
    assert fit["form_range_trimmed_mm"] < fit["form_range_mm"]
    assert fit["residual_rms_mm"] < drift_mm
    cloud = read_cloud(out / "cloud.ply")
    center, radius = fitting.fit_sphere(cloud)  # the PLY's vertices are the cloud's records
    assert radius * 1e3 == pytest.approx(fit["radius_mm"], abs=1e-6)
    # With the pose error taken out, the fit recovers the nominal sphere within 5 um.
    exact = records(
        undo_pose_error(xyz_of(cloud), cloud["frame"], read_joints(out / "joints.csv"), spec),
        np.zeros((len(cloud), 3)),
        np.zeros(len(cloud)),
        np.zeros(len(cloud)),
        0,
    )
    center, radius = fitting.fit_sphere(exact)
    assert abs(radius - sphere.radius) < 5e-6
    np.testing.assert_allclose(center, sphere.center, atol=5e-6)


def xyz_of(cloud: np.ndarray) -> np.ndarray:
    return np.c_[cloud["x"], cloud["y"], cloud["z"]]


def test_outputs_open_in_other_readers(default_run):
    _, out, doc = default_run
    cloud = trimesh.load(out / "cloud.ply")  # a second PLY reader
    assert len(cloud.vertices) == doc["metrics"]["points"]
    names = read_cloud(out / "cloud.ply").dtype.names
    assert names == (
        *("x", "y", "z", "nx", "ny", "nz", "incidence_deg", "standoff_error_mm", "frame"),
        *("face", "sigma_mm", "deviation_mm", "quality"),
    )
    with open(out / "joints.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == doc["metrics"]["frames"]
    assert list(rows[0])[:9] == [
        "frame",
        "time_s",
        "scanning",
        "q1_deg",
        "q2_deg",
        "q3_deg",
        "q4_deg",
        "q5_deg",
        "q6_deg",
    ]
    times = np.array([float(r["time_s"]) for r in rows])
    assert np.all(np.diff(times) > 0)
    statuses = {r["waypoint_status"] for r in rows if r["scanning"] == "1"}
    assert statuses <= {"reached", "tilted"}
    scanned = [r for r in rows if r["scanning"] == "1"]
    q = np.radians([[float(r[f"q{i}_deg"]) for i in range(1, 7)] for r in scanned])
    fanuc = np.array([float(r["fanuc_j3_deg"]) for r in scanned])
    np.testing.assert_allclose(fanuc, np.degrees(q[:, 2] - q[:, 1]), atol=1e-5)


def test_waypoints_csv_records_status_and_tilt(default_run):
    _, out, doc = default_run
    with open(out / "waypoints.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == doc["metrics"]["waypoints"]["total"]
    tilted = [r for r in rows if r["status"] == "tilted"]
    assert len(tilted) == doc["metrics"]["waypoints"]["tilted"] > 0
    assert all(0 < float(r["tilt_deg"]) <= 30.0 for r in tilted)
    assert max(float(r["tilt_deg"]) for r in rows) == pytest.approx(
        doc["metrics"]["waypoints"]["max_tilt_deg"]
    )
    assert all(float(r["tilt_deg"]) == 0.0 for r in rows if r["status"] == "reached")
    sphere = Scenario.load().surface()
    xyz = np.array([[float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] for r in rows]) * 1e-3
    np.testing.assert_allclose(np.linalg.norm(xyz - sphere.center, axis=1), sphere.radius, atol=1e-6)


def test_same_seed_is_byte_identical_and_another_seed_differs(default_run, tmp_path):
    _, out, doc = default_run
    again = allscan("run", "--out", str(tmp_path / "again"), "--no-rrd")
    assert again.returncode == 0
    assert (tmp_path / "again" / "cloud.ply").read_bytes() == (out / "cloud.ply").read_bytes()
    assert (tmp_path / "again" / "joints.csv").read_bytes() == (out / "joints.csv").read_bytes()
    other = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert stable(other["metrics"]) == stable(doc["metrics"])
    seeded = allscan("run", "--out", str(tmp_path / "seed2"), "--no-rrd", "--seed", "2")
    assert seeded.returncode == 0
    assert (tmp_path / "seed2" / "cloud.ply").read_bytes() != (out / "cloud.ply").read_bytes()
    assert json.loads((tmp_path / "seed2" / "metrics.json").read_text())["scenario"]["scanner"]["seed"] == 2


def test_a_failing_check_exits_1_and_names_it(tmp_path):
    scenario = tmp_path / "strict.toml"
    scenario.write_text(
        (SCENARIOS / "default.toml")
        .read_text()
        .replace("min_density_per_mm2 = 0.05", "min_density_per_mm2 = 50.0")
    )
    result = allscan("run", str(scenario), "--out", str(tmp_path / "out"), "--no-rrd")
    assert result.returncode == 1
    assert "FAIL min_density_per_mm2" in result.stdout
    assert "allscan: checks failed: min_density_per_mm2" in result.stderr
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    failed = [c for c in doc["checks"] if not c["passed"]]
    assert [c["name"] for c in failed] == ["min_density_per_mm2"] and failed[0]["threshold"] == 50.0
    assert not list((tmp_path / "out").glob(".allscan-*"))  # no staging left behind


def test_malformed_scenario_exits_2_naming_the_key_and_writes_nothing(tmp_path):
    scenario = tmp_path / "bad.toml"
    scenario.write_text("[scanner]\npoints_per_line = 0\n")
    out = tmp_path / "out"
    result = allscan("run", str(scenario), "--out", str(out))
    assert result.returncode == 2
    assert (
        result.stderr.strip() == "allscan: error: scanner.points_per_line: must be >= 2 and <= 100000, got 0"
    )
    assert "Traceback" not in result.stderr
    assert not out.exists()


def test_thesis_placement_reports_its_unreachable_waypoints(tmp_path):
    result = allscan("run", str(SCENARIOS / "thesis_sphere.toml"), "--out", str(tmp_path), "--no-rrd")
    assert result.returncode == 1  # max_unreachable fails; the run itself completes
    doc = json.loads((tmp_path / "metrics.json").read_text())
    unreachable = doc["metrics"]["waypoints"]["unreachable_list"]
    assert len(unreachable) == doc["metrics"]["waypoints"]["unreachable"] > 0
    for entry in unreachable:
        assert entry["reason"] in {"workspace", "joint_limits"}
        assert np.cos(np.radians(entry["alpha_deg"])) > 0.5  # the far side, away from the robot
        assert 0 < entry["beta_deg"] <= 45.0 + 1e-9
    assert "unreachable waypoint" in result.stdout and "alpha" in result.stdout
    assert doc["metrics"]["coverage"] > 0.5


def test_mesh_part_scenario(tmp_path):
    result = allscan("run", str(SCENARIOS / "mesh_hub.toml"), "--out", str(tmp_path), "--no-rrd")
    assert result.returncode == 0, result.stdout + result.stderr
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["metrics"]
    assert m["coverage"] >= 0.9
    assert m["rejected"]["camera_occluded"] > 0 and m["rejected"]["incidence"] > 0
    assert m["rejected"]["dropout_edge"] > 0  # at the bore's rim and the part's outline
    # Points lie on the mesh within the error model (as on the sphere).
    scenario = Scenario.load(SCENARIOS / "mesh_hub.toml")
    mesh, spec = scenario.surface().mesh, scenario.scanner()
    cloud = read_cloud(tmp_path / "cloud.ply")
    every = len(cloud) // 2000  # trimesh's closest point takes about 2 ms a point
    exact = undo_pose_error(xyz_of(cloud), cloud["frame"], read_joints(tmp_path / "joints.csv"), spec)
    _, distance, _ = trimesh.proximity.closest_point(mesh, exact[::every])
    sigma = spec.sigma(np.radians(cloud["incidence_deg"]), spec.standoff + cloud["standoff_error_mm"] * 1e-3)
    assert np.all(distance <= NOISE_TRUNCATION * sigma[::every] + 1e-7)


def small_scenario(frame_rate: float) -> Scenario:
    text = f"""
[path]
beta_max_deg = 20.0
[scanner]
points_per_line = 40
frame_rate_hz = {frame_rate}
[target]
beta_max_deg = 20.0
cell_mm = 25.0
max_gap_mm = 5.0
"""
    return Scenario(config.parse(text), SCENARIOS, "small")


def test_doubling_the_frame_rate_never_lowers_coverage():
    coverages = [pipeline.run(small_scenario(rate).build()).metrics.coverage for rate in (4.0, 8.0, 16.0)]
    assert coverages[0] <= coverages[1] <= coverages[2]
    assert coverages[0] < coverages[2]  # the sparse scan really is sparser


def test_checks_compare_with_their_thresholds():
    m = pipeline.run(small_scenario(4.0).build()).metrics
    m = dataclasses.replace(
        m,
        coverage=0.9,
        waypoints=dataclasses.replace(m.waypoints, unreachable=2),
        collisions=dataclasses.replace(m.collisions, frames=0),
        density_per_mm2=dataclasses.replace(m.density_per_mm2, p5=0.1),
        points=0,
        holes=dataclasses.replace(m.holes, largest_mm2=900.0),
    )
    checks = Scenario.load().checks()  # the defaults: 0.95, 0, 0, 0.05, 1, 6000 mm²
    evaluated = checks.evaluate(m)
    results = {c.name: c.passed for c in evaluated}
    assert results == {
        "min_coverage": False,
        "max_unreachable": False,
        "max_collisions": True,
        "min_density_per_mm2": True,
        "min_points": False,  # a scan that measured nothing fails
        "max_hole_mm2": True,
    }
    assert [c.to_json() for c in evaluated] == [
        {"name": "min_coverage", "value": 0.9, "threshold": 0.95, "op": ">=", "passed": False},
        {"name": "max_unreachable", "value": 2, "threshold": 0, "op": "<=", "passed": False},
        {"name": "max_collisions", "value": 0, "threshold": 0, "op": "<=", "passed": True},
        {"name": "min_density_per_mm2", "value": 0.1, "threshold": 0.05, "op": ">=", "passed": True},
        {"name": "min_points", "value": 0, "threshold": 1, "op": ">=", "passed": False},
        {"name": "max_hole_mm2", "value": 900.0, "threshold": 6000.0, "op": "<=", "passed": True},
    ]
    relaxed = dataclasses.replace(checks, min_coverage=0.9, max_unreachable=2, min_points=0)
    assert all(c.passed for c in relaxed.evaluate(m))


def test_help_documents_outputs_and_exit_codes():
    result = allscan("run", "--help")
    assert result.returncode == 0
    for word in ("metrics.json", "cloud.ply", "joints.csv", "scan.rrd", "--seed", "--no-rrd", "exit codes"):
        assert word in result.stdout
    assert allscan("defaults").stdout.startswith("# allscan scenario")
    bad = allscan("run")
    assert bad.returncode == 2 and "--out" in bad.stderr


def test_out_that_is_a_file_is_rejected(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    result = allscan("run", "--out", str(target))
    assert result.returncode == 2
    assert "--out" in result.stderr and "not a directory" in result.stderr


def test_parallel_workers_give_identical_results(tmp_path, default_run):
    """--workers 2 spreads the frames over processes; clouds, joints and metrics are identical."""
    _, out, doc = default_run
    result = allscan("run", "--out", str(tmp_path / "p"), "--no-rrd", "--workers", "2")
    assert result.returncode == 0, result.stderr
    for name in ("cloud.ply", "joints.csv", "waypoints.csv"):
        assert (tmp_path / "p" / name).read_bytes() == (out / name).read_bytes(), name
    parallel = json.loads((tmp_path / "p" / "metrics.json").read_text())
    assert stable(parallel["metrics"]) == stable(doc["metrics"])


def test_several_scenarios_run_side_by_side(tmp_path):
    """`allscan run A.toml B.toml --out DIR` writes DIR/A/ and DIR/B/; --workers 2 runs them at once
    and gives the same files as one at a time."""
    small = tmp_path / "small.toml"
    small.write_text(
        "[path]\nbeta_max_deg = 15.0\n[scanner]\nmodel = 'coarse'\npoints_per_line = 30\n"
        "[target]\nbeta_max_deg = 15.0\n"
    )
    other = tmp_path / "other.toml"
    other.write_text(small.read_text().replace("points_per_line = 30", "points_per_line = 40"))
    for workers in ("1", "2"):
        result = allscan(
            "run", str(small), str(other), "--out", str(tmp_path / workers), "--no-rrd", "--workers", workers
        )
        assert result.returncode == 1, result.stderr  # sparse scans: their coverage checks fail ...
        failed = "small: min_coverage, small: max_hole_mm2, other: min_coverage, other: max_hole_mm2"
        assert f"checks failed: {failed}" in result.stderr
        assert "scenario small:" in result.stdout and "scenario other:" in result.stdout  # ... both ran
    for name in ("small", "other"):
        for file in ("cloud.ply", "joints.csv"):
            assert (tmp_path / "1" / name / file).read_bytes() == (tmp_path / "2" / name / file).read_bytes()
    clash = allscan("run", str(small), str(small), "--out", str(tmp_path / "x"))
    assert clash.returncode == 2 and "file names must differ" in clash.stderr
    assert allscan("run", "--out", str(tmp_path / "y"), "--workers", "0").returncode == 2
