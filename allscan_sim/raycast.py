"""Ray casting one scanner frame in a workcell: the laser fan, the cameras' witness rays, errors.

A frame casts the laser fan from the emitter with ``mj_multiRay`` and keeps a hit only if it
(1) hits the part first, (2) lies within the depth of field around the stand-off, (3) has an
incidence angle within the limit, (4) is seen by the required camera(s): a witness ray from the
camera centre reaches it unobstructed (``mj_multiRay`` again), and (5-7) is not lost to a
dropout (rising towards the incidence limit, towards the ends of the depth of field, next to a
silhouette). Every rejected ray is counted under the first reason it fails. The accepted points
are then displaced by the range noise along their rays and moved by the frame's rigid pose
error (``errormodel``: every draw from the frame's own counter-based streams, keyed by (seed,
frame index, term), so a frame's points do not depend on which frames ran before it). A part
with triangles (``Part.ray_mesh``) is cast with Embree where it is available (each point then
knows its triangle), a part that is one
MuJoCo sphere analytically (the arithmetic of MuJoCo's own ray-sphere test, so the distances and
normals are MuJoCo's to the last bit); the rest of the cell (floor, robot) with MuJoCo, and only
for the rays whose segment can meet one of its geoms (``occluders``): a frame's laser rays and
witness rays then need almost no MuJoCo call, and give the same points as casting everything.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import mujoco
import numpy as np

from . import embree
from .errormodel import EDGE_RAYS, FrameStreams, PoseField, Term, rotation_matrix, truncated_normal
from .occluders import Occluders
from .scanner import LaserLineScanner
from .workcell import GROUP_COLLISION, GROUP_FLOOR, GROUP_PART, Workcell


class RejectReason(IntEnum):
    """Why a laser ray gave no point: the first test it fails, in this order."""

    NO_HIT = 0
    NOT_PART = 1
    DEPTH_OF_FIELD = 2
    INCIDENCE = 3
    CAMERA_OCCLUDED = 4
    DROPOUT_INCIDENCE = 5  # lost near the incidence limit (errormodel's dropout ramp)
    DROPOUT_DEPTH = 6  # lost near the ends of the depth of field
    DROPOUT_EDGE = 7  # lost next to a silhouette or the end of the part


REJECT_REASONS: tuple[str, ...] = tuple(r.name.lower() for r in RejectReason)
# A witness ray meets a sphere part's surface this far from tangent (|cos|) or more: its first hit
# is then its point to ~1e-11 m (the root is well conditioned), so it needs no cast.
GRAZING = 1e-3


@dataclass(frozen=True)
class ScanFrame:
    """Accepted points of one frame (K,) and the rejection counts of all its rays."""

    points: np.ndarray  # (K, 3) measured points, world frame, m
    normals: np.ndarray  # (K, 3) surface normals at the true hits
    incidence: np.ndarray  # (K,) rad, laser ray vs surface normal
    standoff_error: np.ndarray  # (K,) m, depth along the scanner axis minus the stand-off
    faces: np.ndarray  # (K,) the part's triangle each point's ray hit (-1: a primitive, or unknown)
    rejected: np.ndarray  # (len(RejectReason),) int64 rays rejected per reason
    hits: np.ndarray  # (R, 3) true hit of every ray (NaN where none), for drawing the laser lines


class RayCaster:
    """Casts one frame's laser fan and witness rays in a workcell. Reuses its buffers between frames."""

    def __init__(self, cell: Workcell, spec: LaserLineScanner, *, use_embree: bool = True):
        self.cell, self.spec = cell, spec
        self.fan = spec.fan_in_scanner()
        self.fan_columns = np.ascontiguousarray(self.fan.T)  # (3, R)
        rays = len(self.fan)
        self._geomid = np.empty(rays, dtype=np.int32)
        self._dist = np.empty(rays)
        self._normal = np.empty((rays, 3))
        # Rays see the floor, the part and the robot's collision geoms, never the visual copies.
        # A part with triangles is handed to Embree when it is available, so MuJoCo then casts
        # against the other groups only.
        self.geomgroup = np.zeros(6, dtype=np.uint8)
        self.geomgroup[[GROUP_FLOOR, GROUP_PART, GROUP_COLLISION]] = 1
        part_geoms = np.flatnonzero(cell.model.geom_group == GROUP_PART)
        self.part_mesh = None
        triangles = cell.part.ray_mesh()
        self.part_sphere = None  # the part's geom id where it is one MuJoCo sphere
        if use_embree and triangles is not None and embree.available() and len(part_geoms) == 1:
            self.part_mesh = embree.MeshIntersector(*triangles)
            self.part_geom = int(part_geoms[0])
            self.geomgroup[GROUP_PART] = 0
        elif len(part_geoms) == 1 and cell.model.geom_type[part_geoms[0]] == mujoco.mjtGeom.mjGEOM_SPHERE:
            self.part_sphere = self.part_geom = int(part_geoms[0])
        self.occluders = Occluders(cell, self.geomgroup)
        self.other_group = self.geomgroup.copy()  # everything but the part
        self.other_group[GROUP_PART] = 0
        # is_part[geomid] for geomid in -1..ngeom-1 (index -1 is the extra last entry: a miss).
        self.is_part = np.append(cell.model.geom_group == GROUP_PART, False)
        self.scanner_site = cell.model.site("scanner").id
        self.rays_cast = 0  # laser and witness rays cast so far
        self.streams = FrameStreams(spec.seed)
        self.pose_error = PoseField(spec.errors.pose, self.streams, spec.standoff)
        self.cameras = spec.camera_offsets()
        self.cos_max_incidence = np.cos(spec.max_incidence)

    def cast(self, origin: np.ndarray, directions: np.ndarray):
        """Every ray from ``origin`` (3,) along unit ``directions`` (n, 3) against the whole cell
        (the scanner excluded): MuJoCo, and Embree for a mesh part.

        Returns (dist (n,), geomid (n,), normal (n, 3), face (n,)); dist is -1 and geomid -1 on a
        miss; face is the part's triangle where Embree cast the part (else -1).
        """
        self.rays_cast += len(directions)
        dist, geomid, normal = (a.copy() for a in self._multi_ray(origin, directions, self.geomgroup))
        face = np.full(len(directions), -1, dtype=np.int64)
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

    def _multi_ray(self, origin: np.ndarray, directions: np.ndarray, geomgroup: np.ndarray):
        """``mj_multiRay`` of the geoms in ``geomgroup``: (dist, geomid, normal) views of the buffers."""
        n = len(directions)
        if n > len(self._dist):
            self._geomid = np.empty(n, dtype=np.int32)
            self._dist = np.empty(n)
            self._normal = np.empty((n, 3))
        geomid, dist, normal = self._geomid[:n], self._dist[:n], self._normal[:n]
        if n:
            mujoco.mj_multiRay(
                self.cell.model,
                self.cell.data,
                origin,
                np.ascontiguousarray(directions).ravel(),
                geomgroup,
                1,
                self.cell.scanner_body,
                geomid,
                dist,
                normal.reshape(-1),
                n,
                mujoco.mjMAXVAL,
            )
        return dist, geomid, normal

    def _first_hits(self, origin: np.ndarray, directions: np.ndarray):
        """What ``cast`` returns, cast as cheaply as possible: the part first (analytically, or by
        Embree), then MuJoCo only for the rays that miss it or whose segment to it can meet an
        occluder (``occluders``)."""
        if self.part_sphere is None and self.part_mesh is None:
            return self.cast(origin, directions)
        self.rays_cast += len(directions)
        if self.part_mesh is not None:
            dist, face, normal = self.part_mesh.cast(origin, directions)
            hit = np.isfinite(dist)
            dist[~hit] = -1.0
            ends = origin + np.where(hit, dist, 0.0)[:, None] * directions
        else:
            dist = self._sphere_distance(origin, directions)
            hit = dist >= 0
            ends = origin + dist[:, None] * directions
            normal = self._sphere_normal(ends)
            face = np.full(len(directions), -1, dtype=np.int64)
        normal[~hit] = 0.0
        geomid = np.where(hit, self.part_geom, -1).astype(np.int32)
        others = np.flatnonzero(~hit | self.occluders.blocking(origin, ends))
        other_dist, other_geom, other_normal = self._multi_ray(origin, directions[others], self.other_group)
        part_dist = dist[others]
        # A tie goes where ``cast`` sends it: to MuJoCo's first geom for a MuJoCo part, else to MuJoCo.
        tie = other_geom < self.part_geom if self.part_sphere is not None else True
        nearer = (other_dist >= 0) & (
            (part_dist < 0) | (other_dist < part_dist) | ((other_dist == part_dist) & tie)
        )
        chosen = others[nearer]
        dist[chosen], geomid[chosen], face[chosen] = other_dist[nearer], other_geom[nearer], -1
        normal[chosen] = other_normal[nearer]
        return dist, geomid, normal, face

    def _sphere_distance(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(n,) distances to the part sphere along ``directions`` (n, 3) from ``origin`` (3,), -1 on
        a miss: MuJoCo's ray_sphere and ray_quad, operation for operation (bit-identical)."""
        center = self.cell.data.geom_xpos[self.part_sphere]
        radius = self.cell.model.geom_size[self.part_sphere, 0]
        dif = origin - center
        u = np.ascontiguousarray(directions.T)
        a = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
        b = u[0] * dif[0] + u[1] * dif[1] + u[2] * dif[2]
        c = dif[0] * dif[0] + dif[1] * dif[1] + dif[2] * dif[2] - radius * radius
        det = b * b - a * c
        real = det >= mujoco.mjMINVAL
        root = np.sqrt(det, where=real, out=np.zeros_like(det))
        near, far = (-b - root) / a, (-b + root) / a
        return np.where(real & (near >= 0), near, np.where(real & (far >= 0), far, -1.0))

    def _sphere_normal(self, hits: np.ndarray) -> np.ndarray:
        """(n, 3) outward normals of the part sphere at ``hits`` (n, 3), as MuJoCo computes them."""
        offset = hits - self.cell.data.geom_xpos[self.part_sphere]
        x, y, z = offset[:, 0], offset[:, 1], offset[:, 2]
        return offset * (1.0 / np.sqrt(x * x + y * y + z * z))[:, None]

    def scan(self, frame_index: int) -> ScanFrame:
        """Scan at the cell's current kinematics (call ``cell.set_joints`` first)."""
        spec, errors = self.spec, self.spec.errors
        data = self.cell.data
        rot = data.site_xmat[self.scanner_site].reshape(3, 3)
        origin = data.site_xpos[self.scanner_site].copy()
        directions = np.ascontiguousarray((rot @ self.fan_columns).T)  # = fan @ rot.T, 20x faster
        dist, geomid, normal, face = self._first_hits(origin, directions)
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
            seen_points, seen_normals = hits[candidates], normal[candidates]
            seen = [self._visible_from(c, seen_points, seen_normals) for c in origin + self.cameras @ rot.T]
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
            turned = (rotation_matrix(rotation_vector) @ np.ascontiguousarray((points - origin).T)).T
            points = origin + turned + translation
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
        facing = np.einsum("ij,ij->i", normals, directions)
        visible = facing < 0
        if self.part_sphere is None and self.part_mesh is None:
            return visible & _clear(self.cast(camera, directions)[0], distance)
        # Only the rays to points facing the camera matter; each is cast against the part (Embree;
        # a sphere only where the ray grazes it, as elsewhere its first hit is the point itself)
        # and, where its segment can meet an occluder, against the rest of the cell (MuJoCo).
        self.rays_cast += len(points)
        rays = np.flatnonzero(visible)
        ray_directions, reach = directions[rays], distance[rays]
        if self.part_mesh is not None:
            dist = self.part_mesh.cast(camera, ray_directions)[0]
        else:
            dist = np.full(len(rays), np.inf)
            center = self.cell.data.geom_xpos[self.part_sphere]
            radius = self.cell.model.geom_size[self.part_sphere, 0]
            outside = float(np.sum((camera - center) ** 2)) > (radius * (1.0 + GRAZING)) ** 2
            grazing = facing[rays] > -GRAZING if outside else np.ones(len(rays), dtype=bool)
            own = self._sphere_distance(camera, ray_directions[grazing])
            dist[grazing] = np.where(own < 0, np.inf, own)
        others = np.flatnonzero(self.occluders.blocking(camera, points[rays]))
        other = self._multi_ray(camera, ray_directions[others], self.other_group)[0]
        dist[others] = np.where(other >= 0, np.minimum(dist[others], other), dist[others])
        visible[rays] = _clear(dist, reach)
        return visible


def _clear(dist: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Whether witness rays whose first hit is at ``dist`` (n,) (-1 or inf: none) reach their points
    ``distance`` (n,) m away: a hit within a micrometre (and 1 ppm) of the point is the point."""
    tolerance = 1e-6 + 1e-6 * distance
    return (dist < 0) | (dist >= distance - tolerance)
