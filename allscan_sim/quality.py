"""Qualified points: the measured points good enough to count towards coverage.

A point qualifies when it meets every quality limit of the target (the ``[target]`` keys
``max_sigma_mm``, ``max_incidence_deg``, ``max_depth_offset``):

- its predicted sigma (the scanner's error model, ``LaserLineScanner.sigma``, along the surface
  normal) is at most ``max_sigma``;
- its laser incidence angle is at most ``max_incidence``;
- its place in the depth of field, |depth - stand-off| in half depths of field on its side of the
  stand-off (0 at the stand-off, 1 at either end of the band), is at most ``max_depth_offset``.

A point that fails is kept in the cloud (``quality`` says which limit it failed first, in this
order) but counts for no coverage; the metrics count the exclusions by limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .cloud import chunks
from .errors import SpecError
from .scanner import LaserLineScanner


class Exclusion(IntEnum):
    """The cloud's ``quality`` field: 0 qualified, else the first limit the point fails."""

    QUALIFIED = 0
    SIGMA = 1
    INCIDENCE = 2
    DEPTH_OF_FIELD = 3


EXCLUSIONS: tuple[str, ...] = tuple(e.name.lower() for e in Exclusion)[1:]


@dataclass(frozen=True)
class QualityLimits:
    """The quality limits of the target, SI: sigma (m), incidence (rad), depth offset (fraction
    of the half depth of field). Raises :class:`SpecError` naming the field outside its
    physical range."""

    max_sigma: float
    max_incidence: float
    max_depth_offset: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.max_sigma) and self.max_sigma > 0):
            raise SpecError("max_sigma", f"must be a positive length, got {self.max_sigma * 1e3:g} mm")
        if not 0 < self.max_incidence < np.pi / 2:
            raise SpecError(
                "max_incidence",
                f"must be above 0 and below 90 degrees, got {np.degrees(self.max_incidence):g}",
            )
        if not 0 < self.max_depth_offset <= 1:
            raise SpecError(
                "max_depth_offset",
                f"must be above 0 and at most 1 (the whole depth of field), got {self.max_depth_offset:g}",
            )

    def classify(self, records: np.ndarray, scanner: LaserLineScanner) -> tuple[np.ndarray, np.ndarray]:
        """Predicted sigma (K,) m and ``Exclusion`` codes (K,) uint8 of point records (K,)."""
        incidence_deg = np.asarray(records["incidence_deg"], dtype=float)
        depth = scanner.standoff + np.asarray(records["standoff_error_mm"], dtype=float) * 1e-3
        sigma = scanner.sigma(np.radians(incidence_deg), depth)
        code = np.select(
            [
                sigma > self.max_sigma,
                incidence_deg > np.degrees(self.max_incidence),
                np.abs(scanner.depth_offset(depth)) > self.max_depth_offset,
            ],
            [Exclusion.SIGMA, Exclusion.INCIDENCE, Exclusion.DEPTH_OF_FIELD],
            Exclusion.QUALIFIED,
        ).astype(np.uint8)
        return sigma, code

    def annotate(self, cloud: np.ndarray, scanner: LaserLineScanner) -> np.ndarray:
        """Fill in the ``sigma_mm`` and ``quality`` fields of ``cloud`` (records, writable), in
        chunks; returns the points per ``Exclusion`` code (len(Exclusion),)."""
        counts = np.zeros(len(Exclusion), dtype=np.int64)
        for chunk in chunks(cloud):
            sigma, code = self.classify(chunk, scanner)
            chunk["sigma_mm"] = sigma * 1e3
            chunk["quality"] = code
            counts += np.bincount(code, minlength=len(Exclusion))
        return counts
