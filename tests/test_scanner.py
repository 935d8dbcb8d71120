"""The laser line scanner: fan geometry, acceptance tests per reason, noise, and MuJoCo rays."""

from __future__ import annotations

import dataclasses
import platform

import mujoco
import numpy as np
import pytest
import trimesh
from helpers import ROBOT, SCENARIOS, workcell_of, workcell_with_boxes

from allscan_sim import embree, kinematics, workcell
from allscan_sim.errormodel import NOISE_TRUNCATION, truncated_normal
from allscan_sim.errors import ScenarioError, SpecError
from allscan_sim.planning import tool_poses
from allscan_sim.raycast import REJECT_REASONS, RayCaster, RejectReason
from allscan_sim.scanner import LaserLineScanner
from allscan_sim.scenario import Scenario
from allscan_sim.surfaces import Sphere
from allscan_sim.workcell import Workcell

SPHERE = Sphere(np.array([1.8, 0.0, 0.0]), 0.6358)
SCANNER = Scenario.load().scanner()  # the default spec (the thesis's MetraSCAN-R)
SHIPPED = sorted(SCENARIOS.glob("*.toml"))
NO_POSE_ERROR = dataclasses.replace(SCANNER.errors.pose, drift=0.0, jitter=0.0)
EXACT = dataclasses.replace(SCANNER.errors, noise=0.0, noise_floor=0.0, pose=NO_POSE_ERROR)


def scanner(**changes) -> LaserLineScanner:
    return dataclasses.replace(SCANNER, **changes)


def make_cell(spec: LaserLineScanner, obstacle: tuple | None = None) -> Workcell:
    """The sphere's cell with the sites of ``spec``; ``obstacle`` (pos, half sizes): a static box
    in the floor's group."""
    return workcell_with_boxes(SPHERE, spec, [] if obstacle is None else [obstacle])


def aim(cell: Workcell, point, normal, travel=(0.0, 1.0, 0.0), *, tilt=0.0, lift=0.0, standoff=None) -> None:
    """Put the beam point ``lift`` (m) above ``point`` along ``normal``, approach -normal, tilted."""
    normal = np.asarray(normal, float)
    pose = tool_poses(
        (np.asarray(point) + lift * normal)[None],
        normal[None],
        np.asarray(travel, float)[None],
        tilt,
        0.0,
        0.0,
    )[0]
    standoff = SCANNER.standoff if standoff is None else standoff
    cell.set_joints(kinematics.ik_nearest(pose, ROBOT.start, standoff=standoff, limits=ROBOT.limits))


def top_of_sphere():
    return SPHERE.center + [0.0, 0.0, SPHERE.radius], np.array([0.0, 0.0, 1.0])


def test_fan_reaches_the_stripe_at_the_standoff():
    spec = scanner(points_per_line=11, lines=2, cross_angle=np.radians(60))
    fan = spec.fan_in_scanner()
    assert fan.shape == (22, 3)
    np.testing.assert_allclose(np.linalg.norm(fan, axis=1), 1.0, atol=1e-15)
    at_standoff = fan * (spec.standoff / fan[:, 2:3])
    lines = at_standoff.reshape(2, 11, 3)
    for line, angle in zip(lines, spec.line_angles, strict=True):
        np.testing.assert_allclose(np.linalg.norm(line[-1] - line[0]), spec.stripe_length, atol=1e-12)
        np.testing.assert_allclose(line[5, :2], 0.0, atol=1e-15)  # lines cross at the beam point
        direction = (line[-1] - line[0]) / spec.stripe_length
        np.testing.assert_allclose(direction, [np.cos(angle), np.sin(angle), 0.0], atol=1e-12)
    np.testing.assert_allclose(spec.swath_width, spec.stripe_length * np.cos(np.radians(30)))


def test_a_standoff_outside_the_depth_of_field_is_a_spec_error():
    with pytest.raises(
        SpecError, match=r"standoff: 600 mm lies outside the depth of field \[275, 525\] mm"
    ) as info:
        scanner(standoff=0.6)
    assert info.value.field == "standoff"
    with pytest.raises(ScenarioError, match=r"scanner.standoff_mm: 600 mm lies outside the depth of field"):
        Scenario.load().with_values({"scanner.standoff_mm": 600.0})


def test_scan_of_the_sphere_top_accepts_every_ray_on_the_surface():
    spec = scanner(points_per_line=101, errors=dataclasses.replace(SCANNER.errors, pose=NO_POSE_ERROR))
    cell = make_cell(spec)
    aim(cell, *top_of_sphere())
    frame = RayCaster(cell, spec).scan(0)
    assert len(frame.points) == spec.rays_per_frame
    assert frame.rejected.sum() == 0
    deviation = np.abs(np.linalg.norm(frame.points - SPHERE.center, axis=1) - SPHERE.radius)
    sigma = spec.sigma(frame.incidence, spec.standoff + frame.standoff_error)
    assert np.all(deviation <= NOISE_TRUNCATION * sigma + 1e-7)  # noise cut at 4 sigma_n, off the surface
    centre = np.argmin(frame.incidence)
    assert frame.incidence[centre] < 1e-6
    assert abs(frame.standoff_error[centre]) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(frame.normals, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize(
    ("reason", "setup"),
    [
        ("depth_of_field", {"lift": 0.2}),
        ("no_hit", {"point": (1.8, 0.0, 2.2), "normal": (0.0, 0.0, -1.0), "travel": (0.0, 1.0, 0.0)}),
        ("not_part", {"point": (1.0, -1.0, 0.0), "normal": (0.0, 0.0, 1.0)}),
        ("incidence", {"tilt": np.radians(75)}),
    ],
)
def test_each_rejection_reason(reason, setup):
    spec = scanner(points_per_line=51, max_incidence=np.radians(60))
    cell = make_cell(spec)
    point, normal = top_of_sphere()
    point = setup.get("point", point)
    normal = setup.get("normal", normal)
    aim(
        cell,
        point,
        normal,
        setup.get("travel", (0.0, 1.0, 0.0)),
        tilt=setup.get("tilt", 0.0),
        lift=setup.get("lift", 0.0),
    )
    frame = RayCaster(cell, spec).scan(0)  # rejected: one count per reason, as REJECT_REASONS
    assert frame.rejected[REJECT_REASONS.index(reason)] > 0.3 * spec.rays_per_frame, frame.rejected
    assert frame.rejected.sum() + len(frame.points) == spec.rays_per_frame


def test_camera_occlusion_and_the_one_camera_mode():
    both = scanner(points_per_line=51, cameras_required="both")
    point, normal = top_of_sphere()
    # A slab between camera_left and the surface, clear of the laser fan (camera baseline along
    # the travel direction y, laser fan in the x-z plane).
    probe = make_cell(both)
    aim(probe, point, normal)
    camera = probe.site_pose("camera_left")[:3, 3]
    slab_at = camera + 0.25 * (point - camera)  # a quarter of the way: clear of the laser fan
    cell = make_cell(both, obstacle=(slab_at, [0.2, 0.03, 0.01]))
    aim(cell, point, normal)
    occluded = RayCaster(cell, both).scan(0)
    assert occluded.rejected[RejectReason.CAMERA_OCCLUDED] > 0.5 * both.rays_per_frame
    one = dataclasses.replace(both, cameras_required="one")
    cell_one = make_cell(one, obstacle=(slab_at, [0.2, 0.03, 0.01]))
    aim(cell_one, point, normal)
    seen_by_one = RayCaster(cell_one, one).scan(0)
    assert seen_by_one.rejected[RejectReason.CAMERA_OCCLUDED] == 0
    assert len(seen_by_one.points) == one.rays_per_frame


def test_the_robot_occludes_the_laser():
    """A scanner looking back at its own robot measures no part points through the arm."""
    spec = scanner(points_per_line=51)
    cell = make_cell(spec)
    cell.set_joints(ROBOT.start)
    caster = RayCaster(cell, spec)
    pose = cell.site_pose("scanner")
    link4 = cell.data.body("link4").xpos
    _, geomid, _, _ = caster.cast(
        pose[:3, 3], ((link4 - pose[:3, 3]) / np.linalg.norm(link4 - pose[:3, 3]))[None]
    )
    assert geomid[0] >= 0 and cell.model.geom_bodyid[geomid[0]] in {
        cell.model.body(f"link{i}").id for i in (3, 4, 5)
    }
    # The scanner's own body is never hit: a ray from the emitter backwards through it.
    back = -pose[:3, 2]
    _, geomid, _, _ = caster.cast(pose[:3, 3], back[None])
    assert cell.model.geom_bodyid[geomid[0]] != cell.scanner_body


def test_noise_is_seeded_per_frame():
    spec = scanner(points_per_line=51)
    cell = make_cell(spec)
    aim(cell, *top_of_sphere())
    caster = RayCaster(cell, spec)
    a, b, c = caster.scan(3), caster.scan(3), caster.scan(4)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)
    exact = RayCaster(cell, dataclasses.replace(spec, errors=EXACT)).scan(3)
    np.testing.assert_allclose(np.linalg.norm(exact.points - SPHERE.center, axis=1), SPHERE.radius, atol=1e-9)
    z = truncated_normal(np.random.default_rng(0), 200_000)
    assert np.abs(z).max() <= 4.0 and abs(z.std() - 0.9993) < 0.01  # sd of N(0,1) cut at 4


# embreex is a dependency where it has wheels (pyproject.toml's marker): there it must load.
needs_embree = pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64", "arm64"), reason="embreex has no wheel for this platform"
)


@needs_embree
def test_embree_part_rays_equal_mujoco_mesh_rays(rng):
    """Mesh parts are cast with Embree: ray by ray it agrees with MuJoCo's own mesh rays."""
    assert embree.available()
    job = Scenario.load(SCENARIOS / "mesh_hub.toml").build()
    spec = job.scanner
    cell = Workcell.build(job.surface, spec, job.robot)
    cell.set_joints(np.array([0.0, 0.2, 0.3, 0.0, -1.2, 0.0]))
    fast, plain = RayCaster(cell, spec), RayCaster(cell, spec, use_embree=False)
    assert fast.part_mesh is not None and plain.part_mesh is None
    part_hits = 0
    for _ in range(40):
        origin = rng.uniform([1.2, -0.5, 0.3], [2.2, 0.5, 1.5])
        directions = rng.normal(size=(250, 3)) + [0.0, 0.0, -1.0]
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        d1, g1, n1, _ = (a.copy() for a in fast.cast(origin, directions))
        d2, g2, n2, _ = (a.copy() for a in plain.cast(origin, directions))
        np.testing.assert_array_equal(g1, g2)
        np.testing.assert_allclose(d1, d2, atol=1e-6)  # Embree is single precision
        on_part = fast.is_part[g1]
        np.testing.assert_allclose(n1[on_part], n2[on_part], atol=1e-4)  # MuJoCo keeps meshes in float32
        part_hits += int(on_part.sum())
    assert part_hits > 800


@needs_embree
def test_embree_casts_split_over_threads_equal_one_thread(rng, monkeypatch):
    """A large cast is split over the cores' threads: the same faces and distances, bit for bit,
    as one call on one thread (a worker process's)."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    part = embree.MeshIntersector(mesh.vertices, mesh.faces, mesh.face_normals)
    directions = rng.normal(size=(50_001, 3)) * [0.3, 0.3, 0.0] + [0.0, 0.0, -1.0]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origin = np.array([0.01, -0.02, 0.6])
    monkeypatch.setattr(embree, "MIN_THREAD_RAYS", 1_000)
    monkeypatch.setattr(embree, "_cores", lambda: 7)  # more threads than cores: still in order
    split = part.cast(origin, directions)
    monkeypatch.setattr(embree, "_one_thread", True)
    alone = part.cast(origin, directions)
    assert (split[1] >= 0).mean() > 0.3
    for a, b in zip(split, alone, strict=True):
        assert a.tobytes() == b.tobytes()


def scene_cells():
    scene = mujoco.MjModel.from_xml_path(str(workcell.models_dir() / "scene.xml"))
    yield "scene.xml", workcell_of(scene, Scenario.load().surface())
    for path in SHIPPED:
        job = Scenario.load(path).build()
        yield path.name, Workcell.build(job.surface, job.scanner, job.robot)


@pytest.mark.parametrize(("name", "cell"), list(scene_cells()), ids=lambda x: x if isinstance(x, str) else "")
def test_multiray_equals_ray_on_every_shipped_scene(name, cell, rng):
    """Guard against mj_multiRay culling bugs (MuJoCo <= 3.4): compare it ray by ray with mj_ray."""
    caster = RayCaster(cell, SCANNER, use_embree=False)
    cell.set_joints(np.array([0.2, 0.3, 0.4, 0.5, -1.2, 0.3]))
    m, d = cell.model, cell.data
    geomid = np.zeros(1, dtype=np.int32)
    groups_hit = []
    part = d.site("part").xpos.copy()
    for batch in range(60):
        origin = rng.uniform([-1.0, -2.0, 0.05], [3.5, 2.0, 3.0])
        directions = rng.normal(size=(250, 3))
        if batch >= 40:  # 20 batches aimed near the part: a small part (the blade) is rarely hit at random
            directions = part - origin + 0.15 * directions
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        dist, ids, _, _ = (a.copy() for a in caster.cast(origin, directions))
        for k in range(len(directions)):
            single = mujoco.mj_ray(
                m, d, origin, directions[k], caster.geomgroup, 1, cell.scanner_body, geomid
            )
            assert ids[k] == geomid[0], (name, k)
            assert dist[k] == pytest.approx(single, abs=1e-12)
        groups_hit.append(m.geom_group[ids[ids >= 0]])
    counts = np.bincount(np.concatenate(groups_hit), minlength=workcell.GROUP_SITES + 1)
    for group in (workcell.GROUP_FLOOR, workcell.GROUP_PART, workcell.GROUP_COLLISION):  # all were compared
        assert counts[group] >= 30, (name, counts)
