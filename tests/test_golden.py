"""Golden outputs: the shipped scenarios, a 2-worker run and the environment's rings replay give
the outputs recorded in tests/golden/outputs.json.

What is compared, for each case:
- cloud.ply, joints.csv, waypoints.csv: their SHA-256, where this machine computes as the one
  that recorded them (same CPU architecture and SIMD level, numpy and mujoco versions: elsewhere
  the last bit of a sine may differ); everywhere, their content as numbers: the same points in
  the same order (count and frame column exact, column sums and a sample of points to 1e-12
  relative), the same joint and waypoint tables to the printed digit;
- metrics.json: every value (numbers to 1e-9 relative), apart from wall times.

Outputs change on purpose (a new feature, a fixed bug): record them again with
``python tests/test_golden.py --update`` and say why in the commit message.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import platform
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np
import pytest
from plyfile import PlyData

from allscan_sim import outputs, pipeline
from allscan_sim.env import ScanEnv, path_actions
from allscan_sim.scenario import Scenario

GOLDEN = Path(__file__).with_name("golden") / "outputs.json"
SCENARIOS = Path(__file__).parents[1] / "scenarios"
FILES = (outputs.CLOUD, outputs.JOINTS, outputs.WAYPOINTS)
SAMPLE = 100  # points of the cloud, rows of a table compared one by one
VOLATILE = {"wall_time_s", "real_time_factor", "allscan_sim"}  # differ run by run
CASES = ("default", "thesis_sphere", "mesh_hub", "mesh_pan", "default_workers_2", "env_rings_replay")


def machine() -> dict:
    """What decides whether float results are bit-identical: CPU, SIMD level, library versions."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    simd = sorted(k for k in ("AVX2", "AVX512F", "AVX512_SKX", "FMA3") if features.get(k))
    return {
        "machine": platform.machine(),
        "simd": simd,
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
    }


def produce(case: str, out: Path) -> None:
    """Write the outputs (no recording) of ``case`` into ``out``."""
    out.mkdir(parents=True)
    if case == "env_rings_replay":
        env = ScanEnv(None, mode="pass", coverage_goal=1.0)
        env.reset()
        for action in path_actions(env):
            if env.step(action).last():
                break
        run = env.episode_run()
    else:
        name = "default" if case == "default_workers_2" else case
        job = Scenario.load(SCENARIOS / f"{name}.toml").build()
        run = pipeline.run(job, workers=2 if case == "default_workers_2" else 1)
    with outputs.staging_dir(out) as staging:
        outputs.write_run(run, out, staging=staging)


def fingerprint(out: Path) -> dict:
    """The comparable content of a run's outputs (see the module docstring)."""
    vertex = PlyData.read(str(out / outputs.CLOUD))["vertex"].data
    columns = [n for n in vertex.dtype.names if n != "frame"]
    sample = np.linspace(0, len(vertex) - 1, min(SAMPLE, len(vertex))).astype(int)
    metrics = json.loads((out / outputs.METRICS).read_text())
    return {
        "sha256": {name: hashlib.sha256((out / name).read_bytes()).hexdigest() for name in FILES},
        "points": len(vertex),
        "frame": hashlib.sha256(np.ascontiguousarray(vertex["frame"]).tobytes()).hexdigest(),
        "column_sums": {n: float(np.sum(vertex[n], dtype=np.float64)) for n in columns},
        "sample": np.column_stack([vertex[n].astype(float) for n in ("x", "y", "z")])[sample].tolist(),
        "tables": {name: table_digest(out / name) for name in (outputs.JOINTS, outputs.WAYPOINTS)},
        "metrics": {k: v for k, v in metrics.items() if k not in VOLATILE}
        | {"metrics": _without(metrics["metrics"], VOLATILE)},
    }


def table_digest(path: Path) -> dict:
    """A CSV table as its header, row count, every numeric column's sum and cell digits (blank
    cells excluded), the SHA-256 of every other column's text, and a sample of its rows."""
    header, *rows = list(csv.reader(path.open()))
    columns, sums, text = list(zip(*rows, strict=True)) if rows else [()] * len(header), {}, {}
    for name, cells in zip(header, columns, strict=True):
        try:
            values = [float(c) for c in cells if c]
        except ValueError:
            text[name] = hashlib.sha256("\n".join(cells).encode()).hexdigest()
            continue
        digits = max((len(c.split(".")[1]) for c in cells if "." in c), default=0)
        sums[name] = [math.fsum(values), digits]
    sample = np.linspace(0, len(rows) - 1, min(SAMPLE // 4, len(rows))).astype(int) if rows else []
    return {
        "header": header,
        "rows": len(rows),
        "sums": sums,
        "text": text,
        "sample": [rows[i] for i in sample],
    }


def _without(value, keys: set[str]):
    if isinstance(value, dict):
        return {k: _without(v, keys) for k, v in value.items() if k not in keys and k != "wall_s"}
    return value


def assert_close(got, want, path: str = "") -> None:
    """Equal structure; numbers within 1e-9 relative (floats) or exact (ints, bools, strings)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), (path, sorted(got), sorted(want))
        for key in want:
            assert_close(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), (path, len(got), len(want))
        for i, (a, b) in enumerate(zip(got, want, strict=True)):
            assert_close(a, b, f"{path}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert isinstance(got, float) and math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12), (
            path,
            got,
            want,
        )
    else:
        assert got == want, (path, got, want)


def assert_tables_close(got: dict, want: dict, name: str) -> None:
    """CSV tables (``table_digest``): the same header, rows and text columns; numeric columns and
    sampled cells equal up to rounding in the last printed digit (at most one unit per cell, and
    in the column sums at most one unit per hundred rows: a rounding flip is rare)."""
    assert (got["header"], got["rows"], got["text"]) == (want["header"], want["rows"], want["text"]), name
    assert got["sums"].keys() == want["sums"].keys(), name
    for column, (total, digits) in want["sums"].items():
        unit = 10.0**-digits
        assert abs(got["sums"][column][0] - total) <= unit * (1 + want["rows"] / 100), (name, column)
    for row, (a, b) in enumerate(zip(got["sample"], want["sample"], strict=True)):
        for col, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                digits = len(y.split(".")[1]) if "." in y else 0
                assert abs(float(x) - float(y)) <= 1.01 * 10.0**-digits, (
                    name,
                    row,
                    want["header"][col],
                    x,
                    y,
                )


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("case", CASES)
def test_outputs_equal_the_recorded_ones(case, golden, tmp_path):
    produce(case, tmp_path / case)
    got, want = fingerprint(tmp_path / case), golden["cases"][case]
    assert got["points"] == want["points"]
    assert got["frame"] == want["frame"]  # every point in the same frame, in the same order
    for column, value in want["column_sums"].items():
        assert math.isclose(got["column_sums"][column], value, rel_tol=1e-12, abs_tol=1e-9), column
    np.testing.assert_allclose(got["sample"], want["sample"], rtol=0, atol=1e-12)
    for name, table in want["tables"].items():
        assert_tables_close(got["tables"][name], table, name)
    assert_close(got["metrics"], want["metrics"])
    if machine() == golden["machine"]:
        assert got["sha256"] == want["sha256"]  # byte for byte where the arithmetic is the same


def test_two_workers_and_the_replay_match_their_references(golden):
    """--workers 2 writes what --workers 1 writes; the environment's replay of the rings covers
    what the fixed path covers to 1 % (the environment's acceptance): the replay scans each ring
    segment as its own pass, whose stripe turns at each waypoint and leaves small wedges
    unsampled on the first ring (holes of about 160 mm² that coverage.png shows)."""
    cases = golden["cases"]
    assert cases["default_workers_2"]["sha256"] == cases["default"]["sha256"]
    replay, fixed = cases["env_rings_replay"]["metrics"]["metrics"], cases["default"]["metrics"]["metrics"]
    assert abs(replay["coverage"] - fixed["coverage"]) < 0.01


def update() -> None:
    """Record the golden outputs of every case on this machine."""
    with tempfile.TemporaryDirectory() as tmp:
        cases = {}
        for case in CASES:
            produce(case, Path(tmp) / case)
            cases[case] = fingerprint(Path(tmp) / case)
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps({"machine": machine(), "cases": cases}, indent=None) + "\n")
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/test_golden.py --update")
    update()
