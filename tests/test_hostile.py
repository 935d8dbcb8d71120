"""Hostile conditions (issue 11): a broken standard output, a full disk, unwritable places,
multi-scenario runs that fail or are interrupted, signals with worker processes, output names
that would escape --out or overwrite an input, the web viewer's exposure, the environment's
arguments. Signals are sent once the scan is seen streaming (a staging folder's cloud or part
file holds data), never after a sleep."""

from __future__ import annotations

import errno
import http.client
import math
import os
import re
import signal
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
from helpers import MESH_PART, QUICK_SPHERE, ROOT, assert_refused, box_mesh, cli_in_process

from allscan_sim import config, outputs, scanning, viewer
from allscan_sim.env.environment import MAX_PASS_LENGTH_LIMIT, EnvArgumentError, ScanEnv
from allscan_sim.scenario import Scenario

OUTPUTS = {
    "cloud.ply",
    "joints.csv",
    "metrics.json",
    "waypoints.csv",
    "cells.csv",
    "coverage.png",
    "report.md",
}  # --no-rrd
# A scan of about 25 s (400 points per line at 600 Hz): long enough to be interrupted mid-scan.
LONG = QUICK_SPHERE.replace("points_per_line = 30", "points_per_line = 400\nframe_rate_hz = 600.0")


def allscan(*args: str, **options) -> subprocess.Popen:
    """``python -m allscan_sim ARGS`` in its own process group (as a shell starts a job), with
    pipes for stdout and stderr unless ``options`` say otherwise."""
    settings = {
        "stdin": subprocess.DEVNULL,
        "stdout": subprocess.PIPE,
        "stderr": subprocess.PIPE,
        "text": True,
    }
    return subprocess.Popen(
        [sys.executable, "-m", "allscan_sim", *args], start_new_session=True, **(settings | options)
    )


def wait_for(condition, process: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, f"{what} did not happen within {timeout:.0f} s"
        time.sleep(0.01)


def has_data(folder: Path, pattern: str) -> bool:
    return any(p.stat().st_size > 0 for p in folder.glob(pattern) if p.is_file())


def finish(process: subprocess.Popen, timeout: float = 120.0) -> tuple[str, str]:
    try:
        return process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def hidden(directory: Path) -> list[Path]:
    """Staging folders and worker part files left anywhere under ``directory``."""
    return [p for p in directory.rglob("*") if p.name.startswith(".") or ".part" in p.name]


@pytest.fixture
def quick(tmp_path) -> Path:
    path = tmp_path / "a.toml"
    path.write_text(QUICK_SPHERE)
    return path


# -- I/O ---------------------------------------------------------------------------------------
def test_a_full_standard_output_exits_74_and_says_the_outputs_were_written(quick, tmp_path):
    out = tmp_path / "out"
    with open("/dev/full", "w") as full:
        process = allscan("run", str(quick), "--out", str(out), "--no-rrd", stdout=full)
        _, err = finish(process)
    assert process.returncode == 74, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("allscan: error: standard output"), lines[0]
    assert "Traceback" not in err
    assert "written" in lines[0] and str(out) in lines[0]
    assert {p.name for p in out.iterdir()} == OUTPUTS
    assert not hidden(out)


@pytest.mark.parametrize(
    "writer", ["write_ply", "write_joints_csv", "write_waypoints_csv", "write_metrics_json"]
)
def test_a_full_disk_exits_74_and_leaves_the_previous_outputs(writer, quick, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(quick), "--out", str(out), "--no-rrd"], capsys)
    assert code == 0, err
    before = snapshot(out)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs, writer, full)
    code, _, err = cli_in_process(["run", str(quick), "--out", str(out), "--no-rrd", "--seed", "2"], capsys)
    assert code == 74
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("allscan: error: "), err
    assert "No space left on device" in lines[0]
    assert "no output of this run was written" in lines[0]
    assert snapshot(out) == before
    assert not hidden(out)


def test_a_failed_move_into_place_says_which_files_were_written(quick, tmp_path, monkeypatch, capsys):
    """The third file cannot be moved into place: the message names the files that were and the
    ones that were not, and the folder holds exactly that."""
    out = tmp_path / "out"
    assert cli_in_process(["run", str(quick), "--out", str(out), "--no-rrd"], capsys)[0] == 0
    before = snapshot(out)
    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):
        if Path(dst).name == "waypoints.csv":
            raise OSError(errno.EIO, "Input/output error")
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(outputs.os, "replace", replace)
    code, _, err = cli_in_process(["run", str(quick), "--out", str(out), "--no-rrd", "--seed", "2"], capsys)
    monkeypatch.undo()
    assert code == 74
    lines = err.splitlines()
    assert len(lines) == 1, err
    written = re.search(r"written: ([^;]*); not written: (.*)$", lines[0])
    assert written, lines[0]
    moved = set(written.group(1).split(", "))
    left = {name.strip() for name in written.group(2).split(",")}
    assert moved == {"cloud.ply", "joints.csv"} and left == OUTPUTS - moved
    after = snapshot(out)
    assert after["cloud.ply"] != before["cloud.ply"]  # the new noise seed's cloud
    assert all(after[name] == before[name] for name in left)
    assert not hidden(out)


@pytest.mark.parametrize(
    "out", ["/proc", "/proc/sys", "/proc/allscan-test", "/dev/full/out", "/sys/allscan/out"]
)
def test_an_unwritable_or_uncreatable_out_exits_2_naming_it(out, quick, capsys):
    code, _, err = cli_in_process(["run", str(quick), "--out", out, "--no-rrd"], capsys)
    assert_refused(code, err, None, r"--out: ")
    assert not Path(out).exists() or Path(out) in (Path("/proc"), Path("/proc/sys"))


def test_an_out_below_a_file_exits_2(quick, tmp_path, capsys):
    (tmp_path / "file").write_text("keep")
    code, _, err = cli_in_process(["run", str(quick), "--out", str(tmp_path / "file" / "out")], capsys)
    assert_refused(code, err, None, r"--out: .*file")
    assert (tmp_path / "file").read_text() == "keep"


# -- multi-scenario runs -----------------------------------------------------------------------
BAD_SECOND = {
    "a bad key": "[path]\nsped_mm_s = 3.0\n",
    "a missing mesh": MESH_PART.format(path="missing.stl"),
    "a run beyond the budget": QUICK_SPHERE.replace(
        "points_per_line = 30", "points_per_line = 100000\nlines = 64"
    ),
}


@pytest.mark.parametrize("bad", list(BAD_SECOND))
def test_every_scenario_is_checked_before_the_first_scan(bad, quick, tmp_path, capsys):
    """`allscan run a.toml b.toml`: b's error before a runs: exit 2, nothing written for a."""
    b = tmp_path / "b.toml"
    b.write_text(BAD_SECOND[bad])
    out = tmp_path / "out"
    code, stdout, err = cli_in_process(["run", str(quick), str(b), "--out", str(out), "--no-rrd"], capsys)
    assert_refused(code, err, out, r".")
    assert "scenario a:" not in stdout
    assert not (out / "a").exists() or not any((out / "a").iterdir())


def test_ctrl_c_during_the_second_scenario_keeps_the_first_and_says_so(quick, tmp_path):
    b = tmp_path / "b.toml"
    b.write_text(LONG)
    out = tmp_path / "out"
    process = allscan("run", str(quick), str(b), "--out", str(out), "--no-rrd")
    wait_for(lambda: has_data(out / "b", ".allscan-*/cloud.bin"), process, "b's scan")
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole job
    stdout, err = finish(process)
    assert process.returncode == 130, err
    assert "scenario a:" in stdout and "scenario b:" not in stdout
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("allscan: interrupted by SIGINT")
    assert re.search(r"written: a \(.*out/a\); not written: b$", lines[0]), lines[0]
    assert {p.name for p in (out / "a").iterdir()} == OUTPUTS
    assert not (out / "b").exists() or not any((out / "b").iterdir())
    assert not hidden(out)


@pytest.mark.parametrize(
    ("signum", "code", "group"),
    [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False), (signal.SIGTERM, 143, True)],
)
def test_a_signal_with_two_workers_leaves_no_staging_and_one_line(signum, code, group, tmp_path):
    """SIGINT to the job (Ctrl-C: the workers get it too) or SIGTERM to the main process or the
    job, once a worker's part file holds data: one stderr line, no worker traceback, nothing left."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    out = tmp_path / "out"
    process = allscan("run", str(scenario), "--out", str(out), "--no-rrd", "--quiet", "--workers", "2")
    wait_for(lambda: has_data(out, ".allscan-*/cloud.part*"), process, "a worker's scan")
    if group:
        os.killpg(process.pid, signum)
    else:
        process.send_signal(signum)
    stdout, err = finish(process)
    assert process.returncode == code, err
    assert stdout == ""
    assert err.splitlines() == [
        f"allscan: interrupted by {signal.Signals(signum).name}; outputs not written or changed"
    ]
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))


def test_more_workers_than_cpus_are_capped_with_a_note_and_change_nothing(quick, tmp_path):
    cpus = len(os.sched_getaffinity(0))
    runs = {}
    for workers in ("1", "16"):
        process = allscan(
            "run", str(quick), "--out", str(tmp_path / workers), "--no-rrd", "--workers", workers
        )
        _, err = finish(process, timeout=300)
        assert process.returncode == 0, err
        runs[workers] = err
    note = runs["16"].splitlines()
    assert len(note) == 1 and re.fullmatch(
        rf"allscan: --workers 16: using {min(16, cpus)} \(.*\)", note[0]
    ), note
    assert runs["1"] == ""
    for name in ("cloud.ply", "joints.csv", "waypoints.csv"):
        assert (tmp_path / "16" / name).read_bytes() == (tmp_path / "1" / name).read_bytes(), name


def test_workers_are_capped_by_the_cpus_and_by_the_memory(monkeypatch):
    """Eight usable CPUs but memory for three workers: three, and the note says why."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    monkeypatch.setattr(scanning, "_available_memory", lambda: 3.5 * scanning.WORKER_BYTES)
    assert scanning.usable_workers(16) == (3, "--workers 16: using 3 (memory for 3 worker processes)")
    assert scanning.usable_workers(2) == (2, "")
    monkeypatch.setattr(scanning, "_available_memory", lambda: 0.0)
    workers, note = scanning.usable_workers(4)
    assert workers == 1 and "using 1" in note


def test_a_system_without_meminfo_runs(quick, tmp_path, monkeypatch, capsys):
    """Where /proc/meminfo is missing (macOS), the available memory is unknown (infinite): the
    CPUs alone cap the workers, and a run works."""
    monkeypatch.setattr(scanning, "_available_memory", lambda: math.inf)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert scanning.usable_workers(16) == (8, "--workers 16: using 8 (8 usable CPUs)")
    code, _, err = cli_in_process(["run", str(quick), "--out", str(tmp_path / "out"), "--no-rrd"], capsys)
    assert code == 0, err


# -- output names --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["...toml", ".hidden.toml", ".toml"])
def test_a_scenario_name_that_would_escape_or_hide_its_folder_is_refused(name, quick, tmp_path, capsys):
    other = tmp_path / name
    other.write_text(QUICK_SPHERE)
    out = tmp_path / "out"
    code, _, err = cli_in_process(["run", str(quick), str(other), "--out", str(out), "--no-rrd"], capsys)
    assert_refused(code, err, out, r"cannot name an output folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["a.toml", name, *(["out"] if out.exists() else [])]
    )


def test_a_part_named_like_an_output_is_never_overwritten(tmp_path, capsys):
    box_mesh((600.0, 400.0, 200.0), (0.0, 0.0, 100.0)).export(tmp_path / "cloud.ply")
    part = (tmp_path / "cloud.ply").read_bytes()
    scenario = tmp_path / "part.toml"
    scenario.write_text(MESH_PART.format(path="cloud.ply"))
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(tmp_path), "--no-rrd"], capsys)
    assert_refused(code, err, None, r"--out: .*cloud\.ply would overwrite the input")
    assert (tmp_path / "cloud.ply").read_bytes() == part
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cloud.ply", "part.toml"]


def test_a_scenario_file_named_like_an_output_is_never_overwritten(tmp_path, capsys):
    scenario = tmp_path / "metrics.json"
    scenario.write_text(QUICK_SPHERE)
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(tmp_path), "--no-rrd"], capsys)
    assert_refused(code, err, None, r"would overwrite the input")
    assert scenario.read_text() == QUICK_SPHERE
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


# -- the web viewer ------------------------------------------------------------------------------
def rerun_starts() -> bool:
    try:
        binary = Path(viewer.rerun_binary())
    except ImportError:
        return False
    return binary.is_file() and os.access(binary, os.X_OK)


needs_rerun = pytest.mark.skipif(not rerun_starts(), reason="the rerun binary is not available")
SECRET = b"the contents of a file beside the recording\n"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The web viewer on a recording in a folder that also holds a secret: (recording bytes, host, port)."""
    folder = tmp_path_factory.mktemp("home")
    recording = bytes(np.random.default_rng(3).integers(0, 256, 100_000, dtype=np.uint8))
    (folder / "scan.rrd").write_bytes(recording)
    (folder / "secret.txt").write_bytes(SECRET)
    (folder / "sub").mkdir()
    (folder / "sub" / "key").write_bytes(SECRET)
    with viewer.serve_web(folder / "scan.rrd", port=0) as url:
        parts = urllib.parse.urlsplit(url)
        yield recording, parts.hostname, parts.port, url, folder


def request(host: str, port: int, method: str, path: str) -> tuple[int, dict[str, str], bytes]:
    connection = http.client.HTTPConnection(host, port, timeout=30)
    try:
        connection.request(method, path)
        response = connection.getresponse()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, response.read()
    finally:
        connection.close()


def listening(port: int) -> set[str]:
    """The addresses (hex, as /proc/net/tcp writes them) a TCP port listens on."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, hex_port = fields[1].rsplit(":", 1)
            if fields[3] == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


@needs_rerun
def test_the_recording_is_served_and_the_page_on_the_same_port(served):
    recording, host, port, url, _ = served
    status, headers, body = request(host, port, "GET", "/recording.rrd")
    assert status == 200 and body == recording
    assert headers["content-length"] == str(len(recording))
    status, headers, body = request(host, port, "HEAD", "/recording.rrd")
    assert status == 200 and body == b"" and headers["content-length"] == str(len(recording))
    status, headers, _ = request(host, port, "GET", "/")
    assert status == 200 and headers["content-type"].startswith("text/html")
    query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)
    source = urllib.parse.urlsplit(query["url"][0])
    assert (source.hostname, source.port, source.path) == (host, port, "/recording.rrd")  # one port


PROBES = [
    "/secret.txt", "/scan.rrd", "/sub/key", "/sub/", "/../secret.txt", "/%2e%2e/secret.txt", "//secret.txt",
    "/recording.rrd/../secret.txt", "/recording.rrd/secret.txt", "/./secret.txt", "/%73ecret.txt",
    "/recording.rrd%2f..%2fsecret.txt", "/..%2fsecret.txt", "/static/../../secret.txt",
    "/secret.txt?download=1",
]  # fmt: skip


@needs_rerun
@pytest.mark.parametrize("path", PROBES)
def test_nothing_else_of_the_folder_is_reachable(path, served):
    recording, host, port, _, _ = served
    status, headers, body = request(host, port, "GET", path)
    assert status == 404, (path, status)
    assert SECRET not in body and recording not in body
    assert b"secret.txt" not in body and b"scan.rrd" not in body
    assert "access-control-allow-origin" not in headers


@needs_rerun
@pytest.mark.parametrize("path", ["secret.txt", "*", "@127.0.0.1/secret.txt", "http://127.0.0.1/secret.txt"])
def test_a_request_target_that_is_not_a_path_is_answered_and_leaks_nothing(path, served):
    _, host, port, _, _ = served
    status, headers, body = request(host, port, "GET", path)
    assert 400 <= status < 500, (path, status)
    assert SECRET not in body and "access-control-allow-origin" not in headers


@needs_rerun
def test_no_listing_and_no_cors_on_any_answer(served):
    _, host, port, _, _ = served
    for method, path in [
        ("GET", "/"),
        ("GET", "/recording.rrd"),
        ("GET", "/nothing"),
        ("OPTIONS", "/recording.rrd"),
    ]:
        _, headers, body = request(host, port, method, path)
        assert "access-control-allow-origin" not in headers, (method, path)
        assert b"Directory listing" not in body and b"secret.txt" not in body and b"scan.rrd" not in body


@needs_rerun
@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH"])
@pytest.mark.parametrize("path", ["/recording.rrd", "/", "/secret.txt"])
def test_writes_are_refused(method, path, served):
    recording, host, port, _, folder = served
    status, headers, _ = request(host, port, method, path)
    assert status == 405
    assert "access-control-allow-origin" not in headers
    assert (folder / "scan.rrd").read_bytes() == recording and (folder / "secret.txt").read_bytes() == SECRET


@needs_rerun
def test_the_viewer_listens_on_loopback_unless_bound_elsewhere(served, tmp_path):
    _, host, port, _, _ = served
    assert host == "127.0.0.1"
    assert listening(port) == {"0100007F"}  # 127.0.0.1 only
    (tmp_path / "scan.rrd").write_bytes(b"x")
    with viewer.serve_web(tmp_path / "scan.rrd", port=0, bind="0.0.0.0") as url:
        everywhere = urllib.parse.urlsplit(url).port
        assert listening(everywhere) == {"00000000"}  # every interface
        assert request("127.0.0.1", everywhere, "GET", "/recording.rrd")[2] == b"x"


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        (["--port", "70000"], r"--port: "),
        (["--port", "-1"], r"--port: "),
        (["--bind", "999.1.1.1"], r"--bind: "),
        (["--bind", "not an address"], r"--bind: "),
    ],
)
def test_the_viewer_refuses_a_bad_port_or_address_in_one_line(options, pattern, tmp_path, capsys):
    (tmp_path / "scan.rrd").write_bytes(b"x")
    code, stdout, err = cli_in_process(["view", str(tmp_path), "--web", *options], capsys)
    assert_refused(code, err, None, pattern)
    assert stdout == ""


# -- the planning environment ----------------------------------------------------------------------
SMALL = QUICK_SPHERE.replace("[scanner]\n", "[scanner]\nframe_rate_hz = 10.0\n")


@pytest.fixture(scope="module")
def job():
    return Scenario(config.parse(SMALL), ROOT, "small").build()


BAD_ARGUMENTS = [
    ("time_cost", math.nan),
    ("time_cost", -1e-9),
    ("time_cost", "0.1"),
    ("penalty", -5.0),
    ("penalty", math.inf),
    ("max_pass_length", 1e9),
    ("max_pass_length", 0.0),
    ("coverage_goal", 2.0),
    ("coverage_goal", 0.0),
    ("coverage_goal", math.nan),
    ("max_steps", 2.5),
    ("max_steps", 0),
    ("max_steps", True),
    ("time_budget", -1.0),
    ("time_budget", math.inf),
    ("mode", "fly"),
]


@pytest.mark.parametrize(("name", "value"), BAD_ARGUMENTS, ids=[f"{n}={v!r}" for n, v in BAD_ARGUMENTS])
def test_a_bad_environment_argument_is_a_one_line_error_naming_it(name, value, job):
    with pytest.raises(EnvArgumentError) as info:
        ScanEnv(job, **{name: value})
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(f"{name}: ") and "\n" not in message, message


@pytest.mark.parametrize(
    "options",
    [
        {
            "time_cost": 0.0,
            "penalty": 1.0,
            "max_pass_length": MAX_PASS_LENGTH_LIMIT,
            "coverage_goal": 1.0,
            "max_steps": 1,
        },
        {
            "time_cost": 1.0,
            "penalty": 0.0,
            "max_pass_length": 1e-6,
            "coverage_goal": 1e-9,
            "time_budget": 1e6,
        },
        {"max_steps": np.int64(3), "time_cost": np.float64(0.5), "coverage_goal": np.float32(0.5)},
    ],
    ids=["upper", "lower", "numpy scalars"],
)
def test_valid_boundary_arguments_are_accepted(options, job):
    env = ScanEnv(job, mode="pass", log=False, **options)
    env.reset()
    step = env.step([3.14159, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.isfinite(step.reward)
    if options.get("max_steps") == 1:
        assert step.last()


@pytest.mark.parametrize("action", ["north", ["a"] * 5, None, [math.nan] * 5, [0.0] * 4, {"u": 1.0}])
def test_a_bad_action_is_a_one_line_error_naming_it(action, job):
    env = ScanEnv(job, mode="view", log=False)
    env.reset()  # a fresh environment's first step() is a reset, whatever the action
    for call in (env.step, env.preview, env.reachable):
        with pytest.raises(EnvArgumentError) as info:
            call(action)
        message = str(info.value)
        assert message.startswith("action: ") and "\n" not in message, message
