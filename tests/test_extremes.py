"""Extreme values (issue 11), table-driven: cases derived from every key's bounds in
``config.SCHEMA`` (just beyond each bound, NaN, infinities, huge numbers, wrong types, vector
components beyond ``config.MAX_COORDINATE``, lists too long) and hand-written runs whose cost the
limits or the budget refuse. Each: exit 2, one stderr line ``allscan: error: `` naming the key or
the option, no traceback, nothing on stdout, no output file, within 10 s."""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field

import pytest
from helpers import QUICK_SPHERE, assert_refused, box_mesh, cli_in_process

from allscan_sim import config

SECONDS = 10.0
BEYOND = math.nextafter(config.MAX_COORDINATE, math.inf)  # the first float past the coordinate bound
MESH_BASE = {"component": ['type = "mesh"', 'path = "{part}"'], "path": ['strategy = "raster"']}


@dataclass(frozen=True)
class Case:
    name: str
    tables: dict[str, list[str]]  # TOML lines by table (dotted), over the base
    key: str  # regex the error line must match (the key or the option)
    mesh: bool = False  # on the mesh base (a box), else the default sphere
    args: list[str] = field(default_factory=list)


def toml_number(value: float | int) -> str:
    if isinstance(value, int):
        return str(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(float(value))


def keys():
    """(table, key, Key, the part type it applies to) of every leaf key; tables dotted (component.pose)."""
    for table, schema in config.SCHEMA.items():
        for key, spec in schema.items():
            if isinstance(spec, dict):
                nested = {k: s for k, s in spec.items() if not k.startswith("_")}
                yield from ((f"{table}.{key}", k, s, spec.get("_only")) for k, s in nested.items())
            else:
                yield table, key, spec, spec.only


def numeric_values(spec: config.Key) -> dict[str, str]:
    """Values of a numeric key that its bounds refuse, by name, as TOML."""
    integer = spec.kind == "int"
    out: dict[str, str] = {}
    low, high = spec.low, spec.high
    assert low is not None and high is not None, "every numeric key is bounded"
    if spec.open_low:
        out["at its open low bound"] = toml_number(int(low) if integer else float(low))
    out["below its low bound"] = toml_number(
        int(low) - 1 if integer else math.nextafter(float(low), -math.inf)
    )
    if spec.open_high:
        out["at its open high bound"] = toml_number(int(high) if integer else float(high))
    out["above its high bound"] = toml_number(
        int(high) + 1 if integer else math.nextafter(float(high), math.inf)
    )
    out |= {"nan": "nan", "inf": "inf", "-inf": "-inf"}
    if integer:
        out |= {"huge": str(10**30), "-huge": str(-(10**30)), "a float": "1e308"}
    else:
        out |= {"huge": "1e308", "-huge": "-1e308"}
    out |= {"a string": '"12"', "a boolean": "true", "an array": "[1]"}
    return out


def vector_values(kind: str, spec: config.Key) -> dict[str, str]:
    """Values of a vector key refused whatever its bounds (or beyond ``spec``'s), as TOML."""
    b = repr(BEYOND)
    if kind == "vec3":
        return {
            "beyond MAX_COORDINATE": f"[{b}, 0.0, 0.0]",
            "beyond -MAX_COORDINATE": f"[0.0, 0.0, -{b}]",
            "nan component": "[0.0, nan, 0.0]",
            "inf component": "[0.0, 0.0, inf]",
            "four components": "[1.0, 0.0, 0.0, 0.0]",
            "a string component": '[1.0, "0", 0.0]',
        }
    if kind == "cameras":
        return {
            "beyond MAX_COORDINATE": f"[[0.0, {b}, 0.0], [0.0, -160.0, 0.0]]",
            "nan component": "[[0.0, 160.0, nan], [0.0, -160.0, 0.0]]",
            "three cameras": "[[0.0, 160.0, 0.0], [0.0, -160.0, 0.0], [160.0, 0.0, 0.0]]",
        }
    if kind == "band":
        return {
            "far beyond MAX_COORDINATE": f"[275.0, {b}]",
            "near beyond -MAX_COORDINATE": f"[-{b}, 525.0]",
            "nan width": "nan",
            "inf width": "inf",
            "nan near": "[nan, 525.0]",
            "three entries": "[275.0, 400.0, 525.0]",
        }
    if kind == "list2":  # [low, high] within the key's bounds
        low, high = float(spec.low), float(spec.high)
        return {
            "below its low bound": f"[{math.nextafter(low, -math.inf)!r}, {high!r}]",
            "above its high bound": f"[{low!r}, {math.nextafter(high, math.inf)!r}]",
            "nan": f"[nan, {high!r}]",
            "inf": f"[{low!r}, inf]",
            "reversed": f"[{high!r}, {low!r}]",
        }
    if kind == "axes_range":  # { j2 = [min, max] }
        low, high = float(spec.low), float(spec.high)
        return {
            "below its low bound": f"{{ j2 = [{math.nextafter(low, -math.inf)!r}, 0.0] }}",
            "above its high bound": f"{{ j3 = [0.0, {math.nextafter(high, math.inf)!r}] }}",
            "nan": "{ j1 = [nan, 10.0] }",
            "reversed": "{ j4 = [10.0, -10.0] }",
            "an axis that does not exist": "{ j7 = [-10.0, 10.0] }",
        }
    if kind == "axes_value":  # { j1 = value }
        high = float(spec.high)
        return {
            "zero": "{ j1 = 0.0 }",
            "above its high bound": f"{{ j2 = {math.nextafter(high, math.inf)!r} }}",
            "nan": "{ j3 = nan }",
            "inf": "{ j4 = inf }",
            "a string": '{ j5 = "fast" }',
            "an axis that does not exist": "{ j0 = 10.0 }",
        }
    if kind == "box":
        return {
            "beyond MAX_COORDINATE": f"[[-{b}, 0.0, 0.0], [1.0, 1.0, 1.0]]",
            "nan corner": "[[0.0, 0.0, 0.0], [nan, 1.0, 1.0]]",
            "inf corner": "[[0.0, 0.0, 0.0], [1.0, 1.0, inf]]",
        }
    if kind == "pairs":
        too_many = "[" + ", ".join(["[0.0, 10.0]"] * (config.MAX_LIST + 1)) + "]"
        return {
            f"{config.MAX_LIST + 1} entries": too_many,
            "alpha beyond MAX_COORDINATE": f"[[{b}, 10.0]]",
            "nan alpha": "[[nan, 10.0]]",
            "inf beta": "[[0.0, inf]]",
            "beta above 180": f"[[0.0, {math.nextafter(180.0, 181.0)!r}]]",
        }
    return {}


def string_values(spec: config.Key) -> dict[str, str]:
    out = {"a number": "5", "an array": '["a"]'}
    if spec.choices:
        out["not a choice"] = '"' + spec.choices[0] + 'x"'
    return out


def schema_cases() -> list[Case]:
    cases = []
    for table, key, spec, only in keys():
        if spec.kind in ("float", "int"):
            values = numeric_values(spec)
        elif spec.kind == "str":
            values = string_values(spec)
        else:
            values = vector_values(spec.kind, spec)
        assert values, f"{table}.{key}: no extreme values for kind {spec.kind!r}"
        for what, text in values.items():
            cases.append(
                Case(
                    f"{table}.{key} {what}",
                    {table: [f"{key} = {text}"]},
                    re.escape(f"{table}.{key}"),
                    only == "mesh",
                )
            )
    return cases


SPHERE_5M = ["radius_mm = 5000.0", "center_mm = [8000.0, 0.0, 0.0]"]  # clear of the robot
FINE_SWATHS = ["overlap = 0.9", "waypoint_spacing_mm = 0.1"]
# Coarse cells and coverage samples on the 5 m sphere, so that the path is what gets refused.
COARSE_5M_TARGET = ["cell_mm = 100.0", "max_gap_mm = 20.0"]
COST_CASES = [
    Case(
        "overlap 0.9, 10 mm stripe, 0.1 mm waypoints",
        {"path": FINE_SWATHS, "scanner": ["stripe_length_mm = 10.0"]},
        r"path\.(waypoint_spacing_mm|overlap)",
    ),
    Case(
        "meridians to 180 deg on a 5 m sphere, overlap 0.9, 10 mm stripe",
        {
            "component": SPHERE_5M,
            "path": ['strategy = "meridians"', "beta_max_deg = 180.0", "overlap = 0.9"],
            "scanner": ["stripe_length_mm = 10.0"],
            "target": COARSE_5M_TARGET,
        },
        r"path\.(waypoint_spacing_mm|overlap)",
    ),
    Case(
        "rings to 180 deg on a 5 m sphere, overlap 0.9, 10 mm stripe",
        {
            "component": SPHERE_5M,
            "path": ["beta_max_deg = 180.0", "overlap = 0.9"],
            "scanner": ["stripe_length_mm = 10.0"],
            "target": COARSE_5M_TARGET,
        },
        r"path\.(waypoint_spacing_mm|overlap)",
    ),
    Case(
        "0.1 mm waypoints on a 5 m sphere to 180 deg",
        {
            "component": SPHERE_5M,
            "path": ["beta_max_deg = 180.0", "waypoint_spacing_mm = 0.1"],
            "target": ["max_gap_mm = 20.0"],
        },
        r"path\.waypoint_spacing_mm",
    ),
    Case(
        "1 mm/s at 1000 Hz",
        {"path": ["speed_mm_s = 1.0"], "scanner": ["frame_rate_hz = 1000.0"]},
        r"path\.speed_mm_s",
    ),
    Case(
        "1 mm/s at 1000 Hz on a 5 m sphere to 180 deg",
        {
            "component": SPHERE_5M,
            "path": ["speed_mm_s = 1.0", "beta_max_deg = 180.0"],
            "scanner": ["frame_rate_hz = 1000.0"],
            "target": COARSE_5M_TARGET,
        },
        r"path\.speed_mm_s",
    ),
    Case(
        "100000 points per line x 64 lines",
        {"scanner": ["points_per_line = 100000", "lines = 64"]},
        r"--max-points",
    ),
    Case(
        "100000 points per line x 64 lines at 1000 Hz",
        {"scanner": ["points_per_line = 100000", "lines = 64", "frame_rate_hz = 1000.0"]},
        r"--max-points",
    ),
    Case(
        "1 mm/s at 1000 Hz with 100000 points x 64 lines",
        {
            "path": ["speed_mm_s = 1.0"],
            "scanner": ["points_per_line = 100000", "lines = 64", "frame_rate_hz = 1000.0"],
        },
        r"path\.speed_mm_s|--max-points",
    ),
    Case(
        "100000 points per line, --max-points 1000",
        {"scanner": ["points_per_line = 100000"]},
        r"--max-points",
        args=["--max-points", "1000"],
    ),
    Case(
        "cell 1 mm on a 5 m sphere", {"component": SPHERE_5M, "target": ["cell_mm = 1.0"]}, r"target\.cell_mm"
    ),
    Case(
        "cell 1 mm on a 5 m sphere to 180 deg",
        {"component": SPHERE_5M, "target": ["cell_mm = 1.0", "beta_max_deg = 180.0"]},
        r"target\.cell_mm",
    ),
    Case(
        "an azimuth range of 1e-300 deg",
        {"target": ["alpha_range_deg = [0.0, 1e-300]"]},
        r"target\.alpha_range_deg",
    ),
    Case("--max-points 1", {}, r"--max-points", args=["--max-points", "1"]),
    Case("--max-points 0", {}, r"--max-points", args=["--max-points", "0"]),
    Case("--max-points -5", {}, r"--max-points", args=["--max-points", "-5"]),
    Case("--seed 2**64", {}, r"--seed", args=["--seed", str(2**64)]),
    Case("--workers -1", {}, r"--workers", args=["--workers", "-1"]),
    Case("cell 1 mm on the box", {"target": ["cell_mm = 1.0"]}, r"target\.cell_mm", mesh=True),
    Case(
        "raster of the box: overlap 0.9, 10 mm stripe, 0.1 mm waypoints",
        {"path": ['strategy = "raster"', *FINE_SWATHS], "scanner": ["stripe_length_mm = 10.0"]},
        r"path\.(waypoint_spacing_mm|overlap)",
        mesh=True,
    ),
    Case(
        "raster of the box at 1 mm/s and 1000 Hz",
        {"path": ['strategy = "raster"', "speed_mm_s = 1.0"], "scanner": ["frame_rate_hz = 1000.0"]},
        r"path\.speed_mm_s|--max-points",
        mesh=True,
    ),
]
CASES = schema_cases() + COST_CASES


def document(case: Case, part: str) -> str:
    """The case's TOML: its lines over the base's (a line of the case replaces the base's key)."""
    tables = {t: list(lines) for t, lines in (MESH_BASE if case.mesh else {}).items()}
    for table, lines in case.tables.items():
        given = {line.split("=")[0].strip() for line in lines}
        tables[table] = [
            line for line in tables.get(table, []) if line.split("=")[0].strip() not in given
        ] + lines
    text = "\n".join(f"[{t}]\n" + "\n".join(lines) for t, lines in tables.items()) + "\n"
    return text.replace("{part}", part)


@pytest.fixture(scope="module")
def part(tmp_path_factory) -> str:
    folder = tmp_path_factory.mktemp("part")
    box_mesh((600.0, 400.0, 200.0), (0.0, 0.0, 100.0)).export(folder / "box.stl")
    return str(folder / "box.stl")


def test_there_are_at_least_60_extreme_cases_covering_every_key():
    assert len(CASES) >= 60
    named = {re.sub(r"\\", "", c.key) for c in CASES}
    every = {f"{table}.{key}" for table, key, _, _ in keys()}
    assert every <= named, every - named


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_an_extreme_value_is_refused_in_one_line(case, part, tmp_path, capsys):
    scenario = tmp_path / "extreme.toml"
    scenario.write_text(document(case, part))
    out = tmp_path / "out"
    start = time.perf_counter()
    code, stdout, err = cli_in_process(
        ["run", str(scenario), "--out", str(out), "--no-rrd", *case.args], capsys
    )
    seconds = time.perf_counter() - start
    assert_refused(code, err, out, case.key)
    assert stdout == ""
    assert seconds < SECONDS, f"refused after {seconds:.1f} s"


def test_a_dry_run_prints_the_estimate_that_bounds_the_real_run(tmp_path, capsys):
    """--dry-run: the plan and its cost, nothing written; the real run then has the estimated
    frames and no more points than the estimate's bound."""
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK_SPHERE)
    out = tmp_path / "out"
    code, stdout, err = cli_in_process(["run", str(scenario), "--out", str(out), "--dry-run"], capsys)
    assert code == 0, err
    assert not out.exists()
    estimate = re.search(
        r"estimate: ([\d,]+) frames \(([\d,]+) scanning\) x ([\d,]+) rays, up to ([\d,]+) points", stdout
    )
    assert estimate, stdout
    frames, scanning, rays, points = (int(g.replace(",", "")) for g in estimate.groups())
    assert points == scanning * rays
    code, _, err = cli_in_process(["run", str(scenario), "--out", str(out), "--no-rrd"], capsys)
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["frames"] == frames and m["scan_frames"] - m["unreachable_frames"] <= scanning
    assert 0 < m["points"] <= points
    code, _, err = cli_in_process(
        ["run", str(scenario), "--out", str(out), "--no-rrd", "--max-points", str(points - 1)], capsys
    )
    assert_refused(code, err, None, r"--max-points")
    code, _, err = cli_in_process(
        ["run", str(scenario), "--out", str(out), "--no-rrd", "--max-points", str(points)], capsys
    )
    assert code == 0, err
