"""The point cloud on disk: fixed-size records streamed to a file while scanning, read back as
a memory map. The file is ``cloud.ply`` from the start: it opens with a PLY header of a fixed
size (``HEADER_BYTES``), whose vertex count is written when the file is closed, so the run's
cloud.ply is that file itself (linked into the output folder, copied only across file systems).

A scan never holds its cloud in Python objects or in one big in-memory array: each frame's
points are appended as records, and everything that needs the cloud afterwards (metrics, the
recording, the PLY file) reads the memory map, in chunks where it must touch every point. A pass
over the chunks (``chunks``, ``field``) releases the map's pages after each chunk: a mapped page
counts in the process's resident memory until it is released (it stays in the page cache), so
a 100-million-point cloud (6 GB) would otherwise be all resident by the end of the first pass.
"""

from __future__ import annotations

import mmap
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import as_strided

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
POSITION_BYTES = 24  # x, y, z: the first three fields of a record (xyz and positions read them so)
assert RECORD.fields is not None and [RECORD.fields[k][1] for k in "xyz"] == [0, 8, 16]
PLY_TYPES = {"<f8": "double", "<f4": "float", "<i4": "int", "|u1": "uchar"}
CHUNK = 1 << 20  # records per chunk when a pass must touch every point


HEADER_BYTES = 512  # the PLY header of a cloud file, padded to this size (records follow it)
COMMENT = "comment allscan_sim point cloud, metres, world frame"


def ply_header(count: int) -> bytes:
    """The PLY header (binary little endian) of ``count`` records, padded to ``HEADER_BYTES`` by
    spaces at the end of its comment line."""
    properties = [f"property {PLY_TYPES[RECORD[name].str]} {name}" for name in RECORD.names or ()]
    lines = [
        "ply",
        "format binary_little_endian 1.0",
        COMMENT,
        f"element vertex {count}",
        *properties,
        "end_header",
    ]
    lines[2] += " " * (HEADER_BYTES - len("\n".join(lines)) - 1)
    return ("\n".join(lines) + "\n").encode("ascii")


class CloudWriter:
    """Appends records to the cloud file ``path`` (a PLY file: its header's count is written on
    close); a context manager that closes the file."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._file = open(self.path, "wb")  # closed in close()
        self._file.write(ply_header(0))
        self.count = 0

    def __enter__(self) -> CloudWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def append(self, records: np.ndarray) -> None:
        self._file.write(np.ascontiguousarray(records, dtype=RECORD).data)  # the bytes, no copy
        self.count += len(records)

    def append_file(self, path: Path) -> None:
        """Append the records of another cloud file (a worker's part)."""
        with open(path, "rb") as part:
            part.seek(HEADER_BYTES)
            shutil.copyfileobj(part, self._file, 1 << 22)
        self.count += (Path(path).stat().st_size - HEADER_BYTES) // RECORD.itemsize

    def close(self) -> None:
        if not self._file.closed:
            self._file.seek(0)
            self._file.write(ply_header(self.count))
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
    """The records of a cloud file (``CloudWriter``'s), memory-mapped read-only (``writable``:
    read-write, for the evaluation to fill in its fields in place); an empty array if none."""
    path = Path(path)
    if path.stat().st_size <= HEADER_BYTES:
        return np.zeros(0, dtype=RECORD)
    return np.memmap(path, dtype=RECORD, mode="r+" if writable else "r", offset=HEADER_BYTES)


def chunks(cloud: np.ndarray, size: int = CHUNK) -> Iterator[np.ndarray]:
    """Consecutive slices spanning at most ``size`` records of the buffer (a strided view's, such
    as every 16th record, hold fewer); a memory map's pages are released after each
    (``release``), so the resident memory stays flat in the cloud's size."""
    for _, part in chunks_at(cloud, size):
        yield part


def chunks_at(cloud: np.ndarray, size: int = CHUNK) -> Iterator[tuple[int, np.ndarray]]:
    """``chunks``, each with the index in ``cloud`` of its first record: (start, slice)."""
    step = abs(cloud.strides[0]) // cloud.itemsize if len(cloud) > 1 else 1
    size = max(1, size // max(1, step))
    for start in range(0, len(cloud), size):
        yield start, cloud[start : start + size]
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
    for start, part in chunks_at(cloud):
        out[start : start + len(part)] = part[name]
    return out


def xyz(cloud: np.ndarray) -> np.ndarray:
    """Positions (N, 3) float64 of records: a strided view, no copy (x, y and z are a record's
    first 24 bytes)."""
    x = cloud["x"]
    return as_strided(x, shape=(len(x), 3), strides=(x.strides[0], 8), writeable=x.flags.writeable)


def positions(records: np.ndarray) -> np.ndarray:
    """Positions (N, 3) float64 of records, copied into a new contiguous array: the first 24
    bytes of each record copied as bytes, about 1.5x faster than copying ``xyz``'s strided view."""
    rows = records if records.flags.c_contiguous else np.ascontiguousarray(records)
    raw = rows.view(np.uint8).reshape(len(rows), RECORD.itemsize)
    return np.ascontiguousarray(raw[:, :POSITION_BYTES]).view("<f8")


def write_ply(path: Path, cloud_path: Path) -> None:
    """cloud.ply at ``path``: the cloud file ``cloud_path`` itself (a hard link, no copy), or a
    copy of it where the two paths cannot share a file (another file system)."""
    try:
        os.link(cloud_path, path)
    except OSError:
        shutil.copyfile(cloud_path, path)
