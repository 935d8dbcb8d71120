"""Wrong results on real CAD parts (issue 11), as physics: parts made with trimesh.creation and
trimesh.boolean (a box, an L-bracket, a pocketed block), scanned in small runs. Each test states
a physical fact of the scan that a wrong implementation breaks."""

from __future__ import annotations

import dataclasses
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import MESH_PART, QUICK_SPHERE, assert_refused, box_mesh, cli_in_process

from allscan_sim import config, outputs, paths, pipeline, report
from allscan_sim.cloud import xyz
from allscan_sim.scenario import Scenario
from allscan_sim.surfaces import MAX_SMALL_FACES, MeshSurface, Sphere

INSIDE = 0.030  # m: a beam point at least this far from its face's edges is "well inside" it
AIM_TOLERANCE_DEG = 0.1
STANDOFF_TOLERANCE_MM = 0.1
TOP = 0.24  # m²: the 600 x 400 mm area every part below shows from above


# -- the parts (mm) -----------------------------------------------------------------------------
def block() -> trimesh.Trimesh:
    return box_mesh((600.0, 400.0, 200.0), (0.0, 0.0, 100.0))


def bracket() -> trimesh.Trimesh:
    """An L-bracket: a 60 mm plate and a 300 mm upright at one end, one solid (boolean union)."""
    plate = box_mesh((600.0, 400.0, 60.0), (0.0, 0.0, 30.0))
    upright = box_mesh((150.0, 400.0, 300.0), (-225.0, 0.0, 150.0))
    return trimesh.boolean.union([plate, upright], engine="manifold")


def pocketed() -> trimesh.Trimesh:
    """The block with a 300 x 240 x 75 mm pocket milled from its top (floor at z = 125 mm)."""
    pocket = box_mesh((300.0, 240.0, 150.0), (0.0, 0.0, 200.0))
    return trimesh.boolean.difference([block(), pocket], engine="manifold")


def subdivided_block(edge: float = 20.0) -> trimesh.Trimesh:
    """The block re-tessellated to edges of at most ``edge`` mm: the same solid, other triangles."""
    vertices, faces = trimesh.remesh.subdivide_to_size(block().vertices, block().faces, max_edge=edge)
    return trimesh.Trimesh(vertices, faces)


def cylinder() -> trimesh.Trimesh:
    """A 400 mm cylinder, 300 mm tall, standing on the floor: a flat top over a faceted side."""
    part = trimesh.creation.cylinder(radius=200.0, height=300.0, sections=64)
    part.apply_translation([0.0, 0.0, 150.0])
    return part


TORUS_R, TORUS_r = 300.0, 100.0  # mm: major and minor radius


def torus() -> trimesh.Trimesh:
    part = trimesh.creation.torus(
        major_radius=TORUS_R, minor_radius=TORUS_r, major_sections=64, minor_sections=32
    )
    part.apply_translation([0.0, 0.0, TORUS_r])
    return part


PARTS = {"box": block, "bracket": bracket, "pocket": pocketed, "cylinder": cylinder}


def part_scenario(tmp_path: Path, mesh: trimesh.Trimesh, name: str = "part", **values) -> Scenario:
    """The mesh written as ``name``.stl beside ``name``.toml (MESH_PART), with ``values`` set
    (dotted keys, double underscores for dots: scanner__noise_mm=0.0)."""
    mesh.export(tmp_path / f"{name}.stl")
    toml = tmp_path / f"{name}.toml"
    toml.write_text(MESH_PART.format(path=f"{name}.stl"))
    scenario = Scenario.load(toml)
    keyed = {key.replace("__", "."): value for key, value in values.items()}
    return scenario.with_values(keyed) if keyed else scenario


def segment_distance(point: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance (S,) of ``point`` (3,) to each segment (S, 2, 3)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - point, axis=1)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between unit vectors (..., 3), robust near 0."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


@dataclasses.dataclass(frozen=True)
class FaceFrame:
    frame: int
    facet: int
    aim_error_deg: float  # beam axis vs the face's inward normal
    standoff_errors_mm: np.ndarray  # |stand-off error| of the frame's points on that face


# A scanner without errors (no noise, no pose error): measured points lie on the part.
EXACT = {
    "scanner__noise_mm": 0.0,
    "scanner__noise_floor_mm": 0.0,
    "scanner__tracker_error_mm": 0.0,
    "scanner__tracker_jitter_mm": 0.0,
}


def facet_of_faces(mesh: trimesh.Trimesh) -> np.ndarray:
    """The flat face (trimesh facet) of every triangle, -1 for a triangle in none."""
    out = np.full(len(mesh.faces), -1)
    for i, faces in enumerate(mesh.facets):
        out[faces] = i
    return out


def flat_face_frames(run: pipeline.Run) -> list[FaceFrame]:
    """Every untilted scan frame whose beam point lies on a flat face of the part, at least
    INSIDE from the face's edges: its aim error and the stand-off errors of its points on the face."""
    mesh = run.job.surface.mesh  # world frame, m
    facet_of = facet_of_faces(mesh)
    tr = run.trajectory
    frames = np.flatnonzero(tr.scanning & tr.reachable)
    frames = frames[run.outcome.tilt[tr.waypoint[frames]] == 0]
    beam_points = tr.beam[frames, :3, 3]
    _, distance, triangle = mesh.nearest.on_surface(beam_points)
    cloud_frames = np.asarray(run.cloud["frame"])
    points = xyz(run.cloud)
    errors = np.abs(np.asarray(run.cloud["standoff_error_mm"], dtype=float))
    out = []
    for f, p, d, t in zip(frames, beam_points, distance, triangle, strict=True):
        facet = facet_of[t]
        if d > 1e-7 or facet < 0:
            continue
        if segment_distance(p, mesh.vertices[mesh.facets_boundary[facet]]).min() < INSIDE:
            continue
        normal = mesh.facets_normal[facet]
        mine = np.flatnonzero(cloud_frames == f)
        on_face = np.abs((points[mine] - p) @ normal) < 1e-6  # noise 0: measured points lie on it
        out.append(
            FaceFrame(int(f), int(facet), float(angle_deg(tr.beam[f, :3, 2], -normal)), errors[mine][on_face])
        )
    return out


# -- 1. aim on flat faces -----------------------------------------------------------------------
@pytest.mark.parametrize("part", list(PARTS))
def test_the_beam_looks_along_the_normal_of_every_flat_face(part, tmp_path):
    """On every flat face that looks up (the target), the untilted frames aim within 0.1° of the
    face's normal and measure its points within 0.1 mm of the stand-off (noise off)."""
    run = pipeline.run(part_scenario(tmp_path, PARTS[part](), **EXACT).build())
    found = flat_face_frames(run)
    mesh = run.job.surface.mesh
    up = {i for i, n in enumerate(mesh.facets_normal) if n[2] > 1 - 1e-9}
    assert up <= {f.facet for f in found}, f"no frame well inside the faces {up - {f.facet for f in found}}"
    aim = np.array([f.aim_error_deg for f in found])
    assert aim.max() < AIM_TOLERANCE_DEG, (
        f"{np.sum(aim >= AIM_TOLERANCE_DEG)} frames off by up to {aim.max():.2f}°"
    )
    standoff = np.concatenate([f.standoff_errors_mm for f in found])
    assert len(standoff) > 1000
    assert standoff.max() < STANDOFF_TOLERANCE_MM
    assert run.metrics.waypoints.tilted == 0


def test_the_aim_does_not_depend_on_the_tessellation(tmp_path):
    """The same box tessellated to 20 mm edges is aimed like the 12-triangle one: along the normal."""
    aims = {}
    for name, mesh in {"coarse": block(), "fine": subdivided_block()}.items():
        (tmp_path / name).mkdir()
        run = pipeline.run(part_scenario(tmp_path / name, mesh, **EXACT).build())
        found = flat_face_frames(run)
        assert len(found) > 50
        aims[name] = max(f.aim_error_deg for f in found)
        assert np.max(np.concatenate([f.standoff_errors_mm for f in found])) < STANDOFF_TOLERANCE_MM
    assert aims["coarse"] < AIM_TOLERANCE_DEG and aims["fine"] < AIM_TOLERANCE_DEG, aims


@pytest.mark.parametrize("part", [*PARTS, "subdivided box"])
def test_waypoint_normals_on_a_flat_top_are_exactly_vertical(part, tmp_path):
    """Raster waypoints on the flat tops carry the normal (0, 0, 1) to 1e-9 (those 1 mm or more
    inside their face; waypoints.csv's nx, ny, nz are these), and so does waypoints.csv."""
    mesh = subdivided_block() if part == "subdivided box" else PARTS[part]()
    job = part_scenario(tmp_path, mesh).build()
    world = job.surface.mesh
    facet_of = facet_of_faces(world)
    _, distance, triangle = world.nearest.on_surface(job.waypoints.points)
    checked = 0
    for p, n, d, t in zip(job.waypoints.points, job.waypoints.normals, distance, triangle, strict=True):
        facet = facet_of[t]
        assert d < 1e-9 and facet >= 0
        if segment_distance(p, world.vertices[world.facets_boundary[facet]]).min() < 1e-3:
            continue
        np.testing.assert_allclose(world.facets_normal[facet], [0.0, 0.0, 1.0], atol=1e-12)
        np.testing.assert_allclose(n, [0.0, 0.0, 1.0], rtol=0, atol=1e-9)
        checked += 1
    assert checked >= 0.8 * len(job.waypoints)


@pytest.mark.parametrize(("crease_deg", "worst_deg"), [(30.0, 1.5), (0.0, 7.0)])
def test_a_curved_surface_is_shaded_smoothly_below_the_crease_angle(crease_deg, worst_deg, tmp_path):
    """A torus tessellated at 11.25° steps: with the default 30° crease angle its waypoint normals
    follow the true torus within 1.5°; with 0 (face normals) they are off by up to half a facet."""
    job = part_scenario(
        tmp_path, torus(), component__crease_angle_deg=crease_deg, target__facing_max_deg=60.0
    ).build()
    local = job.waypoints.points * 1e3 - [1700.0, 0.0, TORUS_r]  # mm, the torus's own frame
    ring = local * [1.0, 1.0, 0.0]
    ring *= TORUS_R / np.linalg.norm(ring, axis=1, keepdims=True)
    true = (local - ring) / np.linalg.norm(local - ring, axis=1, keepdims=True)
    error = angle_deg(job.waypoints.normals, true)
    assert len(error) > 30
    assert error.max() < worst_deg
    if crease_deg == 0.0:
        assert error.max() > 2.0  # faces: the smoothing above is not the tessellation's luck


def test_waypoints_csv_holds_the_exact_normal_of_the_box_top(tmp_path, capsys):
    part_scenario(tmp_path, block())
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(tmp_path / "part.toml"), "--out", str(out), "--no-rrd"], capsys)
    assert code == 0, err
    rows = (out / "waypoints.csv").read_text().splitlines()
    header = rows[0].split(",")
    normals = np.array([[float(r.split(",")[header.index(k)]) for k in ("nx", "ny", "nz")] for r in rows[1:]])
    assert len(normals) > 10
    np.testing.assert_array_equal(np.abs(normals), np.tile([0.0, 0.0, 1.0], (len(normals), 1)))


# -- 2. meridians beyond the equator ------------------------------------------------------------
SPHERE = Sphere(np.array([1.8, 0.0, 0.0]), 0.6358)
SPACING = 0.17  # m between neighbouring passes


def meridian_alphas(wp: paths.Waypoints) -> np.ndarray:
    """The azimuths (rad, [0, 2 pi)) where the meridians cross the equator: two per arc."""
    out = []
    for k in np.unique(wp.pass_index):
        v = wp.points[wp.pass_index == k] - SPHERE.center
        far = v[np.argmax(np.hypot(v[:, 0], v[:, 1]))]  # a point off the pole fixes the arc's plane
        alpha = np.arctan2(far[1], far[0])
        out += [alpha, alpha + np.pi]
    return np.sort(np.mod(out, 2 * np.pi))


@pytest.mark.parametrize("beta_max_deg", [100.0, 120.0, 150.0, 180.0])
def test_meridians_beyond_the_equator_are_counted_at_the_equator(beta_max_deg):
    """The widest circle a path beyond the equator crosses is the equator: as many meridians as
    at 90°, and neighbouring ones at most the pass spacing apart there."""

    def meridians(beta):
        return paths.meridians(SPHERE, beta_max=np.radians(beta), spacing=SPACING, waypoint_spacing=0.04)

    at_equator = meridians(90.0)
    beyond = meridians(beta_max_deg)
    assert beyond.pass_index.max() == at_equator.pass_index.max()
    alphas = meridian_alphas(beyond)
    gaps = np.diff(np.append(alphas, alphas[0] + 2 * np.pi)) * SPHERE.radius  # arc length at the equator
    assert gaps.max() <= SPACING + 1e-9
    _, beta = SPHERE.angles(beyond.points)
    assert beta.max() == pytest.approx(np.radians(beta_max_deg), abs=1e-9)


MERIDIANS = """
[path]
strategy = "meridians"
beta_max_deg = {beta}
speed_mm_s = 500.0
waypoint_spacing_mm = 40.0
[scanner]
points_per_line = 40
[target]
beta_max_deg = 60.0
cell_mm = 40.0
max_gap_mm = 10.0
"""


def test_extending_the_meridians_never_lowers_the_coverage_of_the_same_band():
    """Meridians to 150° scan the 60° cap at least as well as meridians to 60° (what lies under the
    floor only adds unreachable waypoints and collisions)."""
    coverage = {}
    for beta in (60.0, 150.0):
        job = Scenario(config.parse(MERIDIANS.format(beta=beta)), Path.cwd(), "m").build()
        coverage[beta] = pipeline.run(job).metrics.coverage
    assert coverage[150.0] >= coverage[60.0] > 0.5, coverage


# -- 3. metrics that agree ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def sphere_run() -> pipeline.Run:
    return pipeline.run(Scenario(config.parse(QUICK_SPHERE), Path.cwd(), "quick").build())


def test_collision_metrics_count_frames_and_contacts_apart(sphere_run):
    """Synthetic contacts (three contacts in one scan frame, two in another, two pairs in one
    link-move frame): per pair, frames are distinct frames and contacts are contact points;
    the collision frames are the scanning ones plus the link-move ones, and max_collisions checks them."""
    run = sphere_run
    tr = run.trajectory
    simulated = run.scans.frames
    scanning = simulated[tr.scanning[simulated]]
    links = simulated[~tr.scanning[simulated]]
    assert len(scanning) >= 2 and len(links) >= 1
    s1, s2, link = int(scanning[3]), int(scanning[7]), int(links[len(links) // 2])
    contacts = [
        *[(s1, "scanner/housing", "part", 0.001)] * 3,
        *[(s2, "part", "scanner/housing", 0.002)] * 2,  # the same pair, the other order
        (link, "scanner/housing", "part", 0.0005),
        (link, "link2", "link4", 0.004),
    ]
    hit = np.isin(simulated, [s1, s2, link])
    scans = dataclasses.replace(run.scans, collision=hit, collisions=contacts)
    outcome = run.outcome.with_collisions(tr.waypoint[[s1, s2]])
    m = pipeline.evaluate(
        run.job, run.workcell, run.waypoints, outcome, tr, scans, run.cloud_path, wall=run.metrics.wall_time_s
    ).metrics
    c = m.collisions
    assert (c.frames, c.scan_frames, c.link_frames) == (3, 2, 1)
    pairs = {p.bodies: p for p in c.pairs}
    assert set(pairs) == {("part", "scanner/housing"), ("link2", "link4")}
    housing = pairs[("part", "scanner/housing")]
    assert (housing.frames, housing.contacts) == (3, 6)
    assert housing.max_depth_mm == pytest.approx(2.0)
    assert (pairs[("link2", "link4")].frames, pairs[("link2", "link4")].contacts) == (1, 1)
    assert all(p.frames <= p.contacts and p.frames <= c.frames for p in c.pairs)
    checks = run.job.checks.evaluate(m)
    collisions_check = next(ch for ch in checks if ch.name == "max_collisions")
    assert collisions_check.value == 3 and not collisions_check.passed
    text = report.summary(dataclasses.replace(run, metrics=m, checks=checks, outcome=outcome), [])
    assert "collisions: 3 frames (2 scanning, 1 in link moves)" in text
    assert "FAIL max_collisions: 3 <= 0" in text
    assert f"{m.waypoints.collision} in collision while scanning" in text and m.waypoints.collision >= 1


def summary_numbers(text: str) -> dict[str, float]:
    """The numbers of a CLI summary: collision frames, density p5, scan / travel / total time."""
    found = {}
    frames = re.search(r"collisions: (\d+) frames \((\d+) scanning, (\d+) in link moves\)", text)
    if frames:
        found.update(zip(("frames", "scan_frames", "link_frames"), map(int, frames.groups()), strict=True))
    elif "collisions: none" in text:
        found.update(frames=0, scan_frames=0, link_frames=0)
    density = re.search(r"density p5 ([\d.]+) /mm² \(median ([\d.]+)\)", text)
    assert density, text
    found["p5"], found["median"] = map(float, density.groups())
    times = re.search(r"time: scan ([\d.]+) s(?: \([^)]*\))? \+ travel ([\d.]+) s = ([\d.]+) s", text)
    assert times, text
    found["scan"], found["travel"], found["total"] = map(float, times.groups())
    return found


def test_the_summary_agrees_with_metrics_json_in_a_scene_with_collisions(sphere_run, tmp_path):
    """A run with contacts (the planner avoids every contact it knows of, so they are put into a
    real run's scans: two frames scanning, one in a link move): the summary's collision frames are
    metrics.json's and max_collisions's; joints.csv marks the same frames; the density shown is
    the p5 the check uses; the time is scan + travel."""
    run = sphere_run
    tr = run.trajectory
    simulated = run.scans.frames
    scanning, links = simulated[tr.scanning[simulated]], simulated[~tr.scanning[simulated]]
    s1, s2, link = int(scanning[3]), int(scanning[7]), int(links[len(links) // 2])
    contacts = [
        (s1, "scanner/housing", "part", 0.001),
        (s2, "part", "link5", 0.002),
        (link, "link2", "link4", 0.004),
    ]
    scans = dataclasses.replace(run.scans, collision=np.isin(simulated, [s1, s2, link]), collisions=contacts)
    outcome = run.outcome.with_collisions(tr.waypoint[[s1, s2]])
    collided = pipeline.evaluate(
        run.job, run.workcell, run.waypoints, outcome, tr, scans, run.cloud_path, wall=run.metrics.wall_time_s
    )
    out = tmp_path / "out"
    out.mkdir()
    text = report.summary(collided, outputs.write_run(collided, out, staging=tmp_path))
    doc = json.loads((out / "metrics.json").read_text())
    mj, checks = doc["metrics"], {c["name"]: c for c in doc["checks"]}
    shown = summary_numbers(text)
    c = mj["collisions"]
    assert (c["frames"], c["scan_frames"], c["link_frames"]) == (3, 2, 1)
    assert shown["frames"] == c["frames"] == checks["max_collisions"]["value"]
    assert (shown["scan_frames"], shown["link_frames"]) == (c["scan_frames"], c["link_frames"])
    assert f"FAIL max_collisions: {c['frames']:,} <= 0" in text
    for pair in c["pairs"]:
        assert 1 <= pair["frames"] <= min(pair["contacts"], c["frames"])
    rows = [r.split(",") for r in (out / "joints.csv").read_text().splitlines()]
    header, rows = rows[0], rows[1:]
    hit = [r for r in rows if r[header.index("collision")] == "1"]
    assert len(hit) == c["frames"]
    assert sum(r[header.index("scanning")] == "0" for r in hit) == c["link_frames"]
    assert shown["p5"] == pytest.approx(mj["density_per_mm2"]["p5"], abs=5e-4)
    assert checks["min_density_per_mm2"]["value"] == mj["density_per_mm2"]["p5"]
    assert shown["scan"] == pytest.approx(mj["scan_time_s"], abs=0.05)
    assert shown["travel"] == pytest.approx(mj["travel_time_s"], abs=0.05)
    assert mj["scan_time_s"] + mj["travel_time_s"] == pytest.approx(mj["total_time_s"], rel=1e-9)
    assert shown["total"] == pytest.approx(mj["total_time_s"], abs=0.05)


# -- 5. degenerate paths ------------------------------------------------------------------------
WAYPOINTS = QUICK_SPHERE.replace("[path]\n", '[path]\nstrategy = "waypoints"\nwaypoints_deg = {points}\n')


@pytest.mark.parametrize(
    "points",
    ["[[180.0, 20.0]]", "[[180.0, 20.0], [180.0, 20.0]]", "[[180.0, 20.0], [180.0, 20.0], [180.0, 20.0]]"],
)
def test_a_lone_or_repeated_waypoint_is_scanned_as_one_view(points):
    """One waypoint, or one point given several times: one scan frame at it, with points."""
    run = pipeline.run(Scenario(config.parse(WAYPOINTS.format(points=points)), Path.cwd(), "view").build())
    tr = run.trajectory
    scan = np.flatnonzero(tr.scanning & tr.reachable)
    assert len(scan) == 1
    assert run.metrics.scan_frames == 1 and run.metrics.points > 0
    assert np.all(run.cloud["frame"] == scan[0])
    np.testing.assert_allclose(tr.beam[scan[0], :3, 3], SPHERE.point(np.pi, np.radians(20.0)), atol=1e-9)
    assert "min_points" not in run.failed


def test_a_part_above_the_reach_gives_unreachable_waypoints_and_fails(tmp_path, capsys):
    """A box lifted to 10.5 m: the raster still has waypoints (from the part's top), all reported
    unreachable; the run measures no point, so min_points fails too: exit 1, not an empty pass."""
    block().export(tmp_path / "part.stl")
    toml = tmp_path / "lifted.toml"
    toml.write_text(MESH_PART.format(path="part.stl").replace("[1700.0, 0.0, 0.0]", "[1700.0, 0.0, 10500.0]"))
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(toml), "--out", str(out), "--no-rrd"], capsys)
    assert code == 1, err
    assert "max_unreachable" in err and "min_points" in err
    doc = json.loads((out / "metrics.json").read_text())
    wp = doc["metrics"]["waypoints"]
    assert wp["total"] > 0 and wp["unreachable"] == wp["total"]
    assert doc["metrics"]["points"] == 0 and doc["metrics"]["coverage"] == 0.0
    assert doc["passed"] is False
    rows = (out / "waypoints.csv").read_text().splitlines()[1:]
    assert len(rows) == wp["total"] and all(",unreachable," in r for r in rows)
    z = [float(r.split(",")[4]) for r in rows]
    assert z == pytest.approx([10700.0] * len(z))  # on the lifted box's top


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ("camera_positions_mm = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]", "scanner.camera_positions_mm"),
        ("camera_positions_mm = [[0.0, 0.0, 100.0], [0.0, 0.0, -50.0]]", "scanner.camera_positions_mm"),
        ("noise_mm = 50.0", "scanner.noise_mm"),
    ],
)
def test_a_physically_impossible_scanner_is_refused(values, key, tmp_path, capsys):
    """No baseline (cameras on the laser's axis) cannot triangulate; 50 mm noise is no scanner."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(QUICK_SPHERE.replace("[scanner]\n", f"[scanner]\n{values}\n"))
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(out)], capsys)
    assert_refused(code, err, out, re.escape(key))


# -- 6. the noise seed does not re-partition the target -----------------------------------------
def test_the_noise_seed_leaves_the_mesh_target_cells_alone(tmp_path):
    scenario = part_scenario(tmp_path, block())
    targets = [scenario.with_seed(seed).build().target for seed in (1, 2, 3)]
    for other in targets[1:]:
        np.testing.assert_array_equal(other.areas, targets[0].areas)
        np.testing.assert_array_equal(other.centers, targets[0].centers)
    moved = scenario.with_values({"target.seed": 7}).build().target
    assert len(moved) != len(targets[0]) or not np.array_equal(moved.centers, targets[0].centers)
    assert moved.area == pytest.approx(targets[0].area, rel=1e-12)


def test_without_noise_the_coverage_does_not_depend_on_the_seed(tmp_path):
    """Coverage differences across seeds come from the noise alone: with none, every seed scans alike."""
    scenario = part_scenario(tmp_path, block(), **EXACT)
    runs = [pipeline.run(scenario.with_seed(seed).build()) for seed in (1, 2, 3)]
    for run in runs[1:]:
        assert run.metrics.coverage == runs[0].metrics.coverage
        np.testing.assert_array_equal(np.asarray(run.cloud), np.asarray(runs[0].cloud))


# -- 7. self-intersecting meshes, facing_max_deg = 0 ---------------------------------------------
@pytest.mark.parametrize(
    "boxes",
    [
        [((600.0, 400.0, 200.0), (0.0, 0.0, 100.0)), ((600.0, 400.0, 200.0), (300.0, 0.0, 100.0))],
        [((600.0, 100.0, 100.0), (0.0, 0.0, 50.0)), ((100.0, 600.0, 100.0), (0.0, 0.0, 50.0))],
        [((600.0, 400.0, 200.0), (0.0, 0.0, 100.0)), ((100.0, 100.0, 50.0), (0.0, 0.0, 100.0))],
    ],
    ids=["shifted", "crossed", "nested"],
)
def test_overlapping_solids_are_refused(boxes, tmp_path, capsys):
    """Two boxes concatenated without a union (their area would count twice; a box inside the
    other adds a hidden top): refused naming component.path, with 'overlap'."""
    trimesh.util.concatenate([box_mesh(*b) for b in boxes]).export(tmp_path / "two.stl")
    scenario = tmp_path / "two.toml"
    scenario.write_text(MESH_PART.format(path="two.stl"))
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(out)], capsys)
    assert_refused(code, err, out, r"component\.path: .*overlap")


def test_separate_solids_are_accepted_and_their_areas_add(tmp_path):
    two = trimesh.util.concatenate([block(), box_mesh((200.0, 200.0, 100.0), (500.0, 0.0, 50.0))])
    job = part_scenario(tmp_path, two, target__facing_max_deg=0.0).build()
    assert job.target.area == pytest.approx(TOP + 0.04, rel=1e-9)


@pytest.mark.parametrize(
    ("part", "wpr"),
    [("box", [0.0, 0.0, 0.0]), ("bracket", [0.0, 0.0, 0.0]), ("pocket", [0.0, 0.0, 0.0]),
     ("subdivided box", [0.0, 0.0, 0.0]), ("box", [10.0, -7.0, 33.0]), ("pocket", [0.0, 20.0, 0.0])],
)  # fmt: skip
def test_facing_max_zero_keeps_every_face_that_looks_that_way(part, wpr, tmp_path):
    """facing_max_deg = 0 keeps the whole area facing exactly `facing` (in the part's frame),
    600 x 400 mm² from above for each part, whatever the pose's rounding."""
    mesh = subdivided_block() if part == "subdivided box" else PARTS[part]()
    job = part_scenario(
        tmp_path, mesh, target__facing_max_deg=0.0, component__pose__wpr_deg=wpr, target__cell_mm=100.0
    ).build()
    assert job.target.area == pytest.approx(TOP, rel=1e-6)


# -- subdivision limits --------------------------------------------------------------------------
def test_one_millimetre_cells_on_the_box_are_refused_quickly(tmp_path, capsys):
    part_scenario(tmp_path, block())
    toml = tmp_path / "fine.toml"
    toml.write_text(MESH_PART.format(path="part.stl").replace("cell_mm = 40.0", "cell_mm = 1.0"))
    out = tmp_path / "out"
    start = time.perf_counter()
    code, _, err = cli_in_process(["run", str(toml), "--out", str(out)], capsys)
    assert time.perf_counter() - start < 10.0
    assert_refused(code, err, out, r"target\.cell_mm: .*small faces")


def test_an_edge_longer_than_1024_half_cells_subdivides():
    """A sliver (one edge 1.1 m, the far corner 10 mm wide) at 1 mm edges: more than the ten
    halvings trimesh allows by default (its old 'max_iter exceeded' crash), but few faces."""
    vertices = np.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    surface = MeshSurface(trimesh.Trimesh(vertices, faces))
    max_edge = 0.001
    assert surface.mesh.edges_unique_length.max() > 1024 * max_edge
    small_vertices, small_faces = surface.subdivided(max_edge)
    assert len(small_faces) <= MAX_SMALL_FACES
    edges = small_vertices[small_faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)]
    assert np.linalg.norm(edges[:, 0] - edges[:, 1], axis=1).max() <= max_edge * (1 + 1e-9)
    area = trimesh.Trimesh(small_vertices, small_faces, process=False).area
    assert area == pytest.approx(surface.mesh.area, rel=1e-9)
