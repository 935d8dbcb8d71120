"""Deviation of a measured cloud from the true part: each point's signed distance to the
nominal surface (cloud-to-mesh, as CloudCompare's C2M or a 3D-compare report computes it),
positive outside the part, and its statistics.

The distances are the surface's own (``Surface.signed_distance``: analytic for a sphere, exact
point-to-triangle distances for a mesh, ``closest``), computed chunk by chunk into the cloud's
``deviation_mm`` field, so the memory stays flat in the cloud's size. With the scanner's noise
only, the deviations are that noise along the normal: mean 0 and sigma the error model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cloud import chunks, field, xyz
from .surfaces import Surface


@dataclass(frozen=True)
class Deviation:
    """Signed point-to-surface distances of a cloud (mm): mean, standard deviation, RMS, 5th and
    95th percentiles, min and max; the fraction of points within +-``tolerance_mm``; and the RMS
    of the points' predicted sigma (the error model's, to compare with ``sigma_mm``). All None
    (the fraction 0) when the cloud is empty."""

    points: int
    mean_mm: float | None
    sigma_mm: float | None
    rms_mm: float | None
    p5_mm: float | None
    p95_mm: float | None
    min_mm: float | None
    max_mm: float | None
    tolerance_mm: float
    within_tolerance: float
    predicted_sigma_rms_mm: float | None


def _chunk(chunk: np.ndarray, surface: Surface, tolerance: float) -> tuple[float, ...]:
    """Fill in one chunk's deviations; its sums (distance, squares, predicted sigma², within, min, max)."""
    distance = surface.signed_distance(xyz(chunk), np.asarray(chunk["face"]))
    chunk["deviation_mm"] = distance * 1e3
    sigma = np.asarray(chunk["sigma_mm"], dtype=float)
    return (
        float(distance.sum()),
        float(np.dot(distance, distance)),
        float(np.dot(sigma, sigma)),
        int(np.sum(np.abs(distance) <= tolerance)),
        float(distance.min()),
        float(distance.max()),
    )


def annotate(cloud: np.ndarray, surface: Surface, *, tolerance: float) -> Deviation:
    """Fill in the ``deviation_mm`` field of ``cloud`` (records, writable, with ``sigma_mm``
    filled in) and return its statistics (``tolerance`` m), a million points at a time (memory
    flat). Threads over the chunks were tried: slower on 2 cores (the gathers hold the GIL)."""
    n = len(cloud)
    if n == 0:
        return Deviation(0, None, None, None, None, None, None, None, tolerance * 1e3, 0.0, None)
    parts = [_chunk(chunk, surface, tolerance) for chunk in chunks(cloud)]
    total, squares, predicted, within = (sum(p[i] for p in parts) for i in range(4))
    low, high = min(p[4] for p in parts), max(p[5] for p in parts)
    mean = total / n
    p5, p95 = np.percentile(field(cloud, "deviation_mm"), [5, 95], overwrite_input=True)
    return Deviation(
        points=n,
        mean_mm=mean * 1e3,
        sigma_mm=float(np.sqrt(max(squares / n - mean**2, 0.0))) * 1e3,
        rms_mm=float(np.sqrt(squares / n)) * 1e3,
        p5_mm=float(p5),
        p95_mm=float(p95),
        min_mm=low * 1e3,
        max_mm=high * 1e3,
        tolerance_mm=tolerance * 1e3,
        within_tolerance=within / n,
        predicted_sigma_rms_mm=float(np.sqrt(predicted / n)),
    )
