"""Rerun recording of a run (``scan.rrd``). Every Rerun call of the package lives here.

The cell's geometry and per-frame body transforms are logged with ``rerun-loader-mjcf``
(PyPI): it reads the compiled MjModel, logs each visual geom once and sends all frames' body
poses columnar; it worked here with rerun-sdk 0.41 and mujoco 4.0 and saves writing the same
geom-to-mesh conversion by hand.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
from rerun_loader_mjcf import MJCFLogger, MJCFRecorder

from .runner import Run

WORLD = "world"
CELL = f"{WORLD}/cell"


def write_recording(path: Path, run: Run) -> None:
    """Write the recording of ``run`` to ``path`` (an .rrd file)."""
    recording = rr.RecordingStream("allscan_sim", recording_id=f"allscan-{run.scenario.name}")
    recording.save(str(path))
    tr = run.result.trajectory
    frames = np.arange(len(tr.q))
    times = [rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("scan_time", duration=tr.time)]
    recording.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    cell = run.cell
    logger = MJCFLogger(cell.model, entity_path_prefix=CELL)
    recording.set_time("frame", sequence=0)
    recording.set_time("scan_time", duration=0.0)
    logger.log_model(recording=recording)
    with MJCFRecorder(logger, timeline_name="frame", recording=recording) as recorder:
        for f in frames:
            if tr.reachable[f]:
                cell.set_joints(tr.q[f])
            mujoco.mj_kinematics(cell.model, cell.data)
            recorder.record(cell.data, sequence=int(f))

    result = run.result
    counts = np.bincount(result.point_frame, minlength=len(frames))
    recording.send_columns(
        f"{WORLD}/cloud",
        indexes=times,
        columns=rr.Points3D.columns(positions=result.points).partition(counts),
    )
    recording.log(f"{WORLD}/path", rr.LineStrips3D([run.result.waypoints.points]), static=True)
    recording.send_columns("joints", indexes=times, columns=rr.Scalars.columns(scalars=np.degrees(tr.q)))
    recording.disconnect()
