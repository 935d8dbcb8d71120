"""Which rays can meet the cell's occluders: bounding volumes of the geoms a ray sees besides the part.

A ray segment (from an origin to an end point) can hit a geom only if it meets the geom's
bounding sphere (MuJoCo's ``geom_rbound`` about ``geom_xpos``) or, for a plane (which MuJoCo's
rays hit from its front side only), ends on or behind it. The test is conservative (a margin of
``MARGIN``): every segment that ``mj_multiRay`` could find a hit on is flagged, so casting only
the flagged ones changes no result. A frame's segments are first bounded by one box, so most
geoms (the robot's links behind the scanner) are dismissed by a handful of comparisons a frame.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .workcell import GROUP_PART, Workcell

MARGIN = 1e-6  # m, added to every bound: the test never misses a hit by rounding


class Occluders:
    """The geoms other than the part that the rays of ``geomgroup`` (6,) see in ``cell`` (the
    scanner's body excluded, as the casts exclude it), at the cell's current kinematics."""

    def __init__(self, cell: Workcell, geomgroup: np.ndarray):
        m = cell.model
        seen = (
            (geomgroup[np.clip(m.geom_group, 0, len(geomgroup) - 1)] == 1)
            & (m.geom_bodyid != cell.scanner_body)
            & (m.geom_group != GROUP_PART)
        )
        plane = m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
        self.data = cell.data
        self.planes = np.flatnonzero(seen & plane)
        self.solids = np.flatnonzero(seen & ~plane)
        self.radius = m.geom_rbound[self.solids] + MARGIN  # (G,) m

    def blocking(self, origin: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(n,) bool: where the segment from ``origin`` (3,) to ``ends`` (n, 3) can meet an occluder."""
        d = self.data
        flag = np.zeros(len(ends), dtype=bool)
        if not len(ends):
            return flag
        low = np.minimum([ends[:, k].min() for k in range(3)], origin)  # the segments' bounding box
        high = np.maximum([ends[:, k].max() for k in range(3)], origin)
        for p in self.planes:  # a plane is hit from its front only: a segment must end behind it
            normal = d.geom_xmat[p].reshape(3, 3)[:, 2]
            level = float(normal @ d.geom_xpos[p]) + MARGIN
            if float(np.where(normal > 0, low, high) @ normal) <= level:
                flag |= ends[:, 0] * normal[0] + ends[:, 1] * normal[1] + ends[:, 2] * normal[2] <= level
        centers = d.geom_xpos[self.solids]
        radius = self.radius[:, None]
        near = np.flatnonzero(np.all((centers + radius >= low) & (centers - radius <= high), axis=1))
        if len(near):
            segment = ends - origin
            squared = np.einsum("ij,ij->i", segment, segment)
        for g in near:
            offset = centers[g] - origin
            along = segment @ offset
            t = np.clip(along / np.maximum(squared, 1e-300), 0.0, 1.0)
            flag |= float(offset @ offset) - 2.0 * t * along + t * t * squared <= self.radius[g] ** 2
        return flag
