"""The laser line scanner's spec: its geometry, limits and noise, validated once (SI units).

The laser lines lie in planes through the scanner's approach axis z and cross at the beam
point (the stand-off); with ``lines`` > 1 they are spread evenly over ``cross_angle`` about the
scanner's x axis (two lines: an X of +-cross_angle/2). Depths are measured along z from the
scanner reference; the two camera centres are given in the scanner frame relative to it. The
values of a scenario come from ``config.SCHEMA`` (the one place defaults are defined).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errors import SpecError

MIN_TRIANGULATION = np.radians(3.0)  # rad: below it a camera cannot triangulate the laser line


@dataclass(frozen=True)
class LaserLineScanner:
    """Scanner spec, SI units (m, rad, Hz). Raises :class:`SpecError` naming the field when the
    values are not a physically possible scanner."""

    standoff: float  # m, scanner reference to the laser-line crossing
    depth_of_field: tuple[float, float]  # m, (near, far) depth from the reference
    stripe_length: float  # m, length of each laser line at the stand-off
    points_per_line: int
    lines: int
    cross_angle: float  # rad, angle between the outermost lines
    frame_rate: float  # Hz
    max_incidence: float  # rad, laser ray vs surface normal
    camera_positions: tuple[tuple[float, ...], ...]  # m, (x, y, z) per camera, scanner frame
    cameras_required: Literal["one", "both"]
    noise: float  # m, range noise sigma at normal incidence
    seed: int
    line_angles: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        near, far = self.depth_of_field
        if not near < self.standoff < far:
            raise SpecError(
                "standoff",
                f"{self.standoff * 1e3:g} mm lies outside the depth of field "
                f"[{near * 1e3:g}, {far * 1e3:g}] mm",
            )
        if near < 0:
            raise SpecError("depth_of_field", f"the band starts behind the scanner, at {near * 1e3:g} mm")
        # Triangulation needs a camera off the laser's axis: the angle at the beam point between
        # the laser and each camera's line of sight.
        beam = np.array([0.0, 0.0, self.standoff])
        sight = beam - self.camera_offsets()
        angles = np.arccos(np.clip(sight[:, 2] / np.linalg.norm(sight, axis=1), -1.0, 1.0))
        if np.min(angles) < MIN_TRIANGULATION:
            raise SpecError(
                "camera_positions",
                f"a camera sees the beam point at {np.degrees(np.min(angles)):.2g} degrees from the laser; "
                f"triangulation needs at least {np.degrees(MIN_TRIANGULATION):g} (move the cameras apart)",
            )
        if self.lines == 1:
            angles = np.zeros(1)
        else:
            angles = np.linspace(-0.5 * self.cross_angle, 0.5 * self.cross_angle, self.lines)
        angles.flags.writeable = False
        object.__setattr__(self, "line_angles", angles)

    @property
    def rays_per_frame(self) -> int:
        return self.lines * self.points_per_line

    @property
    def swath_width(self) -> float:
        """Width (m) across the travel direction covered by the lines at the stand-off."""
        return self.stripe_length * float(np.min(np.cos(self.line_angles)))

    def fan_in_scanner(self) -> np.ndarray:
        """Unit ray directions (lines * points_per_line, 3) in the scanner frame, from the emitter
        (scanner reference) to evenly spaced points of each line at the stand-off."""
        s = np.linspace(-0.5, 0.5, self.points_per_line) * self.stripe_length
        along = np.stack([np.cos(self.line_angles), np.sin(self.line_angles), np.zeros(self.lines)], axis=-1)
        targets = s[None, :, None] * along[:, None, :]
        targets[..., 2] = self.standoff
        targets = targets.reshape(-1, 3)
        return targets / np.linalg.norm(targets, axis=-1, keepdims=True)

    def camera_offsets(self) -> np.ndarray:
        """Camera centres (2, 3) in the scanner frame, relative to the scanner reference."""
        return np.array(self.camera_positions, dtype=float)

    # -- the error model at a point ---------------------------------------------------------
    # The one place a point's predicted error comes from: the scan draws its noise from it
    # (raycast) and the quality limits judge points by it (quality). A richer error model
    # replaces the body of ``sigma`` (same arguments, same meaning); nothing else changes.
    def depth_offset(self, depth) -> np.ndarray:
        """u: depth (m, along the scanner axis) minus the stand-off, in half depths of field on
        that side of the stand-off (-1 at the near end, 0 at the stand-off, 1 at the far end)."""
        near, far = self.depth_of_field
        offset = np.asarray(depth, dtype=float) - self.standoff
        return np.where(offset < 0, offset / (self.standoff - near), offset / (far - self.standoff))

    def sigma(self, incidence, depth) -> np.ndarray:
        """The predicted standard deviation (m) of a point's error along the surface normal, for
        a laser incidence angle (rad) and a depth (m from the scanner reference), broadcast.

        This model: range noise along the laser ray of sigma ``noise / cos(incidence)``, whose
        component along the surface normal has sigma ``noise`` at every incidence and depth."""
        incidence, depth = np.broadcast_arrays(np.asarray(incidence, float), np.asarray(depth, float))
        return np.full(incidence.shape, self.noise)
