"""Studies: the sweep file, sampling, point ids, resuming, the table, the plots and the page, the
engines (Ray, the process pool, this process) and bad input."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import SCENARIOS

from allscan_sim import cli, config, engine, optimize, results, study, sweep
from allscan_sim.errors import ScenarioError
from allscan_sim.scenario import Scenario

# A fast base: a small cap, coarse frames, few points per line (each point well under a second).
FAST = """
[scenario.scanner]
frame_rate_hz = 5.0
points_per_line = 20
[scenario.path]
beta_max_deg = 20.0
[scenario.target]
beta_max_deg = 20.0
max_gap_mm = 10.0
"""
GRID = (
    FAST
    + """
[parameters]
"scanner.standoff_mm" = [375.0, 425.0]
"path.overlap" = { start = 0.0, stop = 0.4, num = 3 }
"""
)
PROGRESS = re.compile(r"^\[\s*(\d+)/(\d+)\] (\w+) .* pid (\d+)\)$")


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def allscan(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "allscan_sim", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def table(out: Path) -> list[dict]:
    return results.stable(results.read_table(out / results.PARQUET))


# -- the sweep file and its points --------------------------------------------------------


def test_a_grid_is_the_product_of_its_values_the_last_varying_fastest(tmp_path):
    spec = study.load_sweep(write(tmp_path, GRID))
    values = study.point_values(spec)
    assert values == [
        {"scanner.standoff_mm": s, "path.overlap": o} for s in (375.0, 425.0) for o in (0.0, 0.2, 0.4)
    ]
    points = sweep.plan(spec)
    assert points is not None and len({p.id for p in points}) == 6
    assert points[4].scenario.data["scanner"]["standoff_mm"] == 425.0
    assert points[4].scenario.data["scanner"]["frame_rate_hz"] == 5.0  # the inline base values
    again = sweep.plan(study.load_sweep(write(tmp_path, GRID, "again.toml")))
    assert [p.id for p in again] == [p.id for p in points]  # ids: the resolved scenario's hash


def test_point_ids_hash_the_resolved_scenario():
    base = Scenario.load(None)
    a = base.with_values({"path.overlap": 0.3})
    assert study.point_id(a) == study.point_id(base.with_values({"path.overlap": 0.30000}))
    assert study.point_id(a) != study.point_id(base)
    assert len(study.point_id(a)) == study.ID_LENGTH


def test_steps_vectors_and_integer_keys(tmp_path):
    spec = study.load_sweep(
        write(
            tmp_path,
            """
[parameters]
"scanner.standoff_mm" = { start = 350.0, stop = 450.0, step = 25.0 }
"component.center_mm" = { values = [[1800.0, 0.0, 0.0], [2000.0, 0.0, 0.0]] }
"scanner.points_per_line" = { start = 20, stop = 40, num = 3 }
""",
        )
    )
    assert spec.parameters[0].values == (350.0, 375.0, 400.0, 425.0, 450.0)
    assert spec.parameters[2].values == (20, 30, 40) and all(
        type(v) is int for v in spec.parameters[2].values
    )
    assert len(sweep.plan(spec) or []) == 5 * 2 * 3
    row = results.parameters({"component.center_mm": [2000.0, 0.0, 0.0]})
    assert row == {
        "component.center_mm[0]": 2000.0,
        "component.center_mm[1]": 0.0,
        "component.center_mm[2]": 0.0,
    }


@pytest.mark.parametrize("sampler", ["random", "lhs"])
def test_random_and_latin_hypercube_samples_are_seeded(tmp_path, sampler):
    text = f"""
[study]
sampler = "{sampler}"
samples = 10
seed = 3
[parameters]
"scanner.standoff_mm" = {{ low = 350.0, high = 450.0 }}
"path.overlap" = {{ low = 0.0, high = 0.5 }}
"path.strategy" = {{ values = ["rings", "meridians"] }}
"""
    first = study.point_values(study.load_sweep(write(tmp_path, text)))
    assert first == study.point_values(study.load_sweep(write(tmp_path, text, "b.toml")))
    standoff = np.array([p["scanner.standoff_mm"] for p in first])
    assert np.all((standoff >= 350.0) & (standoff <= 450.0))
    assert {p["path.strategy"] for p in first} <= {"rings", "meridians"}
    if sampler == "lhs":  # one point in each tenth of every range
        assert sorted(np.floor((standoff - 350.0) / 10.0).astype(int)) == list(range(10))
        overlap = np.array([p["path.overlap"] for p in first])
        assert sorted(np.floor(overlap / 0.05).astype(int)) == list(range(10))
    other = study.point_values(
        study.load_sweep(write(tmp_path, text.replace("seed = 3", "seed = 4"), "c.toml"))
    )
    assert other != first


def test_the_placement_keys_come_from_the_scenario():
    sphere = Scenario.load(None)
    assert sphere.placement_keys() == ("component.center_mm", None)
    assert sphere.placed(2000, 100) == {"component.center_mm": [2000.0, 100.0, 0.0]}
    with pytest.raises(ScenarioError, match="a sphere part has no orientation"):
        sphere.placed(2000, 0, 90)
    mesh = Scenario.load(SCENARIOS / "mesh_hub.toml")
    position, orientation = mesh.placement_keys()
    assert (position, orientation) == ("component.pose.position_mm", "component.pose.wpr_deg")
    values = mesh.placed(1900, -50, 30)
    assert values[position][:2] == [1900.0, -50.0] and values[position][2] == mesh.key(position)[2]
    assert values[orientation][2] == mesh.key(orientation)[2] + 30.0
    mesh.with_values(values)  # valid


def test_cells_are_shared_by_scenarios_that_differ_in_the_path_only():
    base = Scenario.load(None)
    assert base.cell_key() == base.with_values({"path.overlap": 0.4, "checks.min_coverage": 0.5}).cell_key()
    assert base.cell_key() != base.with_values({"scanner.standoff_mm": 420.0}).cell_key()
    assert base.cell_key() != base.with_values({"component.center_mm": [2000.0, 0.0, 0.0]}).cell_key()


# -- bad input: one line, exit 2, nothing written ------------------------------------------

BAD_SWEEPS = [
    (
        '[parameters]\n"scanner.standof_mm" = [400.0]\n',
        r"\[parameters\] scanner.standof_mm: no such scenario key; did you mean 'scanner.standoff_mm'\?",
    ),
    ('[parameters]\n"sanner.standoff_mm" = [400.0]\n', r"did you mean 'scanner.standoff_mm'"),
    (
        '[parameters]\n"path.overlap" = { start = 0.0, stop = 1.0, num = 3 }\n',
        r"\[parameters\] path.overlap: must be >= 0 and <= 0.9, got 1.0",
    ),
    (
        '[parameters]\n"scanner.points_per_line" = { start = 10, stop = 20, num = 4 }\n',
        r"scanner.points_per_line: expected an integer, got 13.33",
    ),
    ('[parameters]\n"scanner.standoff_mm" = []\n', r"\[parameters\] scanner.standoff_mm: empty \(no values"),
    ('[parameters]\n"path.overlap" = { start = 0.0, stop = 0.4, num = 0 }\n', r"path.overlap: empty"),
    ("[parameters]\n", r"\[parameters\]: empty; name at least one scenario key"),
    (
        '[parameters]\n"scanner.standoff_mm" = [400.0, 600.0]\n',
        r"point 2 of 2 \(scanner.standoff_mm = 600.0\): scanner.standoff_mm: 600 mm lies outside the depth",
    ),
    (
        '[parameters]\n"component.pose.position_mm" = [[1, 2, 3]]\n',
        r"component.pose.position_mm: does not apply to component.type = 'sphere'",
    ),
    ('[parameters]\n"path.overlap" = { low = 0.0, high = 0.5 }\n', r"low/high is a range for random, lhs"),
    ('[study]\nsampler = "sobol"\n', r"study.sampler: 'sobol' is not one of grid, random, lhs, optuna"),
    ('[study]\nsampeler = "grid"\n', r"study.sampeler: unknown key; did you mean 'sampler'\?"),
    ('[paramters]\n"path.overlap" = [0.1]\n', r"\[paramters\]: unknown table; did you mean 'parameters'\?"),
    ('[scenario.scanner]\nstandof_mm = 3\n[parameters]\n"path.overlap" = [0.1]\n', r"did you mean"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SWEEPS)
def test_bad_sweeps_fail_in_one_line_before_anything_is_written(tmp_path, capsys, text, message):
    out = tmp_path / "out"
    code = cli.main(["sweep", str(write(tmp_path, text)), "--out", str(out), "--engine", "inline"])
    err = capsys.readouterr().err.strip()
    assert code == cli.EXIT_INVALID, err
    assert err.splitlines() == [err] and err.startswith("allscan: error: ")
    assert re.search(message, err), err
    assert not out.exists()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("listener", [False, True], ids=["refused", "not-ray"])
def test_an_unreachable_ray_address_fails_in_seconds(tmp_path, listener):
    """A closed port (refused) and a TCP listener that is not Ray: one line, exit 2, in seconds."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    port = server.getsockname()[1]
    if listener:
        server.listen()
    else:
        server.close()
        port = free_port()
    out = tmp_path / "out"
    start = time.monotonic()
    try:
        result = allscan(
            "sweep", str(write(tmp_path, GRID)), "--out", str(out), "--address", f"127.0.0.1:{port}"
        )
    finally:
        server.close()
    elapsed = time.monotonic() - start
    err = result.stderr.strip().splitlines()
    assert result.returncode == cli.EXIT_INVALID, result.stderr
    assert err[-1].startswith(f"allscan: error: --address 127.0.0.1:{port}: ")
    assert elapsed < 20, elapsed
    assert not out.exists()


# -- running, resuming, the outputs ----------------------------------------------------------


# The references run on the pool: its workers, like Ray's, use one BLAS thread each, and the
# sphere fit's last digits depend on the BLAS thread count (the clouds do not).
REFERENCE = ("--engine", "pool", "--workers", "2", "--quiet")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small grid, uninterrupted."""
    root = tmp_path_factory.mktemp("reference")
    out = root / "out"
    assert cli.main(["sweep", str(write(root, GRID)), "--out", str(out), *REFERENCE]) == 0
    return out


def test_the_table_plots_and_page_hold_every_point(reference):
    rows = results.read_table(reference / results.PARQUET)
    assert len(rows) == 6 and [r["point"] for r in rows] == list(range(6))
    assert all(r["status"] == "ok" for r in rows)
    assert {
        "scanner.standoff_mm",
        "path.overlap",
        "coverage",
        "total_time_s",
        "wall_time_s",
        "passed",
    } <= set(rows[0])
    assert "rejected.depth_of_field" in rows[0] and "joint_speed.max_fraction_of_limit[5]" in rows[0]
    csv_lines = (reference / results.CSV).read_text().splitlines()
    assert len(csv_lines) == 7 and csv_lines[0].startswith(
        "point,id,status,error,scanner.standoff_mm,path.overlap"
    )
    page = (reference / "index.html").read_text()
    plots = sorted(p.name for p in (reference / "plots").iterdir())
    assert plots == ["heatmap_coverage.png", "heatmap_total_time_s.png", "pareto.png"]
    for name in plots:
        assert f'src="plots/{name}"' in page
        assert (reference / "plots" / name).stat().st_size > 10_000
    for r in rows:
        assert f'id="point-{r["point"]}"' in page and f'href="points/{r["id"]}/metrics.json"' in page
        assert (reference / "points" / r["id"] / "metrics.json").is_file()
    assert "http" not in page.replace("http-equiv", "")  # self-contained: relative links only


def test_a_rerun_runs_nothing_and_gives_the_same_table(reference, tmp_path, capsys):
    before = table(reference)
    code = cli.main(["sweep", str(write(tmp_path, GRID)), "--out", str(reference), "--engine", "pool"])
    out = capsys.readouterr().out
    assert code == 0 and "6 points, 0 run now, 6 finished before, 0 failed" in out
    assert table(reference) == before


def test_cells_are_reused_between_points_and_give_the_same_clouds(reference, tmp_path):
    spec = study.load_sweep(write(tmp_path, GRID))
    points = sweep.plan(spec) or []
    runner = study.PointRunner()
    outcomes = [runner.run(study.task_of(p, tmp_path / "again", recording=False)) for p in points]
    assert [o.cell_reused for o in outcomes] == [False, True, True, False, True, True]  # per stand-off
    for p in points:
        cloud = study.point_folder(tmp_path / "again", p.id) / "cloud.ply"
        assert cloud.read_bytes() == (study.point_folder(reference, p.id) / "cloud.ply").read_bytes()


@pytest.mark.parametrize("kind", ["pool", "ray"])
def test_every_point_equals_allscan_run_on_its_scenario(reference, tmp_path, kind):
    """The same grid on 2 workers: the clouds of a sample of points are those of `allscan run`."""
    out = tmp_path / "out"
    result = allscan(
        "sweep", str(write(tmp_path, GRID)), "--out", str(out), "--engine", kind, "--workers", "2"
    )
    assert result.returncode == 0, result.stderr
    assert table(out) == table(reference)
    rows = results.read_table(out / results.PARQUET)
    for r in (rows[0], rows[4]):  # a sample: different stand-offs and overlaps
        folder = out / "points" / r["id"]
        document = json.loads((folder / "metrics.json").read_text())
        scenario = {k: v for k, v in document["scenario"].items() if k != "name"}
        single = write(tmp_path, config.to_toml(scenario), f"{r['id']}.toml")
        run = allscan("run", str(single), "--out", str(tmp_path / r["id"]), "--no-rrd", "--quiet")
        assert run.returncode in (0, 1), run.stderr
        for name in ("cloud.ply", "joints.csv", "waypoints.csv"):
            assert (folder / name).read_bytes() == (tmp_path / r["id"] / name).read_bytes(), name
    engines = {"pool": "process pool, 2 workers", "ray": "Ray (local), 2 workers"}
    assert engines[kind] in result.stdout


# A study whose points take long enough to be caught mid-run (about 0.3 s each).
SLOW = (
    FAST.replace("frame_rate_hz = 5.0", "frame_rate_hz = 40.0").replace(
        "points_per_line = 20", "points_per_line = 100"
    )
    + """
[parameters]
"scanner.standoff_mm" = [380.0, 400.0, 420.0]
"path.overlap" = [0.0, 0.1, 0.2]
"""
)


@pytest.fixture(scope="module")
def slow_reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("slow")
    out = root / "out"
    assert cli.main(["sweep", str(write(root, SLOW)), "--out", str(out), *REFERENCE]) == 0
    return out


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "allscan_sim", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def progress_lines(process: subprocess.Popen, count: int) -> list[re.Match]:
    """Read the study's stderr until ``count`` points have been reported."""
    found: list[re.Match] = []
    assert process.stderr is not None
    deadline = time.monotonic() + 180
    while len(found) < count:
        line = process.stderr.readline()
        assert line or process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        match = PROGRESS.match(line.strip())
        if match:
            found.append(match)
    return found


def complete(out: Path) -> int:
    return (
        sum((p / "metrics.json").is_file() for p in (out / "points").iterdir())
        if (out / "points").exists()
        else 0
    )


@pytest.mark.parametrize(
    ("signum", "code", "kind"), [(2, 130, "pool"), (15, 143, "ray")], ids=["SIGINT-pool", "SIGTERM-ray"]
)
def test_an_interrupted_study_resumes_with_the_missing_points_only(
    slow_reference, tmp_path, signum, code, kind
):
    out = tmp_path / "out"
    sweep_file = write(tmp_path, SLOW)
    process = start("sweep", str(sweep_file), "--out", str(out), "--engine", kind, "--workers", "2")
    try:
        progress_lines(process, 2)
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == code, err
    assert "run the same command again to finish the study" in err.strip().splitlines()[-1]
    done = complete(out)
    assert 2 <= done < 9
    assert not (out / results.PARQUET).exists()
    result = allscan("sweep", str(sweep_file), "--out", str(out), "--engine", "pool", "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert f"9 points, {9 - done} run now, {done} finished before, 0 failed" in result.stdout
    assert table(out) == table(slow_reference)
    assert not list(out.glob("points/*/.allscan-*"))  # the killed points' staging folders are gone


@pytest.mark.parametrize("kind", ["pool", "ray"])
def test_a_worker_killed_by_pid_has_its_point_run_again(slow_reference, tmp_path, kind):
    out = tmp_path / "out"
    process = start(
        "sweep", str(write(tmp_path, SLOW)), "--out", str(out), "--engine", kind, "--workers", "1"
    )
    try:
        (first,) = progress_lines(process, 1)
        deadline = time.monotonic() + 60
        while not any(
            not (p.parent / "metrics.json").exists() for p in out.glob("points/*/.allscan-*")
        ):  # the worker is in the middle of its next point
            assert time.monotonic() < deadline
            time.sleep(0.005)
        subprocess.run(["kill", "-9", first.group(4)], check=True)
        stdout, err = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, err
    assert "9 points, 9 run now, 0 finished before, 0 failed" in stdout
    later = {m.group(4) for m in map(PROGRESS.match, err.splitlines()) if m}
    assert first.group(4) not in later and len(later) == 1  # the killed worker's replacement
    assert table(out) == table(slow_reference)


# -- the optimiser, the work window ---------------------------------------------------------

OPTUNA = (
    FAST
    + """
[study]
sampler = "optuna"
samples = 6
batch = 2
seed = 7
[parameters]
"path.overlap" = { low = 0.0, high = 0.5 }
"path.speed_mm_s" = { low = 80.0, high = 160.0 }
[objectives]
total_time_s = "minimize"
[constraints]
coverage = { min = 0.9 }
"""
)


def test_the_optimiser_is_seeded_resumes_and_reports_its_best(tmp_path, capsys):
    sweep_file = write(tmp_path, OPTUNA)
    args = ["sweep", str(sweep_file), "--engine", "inline"]
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 0
    first = capsys.readouterr().out
    assert cli.main([*args, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert table(tmp_path / "a") == table(tmp_path / "b")  # the same seed asks for the same points
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 0
    assert "6 points, 0 run now, 6 finished before" in capsys.readouterr().out
    rows = results.read_table(tmp_path / "a" / results.PARQUET)
    assert len(rows) == 6 and len({r["path.overlap"] for r in rows}) == 6
    page = (tmp_path / "a" / "index.html").read_text()
    assert "optimiser: minimize total_time_s subject to coverage &gt;= 0.9; best: point " in page
    assert "optimiser:" in first
    spec = study.load_sweep(sweep_file)
    best = optimize.optimise(spec, lambda pts: sweep.run_points(pts, tmp_path / "a", engine.InlineEngine()))
    feasible = [r for r in rows if r["coverage"] >= 0.9]
    assert rows[best.best[0]]["total_time_s"] == min(r["total_time_s"] for r in feasible)


def test_optimiser_ranges_are_checked_at_their_extremes(tmp_path, capsys):
    text = OPTUNA.replace(
        '"path.speed_mm_s" = { low = 80.0, high = 160.0 }',
        '"scanner.standoff_mm" = { low = 300.0, high = 600.0 }',
    )
    code = cli.main(["sweep", str(write(tmp_path, text)), "--out", str(tmp_path / "o"), "--engine", "inline"])
    assert code == 2
    assert "(range extremes): point 2 of 4" in capsys.readouterr().err


WORKSPACE_FAST = [
    "--set", "scanner.frame_rate_hz=5", "--set", "scanner.points_per_line=20",
    "--set", "path.beta_max_deg=20", "--set", "target.beta_max_deg=20",
    "--set", "target.max_gap_mm=10",
]  # fmt: skip


def test_the_work_window_maps_reach_coverage_and_cycle_time(tmp_path):
    out = tmp_path / "out"
    result = allscan(
        "workspace", "--out", str(out), "--x", "1600:2400:400", "--y=-400:400:400", "--engine", "pool",
        "--workers", "2", *WORKSPACE_FAST,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rows = results.read_table(out / results.PARQUET)
    assert len(rows) == 9 + 1  # the grid and the default's placement (1800, 0), which it misses
    marks = {(r["placement.x_mm"], r["placement.y_mm"]): r for r in rows}
    assert (1800.0, 0.0) in marks and (2000.0, 0.0) in marks
    for r in rows:
        assert 0.0 <= r["reachable_fraction"] <= 1.0 and r["status"] == "ok"
        assert r["component.center_mm[0]"] == r["placement.x_mm"]
    assert marks[(1800.0, 0.0)]["reachable_fraction"] == 1.0
    lines = result.stdout.splitlines()
    assert any(line.startswith("default: (1800, 0) mm: reach 100.0%, coverage ") for line in lines)
    assert any(line.startswith("thesis: (2000, 0) mm: reach ") for line in lines)
    assert any(line.startswith("best: (") for line in lines)
    page = (out / "index.html").read_text()
    assert 'src="plots/workspace.png"' in page and (out / "plots" / "workspace.png").stat().st_size > 20_000
    assert "default: (1800, 0) mm" in page and "thesis: (2000, 0) mm" in page


def test_the_reach_only_window_scans_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(
        ["workspace", "--out", str(out), "--x", "1400:2600:600", "--y=-600:600:600", "--reach-only"]
    )
    assert code == 0, capsys.readouterr().err
    rows = results.read_table(out / results.PARQUET)
    assert len(rows) == 9 + 1 and all(r["status"] == "planned" for r in rows)
    reach = {(r["placement.x_mm"], r["placement.y_mm"]): r["reachable_fraction"] for r in rows}
    assert reach[(1800.0, 0.0)] == 1.0 and reach[(2600.0, 0.0)] < reach[(2000.0, 0.0)] <= 1.0
    assert not (out / "points").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rz", "0,90"], r"component.center_mm: a sphere part has no orientation to turn about z"),
        (["--x", "2000:1000:100"], r"--x: expected MIN:MAX:STEP"),
        (["--set", "scanner.standof_mm=3"], r"scanner.standof_mm: no such scenario key; did you mean"),
        (["--set", "path.overlap=2"], r"path.overlap: must be >= 0 and <= 0.9, got 2"),
    ],
)
def test_bad_work_windows_fail_in_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    code = cli.main(["workspace", "--out", str(out), "--reach-only", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.splitlines() == [err] and re.search(message, err), err
    assert not out.exists()


def test_pool_workers_run_with_one_thread_each():
    with engine.open_engine("pool", workers=1) as pool:
        assert isinstance(pool, engine.PoolEngine)
        assert pool._executor.submit(engine.thread_settings).result() == {
            **engine.THREAD_ENV,
            "embree_one_thread": True,
        }


@pytest.mark.parametrize("path", sorted((SCENARIOS / "studies").glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_study_is_valid(path):
    spec = study.load_sweep(path)
    points = sweep.plan(spec)
    assert points is None if spec.sampler == "optuna" else len(points or []) >= 20
