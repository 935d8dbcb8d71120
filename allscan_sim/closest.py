"""Exact signed distances from points to a closed triangle mesh (world frame, m), for the
deviation of a measured cloud from the nominal part (cloud-to-mesh, as CloudCompare's C2M).

Every distance is computed in double precision on a candidate triangle: the exact closest point
on the triangle (Ericson, *Real-Time Collision Detection*, 5.1.5), signed by the pseudonormal of
the feature it lies on (face, edge or vertex; Baerentzen and Aanaes 2005), positive outside.
The candidates come from what is known about a point:

1. the triangle its laser ray hit (``faces``, from the scanner): where the foot of the point on
   that triangle's plane lies inside it, farther from its edges than the point is from the plane,
   no other part of the surface can be nearer (a sheet of the part closer than the noise aside),
   so the plane distance is the answer (nearly every point; about 10 M per second here);
2. otherwise the nearest triangle found by a BVH (``fcpw``, single precision, imported on first
   use; trimesh's much slower query where fcpw has no wheel), together with the hit triangle.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

CHUNK = 1 << 19  # points per block (bounded memory: a few hundred bytes each)


@functools.cache
def fcpw_available() -> bool:
    """Whether fcpw can be imported here."""
    try:
        import fcpw  # noqa: F401
    except ImportError:
        return False
    return True


def closest_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest points (N, 3) on triangles (a, b, c) (N, 3 each) to points ``p`` (N, 3), and the
    feature (N,) they lie on: 0 the face, 1-3 the vertices a, b, c, 4-6 the edges ab, bc, ca."""

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", u, v)

    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = p - b
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = p - c
    d5, d6 = dot(ab, cp), dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    region = np.select(
        [
            (d1 <= 0) & (d2 <= 0),
            (d3 >= 0) & (d4 <= d3),
            (vc <= 0) & (d1 >= 0) & (d3 <= 0),
            (d6 >= 0) & (d5 <= d6),
            (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        ],
        [1, 2, 4, 3, 6, 5],
        0,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ca = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        total = va + vb + vc
        v, w = vb / total, vc / total
    face = a + ab * v[:, None] + ac * w[:, None]
    q = np.select(
        [region[:, None] == k for k in (1, 2, 3, 4, 5, 6)],
        [a, b, c, a + ab * t_ab[:, None], b + (c - b) * t_bc[:, None], a + ac * t_ca[:, None]],
        face,
    )
    return q, region


class MeshDistance:
    """Signed distances to one closed, outward-wound triangle mesh (vertices (V, 3) m, faces
    (F, 3)); see the module docstring."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import trimesh

        self.mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
        mesh = self.mesh
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        normals = np.asarray(mesh.face_normals, dtype=float)
        self.face_normals = normals
        corners = self.vertices[self.faces]  # (F, 3, 3)
        self._corners = corners
        # In-plane unit normals of each edge (a->b, b->c, c->a) pointing into the face.
        edges = np.roll(corners, -1, axis=1) - corners
        inward = np.cross(normals[:, None, :], edges)
        self._inward = inward / np.linalg.norm(inward, axis=2, keepdims=True)
        # Planes as n . p = offset: the face's, and each edge's (inward normal, through the edge).
        self._offset = np.einsum("ij,ij->i", normals, corners[:, 0])
        self._edge_offset = np.einsum("ikj,ikj->ik", self._inward, corners)
        # Pseudonormals: per edge the sum of its faces' normals, per vertex the angle-weighted sum.
        unique = mesh.faces_unique_edges  # (F, 3): the edges ab, bc, ca of each face
        edge_normals = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(edge_normals, unique.ravel(), np.repeat(normals, 3, axis=0))
        self._edge_normals = edge_normals[unique]  # (F, 3, 3)
        vertex_normals = np.zeros((len(self.vertices), 3))
        np.add.at(
            vertex_normals,
            self.faces.ravel(),
            (mesh.face_angles[..., None] * normals[:, None]).reshape(-1, 3),
        )
        self._vertex_normals = vertex_normals
        self.center = corners.reshape(-1, 3).mean(axis=0)

    @functools.cached_property
    def _bvh(self) -> Any:
        """The fcpw scene of the mesh (single precision, about the mesh's centre)."""
        import fcpw

        scene = fcpw.scene_3D()
        scene.set_object_count(1)
        scene.set_object_vertices(np.asfortranarray(self.vertices - self.center, dtype=np.float32), 0)
        scene.set_object_triangles(np.asfortranarray(self.faces, dtype=np.int32), 0)
        scene.build(fcpw.aggregate_type.bvh_surface_area, True)
        return scene

    def nearest_faces(self, points: np.ndarray) -> np.ndarray:
        """The nearest triangle (N,) of each point, as a BVH finds it (single precision)."""
        if not len(points):
            return np.zeros(0, dtype=np.int64)
        if not fcpw_available():
            import trimesh

            return np.asarray(trimesh.proximity.closest_point(self.mesh, points)[2], dtype=np.int64)
        import fcpw

        found = fcpw.interaction_3D_list()
        query = np.asfortranarray(points - self.center, dtype=np.float32)
        self._bvh.find_closest_points(query, np.full(len(points), np.inf, dtype=np.float32), found)
        return np.fromiter((f.primitive_index for f in found), dtype=np.int64, count=len(points))

    def on_faces(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Exact signed distance (N,) of each point to the triangle ``faces`` (N,)."""
        corners = self._corners[faces]
        q, region = closest_on_triangles(points, corners[:, 0], corners[:, 1], corners[:, 2])
        vertex = self._vertex_normals[self.faces[faces, np.clip(region - 1, 0, 2)]]
        edge = self._edge_normals[faces, np.clip(region - 4, 0, 2)]
        pseudo = np.where(
            (region == 0)[:, None], self.face_normals[faces], np.where((region <= 3)[:, None], vertex, edge)
        )
        offset = points - q
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        return np.where(np.einsum("ij,ij->i", offset, pseudo) < 0, -distance, distance)

    def signed_distance(self, points: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Signed distance (N,) m of ``points`` (N, 3) to the mesh, positive outside; ``faces``
        (N,) the triangle each point is known to come from (-1 or None: not known)."""
        points = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))  # not strided records
        out = np.empty(len(points))
        hint = np.full(len(points), -1, dtype=np.int64) if faces is None else np.asarray(faces, np.int64)
        for start in range(0, len(points), CHUNK):
            block = slice(start, start + CHUNK)
            out[block] = self._block(points[block], hint[block])
        return out

    def _block(self, points: np.ndarray, hint: np.ndarray) -> np.ndarray:
        face = np.maximum(hint, 0)  # gathers by np.take: faster than indexing, the same values
        plane = np.einsum("ij,ij->i", points, np.take(self.face_normals, face, axis=0)) - self._offset[face]
        # Distance of the point to each edge's line, inward (= its foot's: the edges are in-plane).
        to_edges = np.einsum("nkj,nj->nk", np.take(self._inward, face, axis=0), points) - np.take(
            self._edge_offset, face, axis=0
        )
        nearest_edge = np.minimum(np.minimum(to_edges[:, 0], to_edges[:, 1]), to_edges[:, 2])
        certain = (hint >= 0) & (nearest_edge >= np.abs(plane) + 1e-12)
        out = plane  # the certain points' distances; the others' replaced below
        rest = np.flatnonzero(~certain)
        if len(rest):
            p = points[rest]
            found = self.on_faces(p, self.nearest_faces(p))
            own = hint[rest] >= 0
            if own.any():
                mine = self.on_faces(p[own], hint[rest][own])
                found[own] = np.where(np.abs(mine) < np.abs(found[own]), mine, found[own])
            out[rest] = found
        return out
