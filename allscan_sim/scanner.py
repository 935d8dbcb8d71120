"""The laser line scanner's spec: its geometry, limits and error model, validated once (SI units).

The laser pattern is ``crosses`` laser crosses spaced ``cross_spacing`` apart along the
scanner's y axis (the travel direction) at the stand-off, the middle one at the beam point. Each
cross is ``lines`` laser lines in planes through the emitter (the scanner reference), spread
evenly over ``cross_angle`` about the scanner's x axis (two lines: an X of +-cross_angle/2),
each ``stripe_length`` long at the stand-off and sampled by ``points_per_line`` rays. Depths are
measured along z from the scanner reference; the two camera centres are given in the scanner
frame relative to it. The values of a scenario come from its scanner preset
(``models/scanners/*.toml``) and ``config.SCHEMA``; the errors of the points from
:class:`~allscan_sim.errormodel.ErrorModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errormodel import ErrorModel
from .errors import SpecError

MIN_TRIANGULATION = np.radians(3.0)  # rad: below it a camera cannot triangulate the laser line


@dataclass(frozen=True)
class ScannerSpecification:
    """What a scanner's maker specifies (m), checked by a VDI/VDE 2634 Part 3 acceptance test:
    the largest probing error of form (P_F) and size (P_S), sphere-spacing error (SD) and
    flatness error (F) allowed."""

    probing_form: float
    probing_size: float
    sphere_spacing: float
    flatness: float


@dataclass(frozen=True)
class LaserLineScanner:
    """Scanner spec, SI units (m, rad, Hz). Raises :class:`SpecError` naming the field when the
    values are not a physically possible scanner."""

    standoff: float  # m, scanner reference to the laser-line crossing
    depth_of_field: tuple[float, float]  # m, (near, far) depth from the reference
    stripe_length: float  # m, length of each laser line at the stand-off
    points_per_line: int
    lines: int  # laser lines per cross
    crosses: int
    cross_spacing: float  # m, between neighbouring crosses along the travel direction
    cross_angle: float  # rad, angle between the outermost lines of a cross
    frame_rate: float  # Hz
    max_incidence: float  # rad, laser ray vs surface normal
    camera_positions: tuple[tuple[float, ...], ...]  # m, (x, y, z) per camera, scanner frame
    cameras_required: Literal["one", "both"]
    errors: ErrorModel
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
        sight_angles = np.arccos(np.clip(sight[:, 2] / np.linalg.norm(sight, axis=1), -1.0, 1.0))
        if np.min(sight_angles) < MIN_TRIANGULATION:
            raise SpecError(
                "camera_positions",
                f"a camera sees the beam point at {np.degrees(np.min(sight_angles)):.2g} degrees from the "
                f"laser; triangulation needs at least {np.degrees(MIN_TRIANGULATION):g} (move the cameras "
                "apart)",
            )
        if self.crosses > 1 and not self.cross_spacing > 0:
            raise SpecError("cross_spacing", f"{self.crosses} crosses need a spacing > 0 mm between them")
        if self.errors.dropout_incidence > self.max_incidence:
            raise SpecError(
                "dropout_incidence",
                f"{np.degrees(self.errors.dropout_incidence):g}° lies beyond the incidence limit "
                f"{np.degrees(self.max_incidence):g}° (dropouts start below it)",
            )
        if self.lines == 1:
            angles = np.zeros(1)
        else:
            angles = np.linspace(-0.5 * self.cross_angle, 0.5 * self.cross_angle, self.lines)
        angles.flags.writeable = False
        object.__setattr__(self, "line_angles", angles)

    @property
    def line_count(self) -> int:
        """Laser lines of the whole pattern (crosses x lines per cross)."""
        return self.crosses * self.lines

    @property
    def rays_per_frame(self) -> int:
        return self.line_count * self.points_per_line

    @property
    def measurement_rate(self) -> float:
        """Rays (potential points) per second."""
        return self.rays_per_frame * self.frame_rate

    @property
    def point_spacing(self) -> float:
        """Distance (m) between neighbouring points of a line at the stand-off."""
        return self.stripe_length / (self.points_per_line - 1)

    @property
    def swath_width(self) -> float:
        """Width (m) across the travel direction covered by the lines at the stand-off."""
        return self.stripe_length * float(np.min(np.cos(self.line_angles)))

    @property
    def cross_offsets(self) -> np.ndarray:
        """Offsets (crosses,) m of the crosses' centres along the scanner's y axis."""
        return (np.arange(self.crosses) - 0.5 * (self.crosses - 1)) * self.cross_spacing

    def fan_in_scanner(self) -> np.ndarray:
        """Unit ray directions (line_count * points_per_line, 3) in the scanner frame, from the
        emitter (scanner reference) to evenly spaced points of each line at the stand-off; line
        k of cross c is row block c * lines + k."""
        s = np.linspace(-0.5, 0.5, self.points_per_line) * self.stripe_length
        along = np.stack([np.cos(self.line_angles), np.sin(self.line_angles), np.zeros(self.lines)], axis=-1)
        targets = s[None, None, :, None] * along[None, :, None, :]  # (crosses, lines, points, 3)
        targets = np.broadcast_to(targets, (self.crosses, *targets.shape[1:])).copy()
        targets[..., 1] += self.cross_offsets[:, None, None]
        targets[..., 2] = self.standoff
        targets = targets.reshape(-1, 3)
        return targets / np.linalg.norm(targets, axis=-1, keepdims=True)

    def camera_offsets(self) -> np.ndarray:
        """Camera centres (2, 3) in the scanner frame, relative to the scanner reference."""
        return np.array(self.camera_positions, dtype=float)

    # -- the error model at a point --------------------------------------------------------
    # The one place a point's predicted error comes from: the scan draws its noise from it
    # (raycast) and the quality limits judge points by it (quality).
    def depth_offset(self, depth) -> np.ndarray:
        """u: depth (m, along the scanner axis) minus the stand-off, in half depths of field on
        that side of the stand-off (-1 at the near end, 0 at the stand-off, 1 at the far end)."""
        near, far = self.depth_of_field
        offset = np.asarray(depth, dtype=float) - self.standoff
        return np.where(offset < 0, offset / (self.standoff - near), offset / (far - self.standoff))

    def sigma(self, incidence, depth) -> np.ndarray:
        """The predicted standard deviation (m) of a point's error along the surface normal, for a
        laser incidence angle (rad) and a depth (m from the scanner reference); the pose error of
        the frame comes on top (``errors.pose``)."""
        return self.errors.sigma(incidence, self.depth_offset(depth))

    def keep_probability(self, incidence, depth) -> np.ndarray:
        """Probability that a ray hitting the part at ``incidence`` (rad) and ``depth`` (m) gives a
        point: 0 outside the hard limits, the dropout model inside (no silhouette near)."""
        incidence, depth = np.asarray(incidence, dtype=float), np.asarray(depth, dtype=float)
        near, far = self.depth_of_field
        inside = (incidence <= self.max_incidence) & (depth >= near) & (depth <= far)
        keep = self.errors.keep_probability(incidence, self.depth_offset(depth), self.max_incidence)
        return np.where(inside, keep, 0.0)
