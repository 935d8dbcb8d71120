r"""Part surfaces: the :class:`Surface` protocol, the thesis's :class:`Sphere` and trimesh
:class:`MeshSurface` parts, their target cells and their charts. Units: m, rad.

Everything that depends on the kind of part lives here, behind the protocols: projecting path
samples onto the part, the chart a planner steers in (surface coordinates, tangents, passes), the
cells of the target region, the mesh a viewer draws, the geom a MuJoCo cell holds, the triangles
a ray caster may take over, and the nominal-shape fit of a measured cloud. The rest of the
package never asks which kind of part it has. :class:`Part` is what a cell needs of any part;
the acceptance test's artefacts (:class:`BallBar`, :class:`Plate`, and the probing
:class:`Sphere`) are parts, the scanned parts are :class:`Surface`\ s.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import mujoco
import numpy as np

from . import decompose, transforms
from .closest import MeshDistance
from .errors import SpecError
from .fitting import SphereFits, sphere_fits
from .limits import MAX_TARGET_CELLS, check_count

if TYPE_CHECKING:
    import trimesh

MAX_SMALL_FACES = 4_000_000  # faces of a subdivided mesh part (target cells, display): ~0.5 GB
MAX_SAMPLES = 10_000_000  # coverage samples of a target region: ~0.5 GB with their tree
SAMPLE_EDGE = 1.5  # mesh coverage samples: faces with edges up to 1.5 sample spacings (~1 spacing²)
CORNER_BLOCK = 400_000  # face corners x neighbours per block when smoothing corner normals (~30 MB)


@dataclass(frozen=True)
class TargetCells:
    """Cells (M,) of a target region: areas (m²), centres and outward normals (M, 3); made with
    cells of about ``cell_size`` (m) a side. ``locate(points)`` gives each point's cell, -1 outside;
    ``sample(spacing)`` samples the region's surface finely (for coverage and holes)."""

    areas: np.ndarray
    centers: np.ndarray
    normals: np.ndarray
    cell_size: float
    _locate: Callable[[np.ndarray], np.ndarray] = field(repr=False)
    _sample: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]] = field(repr=False)

    def locate(self, points: np.ndarray) -> np.ndarray:
        return self._locate(np.asarray(points, dtype=float).reshape(-1, 3))

    def sample(self, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface samples of the target region about ``spacing`` (m) apart: points (S, 3) on
        the surface, the area (S,) m² each stands for (they sum to the region's area) and the
        cell (S,) each lies in. Raises :class:`SpecError` (field ``sample_spacing``) where that
        would take more than MAX_SAMPLES samples."""
        check_count(
            self.area / spacing**2, MAX_SAMPLES, "sample_spacing", "the coverage samples",
            "allow a larger gap",
        )  # fmt: skip
        return self._sample(spacing)

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    def __len__(self) -> int:
        return len(self.areas)


class Chart(Protocol):
    """Surface coordinates (u, v) a planner steers in, and straight passes from a point."""

    def coordinates(self, points: np.ndarray) -> np.ndarray:
        """(u, v) (..., 2) of surface points (..., 3)."""
        ...

    def sweep(
        self, u: float, v: float, direction: float, distances: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Points, normals, travel (N, 3) at ``distances`` (N,) m along the pass from (u, v) in
        ``direction`` (rad); None where the pass leaves the part."""
        ...

    def heading(self, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        """(direction, length) of the pass from surface point ``a`` (3,) to ``b`` (3,)."""
        ...

    def bounds(self, target: TargetCells, margin: float) -> tuple[list[float], list[float]]:
        """(low, high) of (u, v) over the target's cells widened by ``margin`` m."""
        ...

    def place(self, u: float, v: float) -> np.ndarray:
        """A world point (3,) standing for (u, v) in reports, also where it is off the part."""
        ...


class Part(Protocol):
    """What a MuJoCo cell and its ray caster need of a part (world frame, m): every part, the
    scanned ones (:class:`Surface`) and the acceptance test's artefacts."""

    def display_mesh(self, edge: float) -> trimesh.Trimesh:
        """A triangle mesh of the part with edges of about ``edge`` m or shorter, for viewers."""
        ...

    def add_to_spec(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, geom: mujoco.MjsGeom) -> None:
        """Make ``geom`` of ``body`` (world frame) in ``spec`` this part (more geoms of ``body``
        like it where the part has several)."""
        ...

    def ray_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Vertices, faces and outward face normals for a triangle ray caster; None: primitives."""
        ...


class Surface(Part, Protocol):
    """What the package needs of a part to plan and judge a scan of it (world frame, m)."""

    def on_surface(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Path samples (N, 3) interpolated between waypoints, with their normals, moved onto the
        surface where that is exact (a sphere); others are returned as they are."""
        ...

    def project_down(self, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays straight down from ``origins`` (N, 3): points, normals (N, 3) (NaN
        where missed) and hit (N,) bool."""
        ...

    def bounds(self) -> np.ndarray:
        """The world-axis-aligned bounding box (2, 3): min and max corners (m)."""
        ...

    def chart(self, spacing: float) -> Chart:
        """The surface's chart; ``spacing`` (m) is the resolution a pass is sampled with."""
        ...

    def describe(self, points: np.ndarray) -> list[dict]:
        """Labels of surface points (K, 3) for reports: position in mm (and alpha/beta on a sphere)."""
        ...

    def form_fit(self, cloud: np.ndarray) -> SphereFits | None:
        """The least-squares nominal shape of cloud records (all and trimmed), where the part has one."""
        ...

    def signed_distance(self, points: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Exact signed distance (N,) m of ``points`` (N, 3) to the part's surface, positive
        outside; ``faces`` (N,): the triangle each point's ray hit, where known (-1: not known),
        a hint that makes a mesh's query fast."""
        ...


def _position_labels(points: np.ndarray) -> list[dict]:
    return [{"position_mm": [round(float(v) * 1e3, 1) for v in p]} for p in points]


@dataclass(frozen=True)
class Sphere:
    """Sphere P = c + r (cos a sin b, sin a sin b, cos b) (thesis Eq. 60-61); a azimuth, b polar."""

    center: np.ndarray  # (3,) m
    radius: float  # m

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise SpecError("radius", f"must be a positive length, got {self.radius * 1e3:g} mm")

    def point(self, alpha, beta) -> np.ndarray:
        """Surface points (..., 3) at azimuth ``alpha`` and polar angle ``beta`` (rad)."""
        return self.center + self.radius * self.normal(alpha, beta)

    @staticmethod
    def normal(alpha, beta) -> np.ndarray:
        """Outward unit normals (..., 3) at (alpha, beta)."""
        alpha, beta = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float))
        return np.stack([np.cos(alpha) * np.sin(beta), np.sin(alpha) * np.sin(beta), np.cos(beta)], axis=-1)

    @staticmethod
    def tangents(alpha, beta) -> tuple[np.ndarray, np.ndarray]:
        """Unit tangents (..., 3) e_alpha (increasing alpha, east) and e_beta (away from the pole)."""
        alpha, beta = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float))
        ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
        e_alpha = np.stack([-sa, ca, np.zeros_like(ca)], axis=-1)
        return e_alpha, np.stack([ca * cb, sa * cb, -sb], axis=-1)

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

    # -- the Surface protocol ------------------------------------------------------------
    def on_surface(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.project(points)

    def bounds(self) -> np.ndarray:
        return np.stack([self.center - self.radius, self.center + self.radius])

    def project_down(self, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        points = np.full_like(origins, np.nan)
        normals = np.full_like(origins, np.nan)
        rel = origins[:, :2] - self.center[:2]
        h2 = self.radius**2 - np.sum(rel**2, axis=1)
        hit = h2 >= 0
        points[hit] = np.c_[origins[hit, :2], self.center[2] + np.sqrt(h2[hit])]
        normals[hit] = (points[hit] - self.center) / self.radius
        return points, normals, hit

    def chart(self, spacing: float) -> SphereChart:
        return SphereChart(self)

    def describe(self, points: np.ndarray) -> list[dict]:
        out = _position_labels(points)
        alpha, beta = self.angles(points)
        for entry, a, b in zip(out, np.degrees(alpha), np.degrees(beta), strict=True):
            entry.update(alpha_deg=round(float(a), 2), beta_deg=round(float(b), 2))
        return out

    def display_mesh(self, edge: float) -> trimesh.Trimesh:
        import trimesh

        # Icosphere edges are about 1.1 r / 2^n: fine enough for ``edge``, at most 81,920 faces.
        subdivisions = int(np.clip(np.ceil(np.log2(1.1 * self.radius / edge)), 2, 6))
        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=self.radius)
        mesh.apply_translation(self.center)
        return mesh

    def add_to_spec(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, geom: mujoco.MjsGeom) -> None:
        body.pos = self.center
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [self.radius, 0.0, 0.0]

    def ray_mesh(self) -> None:
        return None

    def form_fit(self, cloud: np.ndarray) -> SphereFits | None:
        if len(cloud) < 4:
            return None
        return sphere_fits(cloud, nominal_center=self.center, nominal_radius=self.radius)

    def signed_distance(self, points: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        v = np.asarray(points, dtype=float).reshape(-1, 3) - self.center
        return np.sqrt(np.einsum("ij,ij->i", v, v)) - self.radius

    # -- target cells --------------------------------------------------------------------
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
        check_count(
            region / cell_size**2, MAX_TARGET_CELLS, "cell_size", "the target cells", "choose larger cells"
        )
        total = max(1, round(region / cell_size**2))
        cell_area = region / total
        du_per_cell = cell_area / (r2 * width)

        edge_list, count_list = [u_top], []
        remaining = total
        if beta_min == 0.0 and np.isclose(width, 2.0 * np.pi):
            edge_list.append(u_top - du_per_cell)  # polar cap cell
            count_list.append(1)
            remaining -= 1
        if remaining:
            beta_start = np.arccos(edge_list[-1])
            bands = max(1, round(self.radius * (beta_max - beta_start) / cell_size))
            ideal = np.cos(np.linspace(beta_start, beta_max, bands + 1))  # band edges in u
            cumulative = np.round((edge_list[-1] - ideal) / du_per_cell).astype(int)
            cumulative[-1] = remaining
            per_band = np.diff(cumulative)
            keep = per_band > 0
            start = edge_list[-1]
            edge_list.extend((start - cumulative[1:][keep] * du_per_cell).tolist())
            count_list.extend(per_band[keep].tolist())
        edges = np.array(edge_list)
        edges[-1] = u_bottom
        counts = np.array(count_list)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])

        band = np.repeat(np.arange(len(counts)), counts)
        sector = np.arange(total) - first[band]
        alpha_c = a0 + (sector + 0.5) * width / counts[band]
        beta_c = np.arccos(0.5 * (edges[band] + edges[band + 1]))
        normals = self.normal(alpha_c, beta_c)
        areas = r2 * width / counts[band] * (edges[band] - edges[band + 1])

        locate = _ZoneLocator(self.center, edges, counts, first, a0, width, u_top, u_bottom)
        sample = _ZoneSampler(self, beta_max, beta_min, alpha_range, locate)
        return TargetCells(areas, self.center + self.radius * normals, normals, cell_size, locate, sample)


# Geom group of the convex pieces a concave mesh part collides through (no ray sees them).
COLLISION_PIECES_GROUP = 5


@dataclass(frozen=True)
class MeshSurface:
    """A triangle mesh part in the world frame (m), loaded with trimesh; ``source`` the file it
    came from and ``world_from_file`` the scale and pose that placed it (for its convex pieces,
    cached per file, ``decompose``).

    Surface normals (of path samples, hence the scanner's aim) are the face normals smoothed
    only across edges flatter than ``crease_angle`` (rad): at each corner of a face, the
    area-weighted mean of the normals of the faces around that vertex that lie within
    ``crease_angle`` of the face's own. A flat face of a CAD part keeps its exact normal however
    it is tessellated; a tessellated curved surface is shaded smoothly. 0: face normals only."""

    mesh: trimesh.Trimesh
    source: Path | None = None
    world_from_file: np.ndarray = field(default_factory=lambda: np.eye(4))
    crease_angle: float = np.radians(30.0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.crease_angle <= np.pi:
            raise SpecError(
                "crease_angle", f"must be 0 to 180 degrees, got {np.degrees(self.crease_angle):g}"
            )

    @classmethod
    def load(
        cls,
        path: Path,
        *,
        unit_scale: float,
        world_from_part: np.ndarray,
        crease_angle: float = np.radians(30.0),
    ) -> MeshSurface:
        """Load STL/OBJ/PLY at ``path``; scale by ``unit_scale`` (file unit -> m), then place.

        Raises :class:`SpecError` (field ``path``) if the file is missing, empty, not a triangle
        mesh, not watertight, or made of solids that overlap (their area would count twice).
        """
        import trimesh

        path = Path(path)
        if not path.is_file():
            raise SpecError("path", f"mesh file not found: {path}")
        try:
            loaded = trimesh.load_mesh(path, process=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise SpecError("path", f"cannot read {path} as a mesh (STL, OBJ, PLY): {exc}") from exc
        if isinstance(loaded, trimesh.Scene):
            loaded = loaded.to_mesh() if loaded.geometry else None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise SpecError("path", f"{path} holds no triangles")
        if not loaded.is_watertight:
            raise SpecError("path", f"{path} is not watertight (closed); a part must be a closed surface")
        mesh = loaded.copy()
        mesh.fix_normals()  # consistent outward winding: ray normals point out of the part
        mesh.apply_scale(unit_scale)
        mesh.apply_transform(world_from_part)
        overlap = _overlapping_bodies(mesh)
        if overlap is not None:
            raise SpecError(
                "path",
                f"{path} holds solids that overlap, touch or nest (bodies {overlap[0]} and {overlap[1]}): "
                "their hidden surfaces would count as part of the target; make them one solid (a boolean "
                "union)",
            )
        scale = np.diag([unit_scale, unit_scale, unit_scale, 1.0])
        return cls(mesh, path, np.asarray(world_from_part, dtype=float) @ scale, crease_angle)

    @property
    def span(self) -> float:
        """Diagonal of the bounding box (m)."""
        return float(np.linalg.norm(self.mesh.extents))

    # -- the Surface protocol ------------------------------------------------------------
    def on_surface(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return points, normals

    def project_down(self, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import trimesh

        mesh = self.mesh
        down = np.array([0.0, 0.0, -1.0])
        points = np.full_like(origins, np.nan)
        normals = np.full_like(origins, np.nan)
        locations, ray_index, tri_index = mesh.ray.intersects_location(
            origins, np.broadcast_to(down, origins.shape), multiple_hits=False
        )
        hit = np.zeros(len(origins), dtype=bool)
        hit[ray_index] = True
        points[ray_index] = locations
        # Barycentric interpolation of the hit triangle's corner normals (crease-angle smoothing).
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri_index], locations)
        n = np.einsum("ij,ijk->ik", bary, self.corner_normals[tri_index])
        normals[ray_index] = n / np.linalg.norm(n, axis=1, keepdims=True)
        return points, normals, hit

    @functools.cached_property
    def corner_normals(self) -> np.ndarray:
        """(F, 3, 3) unit normal at each corner of each face (see the class docstring)."""
        mesh = self.mesh
        face_normals, areas, faces = mesh.face_normals, mesh.area_faces, mesh.faces
        limit = np.cos(self.crease_angle) - 1e-9
        # The faces around each vertex, descending (trimesh's vertex_faces order, which fixes the
        # sums' order), as runs of one array: not trimesh's (V, max degree) padding, which a vertex
        # shared by hundreds of faces (a UV sphere's pole) makes gigabytes of in the blocks below.
        flat = faces.ravel()
        around = (flat.size - 1 - np.argsort(flat[::-1], kind="stable")) // 3
        counts = np.bincount(faces.ravel(), minlength=len(mesh.vertices))
        starts = np.cumsum(counts) - counts
        width = counts[faces].max(axis=1)  # (F,) the most faces around one of a face's corners
        out = np.empty((len(faces), 3, 3))
        for w in np.unique(width):  # faces alike in width together, in blocks of bounded memory
            same, slot, block = np.flatnonzero(width == w), np.arange(w), max(1, CORNER_BLOCK // int(w))
            for start in range(0, len(same), block):  # block x 3 x w x 3 normals
                f = same[start : start + block]
                corner = faces[f]  # (n, 3)
                neighbours = np.where(
                    slot < counts[corner][..., None],
                    around[np.minimum(starts[corner][..., None] + slot, len(around) - 1)],
                    -1,
                )  # (n, 3, w)
                normals = face_normals[np.maximum(neighbours, 0)]  # (n, 3, w, 3)
                near = (neighbours >= 0) & (np.einsum("nkdc,nc->nkd", normals, face_normals[f]) >= limit)
                summed = np.einsum(
                    "nkd,nkdc->nkc", np.where(near, areas[np.maximum(neighbours, 0)], 0.0), normals
                )
                out[f] = summed / np.linalg.norm(summed, axis=-1, keepdims=True)
        return out

    def bounds(self) -> np.ndarray:
        return np.asarray(self.mesh.bounds, dtype=float)

    def chart(self, spacing: float) -> MeshChart:
        return MeshChart(self, spacing)

    def describe(self, points: np.ndarray) -> list[dict]:
        return _position_labels(points)

    def display_mesh(self, edge: float) -> trimesh.Trimesh:
        import trimesh

        while True:  # a coarser display where the finest would take too many faces
            try:
                return trimesh.Trimesh(*self.subdivided(edge), process=False)
            except SpecError:
                edge *= 2

    def subdivided(self, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and faces of the mesh with every edge longer than ``max_edge`` (m) bisected
        until none is (watertight: no T-junctions). Raises :class:`SpecError` (field
        ``cell_size``) where that takes more than MAX_SMALL_FACES faces: at once where the part's
        area alone needs more (each small face is at most an equilateral triangle of that edge)."""
        import trimesh

        # At least area / (the largest triangle with edges <= max_edge) faces: refused at once beyond.
        least = float(self.mesh.area) / (np.sqrt(3.0) / 4.0 * max_edge**2)
        if least > MAX_SMALL_FACES:
            smallest = np.sqrt(float(self.mesh.area) / (np.sqrt(3.0) / 4.0 * MAX_SMALL_FACES))
            raise SpecError(
                "cell_size",
                f"{max_edge * 2e3:g} mm cells on this part would need at least {least:.3g} small faces (at "
                f"most {MAX_SMALL_FACES:.0e}); choose cells of {smallest * 2e3:.3g} mm or more",
            )
        longest = float(self.mesh.edges_unique_length.max())
        vertices, faces = trimesh.remesh.subdivide_to_size(
            self.mesh.vertices,
            self.mesh.faces,
            max_edge=max_edge,
            max_iter=int(np.ceil(np.log2(longest / max_edge))) + 2,
        )
        if len(faces) > MAX_SMALL_FACES:  # long slivers: more faces than their area suggests
            raise SpecError(
                "cell_size",
                f"{max_edge * 2e3:g} mm cells on this part need {len(faces):.3g} small faces (at most "
                f"{MAX_SMALL_FACES:.0e}); choose larger cells",
            )
        return vertices, faces

    def collision_pieces(self) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The convex pieces (world frame) the part collides through; None: its hull is exact."""
        if self.source is None:
            return None
        file_from_world = np.linalg.inv(self.world_from_file)
        local = self.mesh.vertices @ file_from_world[:3, :3].T + file_from_world[:3, 3]
        pieces = decompose.convex_pieces(self.source, local, np.asarray(self.mesh.faces))
        if pieces is None:
            return None
        m = self.world_from_file
        return [(v @ m[:3, :3].T + m[:3, 3], f) for v, f in pieces]

    def add_to_spec(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, geom: mujoco.MjsGeom) -> None:
        body.pos = [0.0, 0.0, 0.0]
        spec.add_mesh(
            name=geom.name,
            uservert=np.asarray(self.mesh.vertices, dtype=np.float32).ravel().tolist(),
            userface=np.asarray(self.mesh.faces, dtype=np.int32).ravel().tolist(),
        )
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = geom.name
        pieces = self.collision_pieces()
        if pieces is None:  # convex: its hull is its shape
            return
        geom.contype = geom.conaffinity = 0  # the rays' mesh; contacts through the pieces
        for k, (vertices, faces) in enumerate(pieces):
            name = f"{geom.name}_piece{k}"
            spec.add_mesh(
                name=name,
                uservert=np.asarray(vertices, dtype=np.float32).ravel().tolist(),
                userface=np.asarray(faces, dtype=np.int32).ravel().tolist(),
            )
            piece = body.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, group=COLLISION_PIECES_GROUP
            )
            piece.rgba = [0.9, 0.5, 0.2, 0.35]

    def ray_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.mesh.vertices, self.mesh.faces, self.mesh.face_normals

    def form_fit(self, cloud: np.ndarray) -> None:
        return None

    @functools.cached_property
    def distance(self) -> MeshDistance:
        """Exact signed distances to the mesh (built on first use)."""
        return MeshDistance(self.mesh.vertices, self.mesh.faces)

    def signed_distance(self, points: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        return self.distance.signed_distance(points, faces)

    # -- target cells --------------------------------------------------------------------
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
        Raises :class:`SpecError` (field ``target``) if no face is selected.
        """
        import trimesh
        from scipy.spatial import cKDTree

        vertices, faces = self.subdivided(cell_size / 2)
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
        if facing is not None:  # within facing_max, up to rounding (facing_max 0 keeps a flat face)
            selected &= face_normals @ facing >= np.cos(facing_max) - 1e-9
        if not selected.any():
            raise SpecError("target", "no face of the mesh part is inside the target box / facing range")
        areas_in, centers_in = face_areas[selected], face_centers[selected]

        region = areas_in.sum()
        check_count(
            region / cell_size**2, MAX_TARGET_CELLS, "cell_size", "the target cells", "choose larger cells"
        )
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
        locate = _FaceLocator(cKDTree(face_centers), face_owner, cell_size)
        sample = _FaceSampler(vertices, faces[selected], owner)
        return TargetCells(areas, centers, normals, cell_size, locate, sample)


# -- the acceptance test's artefacts (parts, not scanned surfaces) ----------------------------
@dataclass(frozen=True)
class BallBar:
    """Two spheres of ``radius`` (m) at ``centers`` (2, 3), joined by a rod of ``rod_radius``
    between their surfaces (a ball bar, VDI/VDE 2634's sphere-spacing artefact)."""

    centers: np.ndarray  # (2, 3) m
    radius: float
    rod_radius: float

    def __post_init__(self) -> None:
        if not 0 < self.rod_radius < self.radius:
            raise SpecError("rod_radius", "the rod must be thinner than the spheres")
        if self.length <= 2 * self.radius:
            raise SpecError("centers", "the spheres overlap")

    @property
    def length(self) -> float:
        """The calibrated centre distance (m)."""
        return float(np.linalg.norm(self.centers[1] - self.centers[0]))

    def spheres(self) -> tuple[Sphere, Sphere]:
        return Sphere(self.centers[0], self.radius), Sphere(self.centers[1], self.radius)

    def display_mesh(self, edge: float) -> trimesh.Trimesh:
        import trimesh

        axis = (self.centers[1] - self.centers[0]) / self.length
        rod = trimesh.creation.cylinder(
            radius=self.rod_radius, segment=self.centers + np.outer([1, -1], axis) * 0.9 * self.radius
        )
        mesh = trimesh.util.concatenate([*(s.display_mesh(edge) for s in self.spheres()), rod])
        assert isinstance(mesh, trimesh.Trimesh)
        return mesh

    def add_to_spec(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, geom: mujoco.MjsGeom) -> None:
        body.pos = [0.0, 0.0, 0.0]
        geom.type, geom.size, geom.pos = mujoco.mjtGeom.mjGEOM_SPHERE, [self.radius, 0, 0], self.centers[0]
        second = body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[self.radius, 0, 0], pos=self.centers[1]
        )
        axis = (self.centers[1] - self.centers[0]) / self.length
        half = 0.5 * self.length - 0.9 * self.radius  # the rod ends inside the spheres
        rod = body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[self.rod_radius, half, 0],
            pos=self.centers.mean(axis=0),
            quat=transforms.quat_wxyz_from_matrix(_frame_with_z(axis)),
        )
        for extra in (second, rod):
            extra.group, extra.material = geom.group, geom.material

    def ray_mesh(self) -> None:
        return None


@dataclass(frozen=True)
class Plate:
    """A flat plate (a box) of ``size`` (3,) m (length, width, thickness) centred at ``center``
    (3,), its axes the columns of ``rotation`` (3, 3): the measured face is the one at +z/2."""

    center: np.ndarray
    rotation: np.ndarray
    size: np.ndarray

    def __post_init__(self) -> None:
        if not np.all(np.asarray(self.size) > 0):
            raise SpecError("size", "a plate needs a positive length, width and thickness")

    @property
    def normal(self) -> np.ndarray:
        """Outward normal (3,) of the measured face."""
        return self.rotation[:, 2]

    @property
    def face_center(self) -> np.ndarray:
        return self.center + 0.5 * self.size[2] * self.normal

    def display_mesh(self, edge: float) -> trimesh.Trimesh:
        import trimesh

        return trimesh.creation.box(extents=self.size, transform=transforms.pose(self.rotation, self.center))

    def add_to_spec(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, geom: mujoco.MjsGeom) -> None:
        body.pos = [0.0, 0.0, 0.0]
        geom.type, geom.size = mujoco.mjtGeom.mjGEOM_BOX, 0.5 * np.asarray(self.size)
        geom.pos, geom.quat = self.center, transforms.quat_wxyz_from_matrix(self.rotation)

    def ray_mesh(self) -> None:
        return None


def _frame_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose third column is the unit ``axis``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


@dataclass(frozen=True)
class _ZoneLocator:
    """The cell of points (N, 3) in a zonal partition of a sphere: bands between ``edges`` (in
    u = cos(beta), decreasing), ``counts`` sectors each from cell ``first``; -1 outside."""

    center: np.ndarray
    edges: np.ndarray
    counts: np.ndarray
    first: np.ndarray
    a0: float
    width: float
    u_top: float
    u_bottom: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        edges, counts, width = self.edges, self.counts, self.width
        v = np.asarray(points, dtype=float) - self.center
        alpha = np.mod(np.arctan2(v[:, 1], v[:, 0]), 2.0 * np.pi)
        u = v[:, 2] / np.sqrt(np.einsum("ij,ij->i", v, v))  # cos(beta)
        b = np.searchsorted(-edges, -u, side="right") - 1  # edges decrease
        a = np.mod(alpha - self.a0, 2.0 * np.pi)
        inside = (b >= 0) & (b < len(counts)) & (a < width) & (u <= self.u_top) & (u >= self.u_bottom)
        b = np.clip(b, 0, len(counts) - 1)
        s = np.minimum((a / width * counts[b]).astype(int), counts[b] - 1)
        return np.where(inside, self.first[b] + s, -1)


@dataclass(frozen=True)
class _ZoneSampler:
    """Coverage samples of a sphere zone: the centres of the zone's equal-area cells of the
    sample spacing (each stands for its cell), in the cells of ``locate``."""

    sphere: Sphere
    beta_max: float
    beta_min: float
    alpha_range: tuple[float, float]
    locate: _ZoneLocator

    def __call__(self, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fine = self.sphere.target_cells(
            spacing, beta_max=self.beta_max, beta_min=self.beta_min, alpha_range=self.alpha_range
        )
        return fine.centers, fine.areas, self.locate(fine.centers)


@dataclass(frozen=True)
class _FaceSampler:
    """Coverage samples of a mesh target: the centroids of its small faces (``faces`` of
    ``vertices``, in the cells ``owner``) subdivided to edges <= SAMPLE_EDGE sample spacings
    (faces of about a spacing² each; each centroid stands for its face)."""

    vertices: np.ndarray
    faces: np.ndarray
    owner: np.ndarray

    def __call__(self, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import trimesh

        vertices, chosen = self.vertices, self.faces
        edge = SAMPLE_EDGE * spacing
        count = _subdivided_count(vertices, chosen, edge)
        if count > MAX_SAMPLES:
            raise SpecError(
                "sample_spacing",
                f"the coverage samples would need about {count:.3g} (at most {MAX_SAMPLES:,}); "
                "allow a larger gap",
            )
        corners = vertices[chosen]
        longest = float(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max())
        steps = int(np.ceil(np.log2(max(longest / edge, 1.0)))) + 1
        v, f, parent = trimesh.remesh.subdivide_to_size(
            vertices, chosen, max_edge=edge, max_iter=max(steps, 1), return_index=True
        )
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return tri.mean(axis=1), area, self.owner[parent]


@dataclass(frozen=True)
class _FaceLocator:
    """The cell of points (N, 3) on a mesh: that of the nearest small face within ``reach`` m
    (``face_owner``: -1 for faces outside the target); -1 where no face is that near."""

    tree: Any  # scipy.spatial.cKDTree of the small faces' centres
    face_owner: np.ndarray
    reach: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        # inf if none near; on every core (each point's answer is its own: the same bits)
        distance, nearest = self.tree.query(points, distance_upper_bound=self.reach, workers=-1)
        last = len(self.face_owner) - 1
        return np.where(np.isfinite(distance), self.face_owner[np.minimum(nearest, last)], -1)


def _overlapping_bodies(mesh: trimesh.Trimesh) -> tuple[int, int] | None:
    """Two connected bodies of ``mesh`` that overlap, touch or nest (a surface of one reaches into
    or lies inside the other), or None. A scanner sees none of such a surface, and the target area
    would count it: a part must be one solid (or solids apart from each other)."""
    bodies = mesh.split(only_watertight=False)
    for i, j in itertools.combinations(range(len(bodies)), 2):
        a, b = bodies[i], bodies[j]
        if np.any(a.bounds[1] < b.bounds[0]) or np.any(b.bounds[1] < a.bounds[0]):
            continue
        if a.contains(b.vertices[:1])[0] or b.contains(a.vertices[:1])[0]:  # one inside the other
            return i, j
        for body, other in ((a, b), (b, a)):
            ends = other.vertices[other.edges_unique]  # (E, 2, 3)
            direction = ends[:, 1] - ends[:, 0]
            length = np.linalg.norm(direction, axis=1)
            where, ray, _ = body.ray.intersects_location(
                ends[:, 0], direction / length[:, None], multiple_hits=False
            )
            travelled = np.linalg.norm(where - ends[ray, 0], axis=1)
            tolerance = 1e-9 * float(np.linalg.norm(mesh.extents))
            if np.any((travelled > tolerance) & (travelled < length[ray] - tolerance)):
                return i, j
    return None


def _subdivided_count(vertices: np.ndarray, faces: np.ndarray, max_edge: float) -> int:
    """About how many faces ``faces`` become once subdivided to edges <= ``max_edge``."""
    corners = vertices[faces]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    return int(np.sum(4.0 ** np.ceil(np.log2(np.maximum(longest / max_edge, 1.0)))))


def _weighted_sums(owner: np.ndarray, weights: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Per-owner sums of weights * values (K, 3) -> (n, 3)."""
    return np.stack(
        [np.bincount(owner, weights * values[:, i], minlength=n) for i in range(values.shape[1])], axis=1
    )


# -- charts ------------------------------------------------------------------------------------
class SphereChart:
    """(u, v) = (alpha, beta) of the thesis's parametrisation; a direction is an angle in the
    tangent plane from e_alpha (east) towards e_beta (away from the pole), and a pass is the
    great-circle arc (a geodesic) from the view."""

    def __init__(self, sphere: Sphere):
        self.sphere = sphere

    def coordinates(self, points: np.ndarray) -> np.ndarray:
        alpha, beta = self.sphere.angles(points)
        return np.stack([alpha, beta], axis=-1)

    def sweep(self, u, v, direction, distances):
        n0 = self.sphere.normal(u, v)
        e_u, e_v = self.sphere.tangents(u, v)
        t0 = np.cos(direction) * e_u + np.sin(direction) * e_v
        phi = (np.asarray(distances) / self.sphere.radius)[:, None]
        normals = np.cos(phi) * n0 + np.sin(phi) * t0
        travel = np.cos(phi) * t0 - np.sin(phi) * n0
        return self.sphere.center + self.sphere.radius * normals, normals, travel

    def heading(self, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        (u, v), n = self.coordinates(a), (a - self.sphere.center) / self.sphere.radius
        e_u, e_v = self.sphere.tangents(u, v)
        m = (b - self.sphere.center) / self.sphere.radius
        t = m - (m @ n) * n
        angle = float(np.arctan2(np.linalg.norm(t), m @ n))
        return float(np.arctan2(t @ e_v, t @ e_u)), angle * self.sphere.radius

    def bounds(self, target: TargetCells, margin: float) -> tuple[list[float], list[float]]:
        """alpha over [0, 2 pi]; beta over the target's polar range widened by ``margin`` m."""
        beta = self.coordinates(target.centers)[:, 1]
        widen = margin / self.sphere.radius
        return [0.0, max(0.0, float(beta.min()) - widen)], [
            2.0 * np.pi,
            min(np.pi, float(beta.max()) + widen),
        ]

    def place(self, u: float, v: float) -> np.ndarray:
        return self.sphere.point(u, v)


class MeshChart:
    """(u, v) = (x, y) in the world, the surface point being the part's topmost there (a vertical
    projection); a direction is a heading in the world xy plane from +x, and a pass is the
    vertical projection of that straight xy line, its length measured along the surface."""

    def __init__(self, surface: MeshSurface, spacing: float):
        self.surface, self.spacing = surface, spacing
        self.top = float(surface.mesh.bounds[1, 2]) + 1.0

    def _project(self, xy: np.ndarray):
        return self.surface.project_down(np.c_[xy, np.full(len(xy), self.top)])

    def coordinates(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points)[..., :2].copy()

    def sweep(self, u, v, direction, distances):
        heading = np.array([np.cos(direction), np.sin(direction), 0.0])
        distances = np.asarray(distances)
        length = float(distances[-1])
        # Fine xy samples over the horizontal length (an upper bound of the arc length needed).
        t = np.linspace(0.0, length, max(2, int(np.ceil(length / (0.25 * self.spacing))) + 1))
        points, _, hit = self._project(np.array([u, v]) + t[:, None] * heading[:2])
        if not hit.all():
            return None
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        xy = np.array([u, v]) + np.interp(distances, arc, t)[:, None] * heading[:2]
        points, normals, hit = self._project(xy)
        if not hit.all():
            return None
        # Where the heading is along the normal (a vertical face), the horizontal direction at
        # right angles to it.
        across = np.cross(normals, [0.0, 0.0, 1.0])
        return (
            points,
            normals,
            transforms.tangent_directions(normals, np.broadcast_to(heading, normals.shape), across),
        )

    def heading(self, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        d = b - a
        return float(np.arctan2(d[1], d[0])), float(np.linalg.norm(d))

    def bounds(self, target: TargetCells, margin: float) -> tuple[list[float], list[float]]:
        """x, y over the target's extent widened by ``margin`` m."""
        xy = self.coordinates(target.centers)
        return list(xy.min(axis=0) - margin), list(xy.max(axis=0) + margin)

    def place(self, u: float, v: float) -> np.ndarray:
        """(u, v) at the height of the part's top."""
        return np.array([u, v, self.top - 1.0])
