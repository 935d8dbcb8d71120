"""Benchmarks: allscan_sim against peers, side by side in one run; writes BENCHMARKS.md.

    python scripts/bench.py --out BENCHMARKS.md     # full sizes (about 15 minutes on 2 cores)
    python scripts/bench.py --quick                 # tiny sizes: the smoke test that keeps it alive
    python scripts/bench.py --only rays             # one section
    python scripts/bench.py --only evaluation       # quality, deviation, coverage of 10 M points

Peers: py-opw-kinematics and ikpy (the test extra), trimesh + embreex (a dependency), Open3D
(the bench extra, `pip install -e ".[bench]"`; needs Debian's libusb-1.0-0). A peer that is not
installed is reported as such. Each time is the best of ``--repeat`` (the minimum is the least
noisy estimate on a shared machine); ratios compare figures taken in the same run.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import multiprocessing
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from allscan_sim import kinematics
from allscan_sim.robot import default_robot

REPO = Path(__file__).resolve().parent.parent
SPHERE_CENTER, SPHERE_RADIUS = np.array([1.8, 0.0, 0.0]), 0.6358
STANDOFF = 0.400  # m, the thesis's beam row (Table 2): the IK benchmarks use the thesis's tool

FINDINGS = """\
## Profiling findings that shaped the code

Measured with cProfile / line_profiler on the default scenario (numbers from this machine):

- **Reading `MjData.contact` costs more than the collision check.** `contacts()` spent ~200 µs
  per frame building the contact array view even when there were none; returning early on
  `d.ncon == 0` cut the kinematics + collision stage from 0.29 s to 0.04 s.
- **Noise streams:** `np.random.default_rng([seed, frame])` costs ~40 µs (SeedSequence
  hashing) and a new `Philox(key, counter)` ~30 µs; re-keying one Philox per frame costs ~5 µs
  and keeps every frame's noise independent of the others (the parallel mode relies on that).
- **`np.isin` on ray geom ids** cost ~50 µs per frame; a boolean lookup table indexed by geom id
  costs ~1 µs.
- **IK continuity:** the nearest-solution choice runs once per frame (it depends on the previous
  frame); unrolling it into one einsum over the 144 candidates, with NaN branches zeroed and
  masked (an `argmin` over NaN picks the NaN — that bug was caught by the default scenario's
  "no unreachable frames" test), cut the stage from 0.30 s to 0.10 s, and trying the untilted
  poses before the 194-candidate tilt search cut the waypoint planning from 0.16 s to 0.03 s.
- **MuJoCo mesh rays are slow; Embree is not.** `mj_multiRay` reaches ~0.3 M rays/s on an 82k-face
  mesh (its BVH) and ~0.15 M on the hub's long revolved slivers, against 2-3 M for Embree: mesh
  parts are therefore cast with Embree (`allscan_sim/embree.py`) and everything else with
  MuJoCo. The mesh scenario's ray stage went from 7.2 s to 1.1 s.
- **Clouds never live in Python objects or in one big array:** frames append fixed-size records
  to a file (`allscan_sim/cloud.py`), read back as a memory map in 1 M-point chunks for the
  metrics (normal equations of the sphere fit accumulate chunk by chunk), the recording and the
  PLY (a header in front of the same bytes); peak memory then grows with the target cells, not
  with the points (see Scaling).
- **Strided record views are slow to compute on:** the cloud's records are 57 bytes wide, so
  `xyz(chunk)` is a strided view; the deviation's einsums on it ran at half speed; one
  contiguous copy per chunk made the mesh deviation 2x faster (10 M points: 8.8 s to 2.7 s with
  the plane distances precomputed as offsets). Threads over the chunks were slower on 2 cores.
- **Coverage marking asks only what can change:** a block of 32 k qualified points builds one
  k-d tree, and only the unsampled samples in the voxels (2 gaps wide) around the block's
  points query it, and only the points near those samples go into the tree; 10 M points mark
  330 k samples in 2.5 s.
- **The ray stage (issue 15), profiled with cProfile and line_profiler on 20 frames of the
  750-class preset on the default sphere:** before, a frame of 88 914 laser rays cost about
  160 ms of which the casts (laser fan and both cameras' witness rays through `mj_multiRay`)
  were about 90 ms and two `(N, 3) @ (3, 3)` products 32 and 36 ms (OpenBLAS on the loaded 2
  cores; `(R @ X.T).T` gives the same bits in 0.2 ms). The sphere is now intersected in numpy
  with MuJoCo's own arithmetic (bit-identical distances and normals) and MuJoCo casts only the
  ~0.1 % of rays an occluder's bounding sphere or plane can reach; what is left is numpy's own
  per-ray work (selects, gathers, the error model's draws): about 45 ms of CPU a frame.
- **`np.einsum` is not layout-blind:** `einsum("ij,ij->i")` on F-ordered copies of the same
  arrays gave different last bits than on C-ordered ones (26,748 of 88,914 rows here), and an
  explicit `x0*y0 + x1*y1 + x2*y2` differs too; so the fast path keeps every einsum that feeds
  a point on arrays of the old layout, which keeps the clouds byte-identical.
- **Threads over frames do not pay here:** two threads, each with its own `MjData` and caster,
  scanned 40 frames of the 750 in 0.83× the time of one (the 2 cores are shared).
- **Mapped pages count as resident memory:** a 26.6 M-point scan peaked at 2.4 GB, 1.6 GB of it
  the cloud's memory map after the first full pass; releasing the pages after each chunk
  (`cloud.chunks`) keeps the resident memory flat in the cloud's size.
- **Subdividing a sliver mesh explodes:** the hub's 2 560 faces became 369 k at edges ≤ cell/3;
  cell/2 halves the target set-up (1.7 s → 0.8 s) at the same cell quality.
- **The sphere fit's passes (issue 15, second round):** the Gauss–Newton fit made 7–8 passes
  over the cloud (an algebraic start, then steps that each needed a pass for the step and
  another for the residuals). It now starts from the fit of every 16th record, each pass both
  accumulates the 5 × 5 Gram matrix of the rows [u, 1, e] (normal equations and residuals in
  one matrix product a chunk) and fills in the residuals, and the trimmed refit's first step is
  the full fit's last normal equations less those of the few records it leaves out (no pass):
  3 full passes instead of 7–8, 3.4 s instead of 6.6 s on 12.8 M points, within 1e-12 m of
  SciPy's `least_squares` (`tests/test_fitting.py`).
- **A strided view's chunk is not a chunk of the file:** the fit of every 16th record (and its
  own start, every 256th) read its view in chunks of 1 M records, which spanned 16 M and 256 M
  records of the memory map: the whole 6.5 GB cloud of the 106 M-point scan became resident
  (6.8 GB peak). `cloud.chunks` now bounds the span in the file, and the trimmed fit gathers
  its left-out records chunk by chunk (indexing the whole map with them faulted most of it in:
  the kernel maps 64 KB around each fault). The 106 M-point scan then peaked at 1.56 GB.
- **A UV sphere's pole is a (V, 256) array:** the mesh part's corner normals gathered each
  face's neighbours through trimesh's `vertex_faces`, padded to the widest vertex (a pole
  shared by hundreds of faces): 3.5 GB and 13 s on the 101,120-face part. Grouping faces by
  their widest corner gives the same sums in the same order with no padding; the mesh run's
  peak went from 4.95 GB to 1.27 GB.
- **embreex releases the GIL:** two threads casting halves of 2 M rays took 0.26 s against
  0.49 s for one call, with the same answers; mesh casts are now split over the cores (a
  worker process of the parallel mode keeps one thread). Asking Embree for the hit triangles
  alone (`run` without `output=1`, no per-ray dict of six arrays) and recomputing the distance
  on the triangle's plane in double precision, as before, took a 90,000-ray cast from 32 to
  24 ms.
- **cloud.ply is the scan's file:** the cloud file has carried a fixed 512-byte PLY header from
  its first byte, its vertex count written on close, so `cloud.ply` is a hard link to it (a
  copy only across file systems) instead of a 1.6 GB copy (4–5 s of the 750's writing stage).
- **Start-up:** `MUJOCO_GL=disable` unless the user set it (MuJoCo's import otherwise loads
  GLFW: 36 ms on a quiet machine, 0.13 s at load 4–5), the viewer imported by its command,
  `numpy.lib.recfunctions` (which imports `numpy.ma`, ~15 ms) replaced by a strided view: 0.36–0.40 s
  to the first frame with bytecode caches (0.78 s in the first round at load 4–5).
- **One count of qualified points a cell:** the metrics, `cells.csv`, the picture and the
  recording each counted them with their own pass over the cloud's quality field; the
  evaluation now counts them once, chunk by chunk.
"""


# -- helpers ---------------------------------------------------------------------------------


def met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def best_time(function: Callable[[], object], repeat: int, *, warm_up: bool = False) -> float:
    """Minimum wall time (s) of ``repeat`` calls (after one untimed call if ``warm_up``: lazy
    acceleration structures are built on the first cast)."""
    if warm_up:
        function()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [
            line.split(":", 1)[1].strip()
            for line in cpuinfo.read_text().splitlines()
            if line.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cpu}, {cores} cores usable, Python {platform.python_version()}, {platform.system()}"


def table(measured: list[tuple[str, str, float | None]], count: int, *, unit: str, per: str = "µs") -> str:
    """Markdown table of time per ``unit``; the ratio is the peer's time over ours in its group."""
    ours = {group: seconds for group, who, seconds in measured if who.startswith("allscan_sim")}
    lines = [
        f"| task | implementation | {unit}s | {per} per {unit} | ours faster by |",
        "|---|---|---|---|---|",
    ]
    for group, who, seconds in measured:
        if seconds is None:
            lines.append(f"| {group} | {who} | — | not installed | — |")
            continue
        ratio = "—" if who.startswith("allscan_sim") else f"{seconds / ours[group]:.2f}×"
        lines.append(f"| {group} | {who} | {count} | {seconds / count * 1e6:.3f} | {ratio} |")
    return "\n".join(lines) + "\n"


# -- kinematics ------------------------------------------------------------------------------


def opw_robot():
    """py-opw-kinematics (Rust) with this robot's OPW parameters (kinematics.OPW_PARAMETERS_MM), radians."""
    import py_opw_kinematics as opw

    model = opw.KinematicModel(
        **kinematics.OPW_PARAMETERS_MM, offsets=kinematics.OPW_OFFSETS, flip_axes=kinematics.OPW_FLIP_AXES
    )
    return opw.Robot(model, degrees=False)


def ikpy_chain():
    """The same arm as an ikpy chain (URDF-style links, world-aligned at q = 0, as s430iw.xml),
    ending at the beam point."""
    from ikpy.chain import Chain
    from ikpy.link import OriginLink, URDFLink

    joints = [  # (offset from the previous joint, axis), m: the bodies of models/s430iw.xml
        ((0.0, 0.0, 0.0), (0, 0, 1)),
        ((0.305, 0.0, 0.74), (0, 1, 0)),
        ((0.0, 0.0, 1.075), (0, -1, 0)),
        ((0.0, 0.0, 0.25), (-1, 0, 0)),
        ((1.275, 0.0, 0.0), (0, -1, 0)),
        ((0.24, 0.0, 0.0), (-1, 0, 0)),
    ]
    links = [OriginLink()]
    links += [
        URDFLink(name=f"joint{i + 1}", origin_translation=t, origin_orientation=(0, 0, 0), rotation=a)
        for i, (t, a) in enumerate(joints)
    ]
    links.append(
        URDFLink(
            name="beam",
            origin_translation=(kinematics.SCANNER_LENGTH + STANDOFF, 0, 0),
            origin_orientation=(0, 0, 0),
            joint_type="fixed",
        )
    )
    return Chain(links, active_links_mask=[False, *[True] * 6, False])


def bench_kinematics(n: int, repeat: int) -> str:
    """Batched FK and all-branch IK vs py-opw-kinematics; numerical IK (ikpy) on n/100 poses."""
    from scipy.spatial.transform import RigidTransform

    rng = np.random.default_rng(0)
    limits = default_robot().limits
    q = rng.uniform(limits.joint_lower, limits.joint_upper, size=(n, 6))
    flange = kinematics.fk(q, "flange")
    flange_mm = flange.copy()
    flange_mm[:, :3, 3] *= 1e3
    robot = opw_robot()
    poses = RigidTransform.from_matrix(flange_mm)
    measured = [
        ("IK", "allscan_sim `ik` (8 branches)", best_time(lambda: kinematics.ik(flange, "flange"), repeat)),
        ("IK", "py-opw-kinematics `reach` (8 branches)", best_time(lambda: robot.reach(poses), repeat)),
        (
            "IK",
            "py-opw-kinematics `batch_inverse` (1, nearest)",
            best_time(lambda: robot.batch_inverse(poses), repeat),
        ),
        ("FK", "allscan_sim `fk`", best_time(lambda: kinematics.fk(q, "flange"), repeat)),
        ("FK", "py-opw-kinematics `batch_forward`", best_time(lambda: robot.batch_forward(q), repeat)),
    ]
    text = "## Kinematics\n\n" + table(measured, n, unit="pose")
    # Numerical IK (ikpy) on a subset: per pose, from q = 0, position + orientation.
    try:
        chain = ikpy_chain()
    except ImportError:
        return text + "\nikpy: not installed.\n"
    m = max(10, n // 100)
    beam = kinematics.fk(q[:m], "beam", standoff=STANDOFF)
    home = kinematics.fk(np.zeros(6), "beam", standoff=STANDOFF)[
        :3, :3
    ]  # ikpy's end frame is world-aligned at q = 0
    start = time.perf_counter()
    found = []
    for target in beam:
        frame = np.eye(4)
        frame[:3, :3], frame[:3, 3] = target[:3, :3] @ home.T, target[:3, 3]
        found.append(
            chain.inverse_kinematics_frame(frame, initial_position=np.zeros(8), orientation_mode="all")[1:7]
        )
    ikpy_time = time.perf_counter() - start
    error = np.linalg.norm(
        kinematics.fk(np.array(found), "beam", standoff=STANDOFF)[:, :3, 3] - beam[:, :3, 3], axis=1
    )
    ours = best_time(lambda: kinematics.ik(beam, "beam", standoff=STANDOFF), repeat)
    return text + (
        f"\nNumerical IK for comparison: ikpy `inverse_kinematics_frame` (one solution, from q = 0) on "
        f"{m} of the poses: {ikpy_time / m * 1e6:,.0f} µs per pose, {np.mean(error < 1e-6):.0%} within 1 µm "
        f"of the target; allscan_sim `ik` on the same poses: {ours / m * 1e6:.1f} µs per pose for all 8 "
        f"branches, every one exact to 1e-9 m (tests) — {ikpy_time / ours:,.0f}× faster.\n"
    )


# -- ray casting -----------------------------------------------------------------------------


def ray_frames(count: int) -> list[tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]]:
    """The rays of ``count`` frames of the default scenario's scan of the thesis sphere:
    per frame (emitter, fan directions, camera centres, witness directions to the fan's hits)."""
    from allscan_sim.planning import plan_trajectory
    from allscan_sim.scenario import Scenario

    job = Scenario.load().build()
    scanner = job.scanner
    _, trajectory = plan_trajectory(
        job.surface, job.waypoints, scanner, job.robot, speed=job.speed, max_tilt=job.max_tilt,
        clearance=job.clearance,
    )  # fmt: skip
    q = trajectory.q[trajectory.scanning & trajectory.reachable]
    q = q[np.linspace(0, len(q) - 1, count).astype(int)]
    fan = scanner.fan_in_scanner()
    frames = []
    for pose in job.robot.fk(q, "scanner"):
        rot, emitter = pose[:3, :3], pose[:3, 3]
        directions = fan @ rot.T
        # Hits on the sphere (analytic), for the witness rays of both cameras.
        b = directions @ (emitter - SPHERE_CENTER)
        c = np.sum((emitter - SPHERE_CENTER) ** 2) - SPHERE_RADIUS**2
        hits = emitter + (-b - np.sqrt(b * b - c))[:, None] * directions
        cameras = list(emitter + scanner.camera_offsets() @ rot.T)
        witness = [(hits - cam) / np.linalg.norm(hits - cam, axis=1, keepdims=True) for cam in cameras]
        frames.append((emitter, directions, cameras, witness))
    return frames


def sphere_mesh(subdivisions: int) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=SPHERE_RADIUS)
    mesh.apply_translation(SPHERE_CENTER)
    return mesh


def part_model(mesh: trimesh.Trimesh | None) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A MuJoCo model of just the part: the primitive sphere, or ``mesh``."""
    spec = mujoco.MjSpec()
    if mesh is None:
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[SPHERE_RADIUS, 0, 0], pos=SPHERE_CENTER
        )
    else:
        spec.add_mesh(
            name="part", uservert=mesh.vertices.ravel().tolist(), userface=mesh.faces.ravel().tolist()
        )
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="part")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def mujoco_cast_frames(model, data, frames) -> None:
    """All rays of ``frames`` through mj_multiRay: one call per origin, as the scanner does."""
    n = len(frames[0][1])
    geomid, dist, normal = np.empty(n, np.int32), np.empty(n), np.empty(3 * n)
    for emitter, fan, cameras, witness in frames:
        for origin, directions in ((emitter, fan), *zip(cameras, witness, strict=True)):
            mujoco.mj_multiRay(
                model, data, origin, directions.ravel(), None, 1, -1, geomid, dist, normal, n, mujoco.mjMAXVAL
            )


def _mujoco_worker(args) -> float:
    """Process-pool worker: build the mesh model, then time the cast of its frames."""
    subdivisions, frames = args
    model, data = part_model(sphere_mesh(subdivisions))
    start = time.perf_counter()
    mujoco_cast_frames(model, data, frames)
    return time.perf_counter() - start


def flat_rays(frames) -> tuple[np.ndarray, np.ndarray]:
    origins, directions = [], []
    for emitter, fan, cameras, witness in frames:
        for origin, d in ((emitter, fan), *zip(cameras, witness, strict=True)):
            origins.append(np.broadcast_to(origin, d.shape))
            directions.append(d)
    return np.concatenate(origins), np.concatenate(directions)


def bench_rays(frame_count: int, repeat: int, subdivisions: int = 6) -> str:
    """The same laser-fan + witness rays through MuJoCo, Embree and Open3D, primitive and mesh."""
    frames = ray_frames(frame_count)
    origins, directions = flat_rays(frames)
    rays = len(origins)
    mesh = sphere_mesh(subdivisions)
    rows = []  # (scene, implementation, rays/s)

    def add(scene: str, who: str, seconds: float | None) -> None:
        rows.append((scene, who, None if seconds is None else rays / seconds))

    model, data = part_model(None)
    add(
        "primitive sphere",
        "allscan_sim / MuJoCo `mj_multiRay`",
        best_time(lambda: mujoco_cast_frames(model, data, frames), repeat, warm_up=True),
    )
    mesh_model, mesh_data = part_model(mesh)
    add(
        "mesh",
        "MuJoCo `mj_multiRay`",
        best_time(lambda: mujoco_cast_frames(mesh_model, mesh_data, frames), repeat, warm_up=True),
    )
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        halves = [(subdivisions, frames[: len(frames) // 2]), (subdivisions, frames[len(frames) // 2 :])]
        parallel = min(max(pool.map(_mujoco_worker, halves)) for _ in range(repeat))
    add("mesh", "MuJoCo `mj_multiRay`, frames over 2 processes", parallel)
    from allscan_sim import embree

    if embree.available():
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        intersector = RayMeshIntersector(mesh)
        add(
            "mesh",
            "Embree via trimesh, all rays in one call",
            best_time(
                lambda: intersector.intersects_location(origins, directions, multiple_hits=False),
                repeat,
                warm_up=True,
            ),
        )
        ours = embree.MeshIntersector(mesh.vertices, mesh.faces, mesh.face_normals)

        def per_frame() -> None:
            for emitter, fan, cameras, witness in frames:
                for origin, d in ((emitter, fan), *zip(cameras, witness, strict=True)):
                    ours.cast(origin, d)

        add(
            "mesh",
            "allscan_sim (Embree for the part, per origin as the scanner casts)",
            best_time(per_frame, repeat, warm_up=True),
        )
    else:
        add("mesh", "Embree via trimesh", None)
    try:
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32))
        )
        tensor = o3d.core.Tensor(np.c_[origins, directions].astype(np.float32))
        add(
            "mesh",
            "Open3D `RaycastingScene`, 1 thread",
            best_time(lambda: scene.cast_rays(tensor, nthreads=1), repeat, warm_up=True),
        )
        add(
            "mesh",
            "Open3D `RaycastingScene`, all threads",
            best_time(lambda: scene.cast_rays(tensor), repeat, warm_up=True),
        )
    except ImportError:
        add("mesh", "Open3D `RaycastingScene`", None)

    embree_rate = next((r for s, w, r in rows if w.startswith("Embree") and r), None)
    lines = [
        f"## Ray casting: {frame_count} frames of the default scan ({rays:,} rays: each frame's laser fan "
        f"and both cameras' witness rays), thesis sphere as a primitive and as a "
        f"{len(mesh.faces):,}-face mesh\n",
        "| scene | implementation | M rays/s | vs Embree (mesh) |",
        "|---|---|---|---|",
    ]
    for scene_name, who, rate in rows:
        if rate is None:
            lines.append(f"| {scene_name} | {who} | not installed | — |")
        else:
            ratio = f"{rate / embree_rate:.2f}×" if embree_rate else "—"
            lines.append(f"| {scene_name} | {who} | {rate / 1e6:.2f} | {ratio} |")
    lines.append(
        "\nThe 2-process row times each worker's cast loop after it built its model (the wall time of"
        " the slower worker); the full scan's parallel mode is timed in *Parallel mode* below."
    )
    rate = {who: r for _, who, r in rows}
    primitive = rate["allscan_sim / MuJoCo `mj_multiRay`"]
    mesh_one, mesh_two = rate["MuJoCo `mj_multiRay`"], rate["MuJoCo `mj_multiRay`, frames over 2 processes"]
    ours = rate.get("allscan_sim (Embree for the part, per origin as the scanner casts)")

    def verdict(ratio: float, target: float) -> str:
        return f"{ratio:.2f}× (target ≥ {target:g}×: {'met' if ratio >= target else '**not met**'})"

    if embree_rate:
        lines.append(
            f"\n**Targets.** Primitive sphere through MuJoCo: {verdict(primitive / embree_rate, 2)} Embree's "
            f"mesh throughput. Mesh through `mj_multiRay`: {verdict(mesh_one / embree_rate, 0.5)} in one "
            f"process and {verdict(mesh_two / embree_rate, 1)} over 2 processes. The cause of the gap is "
            "MuJoCo's mesh ray cast itself (its BVH "
            f"walk, {mesh_one / 1e6:.2f} M rays/s here); tried: two processes (above), casting without "
            "normals (3 % faster), a distance cutoff (no change), dropping the robot's visual geoms "
            "(no change). What the product does instead: mesh parts are cast with Embree and the rest "
            f"of the cell with MuJoCo: {verdict(ours / embree_rate, 1)} Embree's own batch call, in one "
            "process."
        )
    return "\n".join(lines) + "\n"


# -- end to end, scaling, parallel -----------------------------------------------------------


def timed_run(scenario, *, workers: int = 1, recording: bool = True) -> dict:
    """Run ``scenario`` and write its outputs (as `allscan run` does, imports excluded): wall
    time by stage, total, and the recording's size."""
    from allscan_sim import outputs, pipeline
    from allscan_sim.record import write_recording

    with tempfile.TemporaryDirectory() as tmp, outputs.staging_dir(Path(tmp)) as staging:
        start = time.perf_counter()
        run = pipeline.run(scenario.build(), workdir=staging, workers=workers, keep_hits=recording)
        simulated = time.perf_counter() - start
        t0 = time.perf_counter()
        outputs.write_run(run, Path(tmp), staging=staging)
        files = time.perf_counter() - t0
        t0 = time.perf_counter()
        if recording:
            write_recording(staging / "scan.rrd", run)
        rec = time.perf_counter() - t0
        size = (staging / "scan.rrd").stat().st_size if recording else 0
        cloud = (Path(tmp) / "cloud.ply").read_bytes()
    return {
        **run.document()["metrics"]["wall_time_s"],
        "run": simulated,
        "writing files": files,
        "recording": rec,
        "total": time.perf_counter() - start,
        "rrd_bytes": size,
        "run_metrics": run.metrics.to_json(),
        "cloud": cloud,
    }


def bench_end_to_end(points_per_line: int, repeat: int) -> str:
    """The default scenario: wall time by stage, real-time factor, and the Rerun recording's
    size and cost (best of ``repeat``)."""
    from allscan_sim.scenario import Scenario

    scenario = Scenario.load().with_values({"scanner.points_per_line": points_per_line})
    runs = [timed_run(scenario) for _ in range(repeat)]
    best = {k: min(r[k] for r in runs) for k in runs[0] if k not in ("run_metrics", "cloud")}
    m = runs[0]["run_metrics"]
    scan_time = m["total_time_s"]
    without = best["total"] - best["recording"]
    stages = ("setup", "ik", "kinematics_collision", "rays", "metrics", "writing files", "recording", "total")
    rows = [f"| {k} | {best[k]:.3f} |" for k in stages]
    return (
        f"## End to end: the default scenario ({points_per_line} points per line, "
        f"{m['frames']} frames, {m['points']:,} points)\n\n"
        "Wall time of `run_scenario` + `write_run` (what `allscan run` does after its imports, which take"
        f" about 1.5 s), best of {repeat}.\n\n"
        "| stage | wall time (s) |\n|---|---|\n" + "\n".join(rows) + "\n\n"
        f"- Simulated scan and travel time: {scan_time:.1f} s.\n"
        f"- Real-time factor (scan time ÷ wall time): **{scan_time / best['total']:.1f} with the "
        f"recording**, {scan_time / without:.1f} without it (target ≥ 20 with it: "
        f"{met(scan_time / best['total'] >= 20)}).\n"
        f"- Recording `scan.rrd`: **{best['rrd_bytes'] / 1e6:.1f} MB** (target < 50 MB: "
        f"{met(best['rrd_bytes'] < 50e6)}); writing it adds {best['recording']:.2f} s = "
        f"**{100 * best['recording'] / without:.0f} %** to the run's wall time without it (target ≤ 50 %: "
        f"{met(best['recording'] <= 0.5 * without)}).\n"
    )


# Runs `allscan run` and then reports the process's peak resident memory. VmHWM (not ru_maxrss,
# which a forked child inherits from its parent's size) is reset when the process execs.
PEAK_MEMORY_WRAPPER = """
import sys
from allscan_sim.cli import main
try:
    code = main(sys.argv[2:])
finally:
    with open("/proc/self/status") as status, open(sys.argv[1], "w") as out:
        out.write(next(line for line in status if line.startswith("VmHWM")).split()[1])
sys.exit(code)
"""


def measure_cli(
    scenario_text: str | None, *args: str, files: dict[str, bytes] | None = None
) -> tuple[float, float, dict]:
    """Run `allscan run` on ``scenario_text`` in a fresh process: (wall s, peak memory MB, metrics)."""
    r = measure_process(scenario_text, *args, files=files)
    return r["wall"], r["peak_mb"], r["metrics"]


def default_text(**scanner) -> str:
    """The default scenario's text with the scanner keys ``scanner`` set (replacing its own)."""
    lines = (REPO / "scenarios" / "default.toml").read_text().splitlines(keepends=True)
    text = "".join(line for line in lines if line.split("=")[0].strip() not in scanner)
    extra = "".join(f"{k} = {v}\n" for k, v in scanner.items())
    return text.replace("[scanner]\n", "[scanner]\n" + extra)


def bench_scaling(scale: int, repeat: int) -> str:
    """Wall time and peak memory of whole runs (fresh processes) against frames, points per line
    and mesh face count, and a scan of about 10 million points with and without its recording."""
    lines = [
        "## Scaling (whole `allscan run` processes; *simulation* excludes imports and writing; *µs per"
        " ray*: the rays and collision stages over the rays cast)\n",
        "| case | frames | points | rays | process (s) | simulation (s) | set-up (s) | µs/ray | peak MB |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def row(label: str, text: str, *args: str, files=None) -> None:
        wall, rss, m = measure_cli(text, *args, files=files)
        stages = m["wall_time_s"]  # in process: no imports, no writing
        per_ray = (stages["rays"] + stages["kinematics_collision"]) / max(m["rays_cast"], 1) * 1e6
        lines.append(
            f"| {label} | {m['frames']:,} | {m['points']:,} | {m['rays_cast']:,} | {wall:.1f} | "
            f"{stages['total']:.1f} | {stages['setup']:.2f} | {per_ray:.2f} | {rss:,.0f} |"
        )

    for factor in (1, 4, 16)[: 3 if scale else 1]:
        row(
            f"frames ×{factor} (frame rate {30 * factor} Hz)",
            default_text(frame_rate_hz=30.0 * factor),
            "--no-rrd",
        )
    for ppl in (50, 200, 800)[: 3 if scale else 1]:
        row(f"{ppl} points per line", default_text(points_per_line=ppl), "--no-rrd")
    for subdivisions in (3, 5, 7)[: 3 if scale else 1]:
        mesh = sphere_mesh(subdivisions)
        mesh.apply_translation(-SPHERE_CENTER)
        mesh.apply_scale(1e3)
        text = (
            '[component]\ntype = "mesh"\npath = "sphere.stl"\nunit = "mm"\n'
            "pose = { position_mm = [1800.0, 0.0, 0.0], wpr_deg = [0.0, 0.0, 0.0] }\n"
            '[path]\nstrategy = "raster"\n[target]\nfacing = [0.0, 0.0, 1.0]\nfacing_max_deg = 40.0\n'
        )
        row(
            f"sphere as a {len(mesh.faces):,}-face mesh, raster",
            text,
            "--no-rrd",
            files={"sphere.stl": mesh.export(file_type="stl")},
        )
    if scale:
        big = default_text(points_per_line=1800, frame_rate_hz=60.0)
        row("about 10 million points (1 800 points per line, 60 Hz)", big, "--no-rrd")
        row("the same, with its Rerun recording", big)
    return (
        "\n".join(lines)
        + "\n\nTarget: cost linear in rays, nearly flat in face count, 10 M points under 2 GB. *Set-up* is"
        " building the cell (MuJoCo compiles the mesh, its BVH and convex hull) and the target cells"
        " (the mesh subdivided and partitioned): it grows with the face count, the rays do not.\n"
    )


def bench_parallel(frame_factor: int, repeat: int) -> str:
    """A long scan (the default scenario at ``frame_factor`` × its frame rate): serial against
    --workers 2, with the clouds compared byte for byte."""
    from allscan_sim.scenario import Scenario

    scenario = Scenario.load().with_values({"scanner.frame_rate_hz": 30.0 * frame_factor})
    serial = [timed_run(scenario, recording=False) for _ in range(repeat)]
    parallel = [timed_run(scenario, workers=2, recording=False) for _ in range(repeat)]
    same = serial[0]["cloud"] == parallel[0]["cloud"]
    s, p = min(r["total"] for r in serial), min(r["total"] for r in parallel)
    m = serial[0]["run_metrics"]
    return (
        f"## Parallel mode: the default scenario at {30 * frame_factor} Hz ({m['frames']:,} frames, "
        f"{m['points']:,} points), no recording\n\n"
        "| workers | wall (s) | real-time factor |\n|---|---|---|\n"
        f"| 1 | {s:.2f} | {m['total_time_s'] / s:.1f} |\n| 2 | {p:.2f} | {m['total_time_s'] / p:.1f} |\n\n"
        f"Speed-up {s / p:.2f}× on 2 cores (worker processes are spawned: each imports the package and "
        f"builds its cell, about 1 s). Clouds byte-identical: **{same}**.\n"
    )


def bench_presets(size: int, repeat: int) -> str:
    """The default scenario with each scanner preset (size 0: the coarse one only), whole
    `allscan run --no-rrd` processes: points, rays, wall time, real-time factor, peak memory."""
    from allscan_sim import config

    lines = [
        "## Scanner presets on the default sphere (whole `allscan run --no-rrd` processes; *simulation*"
        " excludes imports and writing; real-time factor: scan and travel time ÷ simulation wall time)\n",
        "| preset | points/s | frames | points | rays | process (s) | simulation (s) | rays (s) "
        "| real-time factor | peak MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in config.PRESETS if size else ("coarse",):
        runs = [measure_cli(default_text(model=f'"{name}"'), "--no-rrd") for _ in range(repeat)]
        wall, peak, m = min(runs, key=lambda r: r[0])
        simulated = m["wall_time_s"]["total"]
        rate = config.preset(name).sampling["measurement_rate_hz"]
        lines.append(
            f"| {name} | {rate:,.0f} | {m['frames']:,} | {m['points']:,} | {m['rays_cast']:,} | {wall:.1f} "
            f"| {simulated:.1f} | {m['wall_time_s']['rays']:.1f} | {m['total_time_s'] / simulated:.2f} "
            f"| {peak:,.0f} |"
        )
    return "\n".join(lines) + "\n"


def bench_env(steps: int, repeat: int) -> str:
    """Cost of one step of the dm_env planning environment (scripts/plan_baselines.py --bench)."""
    from plan_baselines import bench as env_bench  # scripts/ is on sys.path when this script runs

    return (
        f"## Planning environment: one `ScanEnv.step` ({steps} random steps per mode from target cells; "
        "passes 10-30 cm), default scanner\n\n"
        + env_bench(None, steps, 0)
        + "\n\nTarget: under 20 ms per step "
        "(a view step). A pass step costs its frames, about 0.8 ms each, as the fixed-path scan does.\n"
    )


# Start-up is timed as a user's Python starts: with the bytecode caches it writes on the first run
# (pip writes them at install). This workplace sets PYTHONDONTWRITEBYTECODE=1, under which every
# start compiles this package's ~60 modules again (about 0.35 s more, measured 2026-12-16).
USER_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def started(command: list[str], **kwargs) -> subprocess.CompletedProcess:
    """``command`` run as a user's Python runs it (``USER_ENV``), its output captured."""
    return subprocess.run(command, capture_output=True, env=USER_ENV, **kwargs)


STARTUP_PROBE = """
import time
t0 = time.perf_counter()
import allscan_sim.cli
t1 = time.perf_counter()
from allscan_sim.planning import plan_trajectory
from allscan_sim.scenario import Scenario
from allscan_sim.workcell import Workcell
job = Scenario.load().build()
cell = Workcell.build(job.surface, job.scanner, job.robot)
plan_trajectory(
    job.surface, job.waypoints, job.scanner, job.robot, speed=job.speed, max_tilt=job.max_tilt,
    clearance=job.clearance, collides=cell.collides,
)
print(t1 - t0, time.perf_counter() - t0)
"""
# Measured on this machine kind (Intel Xeon, 2 cores) on 2026-12-16 with the code before the
# one-way redesign (commit 9106a6f), by the same commands: the imports were deferred to the
# commands, so `allscan defaults` paid for MuJoCo, trimesh and SciPy.
STARTUP_BEFORE = {"allscan defaults": 0.92, "allscan run --no-rrd (default scenario, whole process)": 1.98}


def bench_startup(_: int, repeat: int) -> str:
    """Start-up of the CLI: the imports, and the time until the first frame is cast."""

    def best(command: list[str]) -> float:
        times = []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                started([*command, *(["--out", tmp] if "run" in command else [])], check=False)
                times.append(time.perf_counter() - t0)
        return min(times)

    probes = [
        started([sys.executable, "-c", STARTUP_PROBE], check=True, text=True) for _ in range(repeat + 1)
    ][1:]
    imports, first_frame = (min(float(p.stdout.split()[i]) for p in probes) for i in (0, 1))
    allscan = [sys.executable, "-m", "allscan_sim"]
    now = {
        "allscan defaults": best([*allscan, "defaults"]),
        "allscan run --no-rrd (default scenario, whole process)": best(
            [*allscan, "run", "--no-rrd", "--quiet"]
        ),
    }
    rows = [f"| {k} | {STARTUP_BEFORE[k]:.2f} | {v:.2f} |" for k, v in now.items()]
    return (
        f"## Start-up (best of {repeat})\n\n"
        f"`import allscan_sim.cli`: {imports:.3f} s; from the first import to the first frame of the default "
        f"scan (imports, scenario, workcell, plan): {first_frame:.3f} s "
        f"(target < 0.5 s: {'met' if first_frame < 0.5 else '**not met**'}).\n\n"
        "| command | before the redesign (s) | now (s) |\n|---|---|---|\n" + "\n".join(rows) + "\n\n"
        "*Before* was measured on this machine kind on 2026-12-16 at commit 9106a6f: its commands imported "
        "every module they might need (MuJoCo, trimesh, SciPy) on start. Now modules import only what "
        "the run needs: trimesh, SciPy, Embree, Rerun, dm_env and tqdm load on first use.\n"
    )


# The same cases run by the code before the robot model (commit 1489d04, R-2000iB placeholder
# limits on the DH angles, nearest-solution IK, joint-interpolated links at the speed limits
# without acceleration limits, collisions against a mesh part's convex hull), on this machine
# kind (Intel Xeon, 2 cores) on 2026-12-16, points per line 4: (scan s, travel s, total s, frames,
# frames in collision, planning wall s).
MOTION_BEFORE = {
    "default": (46.43, 2.17, 48.60, 1457, 0, 0.056),
    "thesis_sphere": (44.41, 2.30, 46.71, 1401, 0, 0.089),
    "mesh_hub": (26.10, 3.13, 29.24, 857, 0, 0.025),
    "mesh_pan": (48.20, 5.40, 53.60, 1608, 1593, 0.043),
    "wide": (71.52, 4.92, 76.44, 4292, 384, 0.261),
}
WIDE = {"scanner.lines": 14, "scanner.cross_angle_deg": 90.0, "scanner.frame_rate_hz": 60.0}


def bench_motion(_: int, repeat: int) -> str:
    """Simulated scan and travel times of the shipped scenarios (and the 14-line, 90 deg, 60 Hz
    scanner on the default sphere) before and after the robot model; the planning's wall time."""
    from allscan_sim import pipeline
    from allscan_sim.scenario import Scenario

    rows, notes = [], []
    for name in MOTION_BEFORE:
        path = None if name in ("default", "wide") else REPO / "scenarios" / f"{name}.toml"
        scenario = Scenario.load(path).with_values(
            {"scanner.points_per_line": 4, **(WIDE if name == "wide" else {})}
        )
        runs = [pipeline.run(scenario.build()) for _ in range(repeat)]
        m = runs[-1].metrics
        plan_s = min(r.metrics.wall_time_s["ik"] for r in runs)
        b = MOTION_BEFORE[name]
        rows.append(
            f"| {name} | {b[0]:.1f} + {b[1]:.1f} = {b[2]:.1f} | "
            f"{m.scan_time_s:.1f} + {m.travel_time_s:.1f} = {m.total_time_s:.1f} | "
            f"{b[3]:,} / {m.frames:,} | {b[4]:,} / {m.collisions.frames:,} | "
            f"{sum(m.left_out_frames.values())} | {b[5]:.3f} / {plan_s:.3f} |"
        )
        js = m.joint_speed
        worst = sorted(js.slowdown_by_limit_s.items(), key=lambda kv: -kv[1])[:2]
        notes.append(
            f"- {name}: slowed {js.slowed_frames} frames by {js.slowdown_s:.1f} s "
            f"({', '.join(f'{k} {v:.1f} s' for k, v in worst) or 'none'}); max speed / limit "
            f"{max(js.max_fraction_of_limit):.2f}, max acceleration / limit "
            f"{max(js.max_acceleration_fraction):.2f}; "
            f"{m.waypoints.unreachable} unreachable waypoints"
        )
    return "\n".join(
        [
            "## Motion: simulated times before and after the robot model "
            f"(best of {repeat} for the wall time)\n",
            "Before: the code at commit 1489d04 (placeholder limits on the DH angles, nearest-solution "
            "IK, links joint-interpolated at the speed limits with no acceleration limit, contacts "
            "against a mesh part's convex hull). After: FANUC-convention limits with the J2/J3 band, "
            "one collision-free configuration per pass, jerk-limited link moves that retract 100 mm "
            "along the scanner axis, passes timed within the speed and acceleration limits, contacts "
            "against a concave part's convex pieces. *wide*: the default scenario with a 14-line, "
            "90 deg, 60 Hz scanner.\n",
            "| case | before: scan + travel (s) | after: scan + travel (s) | frames before / after | "
            "frames in contact before / after | frames left out | planning wall (s) before / after |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
            *notes,
            "",
        ]
    )


def _evaluation_stages(run, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` seconds of each stage of the evaluation of ``run``'s cloud."""
    from allscan_sim import deviation
    from allscan_sim.cloud import open_cloud
    from allscan_sim.coverage import Sampler, find_holes
    from allscan_sim.metrics import locate_cloud

    job = run.job
    writable = open_cloud(run.cloud_path, writable=True)
    stages = {
        "quality (sigma, limits)": lambda: job.quality.annotate(writable, job.scanner),
        "deviation (signed distance)": lambda: deviation.annotate(
            writable, job.surface, tolerance=job.tolerance
        ),
        "target cells of the points": lambda: locate_cloud(job.target, run.cloud),
        "coverage (samples within the gap)": lambda: Sampler(job.samples, job.coverage.max_gap).mark_cloud(
            run.cloud
        ),
        "holes": lambda: find_holes(job.samples, run.sampled),
    }
    return {name: best_time(f, repeat) for name, f in stages.items()}


def _unhinted_deviation(run, repeat: int) -> tuple[int, float]:
    """(points, seconds) of the deviation of up to 1 M of ``run``'s points without the hit triangles."""
    from allscan_sim.cloud import xyz

    sample = xyz(run.cloud[: min(len(run.cloud), 1_000_000)]).copy()
    return len(sample), best_time(lambda: run.job.surface.signed_distance(sample), repeat)


def bench_evaluation(millions: int, repeat: int) -> str:
    """The evaluation of a scan of about ``millions`` M points (the sphere and the hub): quality,
    deviation, coverage and holes, stage by stage (best of ``repeat``), and the deviation of a
    mesh part without the scanner's triangle hints (every point through the BVH)."""
    from allscan_sim import pipeline
    from allscan_sim.scenario import Scenario

    scale = max(millions, 0.05)
    cases = [
        (
            "sphere",
            None,
            {"scanner.points_per_line": max(10, round(180 * scale)), "scanner.frame_rate_hz": 60.0},
        ),
        (
            "hub (2 560 faces)",
            REPO / "scenarios" / "mesh_hub.toml",
            {"scanner.points_per_line": max(10, round(140 * scale)), "scanner.frame_rate_hz": 180.0},
        ),
    ]
    rows, notes = [], []
    for label, path, values in cases[: 2 if millions else 1]:  # the smoke test: the sphere, few samples
        if not millions:
            values = {**values, "target.max_gap_mm": 15.0}
        scenario = Scenario.load(path).with_values(values)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = pipeline.run(scenario.build(), workdir=Path(tmp))
            simulated = time.perf_counter() - t0
            times = _evaluation_stages(run, repeat)
            rows.append((label, len(run.cloud), len(run.job.samples), times, run.metrics_seconds, simulated))
            if path is not None:  # a mesh: the same points without the hit triangles
                count, seconds = _unhinted_deviation(run, repeat)
                notes.append(
                    f"Without the scanner's triangle hints (every point through fcpw's BVH, then the exact "
                    f"distance): {seconds / count * 1e6:.2f} s per million points of the hub "
                    f"({count:,} points in {seconds:.2f} s)."
                )
    head = ["stage", *(f"{r[0]}: {r[1]:,} points, {r[2]:,} samples" for r in rows)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for stage in rows[0][3]:
        lines.append(f"| {stage} | " + " | ".join(f"{r[3][stage]:.2f} s" for r in rows) + " |")
    lines.append(
        "| whole evaluation in the run (incl. density, sphere fit, metrics) | "
        + " | ".join(f"{r[4]:.2f} s" for r in rows)
        + " |"
    )
    lines.append("| the run (scan and evaluation) | " + " | ".join(f"{r[5]:.1f} s" for r in rows) + " |")
    today = datetime.date.today().isoformat()
    return "\n".join(
        [
            f"## Evaluation of a scan of about {scale:g} M points: quality, deviation, coverage, holes "
            f"(best of {repeat}; `python scripts/bench.py --only evaluation` on {today}, {machine()})",
            "",
            *lines,
            "",
            *notes,
            "",
            "Target: the deviation of 10 M points in a few seconds (analytic on the sphere; on a mesh the "
            "hit triangle's plane, certified, for nearly every point, fcpw's BVH for the rest).",
            "",
        ]
    )


# -- issue 15: faster than real time at the real measurement rate ---------------------------

STARTUP_REPEAT = 5  # the start-up is the best of at least this many processes (0.4 s each; shared cores)
FIRST_FRAME_PROBE = """
import os, sys, time
t0 = time.perf_counter()
import allscan_sim.cli as cli
from allscan_sim import raycast
def first_frame(self, frame_index):
    print(time.perf_counter() - t0, flush=True)
    os._exit(0)
raycast.RayCaster.scan = first_frame
cli.main(["run", *sys.argv[1:], "--quiet", "--no-rrd"])
"""


def measure_process(scenario_text: str | None, *args: str, files: dict[str, bytes] | None = None) -> dict:
    """A whole `allscan run` process on ``scenario_text``: wall s, peak memory MB, its metrics and
    the sizes (MB) of scan.rrd and cloud.ply."""
    import json

    with tempfile.TemporaryDirectory() as tmp:
        for name, content in (files or {}).items():
            (Path(tmp) / name).write_bytes(content)
        command = ["run", "--out", f"{tmp}/out", "--quiet", *args]
        if scenario_text is not None:  # else the embedded default scenario
            (Path(tmp) / "s.toml").write_text(scenario_text)
            command.insert(1, f"{tmp}/s.toml")
        start = time.perf_counter()
        result = subprocess.run(
            [sys.executable, "-c", PEAK_MEMORY_WRAPPER, f"{tmp}/peak", *command], check=False, env=USER_ENV
        )
        wall = time.perf_counter() - start
        if result.returncode not in (0, 1):
            raise RuntimeError(f"allscan {' '.join(command)} failed")
        out = Path(tmp) / "out"
        rrd = out / "scan.rrd"
        return {
            "wall": wall,
            "peak_mb": int((Path(tmp) / "peak").read_text()) / 1024,
            "metrics": json.loads((out / "metrics.json").read_text())["metrics"],
            "rrd_mb": rrd.stat().st_size / 1e6 if rrd.exists() else 0.0,
            "ply_mb": (out / "cloud.ply").stat().st_size / 1e6,
        }


def scenario_text(model: str, values: dict | None = None) -> str:
    """The default scenario with ``scanner.model`` = ``model`` and the dotted keys ``values`` set."""
    from allscan_sim import config
    from allscan_sim.scenario import Scenario

    return config.to_toml(Scenario.load().with_values({"scanner.model": model, **(values or {})}).data)


def mesh_part_text(model: str, faces: int, facing_max_deg: float = 40.0) -> tuple[str, dict[str, bytes]]:
    """The default sphere as a mesh of about ``faces`` triangles (a UV sphere), its cap within
    ``facing_max_deg`` of +z scanned in a raster from above by ``model``: (scenario text, files)."""
    rows = int(np.ceil(np.sqrt(faces / 4))) + 1  # a UV sphere of r rows has about 4 r² faces
    mesh = trimesh.creation.uv_sphere(radius=SPHERE_RADIUS * 1e3, count=[rows, rows])
    text = (
        '[component]\ntype = "mesh"\npath = "sphere.stl"\nunit = "mm"\n'
        "pose = { position_mm = [1800.0, 0.0, 0.0], wpr_deg = [0.0, 0.0, 0.0] }\n"
        '[path]\nstrategy = "raster"\n'
        f'[scanner]\nmodel = "{model}"\n'
        f"[target]\nfacing = [0.0, 0.0, 1.0]\nfacing_max_deg = {facing_max_deg}\nmax_gap_mm = 5.0\n"
    )
    return text, {"sphere.stl": mesh.export(file_type="stl"), "faces": str(len(mesh.faces)).encode()}


def ray_stage(text: str, files: dict[str, bytes], frame_count: int, repeat: int) -> dict:
    """The ray stage of ``frame_count`` frames of a scan (laser fans, and the witness rays from both
    cameras to every laser hit on the part): this package's casts against the whole cell, and the
    same rays through Embree (embreex, one call) and Open3D (``RaycastingScene``, all threads)
    against the part's triangles. Seconds each (best of ``repeat``) and the ray count."""
    from allscan_sim import pipeline
    from allscan_sim.raycast import RayCaster
    from allscan_sim.scenario import Scenario

    with tempfile.TemporaryDirectory() as tmp:
        for name, content in files.items():
            (Path(tmp) / name).write_bytes(content)
        (Path(tmp) / "s.toml").write_text(text)
        plan = pipeline.plan(Scenario.load(Path(tmp) / "s.toml").build())
    cell, trajectory, scanner = plan.workcell, plan.trajectory, plan.job.scanner
    caster = RayCaster(cell, scanner)
    frames = np.flatnonzero(trajectory.scanning & trajectory.reachable)
    frames = frames[np.linspace(0, len(frames) - 1, frame_count).astype(int)]
    poses, origins, directions = [], [], []
    for f in frames:  # the rays, as the scan casts them
        cell.set_joints(trajectory.q[f])
        pose = cell.site_pose("scanner")
        fan = scanner.fan_in_scanner() @ pose[:3, :3].T
        dist, geomid, normal, _ = caster._first_hits(pose[:3, 3], fan)
        on = caster.is_part[geomid]
        hits, cameras = (
            pose[:3, 3] + dist[on, None] * fan[on],
            pose[:3, 3] + scanner.camera_offsets() @ pose[:3, :3].T,
        )
        poses.append((trajectory.q[f], pose, fan, hits, normal[on], cameras))
        origins += [
            np.broadcast_to(pose[:3, 3], fan.shape),
            *(np.broadcast_to(c, hits.shape) for c in cameras),
        ]
        directions += [fan, *((hits - c) / np.linalg.norm(hits - c, axis=1, keepdims=True) for c in cameras)]
    o, d = np.concatenate(origins).astype(np.float32), np.concatenate(directions).astype(np.float32)

    def ours() -> None:
        for q, pose, fan, hits, normals, cameras in poses:
            cell.set_joints(q)
            caster._first_hits(pose[:3, 3], fan)
            for camera in cameras:
                caster._visible_from(camera, hits, normals)

    out = {"rays": len(o), "ours": best_time(ours, repeat, warm_up=True)}
    vertices, faces = (
        (np.asarray(a) for a in cell.part.ray_mesh()[:2]) if cell.part.ray_mesh() else (None, None)
    )
    if vertices is None:
        mesh = sphere_mesh(6)
        vertices, faces = mesh.vertices, mesh.faces
    out["faces"] = len(faces)
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=vertices.astype(np.float32), indices=faces.astype(np.int32))
    out["embree"] = best_time(lambda: scene.run(o, d, output=1), repeat, warm_up=True)
    try:
        import open3d as o3d
    except ImportError:
        out["open3d"] = None
    else:
        o3d_scene = o3d.t.geometry.RaycastingScene()
        o3d_scene.add_triangles(
            o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32))
        )
        tensor = o3d.core.Tensor(np.c_[o, d])
        out["open3d"] = best_time(lambda: o3d_scene.cast_rays(tensor), repeat, warm_up=True)
    return out


def form_fit_pass(points: int, repeat: int) -> str:
    """The cost of one pass of the sphere fit (``fitting._gram``) over cloud records, measured on
    a million records and scaled to ``points``: a note for the targets section."""
    from allscan_sim import fitting
    from allscan_sim.cloud import records

    count = 1 << 20
    rng = np.random.default_rng(0)
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cloud = records(SPHERE_RADIUS * u, u, np.zeros(count), np.zeros(count), 0)
    seconds = best_time(lambda: fitting._gram(cloud, np.zeros(3), SPHERE_RADIUS), repeat, warm_up=True)
    return (
        "- limit, evaluation: one pass of the form fit over the records costs "
        f"{seconds / count * 1e9:.0f} ns a point, {seconds / count * points:.1f} s for {points:,} points; "
        "the fit makes 3 (and one over every 16th record), the quality, deviation, cell and coverage "
        "stages one each."
    )


def bench_targets(size: int, repeat: int) -> str:
    """Issue 15's targets, each with its verdict, measured in one run: the 750-class preset's
    real-time factor on the default sphere and on a 100 000-face mesh (whole processes), the
    peak memory of a 100-million-point scan, the recording of a dense scan, the start-up before
    the first frame, the ray stage against Embree and Open3D on the same rays; the coarse and
    default presets' factors for reference."""
    from allscan_sim.scenario import Scenario

    dense = "metrascan_750" if size else "coarse"
    quick = {} if size else {"path.beta_max_deg": 15.0, "target.beta_max_deg": 15.0}
    rows, notes = [], []

    def verdict(name: str, value: str, ratio: float, ok: bool) -> None:
        rows.append(f"| {name} | {value} | {ratio:.2f} | {'met' if ok else '**not met**'} |")
        print(rows[-1], *notes[-1:], file=sys.stderr, flush=True)  # partial results as they come

    def factor_verdict(name: str, run: dict, target: float) -> None:
        factor = run["metrics"]["total_time_s"] / run["wall"]
        label = f"{name}: real-time factor, whole process"
        verdict(label, f"{factor:.2f}", factor / target, factor >= target)

    # Start-up: process start to the first frame's cast (imports, scenario, cell, plan).
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "s.toml").write_text(scenario_text(dense, quick))
        starts = []
        for _ in range(max(repeat, STARTUP_REPEAT) + 1):  # the first writes the bytecode caches
            t0 = time.perf_counter()
            started(
                [sys.executable, "-c", FIRST_FRAME_PROBE, f"{tmp}/s.toml", "--out", f"{tmp}/o{len(starts)}"],
                check=True,
            )
            starts.append(time.perf_counter() - t0)
    start = min(starts[1:])
    verdict(
        f"start-up of `allscan run` before the first frame (s, best of {len(starts) - 1})",
        f"{start:.3f}",
        start / 0.5,
        start < 0.5,
    )

    sphere = measure_process(scenario_text(dense, quick))
    m = sphere["metrics"]
    factor_verdict(f"{dense} on the default sphere", sphere, 10)
    factor_verdict(
        f"{dense} on the default sphere, `--workers 2`",
        measure_process(scenario_text(dense, quick), "--workers", "2"),
        10,
    )
    notes.append(
        f"- {dense} on the default sphere: {m['points']:,} points, {m['frames']:,} frames, "
        f"{m['total_time_s']:.1f} s "
        f"scanned in {sphere['wall']:.1f} s (rays {m['wall_time_s']['rays']:.1f} s, metrics "
        f"{m['wall_time_s']['metrics']:.1f} s, writing {m['wall_time_s'].get('writing', 0.0):.1f} s), "
        f"peak {sphere['peak_mb']:,.0f} MB, cloud.ply {sphere['ply_mb']:,.0f} MB."
    )
    verdict(
        "recording of that scan (MB)",
        f"{sphere['rrd_mb']:.1f}",
        sphere["rrd_mb"] / 100,
        sphere["rrd_mb"] < 100,
    )

    text, files = mesh_part_text(dense, 100_000 if size else 5_000, 40.0 if size else 10.0)
    faces = int(files.pop("faces"))
    mesh = measure_process(text, files=files)
    m = mesh["metrics"]
    factor_verdict(f"{dense} on a {faces:,}-face mesh part", mesh, 3)
    notes.append(
        f"- {dense} on the {faces:,}-face mesh: {m['points']:,} points in {mesh['wall']:.1f} s (rays "
        f"{m['wall_time_s']['rays']:.1f} s, metrics {m['wall_time_s']['metrics']:.1f} s), "
        f"peak {mesh['peak_mb']:,.0f} MB."
    )

    # 100 million points: the dense preset at four times its frame rate (the frames four times closer).
    scanner = Scenario.load().with_values({"scanner.model": dense}).build().scanner
    rate = (4 if size else 1) * scanner.frame_rate
    big = measure_process(
        scenario_text(dense, {"scanner.frame_rate_hz": rate, **quick}),
        "--no-rrd",
        "--max-points",
        "200000000",
    )
    m = big["metrics"]
    verdict(
        f"peak memory of a {m['points'] / 1e6:.0f} M-point scan (MB)",
        f"{big['peak_mb']:,.0f}",
        big["peak_mb"] / 2000,
        big["peak_mb"] < 2000,
    )
    notes.append(
        f"- {m['points']:,} points ({dense} at {rate:g} Hz, no recording): {big['wall']:.1f} s, "
        f"cloud.ply {big['ply_mb']:,.0f} MB."
    )

    for label, (scene_text, scene_files) in {
        "primitive sphere": (scenario_text(dense, quick), {}),
        f"{faces:,}-face mesh": (text, files),
    }.items():
        r = ray_stage(scene_text, scene_files, 12 if size else 2, repeat)
        peers = {k: r[k] for k in ("embree", "open3d") if r[k]}
        best = min(peers, key=peers.get)
        ratio = r["ours"] / peers[best]
        verdict(
            f"ray stage, {label}: ours / best peer ({best}) on {r['rays']:,} rays",
            f"{r['ours']:.3f} s / {peers[best]:.3f} s",
            ratio,
            ratio <= 2,
        )
        rates = ", ".join(f"{k} {r['rays'] / v / 1e6:.2f}" for k, v in {"ours": r["ours"], **peers}.items())
        notes.append(f"- rays, {label} (peers on its {r['faces']:,} triangles): M rays/s {rates}.")
        # The limit the rays alone set: the whole scan's rays (laser and witness) at the best rate.
        scan = (sphere if label == "primitive sphere" else mesh)["metrics"]
        for who, seconds in (("the best peer's", peers[best]), ("ours", r["ours"])):
            alone = scan["rays_cast"] * seconds / r["rays"]
            notes.append(
                f"- limit, {label}: the scan's {scan['rays_cast']:,} rays at {who} rate take {alone:.1f} s "
                f"on their own: a real-time factor of at most {scan['total_time_s'] / alone:.1f} with "
                "nothing else done."
            )
    notes.append(form_fit_pass(sphere["metrics"]["points"] if size else 1_000_000, repeat))

    for model in ("coarse", "metrascan_r") if size else ("coarse",):
        run = measure_process(scenario_text(model, quick))
        m = run["metrics"]
        notes.append(
            f"- {model} on the default sphere (whole process, with its recording): real-time factor "
            f"{m['total_time_s'] / run['wall']:.1f} ({m['total_time_s']:.1f} s in {run['wall']:.1f} s, "
            f"{m['points']:,} points)."
        )
    return "\n".join(
        [
            "## Faster than real time at the real measurement rate (issue 15)\n",
            "Ratio: the measured value over the target (for a real-time factor, its share of the target; "
            "for the ray stage, our time over the best peer's on the same rays).\n",
            "| target | measured | ratio | verdict |",
            "|---|---|---|---|",
            *rows,
            "",
            *notes,
            "",
        ]
    )


SECTIONS: dict[str, Callable[[int, int], str]] = {
    "startup": bench_startup,
    "kinematics": bench_kinematics,
    "rays": bench_rays,
    "end_to_end": bench_end_to_end,
    "parallel": bench_parallel,
    "scaling": bench_scaling,
    "env": bench_env,
    "presets": bench_presets,
    "motion": bench_motion,
    "evaluation": bench_evaluation,
    "targets": bench_targets,
}
FULL_SIZES = {
    "startup": 0,
    "kinematics": 100_000,
    "rays": 300,
    "end_to_end": 200,
    "parallel": 8,
    "scaling": 1,
    "env": 300,
    "presets": 1,
    "motion": 0,
    "evaluation": 10,
    "targets": 1,
}
QUICK_SIZES = {
    "startup": 0,
    "kinematics": 100,
    "rays": 4,
    "end_to_end": 10,
    "parallel": 1,
    "scaling": 0,
    "env": 5,
    "presets": 0,
    "motion": 0,
    "evaluation": 0,
    "targets": 0,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one repeat (smoke test)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    parser.add_argument("--out", type=Path, help="write the markdown here (else print it)")
    args = parser.parse_args(argv)

    names = args.only or list(SECTIONS)
    repeat = 1 if args.quick else args.repeat
    parts = [
        "# Benchmarks\n",
        f"Generated by `python scripts/bench.py` on {datetime.date.today().isoformat()}"
        + (" (quick sizes)." if args.quick else "."),
        "",
        f"- Machine: {machine()}",
        "- Versions: "
        + ", ".join(
            f"{p} {version(p)}"
            for p in (
                "allscan-sim",
                "numpy",
                "mujoco",
                "trimesh",
                "embreex",
                "rerun-sdk",
                "py-opw-kinematics",
                "ikpy",
                "open3d",
            )
        ),
        "",
    ]
    for name in names:
        size = QUICK_SIZES[name] if args.quick else FULL_SIZES[name]
        parts.append(SECTIONS[name](size, repeat))
        print(f"bench: {name} done", file=sys.stderr, flush=True)
    parts.append(FINDINGS)
    text = "\n".join(parts)
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
