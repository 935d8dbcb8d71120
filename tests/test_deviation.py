"""Deviation from the true part and qualified points: exact distances (analytic on the sphere,
brute force over every triangle on a mesh), zero without noise, the error model's sigma with it,
and the quality limits judged by the scanner's predicted sigma."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from helpers import SCENARIOS
from plyfile import PlyData

from allscan_sim import outputs, pipeline
from allscan_sim.closest import MeshDistance
from allscan_sim.cloud import records, xyz
from allscan_sim.quality import Exclusion, QualityLimits
from allscan_sim.scanner import LaserLineScanner
from allscan_sim.scenario import Scenario

STATS = ("mean_mm", "sigma_mm", "rms_mm", "p5_mm", "p95_mm", "min_mm", "max_mm")


def hub_mesh() -> trimesh.Trimesh:
    return Scenario.load(SCENARIOS / "mesh_hub.toml").surface().mesh


def brute_force(distance: MeshDistance, points: np.ndarray) -> np.ndarray:
    """The signed distance to the nearest of all triangles, one triangle at a time."""
    best = np.full(len(points), np.inf)
    for face in range(len(distance.faces)):
        d = distance.on_faces(points, np.full(len(points), face))
        best = np.where(np.abs(d) < np.abs(best), d, best)
    return best


def test_mesh_distances_equal_the_nearest_triangle_by_brute_force():
    mesh = hub_mesh()
    distance = MeshDistance(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(2)
    surface, face = trimesh.sample.sample_surface(mesh, 1500, seed=4)
    near = surface + rng.normal(0.0, 2e-3, surface.shape)  # around edges too
    exact = brute_force(distance, near)
    with_hint = distance.signed_distance(near, face)
    without = distance.signed_distance(near)
    np.testing.assert_allclose(with_hint, exact, rtol=0, atol=1e-8)  # fcpw picks in single precision
    np.testing.assert_allclose(without, exact, rtol=0, atol=1e-8)
    # Signs: negative inside the part (trimesh's winding test), away from the surface.
    clear = np.abs(exact) > 1e-4
    assert np.array_equal(exact[clear] < 0, mesh.contains(near[clear]))
    # Points on the surface, with their triangle: zero to rounding.
    assert np.abs(distance.signed_distance(surface, face)).max() < 1e-12


def noise_free(name: str) -> pipeline.Run:
    scenario = Scenario.load(SCENARIOS / f"{name}.toml").with_values(
        {"scanner.noise_mm": 0.0, "scanner.noise_floor_mm": 0.0, "scanner.tracker_error_mm": 0.0,
         "scanner.tracker_jitter_mm": 0.0}
    )  # fmt: skip
    return pipeline.run(scenario.build())


@pytest.mark.parametrize("name", ["default", "mesh_hub"])
def test_deviation_of_a_noise_free_scan_is_zero(name):
    run = noise_free(name)
    d = run.metrics.deviation
    assert d.points == run.metrics.points > 100_000
    for key in STATS:
        assert abs(getattr(d, key)) <= 1e-6, (key, getattr(d, key))  # mm: 1e-9 m
    assert d.within_tolerance == 1.0
    assert np.abs(np.asarray(run.cloud["deviation_mm"])).max() <= 1e-6


def test_deviation_with_noise_matches_the_error_models_sigma_on_a_million_points():
    scenario = Scenario.load().with_values({"scanner.points_per_line": 400})
    run = pipeline.run(scenario.build())
    d = run.metrics.deviation
    assert d.points >= 1_000_000
    assert d.predicted_sigma_rms_mm == pytest.approx(run.job.scanner.noise * 1e3)
    assert d.sigma_mm == pytest.approx(d.predicted_sigma_rms_mm, rel=0.05)
    assert abs(d.mean_mm) < 5 * d.sigma_mm / np.sqrt(d.points)
    assert d.rms_mm == pytest.approx(d.sigma_mm, rel=1e-3)
    assert d.p5_mm == pytest.approx(-1.645 * d.sigma_mm, rel=0.05)  # a normal distribution's
    assert d.p95_mm == pytest.approx(1.645 * d.sigma_mm, rel=0.05)
    assert d.max_mm <= 4 * d.predicted_sigma_rms_mm + 1e-6  # truncated at 4 sigma


class GrowingSigma(LaserLineScanner):
    """An error model whose sigma along the normal grows as 1 / cos(incidence): the seam a
    richer model (presets, depth-dependent sigma) replaces."""

    def sigma(self, incidence, depth):
        return self.noise / np.cos(np.asarray(incidence, float)) + 0.0 * np.asarray(depth, float)


def growing(scanner: LaserLineScanner) -> GrowingSigma:
    return GrowingSigma(**{f.name: getattr(scanner, f.name) for f in dataclasses.fields(scanner) if f.init})


def test_the_error_models_sigma_drives_the_noise_the_prediction_and_the_quality_limits():
    scenario = Scenario.load().with_values({"scanner.points_per_line": 400, "target.max_sigma_mm": 0.028})
    job = scenario.build()
    job = dataclasses.replace(job, scanner=growing(job.scanner))
    run = pipeline.run(job)
    d, q = run.metrics.deviation, run.metrics.qualified
    assert d.points >= 1_000_000
    assert d.predicted_sigma_rms_mm > 0.026  # above the noise: it grows with incidence
    assert d.sigma_mm == pytest.approx(d.predicted_sigma_rms_mm, rel=0.05)
    # sigma > 0.028 mm where 1 / cos(incidence) > 1.12: incidence above 26.8 degrees.
    cloud = run.cloud
    incidence = np.asarray(cloud["incidence_deg"], dtype=float)
    limit = np.degrees(np.arccos(0.025 / 0.028))
    by_sigma = np.asarray(cloud["quality"]) == Exclusion.SIGMA
    assert q.excluded["sigma"] == int(by_sigma.sum()) > 0
    assert np.all(incidence[by_sigma] > limit - 1e-3) and np.all(incidence[~by_sigma] <= limit + 1e-3)
    np.testing.assert_allclose(
        np.asarray(cloud["sigma_mm"]), 0.025 / np.cos(np.radians(incidence)), rtol=1e-5
    )


def test_quality_limits_exclude_by_the_first_limit_failed():
    scanner = Scenario.load().scanner()
    limits = QualityLimits(max_sigma=1e-4, max_incidence=np.radians(40), max_depth_offset=0.5)
    # standoff error: 0, 0, 100 mm (0.8 of the far half of 125 mm), incidences 10, 45, 10 degrees.
    points = np.zeros((3, 3))
    cloud = records(points, points, np.radians([10.0, 45.0, 10.0]), np.array([0.0, 0.0, 0.1]), 0)
    sigma, code = limits.classify(cloud, scanner)
    assert list(code) == [Exclusion.QUALIFIED, Exclusion.INCIDENCE, Exclusion.DEPTH_OF_FIELD]
    np.testing.assert_allclose(sigma, scanner.noise)
    strict = dataclasses.replace(limits, max_sigma=1e-5)
    assert list(strict.classify(cloud, scanner)[1]) == [Exclusion.SIGMA] * 3


@pytest.mark.parametrize(
    ("field", "values"),
    [
        ("max_sigma", (0.0, -1e-3, np.nan)),
        ("max_incidence", (0.0, np.pi / 2, 2.0)),
        ("max_depth_offset", (0.0, 1.01)),
    ],
)
def test_quality_limits_refuse_values_outside_their_physical_range(field, values):
    from allscan_sim.errors import SpecError

    good = {"max_sigma": 1e-4, "max_incidence": 0.8, "max_depth_offset": 0.8}
    for value in values:
        with pytest.raises(SpecError) as caught:
            QualityLimits(**{**good, field: value})
        assert caught.value.field == field


def test_cloud_ply_carries_deviation_sigma_quality_and_face(tmp_path):
    run = pipeline.run(Scenario.load().build())
    with outputs.staging_dir(tmp_path) as staging:
        outputs.write_run(run, tmp_path, staging=staging)
    vertex = PlyData.read(str(tmp_path / outputs.CLOUD))["vertex"].data
    for name in ("deviation_mm", "sigma_mm", "quality", "face"):
        assert name in vertex.dtype.names
    points = np.c_[vertex["x"], vertex["y"], vertex["z"]]
    sphere = run.job.surface
    analytic = (np.linalg.norm(points - sphere.center, axis=1) - sphere.radius) * 1e3
    np.testing.assert_allclose(vertex["deviation_mm"], analytic, rtol=0, atol=1e-6)
    assert np.all(vertex["face"] == -1)  # a primitive part
    assert int(np.sum(vertex["quality"] == 0)) == run.metrics.qualified.points
    np.testing.assert_array_equal(xyz(run.cloud), points)
