"""Ray casting one scanner frame in a workcell: the laser fan, the cameras' witness rays, noise.

A frame casts the laser fan from the emitter with ``mj_multiRay`` and keeps a hit only if it
(1) hits the part first, (2) lies within the depth of field around the stand-off, (3) has an
incidence angle within the limit, and (4) is seen by the required camera(s): a witness ray from
the camera centre reaches it unobstructed (``mj_multiRay`` again). Every rejected ray is counted
under the first reason it fails. Range noise is Gaussian along the laser ray, of sigma
``LaserLineScanner.sigma`` (the error model's sigma along the normal) / cos(incidence), i.e.
``noise / cos(incidence)`` with the plain noise model, truncated at 4 sigma (the scanner drops
outliers), drawn from a counter-based generator keyed by (seed, frame index), so a frame's noise
does not depend on which frames ran before it. A part with triangles (``Surface.ray_mesh``) is
cast with Embree where it is available (each point then knows its triangle), the rest of the
cell with MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import mujoco
import numpy as np

from . import embree
from .scanner import LaserLineScanner
from .workcell import GROUP_COLLISION, GROUP_FLOOR, GROUP_PART, Workcell


class RejectReason(IntEnum):
    """Why a laser ray gave no point: the first test it fails, in this order."""

    NO_HIT = 0
    NOT_PART = 1
    DEPTH_OF_FIELD = 2
    INCIDENCE = 3
    CAMERA_OCCLUDED = 4


REJECT_REASONS: tuple[str, ...] = tuple(r.name.lower() for r in RejectReason)
NOISE_TRUNCATION = 4.0  # range noise beyond 4 sigma counts as an outlier the scanner rejects


class FrameNoise:
    """Noise generators per frame: counter-based (Philox keyed by the seed, the frame index in
    the counter's second word), so each frame draws from its own stream of 2^64 blocks, whatever
    frames ran before it and in which process. Re-keying one generator per frame costs ~5 µs,
    constructing a new one ~30 µs."""

    def __init__(self, seed: int):
        self._bits = np.random.Philox(key=seed)
        self._state = self._bits.state
        self.generator = np.random.Generator(self._bits)

    def __call__(self, frame_index: int) -> np.random.Generator:
        state = self._state
        state["state"]["counter"] = np.array([0, frame_index, 0, 0], dtype=np.uint64)
        state["buffer_pos"], state["has_uint32"] = 4, 0
        self._bits.state = state
        return self.generator


def truncated_normal(rng: np.random.Generator, n: int, bound: float = NOISE_TRUNCATION) -> np.ndarray:
    """n standard normal samples conditioned on |x| <= bound (rejection sampling)."""
    x = rng.standard_normal(n)
    bad = np.abs(x) > bound
    while bad.any():
        x[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(x) > bound
    return x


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
        self.noise = FrameNoise(spec.seed)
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
        spec = self.spec
        data = self.cell.data
        rot = data.site_xmat[self.scanner_site].reshape(3, 3)
        origin = data.site_xpos[self.scanner_site].copy()
        directions = self.fan @ rot.T
        dist, geomid, normal, face = (a.copy() for a in self.cast(origin, directions))
        depth = dist * self.fan[:, 2]  # along the scanner axis
        cos_incidence = -np.einsum("ij,ij->i", directions, normal)
        near, far = spec.depth_of_field
        # The first failing test names the reason; -1 = accepted.
        reason = np.select(
            [
                geomid < 0,
                ~self.is_part[geomid],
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

        accepted = reason < 0
        cos_accepted = cos_incidence[accepted]
        incidence = np.arccos(np.minimum(cos_accepted, 1.0))
        # The error model's sigma along the normal, drawn along the ray: sigma / cos(incidence).
        along_ray = spec.sigma(incidence, depth[accepted]) / np.maximum(cos_accepted, 1e-6)
        noise = truncated_normal(self.noise(frame_index), len(cos_accepted)) * along_ray
        return ScanFrame(
            points=hits[accepted] + noise[:, None] * directions[accepted],
            normals=normal[accepted],
            incidence=incidence,
            standoff_error=depth[accepted] - spec.standoff,
            faces=face[accepted],
            rejected=np.bincount(reason[~accepted], minlength=len(RejectReason)),
            hits=hits,
        )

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
