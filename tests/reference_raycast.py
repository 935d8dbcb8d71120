"""The ray casting before issue 15, kept as the reference the product's fast paths are held to.

Every laser ray and every witness ray is cast against the whole cell: MuJoCo's ``mj_multiRay``
for the floor, robot and a primitive part, Embree for a mesh part (the nearer hit wins). The
product (``allscan_sim.raycast``) casts the part analytically or with Embree first and asks MuJoCo
only where an occluder can lie on the way; ``tests/test_raycast.py`` checks that both give the
same points, bit for bit.
"""

from __future__ import annotations

import mujoco
import numpy as np

from allscan_sim import embree
from allscan_sim.errormodel import EDGE_RAYS, FrameStreams, PoseField, Term, rotation_matrix, truncated_normal
from allscan_sim.raycast import RejectReason, ScanFrame
from allscan_sim.scanner import LaserLineScanner
from allscan_sim.workcell import GROUP_COLLISION, GROUP_FLOOR, GROUP_PART, Workcell


class ReferenceCaster:
    """Casts every ray of a frame against the whole cell (``raycast.RayCaster`` before issue 15)."""

    def __init__(self, cell: Workcell, spec: LaserLineScanner, *, use_embree: bool = True):
        self.cell, self.spec = cell, spec
        self.fan = spec.fan_in_scanner()
        rays = len(self.fan)
        self._geomid = np.empty(rays, dtype=np.int32)
        self._dist = np.empty(rays)
        self._normal = np.empty((rays, 3))
        self._face = np.full(rays, -1, dtype=np.int64)
        # Rays see the floor, the part and the robot's collision geoms, never the visual copies.
        # A part with triangles is handed to Embree when it is available, so MuJoCo then casts
        # against the other groups only.
        self.geomgroup = np.zeros(6, dtype=np.uint8)
        self.geomgroup[[GROUP_FLOOR, GROUP_PART, GROUP_COLLISION]] = 1
        part_geoms = np.flatnonzero(cell.model.geom_group == GROUP_PART)
        self.part_mesh = None
        triangles = cell.part.ray_mesh()
        if use_embree and triangles is not None and embree.available() and len(part_geoms) == 1:
            self.part_mesh = embree.MeshIntersector(*triangles)
            self.part_geom = int(part_geoms[0])
            self.geomgroup[GROUP_PART] = 0
        # is_part[geomid] for geomid in -1..ngeom-1 (index -1 is the extra last entry: a miss).
        self.is_part = np.append(cell.model.geom_group == GROUP_PART, False)
        self.scanner_site = cell.model.site("scanner").id
        self.rays_cast = 0  # laser and witness rays cast so far
        self.streams = FrameStreams(spec.seed)
        self.pose_error = PoseField(spec.errors.pose, self.streams, spec.standoff)
        self.cameras = spec.camera_offsets()
        self.cos_max_incidence = np.cos(spec.max_incidence)

    def cast(self, origin: np.ndarray, directions: np.ndarray):
        """``mj_multiRay`` from ``origin`` (3,) along unit ``directions`` (n, 3), scanner excluded.

        Returns (dist (n,), geomid (n,), normal (n, 3), face (n,)) views; dist is -1 and geomid -1
        on a miss; face is the part's triangle where Embree cast the part (else -1).
        """
        n = len(directions)
        if n > len(self._dist):
            self._geomid = np.empty(n, dtype=np.int32)
            self._dist = np.empty(n)
            self._normal = np.empty((n, 3))
            self._face = np.full(n, -1, dtype=np.int64)
        geomid, dist, normal, face = self._geomid[:n], self._dist[:n], self._normal[:n], self._face[:n]
        self.rays_cast += n
        m, d = self.cell.model, self.cell.data
        mujoco.mj_multiRay(
            m,
            d,
            origin,
            np.ascontiguousarray(directions).ravel(),
            self.geomgroup,
            1,
            self.cell.scanner_body,
            geomid,
            dist,
            normal.reshape(-1),
            n,
            mujoco.mjMAXVAL,
        )
        face[:] = -1
        if self.part_mesh is not None:
            part_dist, part_face, part_normal = self.part_mesh.cast(origin, directions)
            nearer = part_dist < np.where(dist < 0, np.inf, dist)
            dist[nearer], geomid[nearer], normal[nearer], face[nearer] = (
                part_dist[nearer],
                self.part_geom,
                part_normal[nearer],
                part_face[nearer],
            )
        return dist, geomid, normal, face

    def scan(self, frame_index: int) -> ScanFrame:
        """Scan at the cell's current kinematics (call ``cell.set_joints`` first)."""
        spec, errors = self.spec, self.spec.errors
        data = self.cell.data
        rot = data.site_xmat[self.scanner_site].reshape(3, 3)
        origin = data.site_xpos[self.scanner_site].copy()
        directions = self.fan @ rot.T
        dist, geomid, normal, face = (a.copy() for a in self.cast(origin, directions))
        depth = dist * self.fan[:, 2]  # along the scanner axis
        cos_incidence = -np.einsum("ij,ij->i", directions, normal)
        near, far = spec.depth_of_field
        on_part = self.is_part[geomid]
        # The first failing test names the reason; -1 = accepted.
        reason = np.select(
            [
                geomid < 0,
                ~on_part,
                (depth < near) | (depth > far),
                cos_incidence < self.cos_max_incidence,
            ],
            [RejectReason.NO_HIT, RejectReason.NOT_PART, RejectReason.DEPTH_OF_FIELD, RejectReason.INCIDENCE],
            -1,
        )
        hits = origin + np.where(dist >= 0, dist, np.nan)[:, None] * directions
        candidates = np.flatnonzero(reason < 0)
        if len(candidates):
            seen = [
                self._visible_from(c, hits[candidates], normal[candidates])
                for c in origin + self.cameras @ rot.T
            ]
            visible = np.logical_and(*seen) if spec.cameras_required == "both" else np.logical_or(*seen)
            reason[candidates[~visible]] = RejectReason.CAMERA_OCCLUDED
            self._drop(frame_index, reason, on_part, depth, cos_incidence)

        accepted = reason < 0
        cos_accepted = np.minimum(cos_incidence[accepted], 1.0)
        incidence = np.arccos(cos_accepted)
        points = hits[accepted]
        if errors.noise > 0 or errors.noise_floor > 0:
            # One draw per ray of the frame (the same ray keeps its draw whatever else changes).
            z = truncated_normal(self.streams(frame_index, Term.RANGE), len(reason))[accepted]
            along_ray = z * spec.sigma(incidence, depth[accepted]) / np.maximum(cos_accepted, 1e-6)
            points = points + along_ray[:, None] * directions[accepted]
        if errors.pose.active:
            rotation_vector, translation = self.pose_error.at(frame_index, origin)
            points = origin + (points - origin) @ rotation_matrix(rotation_vector).T + translation
        return ScanFrame(
            points=points,
            normals=normal[accepted],
            incidence=incidence,
            standoff_error=depth[accepted] - spec.standoff,
            faces=face[accepted],
            rejected=np.bincount(reason[~accepted], minlength=len(RejectReason)),
            hits=hits,
        )

    def _drop(
        self,
        frame_index: int,
        reason: np.ndarray,
        on_part: np.ndarray,
        depth: np.ndarray,
        cos_incidence: np.ndarray,
    ) -> None:
        """Mark the dropouts among the rays that passed every hard test (``reason`` -1, in place):
        one uniform draw per ray of the frame and mechanism, in a fixed order."""
        spec, errors = self.spec, self.spec.errors
        draws = self.streams(frame_index, Term.DROPOUT).random((3, len(reason)))
        alive = np.flatnonzero(reason < 0)
        incidence = np.arccos(np.minimum(cos_incidence[alive], 1.0))
        p_incidence, p_depth = errors.dropout(incidence, spec.depth_offset(depth[alive]), spec.max_incidence)
        lost = np.full(len(alive), -1)
        if errors.edge_dropout > 0:
            # Near a silhouette: a ray within EDGE_RAYS along the same line leaves the part.
            off = ~on_part.reshape(-1, spec.points_per_line)
            near_edge = np.zeros_like(off)
            for k in range(1, EDGE_RAYS + 1):
                near_edge[:, k:] |= off[:, :-k]
                near_edge[:, :-k] |= off[:, k:]
            edge = near_edge.reshape(-1)[alive] & (draws[2, alive] < errors.edge_dropout)
            lost[edge] = RejectReason.DROPOUT_EDGE
        lost[draws[1, alive] < p_depth] = RejectReason.DROPOUT_DEPTH
        lost[draws[0, alive] < p_incidence] = RejectReason.DROPOUT_INCIDENCE
        reason[alive] = lost

    def _visible_from(self, camera: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """True where a witness ray from ``camera`` reaches ``points`` (n, 3) unobstructed and the
        camera is on the front side of the surface."""
        offset = points - camera
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        directions = offset / distance[:, None]
        dist = self.cast(camera, directions)[0]
        tolerance = 1e-6 + 1e-6 * distance
        unobstructed = (dist < 0) | (dist >= distance - tolerance)
        front = np.einsum("ij,ij->i", normals, directions) < 0
        return unobstructed & front
