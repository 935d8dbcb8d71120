"""Coverage that resolves holes, checked against computations of its own: analytic zone areas
from the scanner's ray geometry on the sphere, a Monte Carlo estimate of the gap definition,
one scan evaluated with cells of several sizes, and a scan with a ring left out."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
from helpers import SCENARIOS
from scipy.spatial import cKDTree

from allscan_sim import paths, pipeline, report
from allscan_sim.cloud import xyz
from allscan_sim.coverage import Holes, Sampler, Samples, find_holes
from allscan_sim.scenario import Scenario
from allscan_sim.surfaces import Sphere

GAP = 0.003  # m, target.max_gap_mm of these tests
# The default rings scanned by the coarse preset (frames 3.3 mm apart, no pose error), dense
# enough for a 3 mm gap: only the pole is left unsampled, which the ray geometry predicts.
# (The default scanner's frames are 8.3 mm apart: at 3 mm its laser crosses leave small holes.)
DENSE = {"scanner.model": "coarse", "target.max_gap_mm": GAP * 1e3}


def dense_job():
    return Scenario.load().with_values(DENSE).build()


def fan_beta_range(job, beta: float) -> tuple[float, float]:
    """The polar angles (min, max) the laser fan reaches on the sphere from the nominal pose of a
    ring at ``beta`` (approach -normal, stripe across the ring): what the ring sweeps, since
    turning about the sphere's axis keeps beta. Ray-sphere intersections, nothing of the scan."""
    sphere, scanner = job.surface, job.scanner
    n = sphere.normal(0.0, beta)
    _, e_beta = sphere.tangents(0.0, beta)
    emitter = sphere.point(0.0, beta) + scanner.standoff * n
    world_from_scanner = np.stack([e_beta, np.cross(-n, e_beta), -n], axis=1)
    d = scanner.fan_in_scanner() @ world_from_scanner.T
    oc = emitter - sphere.center
    b = d @ oc
    t = -b - np.sqrt(b * b - (oc @ oc - sphere.radius**2))
    hit_beta = sphere.angles(emitter + t[:, None] * d)[1]
    return float(hit_beta.min()), float(hit_beta.max())


def zone_area(sphere: Sphere, beta_low: float, beta_high: float) -> float:
    return 2.0 * np.pi * sphere.radius**2 * (np.cos(beta_low) - np.cos(beta_high))


@pytest.fixture(scope="module")
def default_run():
    return pipeline.run(dense_job())


@pytest.fixture(scope="module")
def skipped_ring_run():
    """The default rings without the middle one (pass 1)."""
    job = dense_job()
    wp = job.waypoints
    keep = wp.pass_index != 1
    waypoints = paths.Waypoints(wp.points[keep], wp.normals[keep], wp.travel[keep], wp.pass_index[keep])
    return pipeline.run(dataclasses.replace(job, waypoints=waypoints))


def ring_betas(job) -> np.ndarray:
    wp = job.waypoints
    first = np.flatnonzero(np.diff(wp.pass_index, prepend=-1))
    return job.surface.angles(wp.points[first])[1]


def test_sphere_cap_coverage_equals_the_zones_its_rings_sweep(default_run):
    """The rings sweep the cap from the first ring's inner reach outwards; only the polar disc
    inside it, shrunk by the gap, is left: coverage = 1 - that disc's area / the cap's."""
    job = default_run.job
    inner, _ = fan_beta_range(job, ring_betas(job)[0])
    disc = zone_area(job.surface, 0.0, inner - GAP / job.surface.radius)
    expected = 1.0 - disc / job.target.area
    assert default_run.metrics.coverage == pytest.approx(expected, abs=2e-4)
    largest = default_run.metrics.holes.largest
    assert largest is not None and largest.area_mm2 == pytest.approx(disc * 1e6, rel=0.05)
    assert largest.center["beta_deg"] < 0.5  # the pole


def test_coverage_equals_a_monte_carlo_estimate_of_its_definition(default_run):
    """Area-uniform random points of the cap, each asking one k-d tree of all qualified points
    whether one lies within the gap: the fraction equals the coverage (no samples, no blocks)."""
    job, cloud = default_run.job, default_run.cloud
    sphere = job.surface
    rng = np.random.default_rng(3)
    n = 200_000
    u = rng.uniform(np.cos(np.radians(45.0)), 1.0, n)  # area-uniform: cos(beta) uniform
    points = sphere.point(rng.uniform(0, 2 * np.pi, n), np.arccos(u))
    qualified = xyz(cloud)[np.asarray(cloud["quality"]) == 0]
    distance, _ = cKDTree(qualified).query(points, distance_upper_bound=GAP)
    estimate = float(np.mean(distance <= GAP))
    standard_error = np.sqrt(estimate * (1 - estimate) / n)
    assert default_run.metrics.coverage == pytest.approx(estimate, abs=4 * standard_error + 5e-4)


def test_a_skipped_ring_is_reported_as_a_hole_of_its_area_at_its_beta(skipped_ring_run):
    run = skipped_ring_run
    job = run.job
    betas = ring_betas(dense_job())
    _, outer = fan_beta_range(job, betas[0])  # what ring 0 reaches outwards
    inner, _ = fan_beta_range(job, betas[2])  # what ring 2 reaches inwards
    margin = GAP / job.surface.radius
    band = zone_area(job.surface, outer + margin, inner - margin)
    largest = run.metrics.holes.largest
    assert largest is not None
    assert largest.area_mm2 == pytest.approx(band * 1e6, rel=0.10)
    beta = np.radians(largest.center["beta_deg"])
    assert outer < beta < inner and abs(beta - betas[1]) < np.radians(1.5)  # the skipped ring's
    assert largest.width_mm == pytest.approx((inner - outer - 2 * margin) * job.surface.radius * 1e3, rel=0.1)
    assert run.metrics.holes.listed[0] == largest
    assert not run.passed and "max_hole_mm2" in run.failed
    summary = report.summary(run, [])
    assert f"largest {largest.area_mm2:,.0f} mm²" in summary and "beta" in summary
    assert [w.pass_ for w in largest.nearest_waypoints]  # named, with their passes


@pytest.mark.parametrize("scenario", ["default", "mesh_hub"])
def test_coverage_agrees_across_cell_sizes_on_the_same_scan(scenario, tmp_path):
    """One scan evaluated with target cells of several sizes: coverage agrees to 0.05
    percentage points (the stated tolerance; exactly on a sphere, whose samples do not depend
    on the cells), and each cell's sampled fraction adds up to the coverage. (The hub's 10 mm
    cells agree too, to 0.003 points, but take 20 s to make: README.)"""
    base = Scenario.load(SCENARIOS / f"{scenario}.toml")
    sizes = (5.0, 10.0, 20.0) if scenario == "default" else (15.0, 20.0, 40.0)
    run = pipeline.run(base.build())
    coverages = []
    for size in sizes:
        job = dataclasses.replace(base.with_values({"target.cell_mm": size}).build(), waypoints=run.waypoints)
        copy = tmp_path / f"cloud_{size:g}.bin"
        shutil.copy(run.cloud_path, copy)
        again = pipeline.evaluate(
            job,
            run.workcell,
            run.waypoints,
            run.outcome,
            run.trajectory,
            run.scans,
            copy,
            wall={"total": 1.0},
        )
        coverages.append(again.metrics.coverage)
        target = job.target
        weighted = float(again.cell_fraction @ target.areas) / target.area
        assert weighted == pytest.approx(again.metrics.coverage, abs=2e-3)
    assert max(coverages) - min(coverages) <= 5e-4, coverages
    if scenario == "default":
        assert len(set(coverages)) == 1


def test_cell_thresholds_are_fractions_of_the_cells_own_area():
    """Mesh cells differ in area (the hub: from about 150 to 900 mm²); a cell is covered when
    all of its own area is sampled, whatever its size: half a cell's area sampled gives 0.5."""
    job = Scenario.load(SCENARIOS / "mesh_hub.toml").build()
    samples, target = job.samples, job.target
    assert target.areas.max() / target.areas.min() > 3  # far from uniform: why fractions
    sampled = np.zeros(len(samples), dtype=bool)
    small, big = int(np.argmin(target.areas)), int(np.argmax(target.areas))
    for cell in (small, big):
        mine = np.flatnonzero(samples.cells == cell)
        half = np.cumsum(samples.areas[mine]) <= 0.5 * target.areas[cell]
        sampled[mine[half]] = True
    fraction = samples.cell_fraction(sampled, target.centers)
    assert fraction[small] == pytest.approx(0.5, abs=0.02) and fraction[big] == pytest.approx(0.5, abs=0.02)
    sampled[samples.cells == small] = True
    assert samples.cell_fraction(sampled, target.centers)[small] == 1.0


def test_samples_cover_the_target_area_exactly():
    for name in ("default", "mesh_hub"):
        job = Scenario.load(SCENARIOS / f"{name}.toml").build()
        assert job.samples.area == pytest.approx(job.target.area, rel=1e-9)
        assert np.all(job.samples.cells >= 0) and np.all(job.samples.cells < len(job.target))


def test_a_band_of_missing_points_is_a_hole_of_the_band_minus_the_gap():
    """Synthetic points on a dense grid of a unit sphere's cap, none in a band: the hole is the
    band shrunk by the gap on both sides, at its middle."""
    sphere = Sphere(np.zeros(3), 1.0)
    target = sphere.target_cells(0.05, beta_max=np.radians(60))
    gap = 0.01
    samples = Samples.of(target, gap / 2)
    fine = sphere.target_cells(0.002, beta_max=np.radians(60)).centers  # 2 mm apart: denser than the gap
    beta = sphere.angles(fine)[1]
    low, high = np.radians(20.0), np.radians(30.0)
    points = fine[(beta < low) | (beta > high)]
    sampler = Sampler(samples, gap)
    sampler.mark(points, np.zeros(len(points), dtype=int))
    holes = find_holes(samples, sampler.sampled)
    band = zone_area(sphere, low + gap, high - gap)
    assert len(holes) == 1 and holes.area[0] == pytest.approx(band, rel=0.02)
    assert sampler.fraction == pytest.approx(1 - band / target.area, abs=2e-3)
    assert np.degrees(sphere.angles(holes.center[0])[1]) == pytest.approx(25.0, abs=0.5)
    assert holes.width[0] == pytest.approx(np.radians(10.0) - 2 * gap, rel=0.1)


def test_no_points_no_coverage_one_hole():
    sphere = Sphere(np.zeros(3), 1.0)
    target = sphere.target_cells(0.1, beta_max=np.radians(30))
    samples = Samples.of(target, 0.02)
    sampler = Sampler(samples, 0.04)
    sampler.mark(np.zeros((0, 3)), np.zeros(0, dtype=int))
    holes = find_holes(samples, sampler.sampled)
    assert sampler.fraction == 0.0 and len(holes) == 1
    assert holes.area[0] == pytest.approx(target.area)
    full = find_holes(samples, np.ones(len(samples), dtype=bool))
    assert isinstance(full, Holes) and len(full) == 0
