"""Run outputs: cloud.ply, joints.csv, waypoints.csv, cells.csv, metrics.json, coverage.png,
report.md (and scan.rrd), written atomically; the JUnit XML of the checks (``--junit``); likewise
the acceptance test's acceptance.json (and acceptance.rrd).

Every file is written to a temporary directory next to its destination and moved into place
with ``os.replace`` only after all of them are complete, so an interrupted or failed run leaves
the previous outputs (or none), never a truncated file.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import junit, picture, report
from .acceptance import AcceptanceResult
from .cloud import chunks_at, write_ply
from .errors import AllscanError
from .pipeline import Run
from .planning import WAYPOINT_STATUSES

CLOUD, JOINTS, WAYPOINTS, CELLS, METRICS, PICTURE, REPORT, RECORDING = (
    "cloud.ply",
    "joints.csv",
    "waypoints.csv",
    "cells.csv",
    "metrics.json",
    "coverage.png",
    "report.md",
    "scan.rrd",
)
ACCEPTANCE, ACCEPTANCE_RECORDING = "acceptance.json", "acceptance.rrd"


class OutputError(AllscanError):
    """Writing the outputs failed (disk full, a read-only place, a broken stdout): the message
    says what was and was not written. Exit code 74."""


OUTPUT_NAMES = (CLOUD, JOINTS, WAYPOINTS, CELLS, METRICS, PICTURE, REPORT, RECORDING)


def subfolder(out_dir: Path, name: str) -> Path:
    """``out_dir/name`` for a scenario's outputs; ``name`` must be a plain folder name."""
    if not name or name.startswith(".") or not all(c.isalnum() or c in "-_." for c in name):
        raise AllscanError(
            f"scenario: {name!r} cannot name an output folder (letters, digits, '-', '_', '.'; not "
            "starting with '.'); rename the scenario file"
        )
    return out_dir / name


def refuse_overwriting_inputs(out_dir: Path, inputs: list[Path]) -> None:
    """An error if an output file of ``out_dir`` would replace one of the run's ``inputs``."""
    for name in OUTPUT_NAMES:
        target = (Path(out_dir) / name).resolve()
        for source in inputs:
            if target == Path(source).resolve():
                raise AllscanError(
                    f"--out: {out_dir / name} would overwrite the input {source}; choose another --out"
                )


def existing_parent(path: Path) -> Path:
    """``path`` or its nearest existing parent folder (to ask its disk for free space)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_output_dir(path: Path) -> None:
    """A clear error, before anything runs, if ``path`` is a file, cannot be created or is not
    writable. A folder created to find out is removed again (the run creates it at its end)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise AllscanError(f"--out: {path} exists and is not a directory")
    if path.exists():
        try:  # a file made and removed again: permissions alone do not tell (root, /proc)
            os.close(os.open(path / ".allscan-probe", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            os.unlink(path / ".allscan-probe")
        except OSError as exc:
            raise AllscanError(f"--out: {path} is not writable ({exc.strerror})") from exc
        return
    parent = existing_parent(path)
    try:
        path.mkdir(parents=True)
    except OSError as exc:
        raise AllscanError(f"--out: cannot create {path}: {exc.strerror}") from exc
    made = path.absolute()
    while made != parent:  # remove what the probe made
        made.rmdir()
        made = made.parent


def prepare_output_dir(path: Path) -> Path:
    """Create ``path`` if needed; a clear error if it is a file or not writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise AllscanError(f"--out: {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AllscanError(f"--out: cannot create {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise AllscanError(f"--out: {path} is not writable")
    return path


def _cells(values: np.ndarray, spec: str = "%s", valid: np.ndarray | None = None) -> np.ndarray:
    """``values`` (N,) or (N, k) formatted with the printf ``spec``; blank where ``valid`` (N,) is false."""
    text = np.char.mod(spec, values)
    return text if valid is None else np.where(np.reshape(valid, (-1,) + (1,) * (text.ndim - 1)), text, "")


def _write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A CSV file with a header row of the column names and then the (N,) string cells, row by row."""
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(np.column_stack(list(columns.values())).tolist())


def _named(names: list[str], cells: np.ndarray) -> dict[str, np.ndarray]:
    """The columns of ``cells`` (N, k) under the k ``names``."""
    return dict(zip(names, cells.T, strict=True))


def write_joints_csv(path: Path, run: Run) -> None:
    """One row per frame: time, the joint angles (the DH angles of the S-430iW) and the
    controller's J3 (coupled on a FANUC: J3 = q3 - q2), in degrees."""
    tr = run.trajectory
    status = np.append(np.array(WAYPOINT_STATUSES)[run.outcome.status], "")  # [-1]: no waypoint
    _write_csv(
        path,
        {
            "frame": _cells(np.arange(len(tr.q))),
            "time_s": _cells(tr.time, "%.6f"),
            "scanning": _cells(tr.scanning.astype(int)),
            **_named([f"q{i}_deg" for i in range(1, 7)], _cells(np.degrees(tr.q), "%.6f", tr.reachable)),
            "fanuc_j3_deg": _cells(np.degrees(run.job.robot.controller(tr.q)[:, 2]), "%.6f", tr.reachable),
            "waypoint": _cells(tr.waypoint, valid=tr.waypoint >= 0),
            "waypoint_status": status[tr.waypoint],
            "reachable": _cells(tr.reachable.astype(int)),
            "collision": _cells(run.collision_frames.astype(int)),
        },
    )


def write_waypoints_csv(path: Path, run: Run) -> None:
    """One row per waypoint: pass, position and normal, status and the tilt/roll that reached it."""
    wp, outcome = run.waypoints, run.outcome
    chosen = outcome.oriented
    _write_csv(
        path,
        {
            "waypoint": _cells(np.arange(len(wp))),
            "pass": _cells(wp.pass_index),
            **_named(["x_mm", "y_mm", "z_mm"], _cells(wp.points * 1e3, "%.4f")),
            **_named(["nx", "ny", "nz"], _cells(wp.normals, "%.6f")),
            "status": np.array(WAYPOINT_STATUSES)[outcome.status],
            "tilt_deg": _cells(np.degrees(outcome.tilt), "%.3f", chosen),
            "tilt_direction_deg": _cells(np.degrees(outcome.tilt_direction), "%.3f", chosen),
            "roll_deg": _cells(np.degrees(outcome.roll), "%.3f", chosen),
            "unreachable_reason": np.asarray(outcome.unreachable_reason, dtype=str),
        },
    )


def write_cells_csv(path: Path, run: Run) -> None:
    """One row per target cell: centre, normal, area, points (accepted and qualified), density of
    qualified points, sampled area fraction, covered (all of it sampled), and the mean and RMS
    deviation of its points from the part (blank without points)."""
    target, cloud = run.job.target, run.cloud
    m = len(target)
    cells = run.point_cells
    inside = cells >= 0
    points = np.bincount(cells[inside], minlength=m)
    qualified = run.qualified_per_cell
    total, squares = np.zeros(m), np.zeros(m)
    for start, chunk in chunks_at(cloud):  # memory flat
        c = cells[start : start + len(chunk)]
        d = np.asarray(chunk["deviation_mm"], dtype=float)[c >= 0]
        total += np.bincount(c[c >= 0], d, minlength=m)
        squares += np.bincount(c[c >= 0], d * d, minlength=m)
    has = points > 0
    count = np.maximum(points, 1)
    fraction = run.cell_fraction
    _write_csv(
        path,
        {
            "cell": _cells(np.arange(m)),
            **_named(["x_mm", "y_mm", "z_mm"], _cells(target.centers * 1e3, "%.4f")),
            **_named(["nx", "ny", "nz"], _cells(target.normals, "%.6f")),
            "area_mm2": _cells(target.areas * 1e6, "%.3f"),
            "points": _cells(points),
            "qualified_points": _cells(qualified),
            "density_per_mm2": _cells(qualified / (target.areas * 1e6), "%.6f"),
            "sampled_fraction": _cells(fraction, "%.6f"),
            "covered": _cells((fraction >= 1.0 - 1e-9).astype(int)),
            "deviation_mean_mm": _cells(total / count, "%.6f", has),
            "deviation_rms_mm": _cells(np.sqrt(squares / count), "%.6f", has),
        },
    )


def write_report_md(path: Path, run: Run) -> None:
    path.write_text(report.markdown(run, picture=PICTURE) + "\n")


def write_metrics_json(path: Path, document: dict) -> None:
    with open(path, "w") as handle:
        json.dump(document, handle, indent=2, allow_nan=False)
        handle.write("\n")


def write_outputs(out_dir: Path, writers: dict[str, Callable[[Path], None]], *, staging: Path) -> list[Path]:
    """Run ``writers`` (file name -> function writing that file) into ``staging`` (a directory on
    the same file system as ``out_dir``), then move every file into place. Returns the paths."""
    for name, write in writers.items():
        try:
            write(staging / name)
        except OSError as exc:
            raise OutputError(
                f"{out_dir / name}: cannot write it ({exc.strerror or exc}); no output of this run was "
                f"written, the previous ones in {out_dir} are as they were"
            ) from exc
    final: list[Path] = []
    for name in writers:
        try:
            os.replace(staging / name, out_dir / name)
        except OSError as exc:
            moved = ", ".join(p.name for p in final) or "none"
            left = ", ".join(n for n in writers if Path(out_dir / n) not in final)
            raise OutputError(
                f"{out_dir / name}: cannot move it into place ({exc.strerror or exc}); written: {moved}; "
                f"not written: {left}"
            ) from exc
        final.append(out_dir / name)
    return final


@contextmanager
def staging_dir(out_dir: Path) -> Iterator[Path]:
    """A temporary directory inside ``out_dir``, removed on exit whatever happens."""
    try:
        path = Path(tempfile.mkdtemp(prefix=".allscan-", dir=out_dir))
    except OSError as exc:
        raise OutputError(
            f"--out: cannot create a staging folder in {out_dir} ({exc.strerror}); nothing written"
        ) from exc
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def write_run(
    run: Run,
    out_dir: Path,
    *,
    staging: Path,
    recording: Callable[[Path, Run], None] | None = None,
) -> list[Path]:
    """Write cloud.ply, joints.csv, waypoints.csv, cells.csv, coverage.png, report.md,
    metrics.json and, with ``recording`` (a writer such as ``record.write_recording``), scan.rrd
    into ``out_dir`` via ``staging`` (see ``write_outputs``). Without a recording an old scan.rrd
    is removed: it would not match."""
    t0 = time.perf_counter()
    writers: dict[str, Callable[[Path], None]] = {
        CLOUD: lambda p: write_ply(p, run.cloud_path),
        JOINTS: lambda p: write_joints_csv(p, run),
        WAYPOINTS: lambda p: write_waypoints_csv(p, run),
        CELLS: lambda p: write_cells_csv(p, run),
        PICTURE: lambda p: picture.write_png(p, run),
        REPORT: lambda p: write_report_md(p, run),
    }
    if recording is not None:
        writers[RECORDING] = lambda p: recording(p, run)
    writers[METRICS] = lambda p: write_metrics_json(p, run.document(writing_seconds=time.perf_counter() - t0))
    written = write_outputs(out_dir, writers, staging=staging)
    if recording is None:
        (Path(out_dir) / RECORDING).unlink(missing_ok=True)
    return written


def write_acceptance(
    result: AcceptanceResult,
    out_dir: Path,
    *,
    staging: Path,
    recording: Callable[[Path, AcceptanceResult], None] | None = None,
) -> list[Path]:
    """Write acceptance.json and, with ``recording``, acceptance.rrd into ``out_dir`` via
    ``staging`` (see ``write_outputs``); without a recording an old acceptance.rrd is removed."""
    writers: dict[str, Callable[[Path], None]] = {}
    if recording is not None:
        writers[ACCEPTANCE_RECORDING] = lambda p: recording(p, result)
    writers[ACCEPTANCE] = lambda p: write_metrics_json(p, result.to_json())
    written = write_outputs(out_dir, writers, staging=staging)
    if recording is None:
        (Path(out_dir) / ACCEPTANCE_RECORDING).unlink(missing_ok=True)
    return written


def check_junit_path(path: Path) -> None:
    """A clear error, before anything runs, if the JUnit file ``path`` cannot be written: a
    folder, a file that is not writable, or a folder that cannot be made or written to."""
    path = Path(path)
    if path.is_dir():
        raise AllscanError(f"--junit: {path} is a directory; give a file name (e.g. {path / 'junit.xml'})")
    if path.exists() and not os.access(path, os.W_OK):
        raise AllscanError(f"--junit: {path} is not writable")
    try:
        check_output_dir(path.parent if str(path.parent) else Path("."))
    except AllscanError as exc:
        raise AllscanError(f"--junit: cannot write {path}: {str(exc).removeprefix('--out: ')}") from exc


def write_junit(path: Path, suites: list[junit.Suite]) -> Path:
    """Write the JUnit XML of ``suites`` (the runs' checks) to ``path`` atomically (a temporary
    file in its folder, moved into place); the folder is created if needed."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=".allscan-junit-", dir=path.parent)
        try:
            with os.fdopen(handle, "wb") as out:
                out.write(junit.document(suites))
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise OutputError(f"--junit: cannot write {path} ({exc.strerror or exc})") from exc
    return path
