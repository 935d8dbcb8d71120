"""Coverage of a target region by a cloud's qualified points, and the holes it leaves.

**Definition.** A point of the target's surface is *sampled* when a qualified point
(``quality``) lies within ``max_gap`` of it (straight-line distance). **Coverage** is the sampled
fraction of the target's area. It is measured on samples of the surface about ``max_gap / 2``
apart (``TargetCells.sample``: equal-area cells of a sphere zone, subdivided faces of a mesh),
each standing for its own area, so it does not depend on the size or shape of the target
cells: the cells only say *where* (each cell's sampled fraction; a cell is *covered* when every
sample of it is sampled).

A **hole** is a connected unsampled region: unsampled samples closer than ``ADJACENT`` sample
spacings are neighbours. Its area is the sum of its samples' areas; its centre is its sample
farthest from any sampled one (the middle of a band, the centre of a disc); its width is twice
that distance (the largest disc that fits in it).

Marking streams: the qualified points arrive in blocks (in frame order), each block's points go
into a k-d tree and the unsampled samples near the block ask it for their nearest point, so the
memory is the samples' and one block's, whatever the cloud's size; each sample remembers the
frame that first sampled it (the coverage over time of the recording and the environment).
SciPy is imported on first use.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from .cloud import chunks, xyz
from .errors import SpecError
from .surfaces import TargetCells

SAMPLES_PER_GAP = 2.0  # samples are max_gap / 2 apart
ADJACENT = 1.6  # unsampled samples closer than 1.6 sample spacings belong to the same hole
BLOCK = 1 << 15  # qualified points per k-d tree when marking
COVERED = 1.0 - 1e-9  # a cell whose sampled fraction reaches this is covered


@dataclass(frozen=True)
class CoverageRule:
    """How coverage is judged (SI): ``max_gap`` (m), the distance within which a qualified point
    samples the surface; ``min_hole_area`` (m²), the smallest hole listed by name."""

    max_gap: float
    min_hole_area: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.max_gap) and self.max_gap > 0):
            raise SpecError("max_gap", f"must be a positive length, got {self.max_gap * 1e3:g} mm")
        if not (np.isfinite(self.min_hole_area) and self.min_hole_area >= 0):
            raise SpecError("min_hole_area", f"must be 0 or more, got {self.min_hole_area * 1e6:g} mm²")

    @property
    def sample_spacing(self) -> float:
        return self.max_gap / SAMPLES_PER_GAP


@dataclass(frozen=True)
class Samples:
    """Surface samples (S,) of a target region: points (S, 3) m, areas (S,) m² (summing to the
    region's), the target cell (S,) of each, about ``spacing`` m apart."""

    points: np.ndarray
    areas: np.ndarray
    cells: np.ndarray
    spacing: float
    cell_count: int

    @classmethod
    def of(cls, target: TargetCells, spacing: float) -> Samples:
        points, areas, cells = target.sample(spacing)
        keep = cells >= 0
        return cls(points[keep], areas[keep], cells[keep].astype(np.int64), spacing, len(target))

    def __len__(self) -> int:
        return len(self.areas)

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    @functools.cached_property
    def tree(self) -> Any:
        """A k-d tree of the sample points (scipy.spatial.cKDTree)."""
        from scipy.spatial import cKDTree

        return cKDTree(self.points)

    @functools.cached_property
    def cell_area(self) -> np.ndarray:
        """(M,) m², the samples' area in each cell."""
        return np.bincount(self.cells, self.areas, minlength=self.cell_count)

    def cell_fraction(
        self, sampled: np.ndarray, centers: np.ndarray, sampled_area: np.ndarray | None = None
    ) -> np.ndarray:
        """The sampled area fraction (M,) of each cell (``sampled_area`` (M,): the cells' sampled
        area, where known); a cell without a sample of its own (one smaller than the spacing)
        takes that of the sample nearest its centre (``centers`` (M, 3))."""
        total = self.cell_area
        hit = (
            np.bincount(self.cells, np.where(sampled, self.areas, 0.0), minlength=self.cell_count)
            if sampled_area is None
            else sampled_area
        )
        fraction = np.divide(hit, total, out=np.zeros(self.cell_count), where=total > 0)
        empty = np.flatnonzero(total == 0)
        if len(empty) and len(self):
            fraction[empty] = sampled[self.tree.query(centers[empty])[1]].astype(float)
        return fraction


class Sampler:
    """Which samples the qualified points have sampled so far, and at which frame.

    The samples are bucketed in voxels of ``2 max_gap``: a block of points asks only for the
    samples in the voxels its points occupy and their neighbours (every sample within
    ``max_gap`` of a point is among them), and of those only the ones not yet sampled; and only
    the points that can reach one of those go into the block's k-d tree."""

    def __init__(self, samples: Samples, max_gap: float):
        self.samples, self.max_gap = samples, max_gap
        self.sampled_at = np.full(len(samples), -1, dtype=np.int64)
        self.sampled_area = 0.0  # m², kept up to date by ``commit``
        self.cell_sampled_area = np.zeros(samples.cell_count)  # (M,) m²
        self.voxel = 2.0 * max_gap
        points = samples.points
        self.origin = (points.min(axis=0) if len(points) else np.zeros(3)) - 1.5 * self.voxel
        top = points.max(axis=0) if len(points) else np.zeros(3)
        self.dims = np.floor((top - self.origin) / self.voxel).astype(np.int64) + 3
        key = self._keys(points)
        self.order = np.argsort(key, kind="stable")
        self.keys, self.starts, counts = np.unique(key[self.order], return_index=True, return_counts=True)
        self.ends = self.starts + counts
        nz, nyz = self.dims[2], self.dims[1] * self.dims[2]
        self.neighbours = np.array(
            [dx * nyz + dy * nz + dz for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
        )

    def _keys(self, points: np.ndarray) -> np.ndarray:
        v = np.floor((points - self.origin) / self.voxel).astype(np.int64)
        return (v[:, 0] * self.dims[1] + v[:, 1]) * self.dims[2] + v[:, 2]

    def _near(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples not yet sampled in the voxels of ``points`` and around them, and which
        points (N,) bool can reach one of those (lie in their voxels or around them)."""
        inside = np.all(
            (points >= self.origin + self.voxel) & (points < self.origin + (self.dims - 1) * self.voxel),
            axis=1,
        )
        keys = np.where(inside, self._keys(points), -1)
        occupied = np.unique(keys[inside])
        around = np.unique((occupied[:, None] + self.neighbours).ravel())
        at = np.searchsorted(self.keys, around).clip(0, max(len(self.keys) - 1, 0))
        found = at[self.keys[at] == around] if len(self.keys) else at[:0]
        starts, lengths = self.starts[found], self.ends[found] - self.starts[found]
        run = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
        near = self.order[run]
        open_ = self.sampled_at[near] < 0
        near = near[open_]
        # The points that can reach an open sample: in the voxels around the open samples' voxels.
        voxels = np.repeat(self.keys[found], lengths)[open_]
        reach = np.unique((np.unique(voxels)[:, None] + self.neighbours).ravel())
        if not len(reach):
            return near, np.zeros(len(points), dtype=bool)
        at = np.searchsorted(reach, keys).clip(0, len(reach) - 1)
        return near, inside & (reach[at] == keys)

    @property
    def sampled(self) -> np.ndarray:
        return self.sampled_at >= 0

    @property
    def fraction(self) -> float:
        total = self.samples.area
        return self.sampled_area / total if total > 0 else 0.0

    def cell_fraction(self, centers: np.ndarray) -> np.ndarray:
        """The sampled area fraction (M,) of each cell so far (``Samples.cell_fraction``)."""
        return self.samples.cell_fraction(self.sampled, centers, self.cell_sampled_area)

    def commit(self, index: np.ndarray, frames: np.ndarray) -> None:
        """Mark samples ``index`` (not yet sampled; from ``reached``) as sampled at ``frames``."""
        self.sampled_at[index] = frames
        area = self.samples.areas[index]
        self.sampled_area += float(area.sum())
        self.cell_sampled_area += np.bincount(
            self.samples.cells[index], area, minlength=len(self.cell_sampled_area)
        )

    def reached(self, points: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples not yet sampled that ``points`` (N, 3) sample, and the frame (from
        ``frames`` (N,)) of the nearest point to each; nothing is marked."""
        from scipy.spatial import cKDTree

        nothing = np.zeros(0, dtype=np.int64)
        if not len(points) or not len(self.samples):
            return nothing, nothing
        near, useful = self._near(points)
        if not len(near):
            return nothing, nothing
        keep = np.flatnonzero(useful)
        distance, nearest = cKDTree(points[keep]).query(
            self.samples.points[near], distance_upper_bound=self.max_gap
        )
        hit = distance <= self.max_gap
        return near[hit], np.asarray(frames)[keep[nearest[hit]]]

    def mark(self, points: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Mark the samples ``points`` (N, 3) sample (in frame order, ``frames`` (N,)); returns
        the newly sampled ones."""
        new = []
        for start in range(0, len(points), BLOCK):
            index, at = self.reached(points[start : start + BLOCK], frames[start : start + BLOCK])
            self.commit(index, at)
            new.append(index)
        return np.concatenate(new) if new else np.zeros(0, dtype=np.int64)

    def mark_cloud(self, cloud: np.ndarray) -> None:
        """Mark the samples the qualified points of ``cloud`` (records, frame order) sample."""
        for chunk in chunks(cloud):
            good = np.asarray(chunk["quality"]) == 0
            self.mark(xyz(chunk)[good], np.asarray(chunk["frame"])[good])


@dataclass(frozen=True)
class Holes:
    """The connected unsampled regions (H,), largest first: area (H,) m², centre (H, 3) (the
    hole's sample farthest from the sampled surface), width (H,) m (twice that distance) and
    the samples (H,) each holds."""

    area: np.ndarray
    center: np.ndarray
    width: np.ndarray
    samples: np.ndarray

    def __len__(self) -> int:
        return len(self.area)

    @classmethod
    def none(cls) -> Holes:
        return cls(np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64))


def find_holes(samples: Samples, sampled: np.ndarray) -> Holes:
    """The holes left by ``sampled`` (S,) bool over ``samples``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    open_ = np.flatnonzero(~sampled)
    if not len(open_):
        return Holes.none()
    points = samples.points[open_]
    pairs = cKDTree(points).query_pairs(ADJACENT * samples.spacing, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(open_),) * 2)
    count, label = connected_components(graph, directed=False)
    area = np.bincount(label, samples.areas[open_], minlength=count)
    size = np.bincount(label, minlength=count)
    if sampled.any():
        depth = cKDTree(samples.points[sampled]).query(points)[0]
    else:  # nothing sampled: the centre is the sample nearest the hole's area-weighted centroid
        weight = samples.areas[open_]
        centroid = (
            np.stack([np.bincount(label, weight * points[:, i], minlength=count) for i in range(3)], axis=1)
            / area[:, None]
        )
        depth = -np.linalg.norm(points - centroid[label], axis=1)
    order = np.lexsort((depth, label))  # by hole, then by depth: each hole's deepest last
    center = order[np.flatnonzero(np.diff(label[order], append=count))]
    if sampled.any():
        width = 2.0 * depth[center]
    else:  # twice the farthest reach from the centre
        width = np.zeros(count)
        np.maximum.at(width, label, 2.0 * np.linalg.norm(points - points[center][label], axis=1))
    biggest = np.argsort(-area, kind="stable")
    return Holes(area[biggest], points[center[biggest]], width[biggest], size[biggest])
