"""Least-squares geometry fits of a point cloud, in chunks so memory stays flat in its size.

The cloud is given as records (``cloud.RECORD``, e.g. the memory map of a run's cloud file).
Each fit is made twice (:func:`sphere_fits`, :func:`plane_fits`): on every point, and again
without the ``EXCLUDED`` share of the points that deviate most from the first fit, as VDI/VDE
2634 allows for its form figures (up to 0.3 % of the points, as applied by Carfagni et al.,
Sensors 19(3):489, 2019). With Gaussian noise truncated at k sigma the range of the residuals of
all points tends to 2k sigma as the points grow in number (it is set by the truncation, not by
the scanner); without the worst 0.3 % it tends to 2 x 2.97 sigma = 5.9 sigma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cloud import CHUNK, chunks_at, positions, xyz

EXCLUDED = 0.003  # share of the points with the largest |residual| left out of the trimmed fit


@dataclass(frozen=True)
class SphereFit:
    """A least-squares sphere (free radius) of ``points`` records against a nominal (calibrated)
    one: centre (3,) and radius (m), the radial residuals' min, max and rms (m)."""

    center: np.ndarray
    radius: float
    residual_min: float
    residual_max: float
    residual_rms: float
    points: int
    nominal_center: np.ndarray
    nominal_radius: float

    @property
    def form_range(self) -> float:
        """Range (max - min) of the radial residuals (m)."""
        return self.residual_max - self.residual_min

    @property
    def diameter_error(self) -> float:
        """Fitted minus nominal diameter (m)."""
        return 2.0 * (self.radius - self.nominal_radius)

    @property
    def center_error(self) -> float:
        """Distance of the fitted centre from the nominal one (m)."""
        return float(np.linalg.norm(self.center - self.nominal_center))


@dataclass(frozen=True)
class SphereFits:
    """The sphere fit of every point (``all``) and without the worst ``EXCLUDED`` (``trimmed``)."""

    all: SphereFit
    trimmed: SphereFit


def sphere_fits(
    cloud: np.ndarray, *, nominal_center: np.ndarray, nominal_radius: float, exclude: float = EXCLUDED
) -> SphereFits:
    """Fit a sphere to every record of ``cloud``, then refit it without the ``exclude`` share of
    the records with the largest |radial residual| from the first fit.

    The refit's first step needs no pass over the cloud: its normal equations are the first
    fit's last ones less those of the few records left out."""
    nominal = (np.asarray(nominal_center, float), float(nominal_radius))
    residual = np.empty(len(cloud), dtype=np.float32)
    center, radius, gram = _fit(cloud, residuals=residual)
    full = SphereFit(center, radius, *_summary(residual), len(cloud), *nominal)
    keep = _kept(residual, exclude)
    if gram is not None:
        dropped = np.concatenate(list(_selected(cloud, ~keep)))  # gathered chunk by chunk: memory flat
        step = _solve(gram - _gram(dropped, center, radius))
        center, radius = center + step[:3], radius + float(step[3])
    center, radius, _ = _fit(cloud, keep=keep, start=(center, radius), residuals=residual)
    return SphereFits(full, SphereFit(center, radius, *_summary(residual, keep), int(keep.sum()), *nominal))


def _summary(residual: np.ndarray, keep: np.ndarray | None = None) -> tuple[float, float, float]:
    """(min, max, rms) of ``residual`` (P,) where ``keep`` (all if None), in chunks of float64."""
    low, high, squares, count = np.inf, -np.inf, 0.0, 0
    for start in range(0, len(residual), CHUNK):
        r = residual[start : start + CHUNK].astype(np.float64)
        if keep is not None:
            r = r[keep[start : start + CHUNK]]
        if len(r):
            low, high = min(low, float(r.min())), max(high, float(r.max()))
            squares, count = squares + float(np.dot(r, r)), count + len(r)
    return low, high, float(np.sqrt(squares / count))


def _kept(residual: np.ndarray, exclude: float) -> np.ndarray:
    """(P,) bool: all but the floor(exclude * P) records of largest |residual| (of equal ones at
    the cut, the last dropped). A partition of one float32 copy finds the cut: no index array."""
    count = len(residual)
    drop = int(np.floor(exclude * count))
    if not drop:
        return np.ones(count, dtype=bool)
    size = np.abs(residual)
    size.partition(count - drop)
    cut = size[count - drop]  # the smallest |residual| dropped
    np.abs(residual, out=size)
    keep = size < cut
    ties = np.flatnonzero(size == cut)
    keep[ties[: count - drop - int(keep.sum())]] = True
    return keep


def _selected(cloud: np.ndarray, keep: np.ndarray | None):
    """Chunks of ``cloud`` restricted to the records where ``keep`` (None: all)."""
    for start, part in chunks_at(cloud):
        yield part if keep is None else part[keep[start : start + len(part)]]


def fit_sphere(
    cloud: np.ndarray,
    iterations: int = 10,
    *,
    keep: np.ndarray | None = None,
    start: tuple[np.ndarray, float] | None = None,
    residuals: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Least-squares (geometric) sphere through cloud records: (centre (3,), radius), m.

    Gauss-Newton on the radial residuals |p - c| - r, one pass over the records a step, until a
    step is under ``CONVERGED``: the sphere returned is the one that step started from, so the
    ``residuals`` (P,) float32 of every record, if given, are filled in by that same pass. The
    start is ``start``, else the fit of every ``SUBSAMPLE``-th record (from its algebraic fit,
    |p|² = 2 c.p + r² - |c|²), which is within about 0.1 µm of the whole cloud's. Each pass
    accumulates its normal equations chunk by chunk, so memory stays flat in the cloud's size.
    ``keep`` (P,) bool restricts the fit to those records.
    """
    return _fit(cloud, iterations, keep=keep, start=start, residuals=residuals)[:2]


def _fit(
    cloud: np.ndarray,
    iterations: int = 10,
    *,
    keep: np.ndarray | None = None,
    start: tuple[np.ndarray, float] | None = None,
    residuals: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray | None]:
    """``fit_sphere``, and the Gram matrix (5, 5) (``_gram``) at the sphere returned (None if
    the fit did not converge within ``iterations``)."""
    if start is not None:
        center, radius = np.asarray(start[0], float), float(start[1])
    elif len(cloud) >= SUBSAMPLE * MIN_SUBSAMPLED:
        center, radius = fit_sphere(cloud[::SUBSAMPLE], keep=None if keep is None else keep[::SUBSAMPLE])
    else:
        center, radius = _algebraic_sphere(cloud, keep)
    for _ in range(iterations):
        gram = _gram(cloud, center, radius, keep, residuals)
        step = _solve(gram)
        if np.max(np.abs(step)) < CONVERGED:
            return center, radius, gram
        center, radius = center + step[:3], radius + float(step[3])
    if residuals is not None:  # not converged: the residuals of the sphere returned
        residuals[:] = radial_residual_values(cloud, center, radius)
    return center, radius, None


CONVERGED = 1e-12  # m: a Gauss-Newton step this small ends the fit (float32 residuals of 10 um resolve 1e-12)
SUBSAMPLE = 16  # a large cloud's fit starts from the fit of every SUBSAMPLE-th record ...
MIN_SUBSAMPLED = 1 << 16  # ... if that subsample has at least this many records


def _gram(
    cloud: np.ndarray,
    center: np.ndarray,
    radius: float,
    keep: np.ndarray | None = None,
    residuals: np.ndarray | None = None,
) -> np.ndarray:
    """The Gram matrix (5, 5) of the rows [u, 1, e] of the records where ``keep`` (u the unit
    offsets from ``center``, e the residuals from ``radius``), from one pass (one matrix product
    a chunk); fills in ``residuals`` (P,) of every record. It holds the sphere fit's normal
    equations at (``center``, ``radius``): ``_solve``."""
    gram = np.zeros((5, 5))
    rows = np.empty((5, 0))
    for start, part in chunks_at(cloud):
        offset = positions(part) - center
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        residual = distance - radius
        if residuals is not None:
            residuals[start : start + len(part)] = residual
        if keep is not None:
            kept = keep[start : start + len(part)]
            offset, distance, residual = offset[kept], distance[kept], residual[kept]
        if rows.shape[1] != len(distance):
            rows = np.empty((5, len(distance)))
        np.divide(offset.T, distance, out=rows[:3])
        rows[3] = 1.0
        rows[4] = residual
        gram += rows @ rows.T
    return gram


def _solve(gram: np.ndarray) -> np.ndarray:
    """The Gauss-Newton step (4,) (centre, radius) of the normal equations in ``gram``: with
    J = [-u, -1], J^T J step = -J^T e."""
    return np.linalg.solve(gram[:4, :4], gram[:4, 4])


def _algebraic_sphere(cloud: np.ndarray, keep: np.ndarray | None) -> tuple[np.ndarray, float]:
    lhs, rhs = np.zeros((4, 4)), np.zeros(4)
    for part in _selected(cloud, keep):
        p = positions(part)
        squared = np.einsum("ij,ij->i", p, p)
        lhs[:3, :3] += 4.0 * p.T @ p
        lhs[:3, 3] += 2.0 * p.sum(axis=0)
        lhs[3, 3] += len(p)
        rhs[:3] += 2.0 * p.T @ squared
        rhs[3] += squared.sum()
    lhs[3, :3] = lhs[:3, 3]
    x = np.linalg.solve(lhs, rhs)
    return x[:3], float(np.sqrt(x[3] + x[:3] @ x[:3]))


def radial_residual_values(cloud: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """|p - c| - r (P,) of every record (m), computed in chunks, kept as float32 (4 bytes a
    point; residuals of micrometres keep 1e-13 m)."""
    out = np.empty(len(cloud), dtype=np.float32)
    for start, part in chunks_at(cloud):
        offset = xyz(part) - center
        out[start : start + len(part)] = np.sqrt(np.einsum("ij,ij->i", offset, offset)) - radius
    return out


@dataclass(frozen=True)
class PlaneFit:
    """A least-squares plane of ``points`` records: a point on it (the centroid) and its unit
    normal, the signed residuals' min, max and rms (m)."""

    point: np.ndarray
    normal: np.ndarray
    residual_min: float
    residual_max: float
    residual_rms: float
    points: int

    @property
    def form_range(self) -> float:
        """Range (max - min) of the residuals (m): the flatness error."""
        return self.residual_max - self.residual_min


@dataclass(frozen=True)
class PlaneFits:
    all: PlaneFit
    trimmed: PlaneFit


def fit_plane(cloud: np.ndarray, *, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares (orthogonal) plane through cloud records: (centroid (3,), unit normal (3,)),
    the normal being the eigenvector of the smallest eigenvalue of their scatter matrix."""
    count, total = 0, np.zeros(3)
    for part in _selected(cloud, keep):
        count += len(part)
        total += xyz(part).sum(axis=0)
    centroid = total / count
    scatter = np.zeros((3, 3))
    for part in _selected(cloud, keep):
        offset = xyz(part) - centroid
        scatter += offset.T @ offset
    _, vectors = np.linalg.eigh(scatter)
    return centroid, vectors[:, 0]


def plane_fits(cloud: np.ndarray, *, exclude: float = EXCLUDED) -> PlaneFits:
    """Fit a plane to every record, then refit without the ``exclude`` share of the records with
    the largest |residual| from the first fit."""

    def residuals(point: np.ndarray, normal: np.ndarray) -> np.ndarray:
        out = np.empty(len(cloud), dtype=np.float32)
        for start, part in chunks_at(cloud):
            out[start : start + len(part)] = (xyz(part) - point) @ normal
        return out

    point, normal = fit_plane(cloud)
    residual = residuals(point, normal)
    full = PlaneFit(point, normal, *_summary(residual), len(cloud))
    keep = _kept(residual, exclude)
    point, normal = fit_plane(cloud, keep=keep)
    residual = residuals(point, normal)[keep]
    return PlaneFits(full, PlaneFit(point, normal, *_summary(residual), int(keep.sum())))
