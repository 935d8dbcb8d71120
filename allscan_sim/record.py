"""Rerun recording of a run (``scan.rrd``). Every Rerun call of the package lives here.

Entities (frames as in docs/architecture.md; world = robot base, RIGHT_HAND_Z_UP):

    world/cell/...              the MuJoCo cell: robot, scanner, floor; body poses per frame
    world/part                  the part, coloured by coverage as the scan proceeds (holes red)
    world/holes                 the holes at the end: their samples, and a labelled wireframe sphere
                                at each listed hole's centre (radius: half its width)
    world/path                  the planned passes (line strips, static)
    world/waypoints             waypoints coloured by status (reached, tilted, unreachable, collision)
    world/scanner/laser         per frame: each laser line, emitter -> hits -> emitter
    world/scanner/beam          per frame: the beam point (laser-line crossing)
    world/scanner/depth_of_field per frame: the depth-of-field band as a box
    world/cloud                 per frame: that frame's accepted points, coloured by incidence (a
                                cloud of more than DISPLAYED_POINTS: one voxel-downsampled cloud per
                                second of scan, at its last frame; cloud.ply keeps every point)
    world/deviation             the same points coloured by their deviation from the part (hidden
                                at first: a layer to switch on; every k-th point beyond 2 M)
    plots/joints/q1..q6         joint angles (deg); plots/joint_range/... as % of the limits
    plots/coverage/coverage     coverage so far; plots/coverage/target the check threshold
    plots/rejections/<reason>   rejected rays so far, by reason
    metrics                     the metrics and checks (markdown)

The acceptance test's recording (``acceptance.rrd``, :func:`write_acceptance_recording`):

    world/acceptance/<k>/artefact   placement k's artefact (static)
    world/acceptance/<k>/sweeps     its beam-point tracks (static)
    world/acceptance/<k>/points     per frame: its points, coloured by their deviation from the
                                    fitted shape (viridis, 0 to the form figure's specification)
    acceptance                      the figures against the specification (markdown)

Timelines: ``frame`` (sequence) and ``scan_time`` (seconds). Per-frame data goes in columnar
``send_columns`` calls. The cell's geometry and body poses are logged with
``rerun-loader-mjcf`` (PyPI; works with rerun-sdk 0.41 and mujoco 4.0): it converts each
visual geom of the compiled MjModel once, which is what a hand-written version would do; the
body poses of all frames are sent here, columnar, on both timelines. Its own copy of the part is hidden in the
blueprint because ``world/part`` shows the part with its coverage colours.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun_loader_mjcf import MJCFLogger

from . import report, transforms
from .acceptance import AcceptanceResult
from .cloud import CHUNK, release, xyz
from .pipeline import Run
from .planning import WAYPOINT_STATUSES
from .raycast import REJECT_REASONS
from .scanner import LaserLineScanner

if TYPE_CHECKING:
    import trimesh

WORLD = "world"
CELL = f"{WORLD}/cell"
# Covered part cells: pale to dark green by density (a hue family apart from the cloud's viridis).
GREENS = np.array([[199, 233, 192], [116, 196, 118], [35, 139, 69], [0, 68, 27]], dtype=float)
STATUS_COLORS = {
    "reached": (40, 180, 70),
    "tilted": (240, 190, 30),
    "unreachable": (220, 40, 40),
    "collision": (200, 40, 200),
}
MISSED, OUTSIDE = (225, 60, 60), (150, 150, 155)
PART_KEYFRAME_S = 1.0  # the part's coverage colours are updated every second of scan time
DEVIATION_POINTS = 2_000_000  # the deviation layer shows at most about this many points
DISPLAYED_POINTS = 4_000_000  # a larger cloud is shown voxel-downsampled, one cloud per second of scan
VOXEL = 1e-3  # m, the voxel of the downsampled cloud: one point (the first measured) per voxel and second
# Anchors of the viridis colour map, for values in [0, 1].
VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float)
# A diverging map for deviations: blue (inside the part) - white (on it) - red (outside).
DIVERGING = np.array(
    [[33, 102, 172], [146, 197, 222], [247, 247, 247], [244, 165, 130], [178, 24, 43]], dtype=float
)
HOLE_SAMPLES = (235, 30, 30)


def colormap(values: np.ndarray, low: float, high: float, anchors: np.ndarray = VIRIDIS) -> np.ndarray:
    """uint8 RGB (N, 3) of ``values`` mapped linearly from [low, high] onto the colour ``anchors``."""
    span = max(high - low, 1e-12)
    t = np.clip((np.asarray(values, dtype=float) - low) / span, 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(t.astype(int), len(anchors) - 2)
    f = (t - i)[..., None]
    return ((1 - f) * anchors[i] + f * anchors[i + 1]).astype(np.uint8)


def coverage_history(run: Run) -> np.ndarray:
    """The coverage so far after each frame (F,): each coverage sample counts from the frame that
    first sampled it (``Run.sampled_at``)."""
    samples, at = run.job.samples, run.sampled_at
    done = at >= 0
    per_frame = np.bincount(at[done], weights=samples.areas[done], minlength=len(run.trajectory.q))
    return np.cumsum(per_frame) / samples.area if samples.area > 0 else np.zeros(len(per_frame))


def deviation_range(run: Run) -> float:
    """The half-range (mm) of the deviation colours: 3 sigma of the deviations, at least the
    noise-free floor 1 µm (a symmetric range about 0)."""
    sigma = run.metrics.deviation.sigma_mm
    return max(3.0 * (sigma or 0.0), 1e-3)


def part_mesh(run: Run) -> trimesh.Trimesh:
    """A display mesh of the part fine enough to show its target cells (edges a third of a
    cell), without what lies below the floor (the thesis sphere is centred on it)."""
    mesh = run.job.surface.display_mesh(run.job.target.cell_size / 3)
    mesh.update_faces(np.any(mesh.vertices[mesh.faces][..., 2] > -1e-3, axis=1))
    mesh.remove_unreferenced_vertices()
    return mesh


def blueprint() -> rrb.Blueprint:
    """3D view of the cell and cloud, joint and coverage plots, rejection counts, metrics.

    The cloud accumulates up to the time cursor (a visible time range on that entity only);
    everything else shows the state at the cursor. The viewer opens at the end of the scan."""
    grow = rrb.VisibleTimeRange(
        "frame", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Cell and cloud",
                origin=WORLD,
                contents=[
                    f"+ /{WORLD}/**",
                    f"- /{CELL}/visual_geometries/part/**",
                    f"- /{CELL}/visual_geometries/world/**",
                ],
                overrides={
                    f"/{WORLD}/cloud": rrb.VisibleTimeRanges(grow),
                    f"/{WORLD}/deviation": [rrb.VisibleTimeRanges(grow), rrb.EntityBehavior(visible=False)],
                },
                eye_controls=rrb.EyeControls3D(position=(3.4, -3.0, 2.3), look_target=(1.3, 0.0, 0.7)),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Joint angles (deg)", origin="/plots/joints"),
                rrb.TimeSeriesView(name="Joints, % of their range", origin="/plots/joint_range"),
                rrb.TimeSeriesView(name="Coverage", origin="/plots/coverage"),
                rrb.TimeSeriesView(name="Rejected rays", origin="/plots/rejections"),
                rrb.TextDocumentView(name="Metrics", origin="/metrics"),
                row_shares=[2, 2, 2, 2, 3],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="frame", play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def _shown_cloud(run: Run) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The cloud as the 3D view shows it, in batches: (frames (B,), points shown at each (B,),
    their records). Every point, about a million a batch, at its own frame; a cloud of more than
    DISPLAYED_POINTS as one cloud per second of scan at that second's last frame, downsampled to
    the first point measured in each VOXEL (in frame order, so the same run shows the same points)."""
    per_frame = run.points_per_frame
    bounds = np.concatenate([[0], np.cumsum(per_frame)])
    count = len(per_frame)
    if bounds[-1] <= DISPLAYED_POINTS:
        first = 0
        while first < count:
            last = int(np.searchsorted(bounds, bounds[first] + CHUNK, side="right")) - 1
            last = min(max(last, first + 1), count)
            yield np.arange(first, last), per_frame[first:last], run.cloud[bounds[first] : bounds[last]]
            release(run.cloud)
            first = last
        return
    second = np.floor(run.trajectory.time / PART_KEYFRAME_S).astype(np.int64)
    edges = [0, *(np.flatnonzero(np.diff(second)) + 1), count]
    for first, last in itertools.pairwise(edges):
        part = run.cloud[bounds[first] : bounds[last]]
        if len(part):
            voxel = np.floor(xyz(part) / VOXEL).astype(np.int64)
            voxel -= voxel.min(axis=0)
            size = voxel.max(axis=0) + 1
            key = (voxel[:, 0] * size[1] + voxel[:, 1]) * size[2] + voxel[:, 2]
            kept = part[np.sort(np.unique(key, return_index=True)[1])]
            release(run.cloud)
            yield np.array([last - 1]), np.array([len(kept)]), kept


def write_recording(path: Path, run: Run) -> None:
    """Write the recording of ``run`` to ``path`` (an .rrd file)."""
    rec = rr.RecordingStream("allscan_sim", recording_id=f"allscan-{run.job.name}")
    rec.save(str(path), default_blueprint=blueprint())
    tr, scanner = run.trajectory, run.job.scanner
    count = len(tr.q)
    frames = np.arange(count)

    def times(index: np.ndarray) -> list:
        return [rr.TimeColumn("frame", sequence=index), rr.TimeColumn("scan_time", duration=tr.time[index])]

    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_cell(rec, run)
    _log_path(rec, run)
    _log_scanner(rec, run, scanner)
    covered = coverage_history(run)
    _log_part(rec, run)
    _log_holes(rec, run)
    reach = deviation_range(run)
    stride = max(1, -(-min(len(run.cloud), DISPLAYED_POINTS) // DEVIATION_POINTS))  # of the shown points

    # The cloud, frame by frame (the 3D view accumulates it up to the time cursor), sent in
    # batches of about a million points so that memory stays flat in the cloud's size.
    shown_total = 0
    for index, counts, part in _shown_cloud(run):
        shown_total += len(part)
        rec.send_columns(
            f"{WORLD}/cloud",
            indexes=times(index),
            columns=rr.Points3D.columns(
                positions=xyz(part).astype(np.float32),
                colors=colormap(part["incidence_deg"], 0.0, np.degrees(scanner.max_incidence)),
            ).partition(counts),
        )
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        shown = np.flatnonzero((np.arange(len(part)) + shown_total - len(part)) % stride == 0)
        some = part[shown]
        rec.send_columns(
            f"{WORLD}/deviation",
            indexes=times(index),
            columns=rr.Points3D.columns(
                positions=xyz(some).astype(np.float32),
                colors=colormap(some["deviation_mm"], -reach, reach, DIVERGING),
            ).partition(np.bincount(np.searchsorted(start, shown, side="right") - 1, minlength=len(index))),
        )
    text = report.markdown(run)
    if shown_total < len(run.cloud):
        text += (
            f"\n\n*The 3D view shows the cloud voxel-downsampled: one point per {VOXEL * 1e3:g} mm voxel per "
            f"second of scan ({shown_total:,} of {len(run.cloud):,} points). `cloud.ply` has every point.*\n"
        )
    rec.log("metrics", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(f"{WORLD}/cloud", rr.Points3D.from_fields(radii=-2.0), static=True)  # 2 UI points
    rec.log(f"{WORLD}/deviation", rr.Points3D.from_fields(radii=-2.0), static=True)

    # Time series.
    ok = np.flatnonzero(tr.reachable)
    q_deg = np.degrees(tr.q[ok])
    limits = run.job.robot.limits  # the share of each controller axis's range
    share = 200.0 * (limits.controller(tr.q[ok]) - limits.lower) / (limits.upper - limits.lower) - 100.0
    for j in range(6):
        name = f"q{j + 1}"
        rec.log(f"plots/joints/{name}", rr.SeriesLines(names=[name]), static=True)
        rec.send_columns(
            f"plots/joints/{name}", indexes=times(ok), columns=rr.Scalars.columns(scalars=q_deg[:, j])
        )
        rec.log(f"plots/joint_range/{name}", rr.SeriesLines(names=[name]), static=True)
        rec.send_columns(
            f"plots/joint_range/{name}", indexes=times(ok), columns=rr.Scalars.columns(scalars=share[:, j])
        )
    ends = np.array([0, count - 1]) if count else np.zeros(0, int)
    for bound, value in (("lower_limit", -100.0), ("upper_limit", 100.0)):
        rec.log(
            f"plots/joint_range/{bound}",
            rr.SeriesLines(colors=[(120, 120, 120)], names=[bound], widths=[1.0]),
            static=True,
        )
        rec.send_columns(
            f"plots/joint_range/{bound}",
            indexes=times(ends),
            columns=rr.Scalars.columns(scalars=np.full(len(ends), value)),
        )
    rec.log(
        "plots/coverage/coverage", rr.SeriesLines(names=["coverage"], colors=[(40, 160, 220)]), static=True
    )
    rec.send_columns(
        "plots/coverage/coverage", indexes=times(frames), columns=rr.Scalars.columns(scalars=covered)
    )
    threshold = run.job.checks.min_coverage
    rec.log(
        "plots/coverage/target",
        rr.SeriesLines(names=["min_coverage"], colors=[(120, 120, 120)], widths=[1.0]),
        static=True,
    )
    rec.send_columns(
        "plots/coverage/target",
        indexes=times(ends),
        columns=rr.Scalars.columns(scalars=np.full(len(ends), threshold)),
    )
    rejected = np.cumsum(run.frame_rejected, axis=0)
    for k, reason in enumerate(REJECT_REASONS):
        rec.log(f"plots/rejections/{reason}", rr.SeriesLines(names=[reason]), static=True)
        rec.send_columns(
            f"plots/rejections/{reason}",
            indexes=times(frames),
            columns=rr.Scalars.columns(scalars=rejected[:, k]),
        )
    rec.flush()
    rec.disconnect()


def _log_cell(rec: rr.RecordingStream, run: Run) -> None:
    """Robot, scanner and floor geometry once (rerun-loader-mjcf); every body's pose per frame,
    on both timelines (the loader's own recorder writes one timeline only)."""
    cell, tr = run.workcell, run.trajectory
    logger = MJCFLogger(cell.model, entity_path_prefix=CELL)
    rec.set_time("frame", sequence=0)
    rec.set_time("scan_time", duration=0.0)
    logger.log_model(recording=rec)
    rec.reset_time()
    count, nbody = len(tr.q), cell.model.nbody
    if not count:
        return
    positions, quaternions = np.empty((count, nbody, 3)), np.empty((count, nbody, 4))
    cell.set_joints(np.zeros(6))  # home until the first reachable frame
    for f in range(count):
        if tr.reachable[f]:
            cell.set_joints(tr.q[f])
        positions[f], quaternions[f] = cell.data.xpos, cell.data.xquat
    index = [rr.TimeColumn("frame", sequence=np.arange(count)), rr.TimeColumn("scan_time", duration=tr.time)]
    for body in range(nbody):
        name = cell.model.body(body).name or f"body_{body}"
        rec.send_columns(
            logger.paths.body_path(name),
            indexes=index,
            columns=rr.Transform3D.columns(
                translation=positions[:, body], quaternion=quaternions[:, body][:, [1, 2, 3, 0]]
            ),
        )


def _log_path(rec: rr.RecordingStream, run: Run) -> None:
    wp = run.waypoints
    strips = np.split(wp.points, np.flatnonzero(np.diff(wp.pass_index)) + 1) if len(wp.points) else []
    rec.log(f"{WORLD}/path", rr.LineStrips3D(strips, colors=[(90, 170, 255)], radii=-1.0), static=True)
    rec.log(
        f"{WORLD}/waypoints",
        rr.AnnotationContext(
            [
                rr.AnnotationInfo(id=i, label=name, color=STATUS_COLORS[name])
                for i, name in enumerate(WAYPOINT_STATUSES)
            ]
        ),
        static=True,
    )
    rec.log(
        f"{WORLD}/waypoints",
        rr.Points3D(wp.points, class_ids=run.outcome.status, radii=-2.5),
        static=True,
    )


def _log_scanner(rec: rr.RecordingStream, run: Run, scanner: LaserLineScanner) -> None:
    """Laser lines, beam point and depth-of-field box of every scanning frame."""
    tr, hits = run.trajectory, run.scans.hits
    shot = np.array(sorted(hits), dtype=int)
    if not len(shot):
        return
    index = [rr.TimeColumn("frame", sequence=shot), rr.TimeColumn("scan_time", duration=tr.time[shot])]
    scanner_pose = run.job.robot.fk(tr.q[shot], "scanner")
    emitter = scanner_pose[:, :3, 3]
    # Each line as one strip emitter -> hits -> emitter, all of the same length so that Rerun
    # takes one (strips, points, 3) array; a ray without a hit repeats the previous hit (or, at
    # the start of a line, the emitter), which draws nothing extra.
    lines = np.stack([hits[f] for f in shot]).astype(float)  # (F, L, k, 3)
    f_count, l_count, k_count = lines.shape[:3]
    ends = np.broadcast_to(emitter[:, None, None, :], (f_count, l_count, 1, 3))
    strips = np.concatenate([ends, lines, ends], axis=2)
    valid = np.isfinite(strips[..., 0])
    last_valid = np.maximum.accumulate(np.where(valid, np.arange(k_count + 2), 0), axis=2)
    strips = np.take_along_axis(strips, last_valid[..., None], axis=2)
    rec.send_columns(
        f"{WORLD}/scanner/laser",
        indexes=index,
        columns=rr.LineStrips3D.columns(strips=strips.reshape(-1, k_count + 2, 3)).partition(
            np.full(f_count, l_count)
        ),
    )
    rec.log(
        f"{WORLD}/scanner/laser", rr.LineStrips3D.from_fields(colors=[(255, 40, 40)], radii=-1.0), static=True
    )
    beam = run.job.robot.fk(tr.q[shot], "beam", standoff=scanner.standoff)[:, :3, 3]
    rec.send_columns(f"{WORLD}/scanner/beam", indexes=index, columns=rr.Points3D.columns(positions=beam))
    rec.log(f"{WORLD}/scanner/beam", rr.Points3D.from_fields(colors=[(255, 0, 255)], radii=-5.0), static=True)
    near, far = scanner.depth_of_field
    axis = scanner_pose[:, :3, 2]
    centers = emitter + 0.5 * (near + far) * axis
    quaternions = transforms.quat_xyzw_from_matrix(scanner_pose[:, :3, :3])
    half = np.array(
        [0.5 * scanner.stripe_length * far / scanner.standoff, 0.01, 0.5 * (far - near)], dtype=np.float32
    )
    rec.send_columns(
        f"{WORLD}/scanner/depth_of_field",
        indexes=index,
        columns=rr.Boxes3D.columns(
            centers=centers, half_sizes=np.tile(half, (len(shot), 1)), quaternions=quaternions
        ),
    )
    rec.log(
        f"{WORLD}/scanner/depth_of_field",
        rr.Boxes3D.from_fields(
            colors=[(255, 160, 60)], fill_mode=rr.components.FillMode.MajorWireframe, radii=-0.75
        ),
        static=True,
    )


def _log_part(rec: rr.RecordingStream, run: Run) -> None:
    """The part as a mesh whose colours show the coverage so far, updated every second: a target
    vertex is green (by its cell's density of qualified points) once the coverage sample nearest
    to it is sampled, red until then (and for good in a hole); outside the target grey."""
    mesh = part_mesh(run)
    target, tr, samples = run.job.target, run.trajectory, run.job.samples
    cell_of_vertex = target.locate(mesh.vertices)
    density = run.qualified_per_cell / (target.areas * 1e6)
    covered_final = run.cell_fraction > 0
    low, high = np.percentile(density[covered_final], [5, 95]) if covered_final.any() else (0.0, 1.0)
    rec.log(
        f"{WORLD}/part",
        rr.Mesh3D(
            vertex_positions=mesh.vertices, triangle_indices=mesh.faces, vertex_normals=mesh.vertex_normals
        ),
        static=True,
    )
    count = len(tr.q)
    if not count or not len(samples):
        return
    keys = np.unique(
        np.searchsorted(tr.time, np.arange(0.0, tr.time[-1], PART_KEYFRAME_S)).clip(0, count - 1)
    )
    keys = np.unique(np.append(keys, count - 1))
    inside = np.flatnonzero(cell_of_vertex >= 0)
    cell = cell_of_vertex[inside]
    at = run.sampled_at[samples.tree.query(mesh.vertices[inside])[1]]
    done = (at >= 0) & (at <= keys[:, None])  # (keys, vertices inside)
    colors = np.tile(np.array(OUTSIDE, dtype=np.uint8), (len(keys), len(mesh.vertices), 1))
    colors[:, inside] = np.where(
        done[..., None], colormap(density, low, high, GREENS)[cell], np.array(MISSED, dtype=np.uint8)
    )
    rec.send_columns(
        f"{WORLD}/part",
        indexes=[rr.TimeColumn("frame", sequence=keys), rr.TimeColumn("scan_time", duration=tr.time[keys])],
        columns=rr.Mesh3D.columns(vertex_colors=colors.reshape(-1, 3)).partition(
            [len(mesh.vertices)] * len(keys)
        ),
    )


def write_acceptance_recording(path: Path, result: AcceptanceResult) -> None:
    """Write the acceptance test ``result`` to ``path`` (an .rrd file): every placement's
    artefact, sweeps and points (on the ``frame`` timeline), and the table of figures."""
    rec = rr.RecordingStream("allscan_sim", recording_id=f"allscan-acceptance-{result.model}")
    rec.save(
        str(path),
        default_blueprint=rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(name="Artefacts and points", origin=WORLD),
                rrb.TextDocumentView(name="Acceptance", origin="/acceptance"),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        ),
    )
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "acceptance",
        rr.TextDocument(report.acceptance_markdown(result), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    scale = result.specification.probing_form
    for k, placement in enumerate(result.placements):
        base = f"{WORLD}/acceptance/{k}"
        mesh = placement.part.display_mesh(0.002)
        rec.log(
            f"{base}/artefact",
            rr.Mesh3D(
                vertex_positions=mesh.vertices,
                triangle_indices=mesh.faces,
                vertex_normals=mesh.vertex_normals,
                albedo_factor=(150, 150, 160, 120),
            ),
            static=True,
        )
        rec.log(
            f"{base}/sweeps",
            rr.LineStrips3D(
                [[s.start, s.end] for s in placement.sweeps], colors=[(90, 170, 255)], radii=-1.0
            ),
            static=True,
        )
        cloud, measurement = placement.cloud, placement.measurement
        if cloud is None or not len(cloud) or measurement is None:
            continue
        points = xyz(cloud)
        deviation = np.abs(measurement.deviation(points))
        colors = colormap(np.nan_to_num(deviation, nan=scale), 0.0, scale)
        frames, first = np.unique(np.asarray(cloud["frame"]), return_index=True)
        counts = np.diff(np.append(first, len(cloud)))
        rec.send_columns(
            f"{base}/points",
            indexes=[rr.TimeColumn("frame", sequence=frames)],
            columns=rr.Points3D.columns(positions=points.astype(np.float32), colors=colors).partition(counts),
        )
        rec.log(f"{base}/points", rr.Points3D.from_fields(radii=-1.5), static=True)
    rec.flush()
    rec.disconnect()


def _log_holes(rec: rr.RecordingStream, run: Run) -> None:
    """The unsampled samples (red points) and a labelled wireframe sphere at the centre of the
    largest hole and of each listed one (radius: half the hole's width), static: the holes at
    the end."""
    samples, holes = run.job.samples, run.metrics.holes
    missed = samples.points[~run.sampled]
    rec.log(
        f"{WORLD}/holes/samples",
        rr.Points3D(missed, colors=[HOLE_SAMPLES], radii=[0.5 * samples.spacing]),
        static=True,
    )
    named = [holes.largest] if holes.largest is not None else []
    named += list(holes.listed[1:]) if holes.listed else []
    if not named:
        return
    centers = np.array([h.center["position_mm"] for h in named]) * 1e-3
    radius = np.repeat(np.array([[0.5e-3 * h.width_mm] for h in named]), 3, axis=1)
    rec.log(
        f"{WORLD}/holes/centers",
        rr.Ellipsoids3D(
            centers=centers,
            half_sizes=np.maximum(radius, 1e-3),
            colors=[HOLE_SAMPLES],
            fill_mode=rr.components.FillMode.MajorWireframe,
            labels=[f"hole {i + 1}: {h.area_mm2:,.0f} mm²" for i, h in enumerate(named)],
        ),
        static=True,
    )
