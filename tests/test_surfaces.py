"""Surfaces: the thesis sphere, mesh parts, equal-area target cells."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from allscan_sim.errors import SpecError
from allscan_sim.surfaces import MeshSurface, Sphere

SPHERE = Sphere(np.array([1.8, 0.0, 0.0]), 0.6358)


def test_sphere_points_follow_thesis_eq_61(rng):
    alpha, beta = rng.uniform(0, 2 * np.pi, 500), rng.uniform(0, np.pi, 500)
    p = SPHERE.point(alpha, beta) - SPHERE.center
    r = SPHERE.radius
    np.testing.assert_allclose(p[:, 0], r * np.cos(alpha) * np.sin(beta), atol=1e-15)
    np.testing.assert_allclose(p[:, 1], r * np.sin(alpha) * np.sin(beta), atol=1e-15)
    np.testing.assert_allclose(p[:, 2], r * np.cos(beta), atol=1e-15)
    a2, b2 = SPHERE.angles(SPHERE.point(alpha, beta))
    np.testing.assert_allclose(b2, beta, atol=1e-12)
    np.testing.assert_allclose(np.cos(a2 - alpha), 1.0, atol=1e-12)


@pytest.mark.parametrize(
    ("cell", "beta_min", "beta_max", "alpha_range"),
    [(0.02, 0.0, 45.0, (0.0, 360.0)), (0.05, 0.0, 90.0, (0.0, 360.0)), (0.03, 10.0, 60.0, (30.0, 200.0))],
)
def test_sphere_cells_have_equal_areas_summing_to_the_zone(cell, beta_min, beta_max, alpha_range, rng):
    a0, a1 = np.radians(alpha_range)
    cells = SPHERE.target_cells(
        cell, beta_max=np.radians(beta_max), beta_min=np.radians(beta_min), alpha_range=(a0, a1)
    )
    zone = SPHERE.radius**2 * (a1 - a0) * (np.cos(np.radians(beta_min)) - np.cos(np.radians(beta_max)))
    np.testing.assert_allclose(cells.area, zone, rtol=1e-12)
    np.testing.assert_allclose(cells.areas, zone / len(cells), rtol=1e-9)  # exactly equal
    np.testing.assert_allclose(cells.areas.mean(), cell**2, rtol=0.05)
    assert np.all(cells.locate(cells.centers) == np.arange(len(cells)))
    # Uniform samples of the whole sphere: inside the zone each lands in a cell, outside in none;
    # each cell gets its area's share.
    n = 400_000
    alpha, beta = rng.uniform(0, 2 * np.pi, n), np.arccos(rng.uniform(-1, 1, n))
    index = cells.locate(SPHERE.point(alpha, beta))
    inside = (beta >= np.radians(beta_min)) & (beta <= np.radians(beta_max)) & (alpha >= a0) & (alpha < a1)
    assert np.array_equal(index >= 0, inside)
    counts = np.bincount(index[index >= 0], minlength=len(cells))
    expected = n * cells.areas / (4 * np.pi * SPHERE.radius**2)
    assert abs(counts.sum() - expected.sum()) < 5 * np.sqrt(expected.sum())
    assert np.all(np.abs(counts - expected) < 6 * np.sqrt(expected) + 1)


def test_sphere_project():
    p, n = SPHERE.project(np.array([[3.0, 0.0, 0.0], [1.8, 0.0, 5.0]]))
    np.testing.assert_allclose(p, [[1.8 + 0.6358, 0, 0], [1.8, 0, 0.6358]], atol=1e-15)
    np.testing.assert_allclose(n, [[1, 0, 0], [0, 0, 1]], atol=1e-15)


def hub_like(tmp_path, name="part.stl", **kwargs):
    mesh = trimesh.creation.cylinder(radius=200.0, height=150.0, sections=64, **kwargs)
    mesh.apply_translation([0, 0, 75.0])
    path = tmp_path / name
    mesh.export(path)
    return mesh, path


def test_mesh_load_scales_and_places(tmp_path):
    mesh, path = hub_like(tmp_path)
    pose = np.eye(4)
    pose[:3, 3] = [1.7, 0.1, 0.0]
    surface = MeshSurface.load(path, unit_scale=1e-3, world_from_part=pose)
    np.testing.assert_allclose(surface.mesh.bounds, mesh.bounds * 1e-3 + [1.7, 0.1, 0.0], atol=1e-12)


def test_mesh_cells_about_equal_area_and_sum_to_the_region(tmp_path):
    _, path = hub_like(tmp_path)
    surface = MeshSurface.load(path, unit_scale=1e-3, world_from_part=np.eye(4))
    up = surface.target_cells(0.03, facing=np.array([0.0, 0.0, 1.0]), facing_max=np.radians(10))
    top_area = surface.mesh.area_faces[surface.mesh.face_normals[:, 2] > 0.99].sum()
    np.testing.assert_allclose(up.area, top_area, rtol=1e-9)  # only the top disc faces up
    assert abs(np.median(up.areas) / 0.03**2 - 1) < 0.25
    assert up.areas.max() / up.areas.min() < 4
    # Points on the top are in cells, points on the side wall are not.
    top = np.array([[0.05, 0.02, 0.15], [-0.1, 0.1, 0.15]])
    side = np.array([[0.2, 0.0, 0.07], [0.0, -0.2, 0.1]])
    assert np.all(up.locate(top) >= 0)
    assert np.all(up.locate(side) == -1)
    everything = surface.target_cells(0.03)
    np.testing.assert_allclose(everything.area, surface.mesh.area, rtol=1e-9)
    boxed = surface.target_cells(0.03, box=np.array([[-1, -1, 0.149], [1, 1, 1]]))
    np.testing.assert_allclose(boxed.area, top_area, rtol=1e-9)


@pytest.mark.parametrize("crease_deg", [0.0, 30.0, 180.0])
def test_mesh_corner_normals_match_a_corner_by_corner_sum(crease_deg):
    """Each corner's normal is the area-weighted sum of the normals of the faces around its vertex
    within the crease angle of its own face (a loop over corners here), also at a UV sphere's
    poles, each shared by 128 faces; there, by symmetry, the smoothed normal is the axis."""
    mesh = trimesh.creation.uv_sphere(radius=0.5, count=[16, 64])
    surface = MeshSurface(mesh, crease_angle=np.radians(crease_deg))
    normals, areas, faces = mesh.face_normals, mesh.area_faces, mesh.faces
    limit = np.cos(np.radians(crease_deg)) - 1e-9
    for f, corners in enumerate(faces):
        for k, v in enumerate(corners):
            around = np.flatnonzero((faces == v).any(axis=1))
            near = around[normals[around] @ normals[f] >= limit]
            expected = (areas[near, None] * normals[near]).sum(axis=0)
            np.testing.assert_allclose(
                surface.corner_normals[f, k], expected / np.linalg.norm(expected), rtol=0, atol=1e-12
            )
    pole = np.flatnonzero(np.isclose(np.abs(mesh.vertices[:, 2]), 0.5))
    assert np.bincount(faces.ravel())[pole].min() == 128
    if crease_deg == 180.0:
        at_pole = np.isin(faces, pole)
        np.testing.assert_allclose(np.abs(surface.corner_normals[at_pole][:, 2]), 1.0, rtol=0, atol=1e-12)


def test_mesh_load_errors(tmp_path):
    """MeshSurface.load names its own field (``path``); the scenario names the key (test_validation)."""
    with pytest.raises(SpecError, match="^path: mesh file not found") as info:
        MeshSurface.load(tmp_path / "missing.stl", unit_scale=1e-3, world_from_part=np.eye(4))
    assert info.value.field == "path"
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(SpecError, match="^path: ") as info:
        MeshSurface.load(empty, unit_scale=1e-3, world_from_part=np.eye(4))
    assert info.value.field == "path"
    text = tmp_path / "notes.obj"
    text.write_text("this is not a mesh\n")
    with pytest.raises(SpecError, match="^path: ") as info:
        MeshSurface.load(text, unit_scale=1e-3, world_from_part=np.eye(4))
    assert info.value.field == "path"
    mesh, _ = hub_like(tmp_path)
    open_mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:-10])
    path = tmp_path / "open.stl"
    open_mesh.export(path)
    with pytest.raises(SpecError, match="^path: .*not watertight") as info:
        MeshSurface.load(path, unit_scale=1e-3, world_from_part=np.eye(4))
    assert info.value.field == "path"
    huge = MeshSurface.load(hub_like(tmp_path)[1], unit_scale=1.0, world_from_part=np.eye(4))
    assert huge.span > 100.0  # read in metres: the scenario layer calls that a unit error (test_scenario)
