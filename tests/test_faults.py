"""Faults never lose data: an interrupted or failing run leaves the previous outputs (or none),
and the results do not depend on how the frames were spread over processes."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import SCENARIOS
from plyfile import PlyData

from allscan_sim import cli, cloud, config
from allscan_sim.cloud import CloudWriter, open_cloud
from allscan_sim.planning import plan_trajectory
from allscan_sim.raycast import RayCaster
from allscan_sim.scanning import merge_scans, scan_frames
from allscan_sim.scenario import Scenario
from allscan_sim.workcell import Workcell

QUICK = """
[path]
beta_max_deg = 20.0
[scanner]
points_per_line = 30
[target]
beta_max_deg = 20.0
max_gap_mm = 10.0
[checks]
min_density_per_mm2 = 0.0
max_hole_mm2 = 10000.0
"""
LONG = QUICK.replace("points_per_line = 30", "points_per_line = 400\nframe_rate_hz = 600.0")


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def scanning_started(out: Path) -> bool:
    """The run's staging folder holds a cloud with points in it: the scan is streaming."""
    return any(p.stat().st_size > 0 for p in out.glob(".allscan-*/cloud.bin"))


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_mid_scan_leaves_the_previous_outputs(signum, code, tmp_path):
    quick, long = tmp_path / "quick.toml", tmp_path / "long.toml"
    quick.write_text(QUICK)
    long.write_text(LONG)
    out = tmp_path / "out"
    first = [sys.executable, "-m", "allscan_sim", "run", str(quick), "--out", str(out), "--quiet"]
    assert subprocess.run(first, check=False).returncode == 0
    before = snapshot(out)
    assert set(before) == {
        *("cells.csv", "cloud.ply", "coverage.png", "joints.csv", "metrics.json", "report.md"),
        *("scan.rrd", "waypoints.csv"),
    }
    process = subprocess.Popen(  # pipes, no terminal: no progress bar
        [sys.executable, "-m", "allscan_sim", "run", str(long), "--out", str(out), "--quiet"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not scanning_started(out):  # points are streaming into the staging folder's cloud
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the scan did not start within 120 s"
            time.sleep(0.01)
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == code, err
    assert f"interrupted by {signal.Signals(signum).name}" in err
    assert snapshot(out) == before  # byte for byte, and no staging folder left
    assert not list(out.glob(".allscan-*"))


def test_an_exception_mid_scan_leaves_the_previous_outputs(tmp_path, monkeypatch, capsys):
    quick = tmp_path / "quick.toml"
    quick.write_text(QUICK)
    out = tmp_path / "out"
    assert cli.main(["run", str(quick), "--out", str(out), "--quiet", "--no-rrd"]) == 0
    before = snapshot(out)
    calls = []
    original = RayCaster.scan

    def failing(self, frame_index):
        calls.append(frame_index)
        if len(calls) > 20:
            raise RuntimeError("simulated failure\nin the middle of the scan")
        return original(self, frame_index)

    monkeypatch.setattr(RayCaster, "scan", failing)
    capsys.readouterr()
    assert cli.main(["run", str(quick), "--out", str(out), "--quiet", "--no-rrd"]) == cli.EXIT_INTERNAL
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err]  # one line
    assert "internal error: RuntimeError: simulated failure in the middle of the scan" in err
    assert snapshot(out) == before and not list(out.glob(".allscan-*"))


def test_a_run_without_recording_removes_an_old_recording(tmp_path):
    """--no-rrd into a folder holding an earlier scan.rrd: no stale recording beside the new outputs."""
    quick = tmp_path / "quick.toml"
    quick.write_text(QUICK)
    out = tmp_path / "out"
    assert cli.main(["run", str(quick), "--out", str(out), "--quiet"]) == 0
    assert (out / "scan.rrd").is_file()
    assert cli.main(["run", str(quick), "--out", str(out), "--quiet", "--no-rrd"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        *("cells.csv", "cloud.ply", "coverage.png", "joints.csv", "metrics.json", "report.md"),
        "waypoints.csv",
    ]


def test_scans_do_not_depend_on_the_order_frames_run_in():
    """Parts of the frames scanned in reverse order (as parallel workers may finish) and joined
    in frame order equal one serial pass, byte for byte."""
    job = Scenario(config.parse(QUICK), SCENARIOS, "order").build()
    surface, spec = job.surface, job.scanner
    _, trajectory = plan_trajectory(
        surface,
        job.waypoints,
        spec,
        job.robot,
        speed=job.speed,
        max_tilt=job.max_tilt,
        clearance=job.clearance,
    )
    frames = np.arange(len(trajectory.q))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)

        def scan(part: np.ndarray, name: str):
            with CloudWriter(tmp / name) as writer:
                return scan_frames(
                    Workcell.build(surface, spec, job.robot), trajectory, spec, part, writer=writer
                )

        serial = scan(frames, "serial.bin")
        parts = np.array_split(frames, 5)
        scanned = {k: scan(parts[k], f"part{k}.bin") for k in reversed(range(5))}  # last part first
        merged = merge_scans([scanned[k] for k in range(5)])
        joined = b"".join(open_cloud(tmp / f"part{k}.bin").tobytes() for k in range(5))
        assert joined == open_cloud(tmp / "serial.bin").tobytes()
    for field in ("frames", "collision", "accepted", "rejected"):
        np.testing.assert_array_equal(getattr(merged, field), getattr(serial, field))
    assert merged.rays_cast == serial.rays_cast


@pytest.mark.parametrize("can_link", [True, False])
def test_cloud_ply_is_the_scan_file_linked_or_copied(tmp_path, monkeypatch, can_link):
    """The cloud file is a PLY from its first byte (its count written on close); cloud.ply is
    that file linked, or copied where a link fails (another file system): the same bytes."""
    points = np.random.default_rng(0).random((1000, 3))
    with cloud.CloudWriter(tmp_path / "cloud.bin") as writer:
        writer.append(cloud.records(points, points, np.zeros(1000), np.zeros(1000), 7))
    if not can_link:

        def refuse(*args):
            raise OSError(errno.EXDEV, "Invalid cross-device link")

        monkeypatch.setattr(os, "link", refuse)
    cloud.write_ply(tmp_path / "cloud.ply", tmp_path / "cloud.bin")
    assert (tmp_path / "cloud.ply").read_bytes() == (tmp_path / "cloud.bin").read_bytes()
    assert (os.stat(tmp_path / "cloud.ply").st_ino == os.stat(tmp_path / "cloud.bin").st_ino) == can_link
    vertex = PlyData.read(tmp_path / "cloud.ply")["vertex"]
    np.testing.assert_array_equal(np.c_[vertex["x"], vertex["y"], vertex["z"]], points)
    assert set(vertex["frame"]) == {7}
