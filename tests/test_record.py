"""The Rerun recording: it loads, holds the documented entities on the right timelines with the
right number of frames and points, opens in the web viewer, and `allscan view` serves it."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
from helpers import ROOT, SCENARIOS
from plyfile import PlyData
from rerun.chunk import RrdReader

from allscan_sim.raycast import REJECT_REASONS
from allscan_sim.workcell import SCANNER_BODY

PER_FRAME = {"frame", "scan_time"}


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "CI": "1"}  # CI set: the rerun CLI sends no analytics
    rerun = Path(sys.executable).with_name("rerun")
    return subprocess.run(
        [str(rerun), *args], capture_output=True, text=True, timeout=300, env=env, check=False
    )


def allscan(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "allscan_sim", *args], capture_output=True, text=True, timeout=600, check=False
    )


@pytest.fixture(scope="module")
def default_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("recorded")
    result = allscan("run", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    return out


@pytest.mark.parametrize("scenario", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_recording_of_every_shipped_scenario_verifies(scenario, tmp_path, default_recording):
    if scenario.stem == "default":
        out = default_recording
    else:
        out = tmp_path
        assert allscan("run", str(scenario), "--out", str(out), "--quiet").returncode in (0, 1)
    verify = rerun_cli("rrd", "verify", str(out / "scan.rrd"))
    assert verify.returncode == 0, verify.stderr
    assert "verified without error" in verify.stderr


def read_back(path: Path) -> tuple[dict, dict, dict]:
    """Per entity: temporal rows, timelines, and the list of per-row point counts of Points3D."""
    rows, timelines, points = defaultdict(int), defaultdict(set), defaultdict(list)
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] += chunk.num_rows
        timelines[chunk.entity_path] |= set(chunk.timeline_names)
        batch = chunk.to_record_batch()
        if "Points3D:positions" in batch.schema.names:
            lengths = pc.list_value_length(batch.column("Points3D:positions")).to_numpy(zero_copy_only=False)
            points[chunk.entity_path].extend(np.nan_to_num(lengths).astype(int).tolist())
    return rows, timelines, points


def test_recording_holds_every_documented_entity(default_recording):
    import json

    out = default_recording
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    rows, timelines, points = read_back(out / "scan.rrd")
    frames, scan_frames = m["frames"], m["scan_frames"]
    expected_rows = {
        "/world/cloud": frames,
        "/world/deviation": frames,
        "/world/scanner/laser": scan_frames,
        "/world/scanner/beam": scan_frames,
        "/world/scanner/depth_of_field": scan_frames,
        "/plots/coverage/coverage": frames,
        **{f"/plots/joints/q{i}": frames for i in range(1, 7)},
        **{f"/plots/joint_range/q{i}": frames for i in range(1, 7)},
        **{f"/plots/rejections/{r}": frames for r in REJECT_REASONS},
    }
    for link in ("base", "link1", "link2", "link3", "link4", "link5", "link6", SCANNER_BODY):
        expected_rows[f"/world/cell/bodies/{link}"] = frames + 1  # + the loader's initial pose
    for entity, count in expected_rows.items():
        assert rows[entity] == count, entity
        assert PER_FRAME <= timelines[entity], entity
    assert rows["/world/part"] >= m["total_time_s"] // 1  # coverage colours once a second
    # Static entities: part geometry, path, waypoints, metrics, view coordinates, blueprint.
    static = {c.entity_path for c in RrdReader(out / "scan.rrd").stream() if c.is_static}
    assert {"/world", "/world/path", "/world/waypoints", "/world/part", "/metrics"} <= static
    assert {"/world/holes/samples", "/world/holes/centers"} <= static
    assert RrdReader(out / "scan.rrd").blueprints()
    # The cloud in the recording is cloud.ply, frame by frame.
    cloud = PlyData.read(str(out / "cloud.ply"))["vertex"].data
    per_frame = np.bincount(cloud["frame"], minlength=frames)
    assert sum(points["/world/cloud"]) == len(cloud) == m["points"]
    assert points["/world/cloud"] == per_frame.tolist() == points["/world/deviation"]


def test_recording_marks_the_holes(default_recording):
    """The largest hole's label and the unsampled samples, as metrics.json lists them."""
    import json

    m = json.loads((default_recording / "metrics.json").read_text())["metrics"]
    largest = m["holes"]["largest"]
    labels, samples = [], 0
    for chunk in RrdReader(default_recording / "scan.rrd").stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/world/holes/centers":
            column = next(n for n in batch.schema.names if n.endswith(":labels"))
            labels += pc.list_flatten(batch.column(column)).to_pylist()
        if chunk.entity_path == "/world/holes/samples":
            samples += len(pc.list_flatten(batch.column("Points3D:positions")))
    assert labels[0] == f"hole 1: {largest['area_mm2']:,.0f} mm²"
    assert samples > 0


def test_recorded_cloud_positions_equal_the_ply(default_recording):
    positions = []
    for chunk in RrdReader(default_recording / "scan.rrd").stream():
        if chunk.entity_path == "/world/cloud" and not chunk.is_static:
            column = chunk.to_record_batch().column("Points3D:positions")
            flat = pc.list_flatten(pc.list_flatten(column)).to_numpy(zero_copy_only=False)
            positions.append(flat.reshape(-1, 3))
    recorded = np.concatenate(positions)
    cloud = PlyData.read(str(default_recording / "cloud.ply"))["vertex"].data
    np.testing.assert_allclose(recorded, np.c_[cloud["x"], cloud["y"], cloud["z"]], atol=1e-6)  # float32


def test_allscan_view_web_serves_the_recording(default_recording):
    process = subprocess.Popen(
        [sys.executable, "-m", "allscan_sim", "view", str(default_recording), "--web", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving" in process.stdout.readline()
        url = process.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:")
        page = urllib.request.urlopen(url, timeout=30).read()
        assert b"Rerun" in page
        data_url = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)["url"][0]
        assert (
            urllib.request.urlopen(data_url, timeout=30).read()
            == (default_recording / "scan.rrd").read_bytes()
        )
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=20) == 0
    time.sleep(0.5)
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True, check=False).stdout
    assert str(default_recording) not in ps  # the rerun server went with it


def test_allscan_view_errors(tmp_path):
    result = allscan("view", str(tmp_path))
    assert result.returncode == 2 and "no recording at" in result.stderr
    (tmp_path / "scan.rrd").write_bytes(b"")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run(
        [sys.executable, "-m", "allscan_sim", "view", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert result.returncode == 2 and "use `allscan view --web`" in result.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = allscan("view", str(tmp_path), "--web", "--port", str(port))
    assert result.returncode == 2 and f"--port: {port} is not free" in result.stderr
    result = allscan("view", str(tmp_path), "--web", "--port", "70000")
    assert result.returncode == 2 and "--port: must be 0 (any free port) to 65535, got 70000" in result.stderr


def test_web_viewer_screenshot_is_not_blank(tmp_path):
    """Rerun's web viewer in headless Chromium renders the default scenario's cloud."""
    if not Path("/usr/bin/chromium").exists() or shutil.which("chromium") is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium (see .ci/run)")
        pytest.skip("Debian's chromium is not installed")
    out = tmp_path / "shot.png"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "viewer_screenshot.py"), "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert out.stat().st_size > 50_000
    pixels = int(result.stdout.rsplit(":", 1)[1].split()[0])
    assert pixels >= 4000


def test_a_dense_cloud_is_shown_voxel_downsampled_once_a_second(tmp_path, monkeypatch):
    """Beyond DISPLAYED_POINTS the 3D view gets one cloud per second of scan, one point per voxel
    (each a point of the cloud), and the metrics text says so; cloud.ply keeps every point."""
    from allscan_sim import pipeline, record
    from allscan_sim.cloud import xyz
    from allscan_sim.scenario import Scenario

    monkeypatch.setattr(record, "DISPLAYED_POINTS", 10_000)
    job = Scenario.load().with_values({"scanner.model": "coarse", "path.beta_max_deg": 15.0}).build()
    run = pipeline.run(job, workdir=tmp_path, keep_hits=True)
    path = tmp_path / "scan.rrd"
    record.write_recording(path, run)
    batches, text = [], ""
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/world/cloud" and not chunk.is_static:
            batch = chunk.to_record_batch()
            frames = batch.column("frame").to_numpy()
            for frame, row in zip(frames, batch.column("Points3D:positions").to_pylist(), strict=True):
                batches.append((int(frame), np.array(row, dtype=float).reshape(-1, 3)))
        if chunk.entity_path == "/metrics":
            text += str(chunk.to_record_batch().column("TextDocument:text").to_pylist())
    seconds = np.floor(run.trajectory.time[[f for f, _ in batches]] / record.PART_KEYFRAME_S)
    assert len(set(seconds)) == len(seconds) > 5  # one cloud per second of scan
    shown = np.concatenate([p for _, p in batches])
    assert 1000 < len(shown) < len(run.cloud)
    for _, points in batches:  # one point per voxel in each second
        voxels = np.floor(points / record.VOXEL + 1e-9)
        assert len(np.unique(voxels, axis=0)) >= 0.99 * len(points)
    cloud = xyz(run.cloud).astype(np.float32).astype(float)
    found = {tuple(p) for p in cloud}
    assert all(tuple(p) in found for p in shown.astype(np.float32).astype(float)[:2000])
    assert "voxel-downsampled" in text and f"of {len(run.cloud):,} points" in text
