"""The scanner's error model: range noise against incidence and depth, dropouts, the pose error,
seeding, and the sampling density a preset's figures predict."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from helpers import ROBOT, workcell_with_boxes

from allscan_sim import kinematics, pipeline
from allscan_sim.errormodel import (
    EDGE_RAYS,
    NOISE_TRUNCATION,
    FrameStreams,
    PoseError,
    PoseField,
    rotation_matrix,
)
from allscan_sim.planning import tool_poses
from allscan_sim.raycast import RayCaster, RejectReason
from allscan_sim.scanner import LaserLineScanner
from allscan_sim.scenario import Scenario
from allscan_sim.surfaces import Plate, Sphere
from allscan_sim.workcell import Workcell

SPHERE = Sphere(np.array([1.8, 0.0, 0.0]), 0.6358)
M750 = Scenario.load().with_values({"scanner.model": "metrascan_750"})
SPEC_750 = M750.scanner()
TRUNCATED_SD = 0.99933  # standard deviation of N(0, 1) cut at +-4


def with_errors(spec: LaserLineScanner, **changes) -> LaserLineScanner:
    """``spec`` with error-model fields changed; ``drift``/``jitter`` change its pose error."""
    pose = {k: changes.pop(k) for k in ("drift", "jitter") if k in changes}
    errors = dataclasses.replace(spec.errors, **changes)
    errors = dataclasses.replace(errors, pose=dataclasses.replace(errors.pose, **pose))
    return dataclasses.replace(spec, errors=errors)


def no_pose(spec: LaserLineScanner) -> LaserLineScanner:
    return with_errors(spec, drift=0.0, jitter=0.0)


def exact(spec: LaserLineScanner) -> LaserLineScanner:
    return with_errors(spec, noise=0.0, noise_floor=0.0, drift=0.0, jitter=0.0)


def aim(cell: Workcell, spec: LaserLineScanner, *, lift: float = 0.0, tilt: float = 0.0, at=None) -> None:
    """Beam point ``lift`` m above the sphere's top (or ``at``), approach down, tilted about x."""
    point = SPHERE.center + [0.0, 0.0, SPHERE.radius + lift] if at is None else np.asarray(at, float)
    pose = tool_poses(
        point[None],
        np.array([[0.0, 0.0, 1.0]]),
        np.array([[0.0, 1.0, 0.0]]),
        np.full(1, tilt),
        np.zeros(1),
        np.zeros(1),
    )[0]
    cell.set_joints(kinematics.ik_nearest(pose, ROBOT.start, standoff=spec.standoff, limits=ROBOT.limits))


def radial(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points - SPHERE.center, axis=1) - SPHERE.radius


def test_sigma_is_the_documented_formula():
    spec = SPEC_750
    e = spec.errors
    near, far = spec.depth_of_field
    at = spec.sigma
    np.testing.assert_allclose(at(0.0, spec.standoff), np.hypot(e.noise_floor, e.noise), rtol=1e-12)
    for depth in (near, far):  # u = -1, +1: sigma0 (1 + k)
        np.testing.assert_allclose(
            at(0.0, depth), np.hypot(e.noise_floor, e.noise * (1 + e.depth_gain)), rtol=1e-12
        )
    np.testing.assert_allclose(
        at(np.radians(60.0), spec.standoff), np.hypot(e.noise_floor, 2 * e.noise), rtol=1e-12
    )
    halfway = spec.standoff + 0.5 * (far - spec.standoff)
    np.testing.assert_allclose(
        at(np.radians(30.0), halfway),
        np.hypot(e.noise_floor, e.noise * (1 + 0.25 * e.depth_gain) / np.cos(np.radians(30.0))),
        rtol=1e-12,
    )
    # The keep probability: 1 inside the ramps, 0 at and beyond the hard limits.
    keep = spec.keep_probability
    assert keep(0.0, spec.standoff) == 1.0 and keep(np.radians(61.0), spec.standoff) == 0.0
    assert keep(0.0, far + 1e-3) == 0.0
    assert keep(np.radians(52.5), spec.standoff) == pytest.approx(0.5)  # 45 -> 60 deg ramp
    u90 = spec.standoff + 0.9 * (far - spec.standoff)
    assert keep(0.0, u90) == pytest.approx(0.5)  # 0.8 -> 1 of the half depth of field


@pytest.fixture(scope="module")
def sphere_scan():
    """750-class frames over the sphere's top at five heights and three tilts, without pose
    error: (points, incidence, depth) of the accepted points, and the exact scan's candidates."""
    spec = no_pose(SPEC_750)
    cell = Workcell.build(SPHERE, spec, ROBOT)
    caster = RayCaster(cell, spec)
    half = spec.depth_of_field[1] - spec.standoff
    points, incidence, depth, frame = [], [], [], 0
    for lift in (-0.95, -0.5, 0.0, 0.5, 0.95):
        for tilt in (0.0, 25.0, 45.0):
            aim(cell, spec, lift=lift * half, tilt=np.radians(tilt))
            scan = caster.scan(frame)
            points.append(scan.points)
            incidence.append(scan.incidence)
            depth.append(spec.standoff + scan.standoff_error)
            frame += 1
    return spec, np.concatenate(points), np.concatenate(incidence), np.concatenate(depth)


def binned(values, residual, sigma, edges):
    """Per bin of ``values``: (measured sd, predicted sd, standard error, count)."""
    out = []
    for low, high in itertools.pairwise(edges):
        rows = (values >= low) & (values < high)
        n = int(rows.sum())
        measured = float(np.sqrt(np.mean(residual[rows] ** 2)))
        predicted = float(np.sqrt(np.mean(sigma[rows] ** 2))) * TRUNCATED_SD
        out.append((measured, predicted, measured / np.sqrt(2 * n), n))
    return out


def test_normal_error_grows_with_incidence_and_with_depth_offset(sphere_scan):
    """Binned over a 750-class sphere scan: the error along the normal grows monotonically with
    the incidence angle (points near the stand-off) and with |u| (points near normal incidence),
    within 3 standard errors of each bin, and each bin is the model's sigma within 4 %."""
    spec, points, incidence, depth = sphere_scan
    residual = radial(points)
    sigma = spec.sigma(incidence, depth)
    u = np.abs(spec.depth_offset(depth))
    by_incidence = binned(
        np.degrees(incidence[u < 0.25]), residual[u < 0.25], sigma[u < 0.25], np.arange(0, 61, 10)
    )
    low = incidence < np.radians(20)
    by_depth = binned(u[low], residual[low], sigma[low], np.linspace(0.0, 1.0, 6))
    for bins in (by_incidence, by_depth):
        assert min(n for *_, n in bins) > 2000, bins
        for (m1, _, se1, _), (m2, _, se2, _) in itertools.pairwise(bins):
            assert m2 > m1 - 3 * np.hypot(se1, se2), bins  # monotone within the bins' noise
        for measured, predicted, _, _ in bins:
            assert measured == pytest.approx(predicted, rel=0.04), bins
    assert by_incidence[-1][0] > 1.4 * by_incidence[0][0]  # 50-60 deg against 0-10 deg
    assert by_depth[-1][0] > 1.4 * by_depth[0][0]  # the depth of field's ends against its middle


def test_zero_noise_puts_every_point_on_the_surface():
    """With no range noise and no pose error (dropouts on), every point lies on the sphere within
    1e-9 m: 750-class frames at several heights and tilts, and a default-scenario run."""
    spec = exact(SPEC_750)
    cell = Workcell.build(SPHERE, spec, ROBOT)
    caster = RayCaster(cell, spec)
    total = 0
    for k, (lift, tilt) in enumerate([(0.0, 0.0), (0.08, 30.0), (-0.08, 45.0)]):
        aim(cell, spec, lift=lift, tilt=np.radians(tilt))
        scan = caster.scan(k)
        assert np.abs(radial(scan.points)).max() < 1e-9
        assert scan.rejected[RejectReason.DROPOUT_INCIDENCE] + scan.rejected[RejectReason.DROPOUT_DEPTH] > 0
        total += len(scan.points)
    assert total > 100_000
    quiet = Scenario.load().with_values(
        {"scanner.noise_mm": 0.0, "scanner.noise_floor_mm": 0.0, "scanner.tracker_error_mm": 0.0,
         "scanner.tracker_jitter_mm": 0.0, "path.beta_max_deg": 10.0, "target.beta_max_deg": 10.0}
    )  # fmt: skip
    run = pipeline.run(quiet.build())
    cloud = np.c_[run.cloud["x"], run.cloud["y"], run.cloud["z"]]
    assert len(cloud) > 10_000 and np.abs(radial(cloud)).max() < 1e-9


def test_dropouts_follow_their_ramps(sphere_scan):
    """The points a scan with dropouts keeps are, ray by ray, a subset of those of the same scan
    without them (separate streams), and per bin the kept share is the model's keep probability."""
    spec = no_pose(SPEC_750)
    keepall = with_errors(spec, dropout_incidence=spec.max_incidence, dropout_depth=1.0, edge_dropout=0.0)
    cell = Workcell.build(SPHERE, spec, ROBOT)
    half = spec.depth_of_field[1] - spec.standoff
    every, kept = [], []
    for k, (lift, tilt) in enumerate([(0.0, 40.0), (0.9, 0.0), (-0.9, 20.0), (0.5, 45.0)]):
        aim(cell, spec, lift=lift * half, tilt=np.radians(tilt))
        a, b = RayCaster(cell, keepall).scan(k), RayCaster(cell, spec).scan(k)
        assert a.rejected[RejectReason.DROPOUT_INCIDENCE :].sum() == 0
        # b's points are a's where kept: the same points (same draws) in the same order.
        assert len(b.points) + b.rejected[RejectReason.DROPOUT_INCIDENCE :].sum() == len(a.points)
        index = {p.tobytes(): i for i, p in enumerate(a.points)}
        chosen = np.zeros(len(a.points), bool)
        chosen[[index[p.tobytes()] for p in b.points]] = True
        every.append((a.incidence, spec.standoff + a.standoff_error))
        kept.append(chosen)
    incidence, depth = (np.concatenate(x) for x in zip(*every, strict=True))
    chosen = np.concatenate(kept)
    p = spec.keep_probability(incidence, depth)
    for low, high in zip(np.linspace(0, 1, 6)[:-1], np.linspace(0, 1, 6)[1:], strict=True):
        rows = (p >= low) & (p < high) if high < 1 else (p >= low)
        n = int(rows.sum())
        assert n > 500
        expected = p[rows].mean()
        spread = np.sqrt(np.sum(p[rows] * (1 - p[rows]))) / n
        assert abs(chosen[rows].mean() - expected) < 4 * spread + 1e-3, (low, n)


def test_edge_dropouts_take_the_rays_next_to_a_silhouette():
    """With edge_dropout 1, exactly the rays within EDGE_RAYS (along their line) of a ray that
    leaves the part are lost: a plate narrower than the stripe, seen from above."""
    base = Scenario.load().with_values({"scanner.model": "coarse", "scanner.points_per_line": 400}).scanner()
    plate = Plate(np.array([1.8, 0.0, 0.3]), np.eye(3), np.array([0.05, 0.3, 0.02]))
    spec = exact(with_errors(base, edge_dropout=0.0))
    cell = Workcell.build(plate, spec, ROBOT)
    aim(cell, spec, at=plate.face_center)
    caster = RayCaster(cell, spec)
    plain = caster.scan(0)
    edged = RayCaster(cell, with_errors(spec, edge_dropout=1.0)).scan(0)
    origin = cell.data.site_xpos[caster.scanner_site]
    directions = caster.fan @ cell.data.site_xmat[caster.scanner_site].reshape(3, 3).T
    _, geomid, _, _ = caster.cast(origin, directions)
    off = ~caster.is_part[geomid].reshape(spec.line_count, spec.points_per_line)
    near = np.zeros_like(off)
    for k in range(1, EDGE_RAYS + 1):
        near[:, k:] |= off[:, :-k]
        near[:, :-k] |= off[:, k:]
    accepted = {p.tobytes() for p in plain.points}
    hits = plain.hits.reshape(spec.line_count, spec.points_per_line, 3)
    expected = sum(
        1 for line, i in zip(*np.nonzero(near), strict=True) if hits[line, i].tobytes() in accepted
    )
    assert edged.rejected[RejectReason.DROPOUT_EDGE] == expected >= 4 * spec.line_count  # 2 a side
    assert len(edged.points) == len(plain.points) - expected


def test_a_frames_points_move_by_one_rigid_pose_error():
    """Noise off, pose error on: a frame's points are its true hits moved by the rotation and
    translation PoseField gives for that frame at the scanner's position (to 1e-12 m); the
    smooth field's rms over the cell is the preset's figure per axis (within 10 %)."""
    spec = with_errors(SPEC_750, noise=0.0, noise_floor=0.0)
    cell = Workcell.build(SPHERE, spec, ROBOT)
    aim(cell, spec)
    moved = RayCaster(cell, spec).scan(5)
    still = RayCaster(cell, exact(spec)).scan(5)
    assert len(moved.points) == len(still.points)
    site = cell.model.site("scanner").id
    origin = cell.data.site_xpos[site]
    rotation_vector, translation = PoseField(spec.errors.pose, FrameStreams(spec.seed), spec.standoff).at(
        5, origin
    )
    expected = origin + (still.points - origin) @ rotation_matrix(rotation_vector).T + translation
    np.testing.assert_allclose(moved.points, expected, atol=1e-12)
    assert np.abs(moved.points - still.points).max() > 1e-6
    field = PoseField(PoseError("tracker", 1.0, 0.0, 2.0), FrameStreams(3), 0.3)
    samples = np.random.default_rng(0).uniform(-30.0, 30.0, (4000, 3))
    values = np.array([field.at(0, x)[1] for x in samples])
    np.testing.assert_allclose(values.std(axis=0), 1.0, rtol=0.1)


def test_robot_mode_takes_the_robots_figures():
    scenario = Scenario.load().with_values(
        {"scanner.referencing": "robot", "scanner.robot_error_mm": 0.4, "scanner.robot_jitter_mm": 0.05}
    )
    pose = scenario.scanner().errors.pose
    assert (pose.referencing, pose.drift, pose.jitter) == ("robot", 0.4e-3, 0.05e-3)
    tracker = Scenario.load().scanner().errors.pose
    assert tracker.referencing == "tracker" and tracker.drift == pytest.approx(0.058e-3)


def test_every_ray_keeps_its_draws():
    """Twice the noise moves the same points twice as far; a frame's points do not depend on the
    frames scanned before it (counter-based streams per frame and term)."""
    spec = no_pose(SPEC_750)
    cell = Workcell.build(SPHERE, spec, ROBOT)
    aim(cell, spec, tilt=np.radians(20.0))
    caster = RayCaster(cell, spec)
    first = caster.scan(3)
    caster.scan(7)
    again = caster.scan(3)
    np.testing.assert_array_equal(first.points, again.points)
    doubled = RayCaster(
        cell, with_errors(spec, noise=2 * spec.errors.noise, noise_floor=2 * spec.errors.noise_floor)
    )
    twice = doubled.scan(3)
    truth = RayCaster(cell, exact(spec)).scan(3).points
    np.testing.assert_allclose(twice.points - truth, 2 * (first.points - truth), atol=1e-15)
    assert not np.array_equal(caster.scan(4).points, first.points)


def test_density_of_a_750_pass_is_what_its_resolution_predicts():
    """A 750-class pass over the default sphere's pole (100 mm/s): points per mm² in a 100 x 20 mm
    patch at the pole within 10 % of lines x (1 / resolution along a line) x (frames per mm
    across), i.e. 14 x 5.399 Hz / (100 mm/s x 0.05 mm x cos 30°) = 17.5 /mm²; the spacing along
    a line and between frames as the preset says."""
    scenario = M750.with_values(
        {"path.strategy": "waypoints", "path.waypoints_deg": [[180.0, 18.0], [0.0, 18.0]]}
    )
    job = scenario.build()
    spec = job.scanner
    run = pipeline.run(job)
    points = np.c_[run.cloud["x"], run.cloud["y"], run.cloud["z"]] - SPHERE.center
    r = SPHERE.radius
    along = r * np.arctan2(points[:, 0], points[:, 2])  # arc along the pass (x-z great circle)
    across = r * np.arcsin(np.clip(points[:, 1] / np.linalg.norm(points, axis=1), -1, 1))
    half_along, half_across = 0.05, 0.01
    inside = (np.abs(along) <= half_along) & (np.abs(across) <= half_across)
    area_mm2 = r**2 * (2 * half_along / r) * 2 * np.sin(half_across / r) * 1e6
    measured = inside.sum() / area_mm2
    speed = job.speed
    predicted = (
        spec.line_count
        * spec.frame_rate
        / (speed * 1e3 * spec.point_spacing * 1e3 * np.cos(spec.cross_angle / 2))
    )
    assert predicted == pytest.approx(17.45, rel=0.01)
    assert measured == pytest.approx(predicted, rel=0.10)
    # Along a line: neighbouring points of the middle frame 0.05 mm apart near the pole.
    frames = np.asarray(run.cloud["frame"])
    middle = frames == np.unique(frames)[len(np.unique(frames)) // 2]
    p = points[middle & (np.abs(across) <= half_across) & (np.abs(along) <= half_along)]
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    steps = steps[steps < 10 * spec.point_spacing]  # within a line
    assert len(steps) > 1000
    assert np.median(steps) == pytest.approx(spec.point_spacing, rel=0.05)
    # Across: frames speed / frame rate apart along the path.
    beam = run.trajectory.beam[run.trajectory.scanning, :3, 3]
    np.testing.assert_allclose(
        np.median(np.linalg.norm(np.diff(beam, axis=0), axis=1)), speed / spec.frame_rate, rtol=0.01
    )


def test_the_750_preset_is_deterministic_across_workers(tmp_path):
    job = M750.with_values(
        {"path.strategy": "waypoints", "path.waypoints_deg": [[180.0, 8.0], [0.0, 8.0], [90.0, 8.0]]}
    ).build()
    clouds = []
    for workers in (1, 2):
        folder = tmp_path / str(workers)
        folder.mkdir()
        pipeline.run(job, workdir=folder, workers=workers)
        clouds.append((folder / "cloud.bin").read_bytes())
    assert len(clouds[0]) > 1_000_000 and clouds[0] == clouds[1]


def test_obstacles_do_not_change_other_rays_draws():
    """A box occluding part of the fan removes those points only: the others keep their noise."""
    spec = no_pose(SPEC_750)
    free = Workcell.build(SPHERE, spec, ROBOT)
    aim(free, spec)
    blocked = workcell_with_boxes(
        SPHERE, spec, [(SPHERE.center + [0.0, 0.1, SPHERE.radius + 0.1], [0.05, 0.05, 0.01])]
    )
    aim(blocked, spec)
    a, b = RayCaster(free, spec).scan(2), RayCaster(blocked, spec).scan(2)
    assert 0 < len(b.points) < len(a.points)
    assert {p.tobytes() for p in b.points} <= {p.tobytes() for p in a.points}
    assert NOISE_TRUNCATION == 4.0
