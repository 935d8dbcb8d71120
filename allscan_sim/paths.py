"""Scan path strategies -> waypoints on the part surface -> tool (beam) poses.

A waypoint is a surface point, its outward normal and the travel direction (unit, tangent).
Consecutive waypoints of one pass are scanned continuously; between passes the robot makes a
link move with the laser off. The nominal tool pose at a waypoint puts the beam point on the
surface with approach = -normal (view angle 0) and the laser stripe (scanner x) across the
direction of travel (scanner y = travel). Tilted candidates rotate that pose about an axis in
the tangent plane through the beam point, and may roll it half a turn about the approach.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import trimesh

from .surfaces import MeshSurface, Sphere


@dataclass(frozen=True)
class Waypoints:
    """N waypoints: points, normals, travel (N, 3) and the pass each belongs to (N,)."""

    points: np.ndarray
    normals: np.ndarray
    travel: np.ndarray
    pass_index: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def segment_lengths(self) -> np.ndarray:
        """Chord length (N - 1,) from each waypoint to the next; 0 across a pass boundary."""
        step = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return np.where(np.diff(self.pass_index) == 0, step, 0.0)


def _tangent(normals: np.ndarray, direction: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``direction`` (N, 3) projected onto the tangent planes and normalised; where it is
    (nearly) parallel to the normal, ``fallback`` (N, 3) is used instead."""

    def project(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = v - np.sum(v * normals, axis=-1, keepdims=True) * normals
        return t, np.linalg.norm(t, axis=-1, keepdims=True)

    t, length = project(direction)
    f, f_length = project(fallback)
    use = length > 1e-9
    return np.where(use, t / np.where(use, length, 1.0), f / np.maximum(f_length, 1e-300))


def _arc_samples(start: float, stop: float, radius: float, spacing: float) -> np.ndarray:
    """Angles from ``start`` to ``stop`` (both included) so that arcs of ``radius`` are <= spacing."""
    count = max(1, int(np.ceil(abs(stop - start) * radius / spacing)))
    return np.linspace(start, stop, count + 1)


def _robot_side_azimuth(sphere: Sphere) -> float:
    """Azimuth of the sphere point facing the robot base (the world origin)."""
    return float(np.arctan2(-sphere.center[1], -sphere.center[0]))


def rings(
    sphere: Sphere, *, beta_max: float, spacing: float, swath: float, waypoint_spacing: float
) -> Waypoints:
    """Circles of constant beta, from the pole outwards, alternating direction (no wind-up).

    Ring k sits at beta_k = (k - 1/2) spacing / r, so the first swath covers the pole; rings are
    added until the last swath reaches ``beta_max``. Each ring starts and ends facing the robot.
    """
    r = sphere.radius
    needed = (beta_max - 0.5 * swath / r) * r / spacing + 0.5
    count = max(1, int(np.ceil(needed - 1e-9)))
    start = _robot_side_azimuth(sphere)
    parts = []
    for k in range(count):
        beta = (k + 0.5) * spacing / r
        sign = 1.0 if k % 2 == 0 else -1.0
        alpha = _arc_samples(start, start + sign * 2.0 * np.pi, r * np.sin(beta), waypoint_spacing)
        normals = sphere.normal(alpha, np.full_like(alpha, beta))
        travel = sign * np.stack([-np.sin(alpha), np.cos(alpha), np.zeros_like(alpha)], axis=-1)
        parts.append((sphere.center + r * normals, normals, travel, np.full(len(alpha), k)))
    return _join(parts)


def meridians(sphere: Sphere, *, beta_max: float, spacing: float, waypoint_spacing: float) -> Waypoints:
    """Great-circle arcs through the pole (constant alpha on either side), alternating direction.

    Arc k runs from (alpha_k, beta_max) over the pole to (alpha_k + pi, beta_max); the arcs are
    ``spacing`` apart at the cap's edge.
    """
    r = sphere.radius
    step = spacing / (r * max(np.sin(beta_max), 1e-9))
    count = max(1, int(np.ceil(np.pi / step - 1e-9)))
    start = _robot_side_azimuth(sphere) + np.pi / 2  # arcs across the robot's line of sight first
    parts = []
    for k in range(count):
        alpha = start + k * np.pi / count
        theta = _arc_samples(-beta_max, beta_max, r, waypoint_spacing)  # signed polar angle
        if k % 2:
            theta = theta[::-1]
        # Great circle in the plane of the z axis and (cos alpha, sin alpha, 0).
        radial = np.array([np.cos(alpha), np.sin(alpha), 0.0])
        normals = np.sin(theta)[:, None] * radial + np.cos(theta)[:, None] * np.array([0.0, 0.0, 1.0])
        sign = 1.0 if k % 2 == 0 else -1.0
        travel = sign * (np.cos(theta)[:, None] * radial - np.sin(theta)[:, None] * np.array([0.0, 0.0, 1.0]))
        parts.append((sphere.center + r * normals, normals, travel, np.full(len(theta), k)))
    return _join(parts)


def sphere_waypoints(sphere: Sphere, angles: np.ndarray, *, waypoint_spacing: float) -> Waypoints:
    """One pass through explicit (alpha, beta) waypoints (rad, (K, 2)) along great-circle arcs.

    Travel follows the arc; at a single waypoint, or where an arc degenerates, the direction of
    a neighbouring arc is used, and with no arc at all, the horizontal direction at right angles
    to the first waypoint's azimuth alpha.
    """
    anchors = sphere.normal(angles[:, 0], angles[:, 1])
    normals = [anchors[:1]]
    for a, b in itertools.pairwise(anchors):
        angle = np.arccos(np.clip(a @ b, -1.0, 1.0))
        t = _arc_samples(0.0, 1.0, sphere.radius * angle, waypoint_spacing)[1:]
        normals.append(_slerp(a, b, t))
    normals = np.concatenate(normals)
    ahead = np.roll(normals, -1, axis=0) - normals
    ahead[-1] = normals[-1] - normals[-2] if len(normals) > 1 else 0.0
    fallback = np.broadcast_to(sphere.normal(angles[0, 0] + np.pi / 2, np.pi / 2), normals.shape)
    travel = _tangent(normals, ahead, fallback)
    return Waypoints(
        sphere.center + sphere.radius * normals, normals, travel, np.zeros(len(normals), dtype=int)
    )


def _slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit vectors (len(t), 3) along the great circle from unit a to unit b."""
    angle = np.arccos(np.clip(a @ b, -1.0, 1.0))
    if angle < 1e-12:
        return np.broadcast_to(a, (len(t), 3)).copy()
    return (np.sin((1 - t) * angle)[:, None] * a + np.sin(t * angle)[:, None] * b) / np.sin(angle)


def raster(
    surface: Sphere | MeshSurface,
    *,
    bounds: np.ndarray,
    direction: np.ndarray,
    spacing: float,
    waypoint_spacing: float,
    height: float = 10.0,
) -> Waypoints:
    """Parallel passes along ``direction`` (horizontal unit (3,)) over the xy ``bounds`` ((2, 3)
    world box), ``spacing`` apart, projected straight down onto the surface (noether-style).
    Samples that miss the part split a pass; passes alternate direction."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d[:2]) * np.array([1.0, 1.0, 0.0])
    e = np.array([-d[1], d[0], 0.0])
    corners = np.array([[x, y, 0.0] for x in bounds[:, 0] for y in bounds[:, 1]])
    u_range = [float(np.min(corners @ d)), float(np.max(corners @ d))]
    v_min, v_max = float(np.min(corners @ e)), float(np.max(corners @ e))
    lanes = max(1, int(np.ceil((v_max - v_min) / spacing)))
    v = v_min + (np.arange(lanes) + 0.5) * (v_max - v_min) / lanes
    u = np.linspace(*u_range, max(2, int(np.ceil((u_range[1] - u_range[0]) / waypoint_spacing)) + 1))
    uu, vv = np.meshgrid(u, v)  # (lanes, samples)
    flip = (np.arange(lanes) % 2 == 1)[:, None]
    uu = np.where(flip, uu[:, ::-1], uu)
    xy = uu[..., None] * d + vv[..., None] * e
    origins = xy.reshape(-1, 3) + np.array([0.0, 0.0, height])
    points, normals, hit = project_down(surface, origins)
    hit = hit.reshape(lanes, -1)
    lane_dir = np.where(flip, -1.0, 1.0)[..., None] * d  # (lanes, 1, 3)
    travel_all = np.broadcast_to(lane_dir, (*hit.shape, 3)).reshape(-1, 3)
    # A pass is a run of consecutive hits within a lane.
    previous = np.zeros_like(hit)
    previous[:, 1:] = hit[:, :-1]
    pass_index = np.cumsum((hit & ~previous).ravel()) - 1  # 0, 1, ... on the hits
    flat_hit = hit.ravel()
    travel = _tangent(normals[flat_hit], travel_all[flat_hit], np.broadcast_to(e, (int(flat_hit.sum()), 3)))
    return Waypoints(points[flat_hit], normals[flat_hit], travel, pass_index[flat_hit])


def project_down(surface: Sphere | MeshSurface, origins: np.ndarray):
    """First surface hits of rays straight down from ``origins`` (N, 3): (points, normals, hit)."""
    down = np.array([0.0, 0.0, -1.0])
    points = np.full_like(origins, np.nan)
    normals = np.full_like(origins, np.nan)
    if isinstance(surface, Sphere):
        rel = origins[:, :2] - surface.center[:2]
        h2 = surface.radius**2 - np.sum(rel**2, axis=1)
        hit = h2 >= 0
        points[hit] = np.c_[origins[hit, :2], surface.center[2] + np.sqrt(h2[hit])]
        normals[hit] = (points[hit] - surface.center) / surface.radius
        return points, normals, hit
    mesh = surface.mesh
    locations, ray_index, tri_index = mesh.ray.intersects_location(
        origins, np.broadcast_to(down, origins.shape), multiple_hits=False
    )
    hit = np.zeros(len(origins), dtype=bool)
    hit[ray_index] = True
    points[ray_index] = locations
    # Smooth normals: barycentric interpolation of the vertex normals of the hit triangle.
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri_index], locations)
    n = np.einsum("ij,ijk->ik", bary, mesh.vertex_normals[mesh.faces[tri_index]])
    normals[ray_index] = n / np.linalg.norm(n, axis=1, keepdims=True)
    return points, normals, hit


def _join(parts) -> Waypoints:
    points, normals, travel, index = (np.concatenate(x) for x in zip(*parts, strict=True))
    return Waypoints(points, normals, travel, index)


@dataclass(frozen=True)
class Orientations:
    """Candidate tool orientations relative to the nominal pose: tilt (K,) rad about the tangent
    axis at ``tilt_direction`` (K,) rad (measured from the stripe axis x), and roll (K,) in {0, pi}."""

    tilt: np.ndarray
    tilt_direction: np.ndarray
    roll: np.ndarray

    @classmethod
    def search(
        cls, max_tilt: float, *, tilt_step: float = np.radians(2.5), directions: int = 8
    ) -> Orientations:
        """Nominal first, then tilts in ``tilt_step`` steps up to ``max_tilt`` in ``directions``
        evenly spaced directions, each with roll 0 and pi."""
        levels = np.arange(1, int(np.floor(max_tilt / tilt_step + 1e-9)) + 1) * tilt_step
        phi = np.arange(directions) * 2.0 * np.pi / directions
        tilt = np.concatenate([[0.0], np.repeat(levels, directions)])
        direction = np.concatenate([[0.0], np.tile(phi, len(levels))])
        return cls(
            tilt=np.tile(tilt, 2),
            tilt_direction=np.tile(direction, 2),
            roll=np.repeat([0.0, np.pi], len(tilt)),
        )

    def __len__(self) -> int:
        return len(self.tilt)


def nominal_rotations(normals: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """Nominal beam-frame rotations (N, 3, 3): z = -normal, y = travel, x = y x z (the stripe)."""
    z = -normals
    y = travel
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def tool_poses(
    points: np.ndarray,
    normals: np.ndarray,
    travel: np.ndarray,
    tilt: np.ndarray,
    tilt_direction: np.ndarray,
    roll: np.ndarray,
) -> np.ndarray:
    """``world_from_beam`` (..., 4, 4): beam point at ``points`` (N, 3), nominal orientation tilted
    by ``tilt`` about the tangent axis cos(dir) x + sin(dir) y of the nominal frame, then rolled
    by ``roll`` about the approach. Orientation arrays broadcast against (N,)."""
    nominal = nominal_rotations(normals, travel)
    tilt, tilt_direction, roll = np.broadcast_arrays(tilt, tilt_direction, roll)
    shape = np.broadcast_shapes(tilt.shape, points.shape[:-1])
    # In the nominal frame: R_local = Rot(axis=(cos d, sin d, 0), tilt) @ Rz(roll).
    c, s = np.cos(tilt), np.sin(tilt)
    ax, ay = np.cos(tilt_direction), np.sin(tilt_direction)
    tilt_rot = np.empty((*tilt.shape, 3, 3))
    tilt_rot[..., 0, 0] = c + ax * ax * (1 - c)
    tilt_rot[..., 0, 1] = ax * ay * (1 - c)
    tilt_rot[..., 0, 2] = ay * s
    tilt_rot[..., 1, 0] = ax * ay * (1 - c)
    tilt_rot[..., 1, 1] = c + ay * ay * (1 - c)
    tilt_rot[..., 1, 2] = -ax * s
    tilt_rot[..., 2, 0] = -ay * s
    tilt_rot[..., 2, 1] = ax * s
    tilt_rot[..., 2, 2] = c
    cr, sr = np.cos(roll), np.sin(roll)
    roll_rot = np.zeros((*roll.shape, 3, 3))
    roll_rot[..., 0, 0], roll_rot[..., 0, 1], roll_rot[..., 1, 0], roll_rot[..., 1, 1] = cr, -sr, sr, cr
    roll_rot[..., 2, 2] = 1.0
    poses = np.zeros((*shape, 4, 4))
    poses[..., :3, :3] = nominal @ tilt_rot @ roll_rot
    poses[..., :3, 3] = points
    poses[..., 3, 3] = 1.0
    return poses
