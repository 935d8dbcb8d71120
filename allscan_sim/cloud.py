"""The point cloud on disk: fixed-size records streamed to a file while scanning, read back as
a memory map, and turned into ``cloud.ply`` by prefixing a PLY header.

A scan never holds its cloud in Python objects or in one big in-memory array: each frame's
points are appended as records, and everything that needs the cloud afterwards (metrics, the
recording, the PLY file) reads the memory map, in chunks where it must touch every point. A pass
over the chunks (``chunks``, ``field``) releases the map's pages after each chunk: a mapped page
counts in the process's resident memory until it is released (it stays in the page cache), so
a 100-million-point cloud (6 GB) would otherwise be all resident by the end of the first pass.
"""

from __future__ import annotations

import mmap
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured

# One record per accepted point: the vertex layout of cloud.ply (binary little endian).
RECORD = np.dtype(
    [
        ("x", "<f8"), ("y", "<f8"), ("z", "<f8"),  # m, world frame
        ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),  # surface normal at the true hit
        ("incidence_deg", "<f4"),  # laser ray vs normal
        ("standoff_error_mm", "<f4"),  # depth along the scanner axis minus the stand-off
        ("frame", "<i4"),  # trajectory frame index
        ("face", "<i4"),  # the part's triangle the ray hit (-1: a primitive part, or not known)
        # Filled in by the evaluation (pipeline.evaluate), after the scan:
        ("sigma_mm", "<f4"),  # predicted sigma of the point's error along the normal (error model)
        ("deviation_mm", "<f4"),  # signed distance to the nominal part, + outside (cloud-to-mesh)
        ("quality", "u1"),  # 0 qualified; else the first quality limit it fails (quality.Exclusion)
    ]
)  # fmt: skip
PLY_TYPES = {"<f8": "double", "<f4": "float", "<i4": "int", "|u1": "uchar"}
CHUNK = 1 << 20  # records per chunk when a pass must touch every point


class CloudWriter:
    """Appends records to ``path`` (raw, no header); a context manager that closes the file."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._file = open(self.path, "wb")  # closed in close()
        self.count = 0

    def __enter__(self) -> CloudWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def append(self, records: np.ndarray) -> None:
        self._file.write(np.ascontiguousarray(records, dtype=RECORD).tobytes())
        self.count += len(records)

    def append_file(self, path: Path) -> None:
        """Append another raw record file (a worker's part)."""
        with open(path, "rb") as part:
            shutil.copyfileobj(part, self._file, 1 << 22)
        self.count += Path(path).stat().st_size // RECORD.itemsize

    def close(self) -> None:
        self._file.close()


def records(points, normals, incidence, standoff_error, frame: int, faces=None) -> np.ndarray:
    """Records of one frame's points (SI inputs: m, rad, m); ``faces`` (K,) the hit triangles
    (None: -1). The evaluation's fields start as NaN (sigma, deviation) and 0 (quality)."""
    out = np.empty(len(points), dtype=RECORD)
    out["x"], out["y"], out["z"] = points.T
    out["nx"], out["ny"], out["nz"] = normals.T
    out["incidence_deg"] = np.degrees(incidence)
    out["standoff_error_mm"] = standoff_error * 1e3
    out["frame"] = frame
    out["face"] = -1 if faces is None else faces
    out["sigma_mm"] = np.nan
    out["deviation_mm"] = np.nan
    out["quality"] = 0
    return out


def open_cloud(path: Path, *, writable: bool = False) -> np.ndarray:
    """The records of a raw cloud file, memory-mapped read-only (``writable``: read-write, for
    the evaluation to fill in its fields in place); an empty array if none."""
    path = Path(path)
    if path.stat().st_size == 0:
        return np.zeros(0, dtype=RECORD)
    return np.memmap(path, dtype=RECORD, mode="r+" if writable else "r")


def chunks(cloud: np.ndarray, size: int = CHUNK) -> Iterator[np.ndarray]:
    """Consecutive slices of at most ``size`` records; a memory map's pages are released after
    each (``release``), so the resident memory stays flat in the cloud's size."""
    for start in range(0, len(cloud), size):
        yield cloud[start : start + size]
        release(cloud)


def release(cloud: np.ndarray) -> None:
    """Drop the pages of a memory-mapped cloud from this process's resident memory (no-op for an
    in-memory array). They stay in the page cache, written ones included (the map is shared)."""
    mapped = getattr(cloud, "_mmap", None)
    if isinstance(mapped, mmap.mmap):
        mapped.madvise(mmap.MADV_DONTNEED)


def field(cloud: np.ndarray, name: str) -> np.ndarray:
    """One field of every record (P,), gathered chunk by chunk (``chunks``: memory flat)."""
    out = np.empty(len(cloud), dtype=cloud.dtype[name])
    start = 0
    for part in chunks(cloud):
        out[start : start + len(part)] = part[name]
        start += len(part)
    return out


def xyz(cloud: np.ndarray) -> np.ndarray:
    """Positions (N, 3) float64 of records: a strided view, no copy."""
    return structured_to_unstructured(cloud[["x", "y", "z"]], copy=False)


def write_ply(path: Path, cloud_path: Path, count: int) -> None:
    """cloud.ply: a binary little-endian PLY header followed by the raw records."""
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment allscan_sim point cloud, metres, world frame",
    ]
    header.append(f"element vertex {count}")
    header += [f"property {PLY_TYPES[RECORD[name].str]} {name}" for name in RECORD.names or ()]
    header.append("end_header")
    with open(path, "wb") as out, open(cloud_path, "rb") as body:
        out.write(("\n".join(header) + "\n").encode("ascii"))
        shutil.copyfileobj(body, out, 1 << 22)
