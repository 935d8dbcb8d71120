"""Part surfaces (the thesis's sphere, trimesh meshes) and their equal-area target cells.

A :class:`TargetCells` splits the region to be scanned into cells of about equal area and maps
measured points to cells; coverage (``coverage.py``) counts points per cell. Units: m.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .errors import ScenarioError


@dataclass(frozen=True)
class TargetCells:
    """Cells (M,) of a target region: areas (m²), centres and outward normals (M, 3).

    ``locate(points)`` gives each point's cell index, or -1 outside the region.
    """

    areas: np.ndarray
    centers: np.ndarray
    normals: np.ndarray
    _locate: object  # callable (N, 3) -> (N,) int

    def locate(self, points: np.ndarray) -> np.ndarray:
        return self._locate(np.asarray(points, dtype=float).reshape(-1, 3))

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    def __len__(self) -> int:
        return len(self.areas)


@dataclass(frozen=True)
class Sphere:
    """Sphere P = c + r (cos a sin b, sin a sin b, cos b) (thesis Eq. 60-61); a azimuth, b polar."""

    center: np.ndarray  # (3,) m
    radius: float  # m

    def point(self, alpha, beta) -> np.ndarray:
        """Surface points (..., 3) at azimuth ``alpha`` and polar angle ``beta`` (rad)."""
        return self.center + self.radius * self.normal(alpha, beta)

    @staticmethod
    def normal(alpha, beta) -> np.ndarray:
        alpha, beta = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float))
        return np.stack([np.cos(alpha) * np.sin(beta), np.sin(alpha) * np.sin(beta), np.cos(beta)], axis=-1)

    def angles(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(alpha in [0, 2 pi), beta in [0, pi]) of points (..., 3), projected radially."""
        v = np.asarray(points, dtype=float) - self.center
        alpha = np.mod(np.arctan2(v[..., 1], v[..., 0]), 2.0 * np.pi)
        beta = np.arctan2(np.hypot(v[..., 0], v[..., 1]), v[..., 2])
        return alpha, beta

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Nearest surface points and outward normals (..., 3) of ``points``."""
        v = np.asarray(points, dtype=float) - self.center
        n = v / np.linalg.norm(v, axis=-1, keepdims=True)
        return self.center + self.radius * n, n

    def target_cells(
        self,
        cell_size: float,
        *,
        beta_max: float,
        beta_min: float = 0.0,
        alpha_range: tuple[float, float] = (0.0, 2.0 * np.pi),
    ) -> TargetCells:
        """Equal-area cells (each of area A = region / N, N = round(region / cell_size²)) of the
        zone beta_min <= b <= beta_max, alpha_range[0] <= a < alpha_range[1].

        Zonal partition (after Leopardi's recursive zonal equal-area partition): bands of about
        ``cell_size`` in height, each split into equal azimuth sectors; band edges are placed so
        every cell has exactly area A. A full-azimuth cap starting at the pole gets one polar cell.
        """
        a0, a1 = alpha_range
        width = a1 - a0
        r2 = self.radius**2
        u_top, u_bottom = np.cos(beta_min), np.cos(beta_max)  # u = cos(beta); dA = r² da du
        region = r2 * width * (u_top - u_bottom)
        total = max(1, round(region / cell_size**2))
        cell_area = region / total
        du_per_cell = cell_area / (r2 * width)

        edges, counts = [u_top], []
        remaining = total
        if beta_min == 0.0 and np.isclose(width, 2.0 * np.pi):
            edges.append(u_top - du_per_cell)  # polar cap cell
            counts.append(1)
            remaining -= 1
        if remaining:
            beta_start = np.arccos(edges[-1])
            bands = max(1, round(self.radius * (beta_max - beta_start) / cell_size))
            ideal = np.cos(np.linspace(beta_start, beta_max, bands + 1))  # band edges in u
            cumulative = np.round((edges[-1] - ideal) / du_per_cell).astype(int)
            cumulative[-1] = remaining
            per_band = np.diff(cumulative)
            keep = per_band > 0
            start = edges[-1]
            edges.extend((start - cumulative[1:][keep] * du_per_cell).tolist())
            counts.extend(per_band[keep].tolist())
        edges = np.array(edges)
        edges[-1] = u_bottom
        counts = np.array(counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])

        band = np.repeat(np.arange(len(counts)), counts)
        sector = np.arange(total) - first[band]
        alpha_c = a0 + (sector + 0.5) * width / counts[band]
        beta_c = np.arccos(0.5 * (edges[band] + edges[band + 1]))
        normals = self.normal(alpha_c, beta_c)
        areas = r2 * width / counts[band] * (edges[band] - edges[band + 1])

        def locate(points: np.ndarray) -> np.ndarray:
            v = np.asarray(points, dtype=float) - self.center
            alpha = np.mod(np.arctan2(v[:, 1], v[:, 0]), 2.0 * np.pi)
            u = v[:, 2] / np.sqrt(np.einsum("ij,ij->i", v, v))  # cos(beta)
            b = np.searchsorted(-edges, -u, side="right") - 1  # edges decrease
            a = np.mod(alpha - a0, 2.0 * np.pi)
            inside = (b >= 0) & (b < len(counts)) & (a < width) & (u <= u_top) & (u >= u_bottom)
            b = np.clip(b, 0, len(counts) - 1)
            s = np.minimum((a / width * counts[b]).astype(int), counts[b] - 1)
            return np.where(inside, first[b] + s, -1)

        return TargetCells(areas, self.center + self.radius * normals, normals, locate)


@dataclass(frozen=True)
class MeshSurface:
    """A triangle mesh part in the world frame (m), loaded with trimesh."""

    mesh: trimesh.Trimesh

    @classmethod
    def load(cls, path: Path, *, unit_scale: float, world_from_part: np.ndarray) -> MeshSurface:
        """Load STL/OBJ/PLY at ``path``; scale by ``unit_scale`` (file unit -> m), then place.

        Raises :class:`ScenarioError` (key ``component.path``) if the file is missing, empty,
        not a triangle mesh, or not watertight.
        """
        path = Path(path)
        key = "component.path"
        if not path.is_file():
            raise ScenarioError(f"{key}: mesh file not found: {path}")
        try:
            loaded = trimesh.load_mesh(path, process=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise ScenarioError(f"{key}: cannot read {path} as a mesh (STL, OBJ, PLY): {exc}") from exc
        if isinstance(loaded, trimesh.Scene):
            loaded = loaded.to_mesh() if loaded.geometry else None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ScenarioError(f"{key}: {path} holds no triangles")
        if not loaded.is_watertight:
            raise ScenarioError(f"{key}: {path} is not watertight (closed); a part must be a closed surface")
        mesh = loaded.copy()
        mesh.fix_normals()  # consistent outward winding: ray normals point out of the part
        mesh.apply_scale(unit_scale)
        mesh.apply_transform(world_from_part)
        return cls(mesh)

    def target_cells(
        self,
        cell_size: float,
        *,
        box: np.ndarray | None = None,
        part_from_world: np.ndarray | None = None,
        facing: np.ndarray | None = None,
        facing_max: float = np.pi / 2,
        seed: int = 0,
    ) -> TargetCells:
        """About equal-area cells over the faces selected by ``box`` ((2, 3) min/max corners in the
        frame ``part_from_world`` maps to (default world), tested on face centroids) and ``facing``
        (unit (3,), world: face normal within ``facing_max`` of it).

        The mesh is subdivided to edges <= cell_size / 2; the selected area is sampled with
        N = round(area / cell_size²) seeds (area-weighted, seeded), relaxed by Lloyd iterations,
        and each small selected face goes to its nearest seed: cell area = sum of its faces' areas
        (the areas sum exactly to the region's). A point belongs to the cell of the nearest small
        face (selected or not), so points on unselected faces are outside the region.
        """
        vertices, faces = trimesh.remesh.subdivide_to_size(
            self.mesh.vertices, self.mesh.faces, max_edge=cell_size / 2
        )
        fine = trimesh.Trimesh(vertices, faces, process=False)
        face_areas, face_centers, face_normals = fine.area_faces, fine.triangles_center, fine.face_normals
        selected = np.ones(len(faces), dtype=bool)
        if box is not None:
            local = (
                face_centers
                if part_from_world is None
                else face_centers @ part_from_world[:3, :3].T + part_from_world[:3, 3]
            )
            selected &= np.all((local >= box[0]) & (local <= box[1]), axis=1)
        if facing is not None:
            selected &= face_normals @ facing >= np.cos(facing_max)
        if not selected.any():
            raise ScenarioError("target: no face of the mesh part is inside the target box / facing range")
        areas_in, centers_in = face_areas[selected], face_centers[selected]

        region = areas_in.sum()
        total = max(1, round(region / cell_size**2))
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(areas_in), size=min(total, len(areas_in)), replace=False, p=areas_in / region)
        seeds = centers_in[pick]
        for _ in range(6):  # Lloyd relaxation on the area-weighted face centres
            owner = cKDTree(seeds).query(centers_in)[1]
            weight = np.bincount(owner, areas_in, minlength=len(seeds))
            live = weight > 0
            seeds[live] = _weighted_sums(owner, areas_in, centers_in, len(seeds))[live] / weight[live, None]
        _, owner = np.unique(cKDTree(seeds).query(centers_in)[1], return_inverse=True)  # drop empty seeds
        cells = owner.max() + 1
        areas = np.bincount(owner, areas_in, minlength=cells)
        centers = _weighted_sums(owner, areas_in, centers_in, cells) / areas[:, None]
        normal_sum = _weighted_sums(owner, areas_in, face_normals[selected], cells)
        normals = normal_sum / np.linalg.norm(normal_sum, axis=1, keepdims=True)

        face_owner = np.full(len(faces), -1)
        face_owner[selected] = owner
        tree = cKDTree(face_centers)

        def locate(points: np.ndarray) -> np.ndarray:
            distance, nearest = tree.query(points, distance_upper_bound=cell_size)  # inf if none near
            return np.where(np.isfinite(distance), face_owner[np.minimum(nearest, len(faces) - 1)], -1)

        return TargetCells(areas, centers, normals, locate)


def _weighted_sums(owner: np.ndarray, weights: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Per-owner sums of weights * values (K, 3) -> (n, 3)."""
    return np.stack(
        [np.bincount(owner, weights * values[:, i], minlength=n) for i in range(values.shape[1])], axis=1
    )
