"""The sphere fit against an independent least-squares solver (SciPy's), on clouds small enough
for its algebraic start and large enough for its subsample start, with and without a mask."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from allscan_sim import fitting
from allscan_sim.cloud import CloudWriter, chunks, open_cloud, records, xyz

CENTER, RADIUS = np.array([1.8, -0.05, 0.3]), 0.15


def sphere_cloud(count: int, seed: int = 0) -> np.ndarray:
    """Records on a 60 deg cap of the sphere, radial noise 20 um plus a smooth 50 um bend."""
    rng = np.random.default_rng(seed)
    polar = np.arccos(rng.uniform(np.cos(np.radians(60)), 1.0, count))
    azimuth = rng.uniform(0, 2 * np.pi, count)
    u = np.c_[np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
    radial = RADIUS + 20e-6 * rng.standard_normal(count) + 50e-6 * np.sin(3 * azimuth)
    return records(CENTER + radial[:, None] * u, u, np.zeros(count), np.zeros(count), 0)


def reference_fit(points: np.ndarray) -> np.ndarray:
    """(cx, cy, cz, r) minimising sum (|p - c| - r)^2, solved by SciPy to its tightest tolerances."""

    def residual(x):
        return np.linalg.norm(points - x[:3], axis=1) - x[3]

    return least_squares(residual, np.r_[points.mean(axis=0), RADIUS], xtol=1e-15, ftol=1e-15, gtol=1e-15).x


@pytest.mark.parametrize("count", [50_000, fitting.SUBSAMPLE * fitting.MIN_SUBSAMPLED + 3])
@pytest.mark.parametrize("masked", [False, True])
def test_fit_sphere_matches_an_independent_solver(count, masked):
    cloud = sphere_cloud(count)
    keep = np.random.default_rng(1).random(count) > 0.2 if masked else None
    residuals = np.empty(count, dtype=np.float32)
    center, radius = fitting.fit_sphere(cloud, keep=keep, residuals=residuals)
    points = xyz(cloud) if keep is None else xyz(cloud)[keep]
    want = reference_fit(np.ascontiguousarray(points))
    np.testing.assert_allclose(center, want[:3], rtol=0, atol=1e-12)
    assert radius == pytest.approx(want[3], rel=0, abs=1e-12)
    # The residuals are those of the sphere returned, for every record (masked ones included).
    np.testing.assert_array_equal(residuals, fitting.radial_residual_values(cloud, center, radius))


def test_unconverged_fit_still_returns_its_own_residuals():
    cloud = sphere_cloud(20_000)
    residuals = np.empty(len(cloud), dtype=np.float32)
    center, radius = fitting.fit_sphere(
        cloud, iterations=1, start=(CENTER + 1e-3, RADIUS), residuals=residuals
    )
    np.testing.assert_array_equal(residuals, fitting.radial_residual_values(cloud, center, radius))


@pytest.mark.parametrize("count", [100_000, fitting.SUBSAMPLE * fitting.MIN_SUBSAMPLED])
def test_trimmed_fit_is_the_least_squares_sphere_of_the_records_kept(count):
    cloud = sphere_cloud(count)
    for axis in "xyz":  # 50 outliers 5 mm out
        cloud[axis][:50] += 5e-3 * cloud[f"n{axis}"][:50]
    fits = fitting.sphere_fits(cloud, nominal_center=CENTER, nominal_radius=RADIUS)
    assert fits.trimmed.points == len(cloud) - int(fitting.EXCLUDED * len(cloud))
    assert fits.all.residual_max > 1e-3 > 2e-4 > fits.trimmed.residual_max
    residual = fitting.radial_residual_values(cloud, fits.all.center, fits.all.radius)
    keep = fitting._kept(residual, fitting.EXCLUDED)
    assert not keep[:50].any()
    want = reference_fit(np.ascontiguousarray(xyz(cloud)[keep]))
    np.testing.assert_allclose(fits.trimmed.center, want[:3], rtol=0, atol=1e-12)
    assert fits.trimmed.radius == pytest.approx(want[3], rel=0, abs=1e-12)
    kept = fitting.radial_residual_values(cloud, fits.trimmed.center, fits.trimmed.radius)[keep]
    assert fits.trimmed.residual_max == pytest.approx(float(kept.max()), rel=0, abs=1e-15)


def test_chunks_of_a_strided_view_span_at_most_a_chunk_of_the_buffer():
    """Every 16th record of a cloud: each chunk covers at most ``size`` records of the file (its
    pages are what a pass holds resident before they are released), not ``size`` of the view."""
    cloud = sphere_cloud(10_000)
    for view in (cloud, cloud[::16], cloud[::16][::16], cloud[3::7]):
        parts = list(chunks(view, size=256))
        assert sum(len(p) for p in parts) == len(view)
        assert np.concatenate(parts).tobytes() == view.tobytes()
        span = max((len(p) - 1) * p.strides[0] + p.itemsize for p in parts)
        assert span <= 256 * cloud.itemsize


def mapped_kib(path) -> int:
    """Resident KiB of this process's mappings of ``path`` (/proc/self/smaps)."""
    total, inside = 0, False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        if line[:1].isalnum() and "-" in line.split()[0]:  # a mapping's first line
            inside = line.endswith(str(path))
        elif inside and line.startswith("Rss:"):
            total += int(line.split()[1])
    return total


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux's /proc/self/smaps")
def test_sphere_fits_leave_no_page_of_a_mapped_cloud_resident(tmp_path, monkeypatch):
    """The fits read a memory-mapped cloud chunk by chunk, releasing each chunk's pages, the
    left-out records' gather included (an index into the whole map keeps most of it resident):
    nothing of the map is resident at any step's solve."""
    path = tmp_path / "cloud.ply"
    with CloudWriter(path) as writer:
        writer.append(sphere_cloud(fitting.SUBSAMPLE * fitting.MIN_SUBSAMPLED + 3))
    resident, solve = [], fitting._solve
    monkeypatch.setattr(fitting, "_solve", lambda gram: resident.append(mapped_kib(path)) or solve(gram))
    fitting.sphere_fits(open_cloud(path), nominal_center=CENTER, nominal_radius=RADIUS)
    assert len(resident) >= 3 and max(resident) <= 64  # KiB of a 64 MB file
