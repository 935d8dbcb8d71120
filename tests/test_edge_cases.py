"""Geometric edge cases: each runs to the end and reports what happened instead of crashing."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from allscan_sim import cell as cellmod
from allscan_sim import coverage, kinematics
from allscan_sim.cloud import CloudWriter, open_cloud
from allscan_sim.runner import run_scenario
from allscan_sim.scenario import Scenario, parse
from allscan_sim.simulate import FramePoses, assemble, plan_trajectory, scan_frames, solve_frames

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SMALL = "[scanner]\npoints_per_line = 20\n"


def scenario(text: str) -> Scenario:
    return Scenario(parse(SMALL + text), SCENARIOS, "edge")


def frames_of(q: np.ndarray) -> FramePoses:
    n = len(q)
    return FramePoses(kinematics.fk(q, "beam"), np.zeros(n, int), np.zeros(n, int), np.arange(n) * 0.003)


def test_a_pass_through_the_wrist_singularity_stays_smooth():
    """q5 crosses 0 mid-pass: the wrist changes branch (noflip -> flip) without a jump."""
    q = np.tile([0.3, 0.2, 0.5, 0.4, 0.0, 0.1], (81, 1))
    q[:, 4] = np.linspace(-0.2, 0.2, 81)
    trajectory = solve_frames(frames_of(q), standoff=0.4, speed=0.1, frame_rate=30.0, q_start=q[0])
    solved = trajectory.q[trajectory.scanning]
    assert np.all(np.isfinite(solved))
    np.testing.assert_allclose(kinematics.fk(solved, "beam"), kinematics.fk(q, "beam"), atol=1e-9)
    assert np.abs(np.diff(solved, axis=0)).max() < 0.02  # no half turn of J4/J6
    _, _, flip = kinematics.configuration_of(solved)
    assert np.count_nonzero(np.diff(flip.astype(int))) == 1  # one configuration change, reported


def test_a_pass_sitting_on_the_wrist_singularity_holds_j4():
    q = np.tile([0.3, 0.2, 0.5, 0.4, 0.0, 0.1], (30, 1))
    q[:, 5] = np.linspace(0.1, 0.6, 30)  # only q4 + q6 matters at q5 = 0
    trajectory = solve_frames(frames_of(q), standoff=0.4, speed=0.1, frame_rate=30.0, q_start=q[0])
    solved = trajectory.q[trajectory.scanning]
    np.testing.assert_allclose(solved[:, 3], 0.4, atol=1e-12)
    np.testing.assert_allclose(kinematics.fk(solved, "beam"), kinematics.fk(q, "beam"), atol=1e-9)


def test_poses_exactly_at_the_joint_limits_are_reachable():
    for joint in range(6):
        for bound in (kinematics.LIMITS.lower, kinematics.LIMITS.upper):
            q = np.array([0.1, 0.2, 0.3, 0.4, -0.8, 0.6])
            q[joint] = bound[joint]
            if joint == 4:
                q[3] = 0.4
            solved = kinematics.ik_nearest(kinematics.fk(q, "beam"), q)
            assert kinematics.LIMITS.contains(solved)
            np.testing.assert_allclose(kinematics.fk(solved, "beam"), kinematics.fk(q, "beam"), atol=1e-9)


def test_a_part_outside_the_workspace():
    run = run_scenario(scenario("[component]\ncenter_mm = [5000.0, 0.0, 0.0]\n"))
    m = run.metrics
    assert m["waypoints"]["unreachable"] == m["waypoints"]["total"] > 0
    assert {u["reason"] for u in m["waypoints"]["unreachable_list"]} == {"workspace"}
    assert m["frames"] == 0 and m["points"] == 0 and m["coverage"] == 0.0
    assert not run.passed
    json.dumps(run.document(), allow_nan=False)  # a valid metrics.json


def test_waypoints_at_the_pole():
    single = run_scenario(scenario("[path]\nstrategy = 'waypoints'\nwaypoints_deg = [[0.0, 0.0]]\n"))
    assert single.metrics["waypoints"]["total"] == 1 and single.metrics["waypoints"]["reached"] == 1
    assert single.metrics["scan_frames"] == 0  # one waypoint: nothing to sweep
    across = run_scenario(
        scenario("[path]\nstrategy = 'waypoints'\nwaypoints_deg = [[0.0, 30.0], [0.0, 0.0], [180.0, 30.0]]\n")
    )
    m = across.metrics
    assert m["scan_frames"] > 100 and m["points"] > 0 and m["unreachable_frames"] == 0
    assert np.all(np.isfinite(across.result.trajectory.q))


def test_a_part_that_intersects_the_robot_base():
    run = run_scenario(scenario("[component]\ncenter_mm = [400.0, 0.0, 0.0]\n[path]\nbeta_max_deg = 20.0\n"))
    m = run.metrics
    assert m["collisions"]["frames"] > 0
    bodies = {body for pair in m["collisions"]["pairs"] for body in pair["bodies"]}
    assert "part" in bodies
    assert m["waypoints"]["collision"] + m["waypoints"]["unreachable"] > 0
    assert not run.passed


def test_a_part_the_laser_never_hits():
    """A plate between the scanner and the sphere takes every laser ray: no point, coverage 0."""
    s = scenario("[path]\nbeta_max_deg = 15.0\n[target]\nbeta_max_deg = 15.0\n")
    surface, spec = s.surface(), s.scanner()
    model_spec = cellmod.load_scene_spec()
    cellmod.set_part(model_spec, surface)
    top = surface.center + [0.0, 0.0, surface.radius + 0.1]
    model_spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=top, size=[0.6, 0.6, 0.005], group=0)
    cell = cellmod.Cell.from_spec(model_spec)
    target = s.target(surface)
    waypoints = s.waypoints(surface, spec, target)
    plan, trajectory = plan_trajectory(surface, waypoints, spec, speed=s.speed, max_tilt=s.max_tilt)
    with tempfile.TemporaryDirectory() as tmp:
        writer = CloudWriter(Path(tmp) / "cloud.bin")
        scans = scan_frames(cell, trajectory, spec, range(len(trajectory.q)), writer=writer)
        writer.close()
        result = assemble(waypoints, plan, trajectory, scans, open_cloud(Path(tmp) / "cloud.bin"), {})
        cells = coverage.locate_cloud(target, result.cloud)
        m = coverage.metrics(result, target, cells, surface=surface, min_points_per_cell=10, speed=s.speed,
                             noise=spec.noise, wall_time=1.0)  # fmt: skip
    assert m["points"] == 0 and m["coverage"] == 0.0
    assert m["rejected"]["not_part"] == m["scan_frames"] * spec.rays_per_frame > 0
    assert "sphere_fit" not in m
    json.dumps(m, allow_nan=False)


def test_a_max_tilt_below_the_tilt_step_plans_untilted():
    """max_tilt_deg = 1 allows no tilt level (2.5 deg steps): hard waypoints are unreachable, not a crash."""
    text = (SCENARIOS / "thesis_sphere.toml").read_text().replace("max_tilt_deg = 30.0", "max_tilt_deg = 1.0")
    m = run_scenario(scenario(text)).metrics["waypoints"]
    assert m["tilted"] == 0 and m["max_tilt_deg"] == 0.0
    assert m["unreachable"] > 0 and m["reached"] + m["unreachable"] + m["collision"] == m["total"]
