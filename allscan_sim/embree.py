"""Ray casting against a mesh part with Intel Embree (``embreex``, the backend trimesh uses).

MuJoCo's ``mj_multiRay`` walks its mesh BVH at about 0.3 million rays/s on an 82k-face mesh
here, Embree at 2-3 million (BENCHMARKS.md), so for mesh parts the scanner asks Embree for
the part and MuJoCo for everything else (robot, scanner, floor), and keeps the nearer hit.
Embree works in single precision; each hit's distance is then recomputed in double precision on
the plane of the triangle Embree found, so a hit lies on its triangle to ~1e-15 m (a measured
point's deviation from the part is then the noise alone). Distances agree with MuJoCo's within
1e-6 m (tested).
embreex is imported on first use (a primitive part never needs it); where it has no wheel,
MuJoCo casts against the mesh itself.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

MIN_THREAD_RAYS = (
    20_000  # rays a thread at least: a smaller cast is split over fewer threads (a hand-off ~0.1 ms)
)


@functools.cache
def available() -> bool:
    """Whether embreex can be imported here."""
    try:
        import embreex.rtcore_scene  # noqa: F401
    except ImportError:
        return False
    return True


def use_one_thread() -> bool:
    """Size Embree's thread pool in this process to one thread, and cast on one thread (for
    worker processes that must not oversubscribe the cores). embreex offers no device
    configuration, but Embree's TBB reads the CPU affinity mask once, when its first device
    starts: the first device is made under a one-CPU mask, which is then restored. Returns
    whether it was applied (False where embreex or affinity masks are missing, or a device
    already started)."""
    global _one_thread
    if not available() or not hasattr(os, "sched_setaffinity") or _started:
        return _one_thread
    mask = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(mask)})
    try:
        MeshIntersector(np.eye(3), np.array([[0, 1, 2]]), np.array([[1.0, 1.0, 1.0]]) / np.sqrt(3.0))
    finally:
        os.sched_setaffinity(0, mask)
    _one_thread = True
    return True


def one_thread() -> bool:
    """Whether ``use_one_thread`` sized Embree's pool in this process."""
    return _one_thread


@functools.cache
def _cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@functools.cache
def _threads() -> ThreadPoolExecutor:
    """This process's threads for Embree's casts, one a core (embreex releases the GIL while it
    traverses, so a cast split over them is up to that many times faster)."""
    return ThreadPoolExecutor(_cores(), thread_name_prefix="embree")


if hasattr(os, "register_at_fork"):  # a forked child has none of its parent's threads
    os.register_at_fork(after_in_child=_threads.cache_clear)

_started = False  # a MeshIntersector (an Embree device) was made in this process
_one_thread = False


class MeshIntersector:
    """First hits of rays with one triangle mesh (world frame, m)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        global _started
        _started = True
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(vertices, dtype=np.float32),
            indices=np.ascontiguousarray(faces, dtype=np.int32),
        )
        self.face_normals = np.asarray(face_normals, dtype=float)
        self._corner = np.asarray(vertices, dtype=float)[np.asarray(faces)[:, 0]]  # (F, 3)

    def cast(self, origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from ``origin`` (3,) along unit ``directions`` (n, 3): (distance (n,), face (n,),
        outward face normal (n, 3)); distance is +inf and face -1 where a ray misses. The
        distance is Embree's, refined in double precision on the hit triangle's plane."""
        n = len(directions)
        origins = np.ascontiguousarray(np.broadcast_to(np.asarray(origin, dtype=np.float32), (n, 3)))
        rays = np.ascontiguousarray(directions, dtype=np.float32)
        face = self._first_faces(origins, rays)
        missed = face < 0
        safe = np.maximum(face, 0)
        normal = np.take(self.face_normals, safe, axis=0)
        along = np.einsum("ij,ij->i", directions, normal)
        exact = np.einsum("ij,ij->i", np.take(self._corner, safe, axis=0) - origin, normal) / np.where(
            along == 0, 1.0, along
        )
        distance = np.where(missed, np.inf, exact)
        grazing = np.flatnonzero(~missed & (np.abs(along) <= 1e-9))  # along the plane: Embree's distance
        if len(grazing):
            tfar = self._scene.run(origins[grazing], rays[grazing], query="DISTANCE")
            distance[grazing] = tfar.astype(float)
        return distance, face.astype(np.int64), normal

    def _first_faces(self, origins: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """The triangle each ray (n,) hits first, int32, -1 on a miss (Embree's hit triangles
        alone, no per-ray records): split over ``_threads`` in order, unless a worker process
        was kept to one thread (``use_one_thread``). Each ray's answer is its own, so the split
        changes no bit."""
        parts = 1 if _one_thread else min(_cores(), len(rays) // MIN_THREAD_RAYS)
        if parts <= 1:
            return self._scene.run(origins, rays)
        cuts = np.linspace(0, len(rays), parts + 1).astype(int)
        runs = _threads().map(lambda a, b: self._scene.run(origins[a:b], rays[a:b]), cuts[:-1], cuts[1:])
        return np.concatenate(list(runs))
